"""What each stored result was computed from, so that resuming after the data changed never
mixes old and new results.

A run folder keeps, in ``inputs.parquet``, one row per pair of every data set evaluated
there: a digest of the pair's ground truth and labels, and the first 8 bytes of the SHA-256
of its map and live image files. A later ``evaluate`` into the folder compares its pairs
with these. A pair whose image content, ground truth or labels changed (a flipped image, a
corrected ``gt``) and that has a finished result is *changed*: by default the run is refused with the files named;
with ``rerun_changed`` (``--rerun-changed``) the stored results of those pairs, for every
method in the folder, are replaced by input errors ("input changed") and this run computes
them again. A pair that is new (say, a larger ``--limit``) or gone is not a change. Moving
the data set to another folder is not a change either: only content is compared.

A run folder written before this file existed has no record to compare with: its pairs are
recorded from this run on.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tralign.datasets import Dataset
from tralign.errors import ConfigError, TralignError
from tralign.evaluation.rows import ResultRow
from tralign.evaluation.store import FINISHED, INPUTS_NAME, write_atomically
from tralign.types import ImageRef, Pair

INPUTS_FILE = INPUTS_NAME
_COLUMNS = ["dataset", "pair_id", "labels", "map_sha", "live_sha"]


@dataclass
class Changes:
    """Pairs of one data set whose inputs differ from those of the stored results."""

    dataset: str
    pairs: list[Pair] = field(default_factory=list)
    files: dict[str, int] = field(default_factory=dict)  # changed image file -> pairs using it
    labels: list[str] = field(default_factory=list)  # ids whose ground truth or labels changed

    def describe(self, shown: int = 5) -> str:
        parts = []
        if self.files:
            names = sorted(self.files)
            listed = ", ".join(f"{n} ({self.files[n]} pair{'s' if self.files[n] > 1 else ''})" for n in names[:shown])
            parts.append(f"{len(names)} image file(s) changed: {listed}{' ...' if len(names) > shown else ''}")
        if self.labels:
            listed = ", ".join(repr(i) for i in self.labels[:shown])
            parts.append(f"ground truth or labels of {len(self.labels)} pair(s) changed: {listed}")
        return f"data set {self.dataset!r}: " + "; ".join(parts)


def _digest64(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little", signed=True)


def _file64(sums: dict[str, str], ref: ImageRef) -> int:
    return _digest64(sums.get(str(ref.path), f"unknown:{ref.path}"))


def _labels(pair: Pair) -> int:
    # the part of an image key after its path: crop and transforms, not where the file lives
    extra = "|".join(ref.key[len(str(ref.path)) :] for ref in (pair.map_image, pair.live_image))
    return _digest64(f"{pair.gt_shift}|{pair.condition}|{pair.sequence}|{pair.position}|{extra}")


def input_table(datasets: Iterable[Dataset], sums: dict[str, dict[str, str]]) -> pd.DataFrame:
    """One row per pair: its data set, id, labels digest and image-content digests."""
    frames = []
    for ds in datasets:
        file_sums = sums[ds.name]
        pairs = list(ds.pairs)
        frames.append(
            pd.DataFrame(
                {
                    "dataset": ds.name,
                    "pair_id": [p.id for p in pairs],
                    "labels": np.fromiter((_labels(p) for p in pairs), np.int64, len(pairs)),
                    "map_sha": np.fromiter((_file64(file_sums, p.map_image) for p in pairs), np.int64, len(pairs)),
                    "live_sha": np.fromiter((_file64(file_sums, p.live_image) for p in pairs), np.int64, len(pairs)),
                }
            )
        )
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=_COLUMNS)


def read_inputs(run_dir: Path) -> pd.DataFrame | None:
    """The stored table, or None for a run folder that has none (written before it existed)."""
    path = Path(run_dir) / INPUTS_FILE
    if not path.is_file():
        if os.path.lexists(path):
            # a FIFO, a folder or a dangling link read as "a run from before the record": the resume
            # checked no pair for changed images, then replaced the entry (or failed writing into a folder)
            raise TralignError(f"{path}: not a regular file (the record of the run's inputs is a Parquet file); move it away")
        return None
    try:
        frame = pd.read_parquet(path)
    except Exception as err:
        raise TralignError(f"{path}: unreadable record of the run's inputs ({err}); move it away and re-run") from None
    if list(frame.columns) != _COLUMNS:
        raise TralignError(f"{path}: not tralign's record of the run's inputs (columns {list(frame.columns)})")
    return frame


def changed_pairs(run_dir: Path, datasets: list[Dataset], new: pd.DataFrame, finished: pd.DataFrame) -> list[Changes]:
    """Per data set, the pairs with a finished result (``finished``: its ``dataset`` and
    ``pair_id``) whose inputs differ from the stored record (none without one). A pair whose
    results are all input errors is not a change: the next run computes it anyway, which is
    how a fixed image is picked up."""
    old = read_inputs(run_dir)
    if old is None or old.empty or finished.empty:
        return []
    done = finished[["dataset", "pair_id"]].drop_duplicates()
    merged = new.rename_axis("row").reset_index().merge(old, on=["dataset", "pair_id"], suffixes=("", "_old"))
    merged = merged.merge(done, on=["dataset", "pair_id"])
    differs = merged[
        (merged["labels"] != merged["labels_old"])
        | (merged["map_sha"] != merged["map_sha_old"])
        | (merged["live_sha"] != merged["live_sha_old"])
    ]
    if differs.empty:
        return []
    by_name = {ds.name: ds for ds in datasets}
    result = []
    for name, rows in differs.groupby("dataset", sort=False):
        ds = by_name[name]
        offsets = _offsets(new, name)
        change = Changes(name)
        for row in rows.itertuples(index=False):
            pair = ds.pairs[int(row.row) - offsets]
            change.pairs.append(pair)
            for ref, now, before in (
                (pair.map_image, row.map_sha, row.map_sha_old),
                (pair.live_image, row.live_sha, row.live_sha_old),
            ):
                if now != before:
                    change.files[str(ref.path)] = change.files.get(str(ref.path), 0) + 1
            if row.labels != row.labels_old:
                change.labels.append(pair.id)
        result.append(change)
    return result


def _offsets(table: pd.DataFrame, name: str) -> int:
    """Row of the table where data set ``name``'s pairs start (the table lists them in order)."""
    return int(np.flatnonzero((table["dataset"] == name).to_numpy())[0])


