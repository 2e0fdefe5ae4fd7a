"""A run folder: per-pair results as Parquet parts plus a metadata file. This module is the
only one that reads or writes one (``meta.json``, ``results/``, ``lock``, ``experiment.yaml``).

Results are appended as small Parquet files written atomically (temporary name, then
``os.replace``), so a crash or ``kill`` loses at most the rows since the last flush and
never leaves a half-written file. Reading merges all parts and keeps the newest row per
``(dataset, method, pair_id)``, which is how a re-run that retries failed inputs wins.

One run folder holds one experiment: ``meta.json`` records, per data set, the loader and
its options (protocol, reference...), per method its configuration, and one record per
invocation (the rules: :mod:`tralign.evaluation.meta`). The columns are
:class:`~tralign.evaluation.rows.ResultRow`'s. A writer holds an exclusive lock on the folder (``lock``, ``fcntl.flock``) for
its whole run, so a second ``evaluate`` on the same folder stops at once with the process id
of the first instead of racing it on ``meta.json`` and on the compaction of the parts.
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import re
import stat
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from tralign.errors import TralignError
from tralign.evaluation.folder_checks import KEY, REQUIRED_COLUMNS, check_meta_shape, check_part_columns
from tralign.evaluation.meta import folder_experiment, with_invocation
from tralign.evaluation.rows import COLUMNS, TEXT_COLUMNS, ResultRow
from tralign.files import atomic_write, release_lock, try_lock, write_holder

#: options of a synthetic-condition run; another invocation may add conditions to a run folder
CONDITION_OPTIONS = ("conditions", "condition_seed", "condition_severity")
#: statuses of a finished pair; "error" (bad input) is retried by the next run
FINISHED = ("ok", "no-estimate")


#: files beside meta.json that a run writes (the inputs record: tralign.evaluation.inputs)
INPUTS_NAME = "inputs.parquet"
EXPERIMENT_NAME = "experiment.yaml"

# Lock files this process holds. A forked pool worker inherits them; closing its copies keeps
# the lock the driver's alone (closing one copy of an flock'ed descriptor does not unlock it).
_HELD_LOCKS: set[int] = set()


def _close_inherited_locks() -> None:
    for fd in list(_HELD_LOCKS):
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD_LOCKS.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_inherited_locks)


class RunFolderBusy(TralignError):
    """Another process is writing to the run folder."""


class RunStore:
    def __init__(self, run_dir: str | Path):
        self.dir = Path(run_dir)
        self.parts_dir = self.dir / "results"
        self.meta_path = self.dir / "meta.json"
        self.lock_path = self.dir / "lock"

    @contextmanager
    def locked(self) -> Iterator[None]:
        """Hold the run folder for one writer; a second one gets :class:`RunFolderBusy` at once.

        The kernel drops an ``flock`` when its holder dies, so a killed run never leaves a
        stale lock behind; the pid in the file is only there for the message.
        """
        self._ensure_dir()
        self._check_not_foreign()
        try:
            # never through a link: a ``lock`` that is a link is refused above; this closes the race too
            fd, holder = try_lock(self.lock_path)
        except OSError as err:  # read-only folder: say so before any pair is computed
            raise TralignError(f"{self.dir}: cannot write results here ({err.strerror or err})") from None
        if fd is None:
            raise RunFolderBusy(
                f"run folder {self.dir} is in use by process {holder}; wait for it to finish or use another --out folder"
            )
        _HELD_LOCKS.add(fd)
        try:
            self._write_pid(fd)
            self._remove_partial_writes()
            yield
        finally:
            _HELD_LOCKS.discard(fd)
            release_lock(fd)

    def _check_not_foreign(self) -> None:
        """A TralignError naming the files when ``--out`` is a folder that holds, under the names
        a run writes (``lock``, ``meta.json``, ``inputs.parquet``, ``experiment.yaml``), files
        that are not a run's: a writer truncates ``lock`` and replaces the others, and a user's
        own ``meta.json`` or ``experiment.yaml`` in a folder named by mistake must not be lost."""
        foreign = []
        try:
            info = os.lstat(self.lock_path)
        except FileNotFoundError:
            pass
        except OSError as err:
            raise TralignError(f"{self.lock_path}: cannot use as a run folder's lock ({err.strerror or err})") from None
        else:
            # a run's lock is empty or holds its writer's pid (and host)
            if not stat.S_ISREG(info.st_mode) or not re.fullmatch(rb"(\d+( [\w.-]+)?)?\s*", _head(self.lock_path)):
                foreign.append(self.lock_path.name)
        if not self._is_run_meta():
            foreign += [n for n in (self.meta_path.name, INPUTS_NAME, EXPERIMENT_NAME) if os.path.lexists(self.dir / n)]
        if foreign:
            raise TralignError(
                f"{self.dir}: holds {', '.join(foreign)} that {'are' if len(foreign) > 1 else 'is'} not a tralign run's, "
                "which a run would overwrite; name a new or empty --out folder, or move them away"
            )

    def _is_run_meta(self) -> bool:
        """Whether ``meta.json`` is a run's (an object with its ``invocations`` list); a
        missing one is not, an unreadable one is left to :meth:`read_meta` to name."""
        if not self.meta_path.is_file():
            return False
        try:
            meta = json.loads(self.meta_path.read_text())
        except (OSError, UnicodeDecodeError, ValueError, RecursionError):
            return True
        return not isinstance(meta, dict) or isinstance(meta.get("invocations"), list)

    def _write_pid(self, fd: int) -> None:
        """The holder's pid in the lock file, for the message of a second writer; a full disk
        says so with the lock file's path (``os.pwrite`` names no file)."""
        try:
            write_holder(fd)
        except OSError as err:  # the caller's clean-up releases the lock
            raise TralignError(f"{self.lock_path}: cannot write results here ({err.strerror or err})") from None

    def _remove_partial_writes(self) -> None:
        """Temporary files left by a writer killed mid-write (kill -9 runs no clean-up). Only
        called holding the lock, so no live writer owns them."""
        # only the names of tralign's temporary files (atomic_write's, check_writable's probe):
        # another ``.*.tmp`` in results/ may be anyone's
        found = [*self.parts_dir.glob(".part-*.tmp"), *self.parts_dir.glob(".probe-*.tmp")] if self.parts_dir.is_dir() else []
        for tmp in found:
            with contextlib.suppress(OSError):
                tmp.unlink()

    def begin(self, datasets: dict[str, dict[str, Any]], methods: dict[str, dict[str, Any]], invocation: dict[str, Any]) -> None:
        """Check that this invocation belongs to the experiment in the folder, then record it
        (:func:`tralign.evaluation.meta.with_invocation`). Call it holding :meth:`locked`."""
        self.write_meta(with_invocation(self.read_meta(), self.dir, datasets, methods, invocation))

    @contextmanager
    def writing(
        self,
        datasets: dict[str, dict[str, Any]],
        methods: dict[str, dict[str, Any]],
        invocation: dict[str, Any],
        flush_seconds: float = 2.0,
        check_inputs: Callable[[], Callable[[], object]] | None = None,
    ) -> Iterator[RunWriter]:
        """The folder held for one run (:meth:`locked`), this invocation recorded (:meth:`begin`),
        and the :class:`RunWriter` the run's rows go through; rows not yet written are written
        on the way out, whatever ends the run.

        ``check_inputs`` runs holding the lock before anything is recorded (it may refuse the
        run); what it returns runs once the folder is known to be writable, before the writer
        reads which pairs are finished (:mod:`tralign.evaluation.inputs`)."""
        made = self._not_there_yet()
        writer = None
        held = False
        try:
            with self.locked():  # one writer per run folder: meta.json and the compaction are not shared
                held = True
                # a run that started beside this one may have written its files between the look above and this
                # lock: they are its own, never this refusal's to remove (the lock file and folders locked() makes)
                made = [p for p in made if p in self._made_by_locking() or not os.path.lexists(p)]
                # another experiment first: a grid with another --condition-seed was refused as 'ground truth or
                # labels changed, re-run with --rerun-changed', and that flag then met this refusal
                with_invocation(copy.deepcopy(self.read_meta()), self.dir, datasets, methods, invocation)
                commit = check_inputs() if check_inputs is not None else None
                self.begin(datasets, methods, invocation)
                self.check_writable()  # fail now, not at the first flush with pairs computed and lost
                if commit is not None:
                    commit()
                writer = RunWriter(self, invocation, flush_seconds)
                try:
                    yield writer
                finally:
                    writer.flush()
        except BaseException:
            if writer is None:  # refused before the run began: the file system as it was
                # not holding the lock (another run has it): only the empty folders this call made are this call's
                self._remove(made if held else [p for p in made if p in (self.dir, *self.dir.parents)])
            raise

    def _made_by_locking(self) -> tuple[Path, ...]:
        return (self.lock_path, self.dir, *self.dir.parents)

    def _not_there_yet(self) -> list[Path]:
        """What a run may create that is not there now, the deepest first: its files, then the
        folder and its parents (a folder the user made is never among them)."""
        files = (self.lock_path, self.meta_path, self.dir / INPUTS_NAME, self.parts_dir)
        folders = (self.dir, *self.dir.parents)
        return [path for path in (*files, *folders) if not os.path.lexists(path)]

    @staticmethod
    def _remove(made: list[Path]) -> None:
        """Remove what :meth:`_not_there_yet` listed; a folder only once empty (one that another
        process wrote into meanwhile is left as it is)."""
        for path in made:
            with contextlib.suppress(OSError):
                if path.is_dir() and not path.is_symlink():
                    path.rmdir()
                else:
                    path.unlink()

    def exists(self) -> bool:
        return self.meta_path.is_file() or self.parts_dir.is_dir()

    # --- metadata ---
    def read_meta(self) -> dict[str, Any]:
        if not self.meta_path.is_file():
            return {}
        try:
            meta = json.loads(self.meta_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise TralignError(f"{self.meta_path}: unreadable run metadata ({err}); repair or move it away") from None
        except RecursionError:
            raise TralignError(f"{self.meta_path}: unreadable run metadata (nested too deeply); repair or move it away") from None
        check_meta_shape(meta, self.meta_path)
        checked: dict[str, Any] = meta
        return checked

    def _ensure_dir(self) -> None:
        if self.dir.exists() and not self.dir.is_dir():
            raise TralignError(f"{self.dir}: is a file, not a run folder")
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:  # e.g. a parent of --out is a file
            raise TralignError(f"{self.dir}: cannot use as a run folder ({err.strerror or err})") from None

    def write_meta(self, meta: dict[str, Any]) -> None:
        self._ensure_dir()
        write_atomically(self.meta_path, json.dumps(meta, indent=2, default=str).encode())

    def write_text(self, name: str, text: str) -> None:
        """A small file beside ``meta.json``, written atomically."""
        self.dir.mkdir(parents=True, exist_ok=True)
        write_atomically(self.dir / name, text.encode())

    # --- results ---
    def append(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Write ``rows`` (column -> value, e.g. :meth:`ResultRow.record`) as one new part."""
        if not rows:
            return
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        frame = pd.DataFrame(rows, columns=COLUMNS)
        for column in TEXT_COLUMNS:  # all missing: None (Arrow's null type), not pandas' float NaN, so parts merge
            if not frame[column].notna().any():
                frame[column] = None
        name = f"part-{time.time_ns()}-{os.getpid()}-{uuid.uuid4().hex[:6]}.parquet"
        _write_parquet(frame, self.parts_dir / name)

    def check_writable(self) -> None:
        """Raise a TralignError naming the folder unless a result part can be written there."""
        try:
            self.parts_dir.mkdir(parents=True, exist_ok=True)
            probe = self.parts_dir / f".probe-{os.getpid()}-{uuid.uuid4().hex[:6]}.tmp"
            probe.write_bytes(b"tralign")
            probe.unlink()
        except OSError as err:
            raise TralignError(f"{self.parts_dir}: cannot write results here ({err.strerror or err})") from None

    def read(self, columns: list[str] | None = None) -> pd.DataFrame:
        """All results, one row per (dataset, method, pair): the last finished wins.
        ``columns``: only these (plus what decides the winner), e.g. to list finished pairs cheaply."""
        if columns is not None:
            columns = list(dict.fromkeys([*KEY, "finished_at", *columns]))
        # A writer compacting the folder meanwhile (``tralign summary`` during a run) removes
        # parts only after their merged copy is in place, so listing again finds every row.
        for _ in range(5):
            parts = self._parts()
            try:
                frames = [_read_part(part, columns) for part in parts]
                break
            except FileNotFoundError:
                continue
        else:
            raise TralignError(
                f"{self.parts_dir}: result parts kept disappearing while reading; is another process compacting it?"
            )
        if not frames:
            return pd.DataFrame(columns=columns or COLUMNS)
        frame = pd.concat(frames, ignore_index=True)
        frame = frame.sort_values("finished_at", kind="stable").drop_duplicates(KEY, keep="last")
        return frame.reset_index(drop=True)

    def _parts(self) -> list[Path]:
        return sorted(self.parts_dir.glob("part-*.parquet")) if self.parts_dir.is_dir() else []

    def finished_keys(self) -> set[tuple[str, str, str]]:
        frame = self.read(columns=["status"])
        done = frame[frame["status"].isin(FINISHED)]
        return set(zip(done["dataset"], done["method"], done["pair_id"], strict=False))

    def compact(self) -> None:
        """Merge all parts into one (atomically), e.g. at the end of a run.

        Part by part, not through one table of the whole run: the winner of each key is found
        from the key columns alone, then each part's winning rows are streamed to the merged
        file, so memory stays at one part however long the run was (a whole 100,000-pair
        table took ~100 MB more than the run itself).
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        parts = self._parts()
        if len(parts) <= 1:
            return
        keys = []
        for index, part in enumerate(parts):
            frame = _read_part(part, [*KEY, "finished_at"])
            keys.append(frame.assign(_part=index, _row=np.arange(len(frame))))
        # The same winner as read(): part order, then a stable sort by finish time, the last wins.
        winners = pd.concat(keys, ignore_index=True).sort_values("finished_at", kind="stable")
        winners = winners.drop_duplicates(KEY, keep="last")
        rows_of = {index: np.sort(group["_row"].to_numpy()) for index, group in winners.groupby("_part")}
        del keys, winners
        try:  # int64 in one part and double in another (a column with a None) become double, as in pandas.concat
            schema = pa.unify_schemas([pq.read_schema(part).remove_metadata() for part in parts], promote_options="permissive")
        except (pa.ArrowTypeError, pa.ArrowInvalid):  # parts of an older tralign whose types do not merge
            self._compact_in_memory(parts)
            return
        path = self.parts_dir / f"part-{time.time_ns()}-{os.getpid()}-merged.parquet"
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            with pq.ParquetWriter(tmp, schema) as writer:
                for index, part in enumerate(parts):
                    if index in rows_of:
                        table = pq.read_table(part).replace_schema_metadata(None)
                        writer.write_table(table.take(pa.array(rows_of[index])).select(schema.names).cast(schema))
            os.replace(tmp, path)
        except OSError as err:
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
            raise TralignError(f"{self.parts_dir}: cannot write results ({err.strerror or err}); the parts are kept") from None
        for part in parts:
            part.unlink(missing_ok=True)

    def _compact_in_memory(self, parts: list[Path]) -> None:
        frame = self.read()
        _write_parquet(frame, self.parts_dir / f"part-{time.time_ns()}-{os.getpid()}-merged.parquet")
        for part in parts:
            part.unlink(missing_ok=True)


class RunWriter:
    """One run's writes to its folder (see :meth:`RunStore.writing`): the pairs it finished
    before, its rows, at least every ``flush_seconds`` (a kill loses at most that much), and
    what a finished run leaves."""

    def __init__(self, store: RunStore, invocation: dict[str, Any], flush_seconds: float):
        self.store, self.invocation, self.flush_seconds = store, invocation, flush_seconds
        #: ``(dataset, method, pair id)`` of the pairs finished by earlier runs: skipped
        self.finished = store.finished_keys()
        self._buffer: list[dict[str, Any]] = []
        self._last_flush = time.monotonic()

    def add(self, row: ResultRow) -> None:
        self._buffer.append(row.record())
        if time.monotonic() - self._last_flush >= self.flush_seconds:
            self.flush()

    def flush_if_due(self) -> None:
        """Write the buffered rows if ``flush_seconds`` have passed since the last write: called
        while the run computes without rows to add (:attr:`tralign.evaluation.graph.Scheduler.tick`)."""
        if self._buffer and time.monotonic() - self._last_flush >= self.flush_seconds:
            self.flush()

    def flush(self) -> None:
        self.store.append(self._buffer)
        self._buffer, self._last_flush = [], time.monotonic()

    def complete(self) -> None:
        """The run got through its work: one part instead of many, and, for an experiment,
        ``experiment.yaml`` with the data sets, methods and conditions of every invocation in the
        folder, so that ``tralign evaluate --config OUT/experiment.yaml`` re-creates the whole folder."""
        self.flush()
        self.store.compact()
        experiment = self.invocation.get("experiment")
        if experiment is not None:
            merged = folder_experiment(self.store.read_meta(), experiment)
            self.store.write_text(EXPERIMENT_NAME, yaml.safe_dump(merged, sort_keys=False))


def load_results(run_dir: str | Path) -> pd.DataFrame:
    """The results of a run folder, one row per (dataset, method, pair): see :meth:`RunStore.read`."""
    store = RunStore(run_dir)
    if not store.exists():
        raise TralignError(f"{run_dir}: not a run folder (no meta.json or results/)")
    return store.read()


def require_results(run_dir: str | Path) -> pd.DataFrame:
    """:func:`load_results`, or a TralignError naming ``run_dir`` when the folder holds no results
    yet (a ``meta.json`` of a run that was stopped before its first pair, or is still computing
    it). Every command that reads a run's results refuses such a folder alike: ``summary`` printed
    an empty table with exit status 0 and ``compare`` said the run has no methods, where
    ``report`` refused it."""
    results = load_results(run_dir)
    if results.empty:
        raise TralignError(f"{run_dir}: the run has no results yet")
    return results


def _head(path: Path, size: int = 64) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(size)
    except OSError:
        return b"?"


def _read_part(part: Path, columns: list[str] | None = None) -> pd.DataFrame:
    if os.path.lexists(part) and not part.is_file():
        # a FIFO, a folder or a dangling link: Arrow's FileNotFoundError made every read retry, then
        # blame "another process compacting" the folder
        raise TralignError(f"{part}: not a regular file (a result part is a Parquet file); move it away and re-run")
    try:
        frame = pd.read_parquet(part, columns=columns)
    except FileNotFoundError:
        raise
    except Exception as err:  # a foreign or damaged file must not hide the rest
        missing = _missing_columns(part, columns)
        # Arrow's error for a missing column of a foreign Parquet file is its whole schema, one field a line
        detail = f"not tralign's: no column {missing[0]!r}" if missing else str(err)
        raise TralignError(f"{part}: unreadable result part ({detail}); move it away and re-run") from None
    check_part_columns(frame, part, REQUIRED_COLUMNS if columns is None else [c for c in REQUIRED_COLUMNS if c in columns])
    return frame


def _missing_columns(part: Path, columns: list[str] | None) -> list[str]:
    """The ``columns`` a readable Parquet file lacks (none when it cannot be read at all)."""
    if not columns:
        return []
    try:
        import pyarrow.parquet as pq

        names = set(pq.read_schema(part).names)
    except Exception:
        return []
    return [c for c in columns if c not in names]


def _write_parquet(frame: pd.DataFrame, path: Path) -> None:
    """Write atomically; on failure (disk full, read-only) nothing partial is left, and the error says where."""
    try:
        atomic_write(path, frame.to_parquet(index=False))
    except OSError as err:
        raise TralignError(f"{path.parent}: cannot write results ({err.strerror or err}); {len(frame)} rows not saved") from None


def write_atomically(path: Path, data: bytes) -> None:
    """``data`` in ``path`` whole or not at all; a failure (disk full, read-only) is a TralignError naming ``path``."""
    try:
        atomic_write(path, data)
    except OSError as err:
        raise TralignError(f"{path}: cannot write ({err.strerror or err})") from None