def refuse_changes(run_dir: Path, changes: list[Changes]) -> None:
    """The ConfigError of a run that would mix results from before and after a data change."""
    lines = "; ".join(change.describe() for change in changes)
    raise ConfigError(
        f"the data changed since results in {run_dir} were computed: {lines}. Re-run with --rerun-changed to compute "
        "the pairs that use them again (their stored results become input errors until then), or use a new --out folder"
    )


def stale_rows(stored: pd.DataFrame, changes: list[Changes], reason_of: Any) -> list[dict[str, Any]]:
    """Rows that replace every stored result (any method) of a changed pair: input errors,
    kept out of the statistics and computed again by the next run of that method."""
    rows = []
    for change in changes:
        ids = {pair.id: pair for pair in change.pairs}
        mine = stored[(stored["dataset"] == change.dataset) & stored["pair_id"].isin(list(ids)) & stored["status"].isin(FINISHED)]
        for method, pair_id in zip(mine["method"], mine["pair_id"], strict=True):
            row = ResultRow.of(change.dataset, method, ids[pair_id])
            rows.append(row.failed("error", reason_of(change, ids[pair_id])).record())
    return rows


def write_inputs(run_dir: Path, new: pd.DataFrame) -> None:
    """Store ``new`` as the record, keeping the rows of pairs (and data sets) not in it."""
    path = Path(run_dir) / INPUTS_FILE
    old = read_inputs(run_dir)
    table = new if old is None else pd.concat([old, new], ignore_index=True)
    table = table.drop_duplicates(["dataset", "pair_id"], keep="last").reset_index(drop=True)
    write_atomically(path, table.to_parquet(index=False))


def find_changes(
    store: Any, datasets: list[Dataset], sums: dict[str, dict[str, str]], rerun_changed: bool
) -> tuple[pd.DataFrame, list[Changes]]:
    """This run's input table and its changes against the stored record (see the module
    docstring); refused unless ``rerun_changed``. Nothing is written: see :func:`commit_inputs`."""
    new = input_table(datasets, sums)
    stored = store.read(columns=["status"])
    changes = changed_pairs(store.dir, datasets, new, stored[stored["status"].isin(FINISHED)])
    if changes and not rerun_changed:
        refuse_changes(store.dir, changes)
    return new, changes


def commit_inputs(store: Any, new: pd.DataFrame, changes: list[Changes]) -> int:
    """Make the stored results of changed pairs input errors, then record this run's inputs;
    returns how many results were replaced. In this order: a run killed in between finds the
    input errors and computes the pairs again. Call holding the run folder's lock."""
    marked = 0
    if changes:

        def reason(change: Changes, pair: Pair) -> str:
            files = [str(r.path) for r in (pair.map_image, pair.live_image) if str(r.path) in change.files]
            what = f"image {', '.join(files)} changed" if files else "ground truth or labels changed"
            return f"input changed since this result ({what}); re-run this method to compute it again"

        rows = stale_rows(store.read(columns=["status"]), changes, reason)
        store.append(rows)
        marked = len(rows)
    write_inputs(store.dir, new)
    return marked
