"""Evaluate methods on data sets, resumably.

Every method runs on every pair. The per-image part of a method (features, embeddings)
is computed once per image and reused by all pairs containing that image; its time is
still charged to each pair (``runtime_ms = prepare(map) + prepare(live) + compare``), so
``ms_per_pair`` is what one standalone alignment costs. Finished pairs already in the run
folder are skipped, so re-running the same command resumes an interrupted run.
"""

from __future__ import annotations

import json
import os
import platform
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

import cv2

from tralign.datasets import Dataset
from tralign.datasets.base import check_unique_ids
from tralign.errors import DataError, TralignError
from tralign.evaluation.store import RunStore
from tralign.images import freeze_arrays
from tralign.methods import make_method
from tralign.methods.base import Aligner
from tralign.types import ImageRef, Pair

PACKAGES = ("tralign", "numpy", "scipy", "pandas", "pyarrow", "opencv-contrib-python-headless", "mahotas", "torch", "onnxruntime")


@dataclass
class RunReport:
    attempted: int = 0
    skipped: int = 0
    errors: list[str] = field(default_factory=list)
    interrupted: bool = False


def pin_threads(threads: int) -> None:
    """Limit OpenCV (and torch, when installed) to ``threads`` threads in this process."""
    cv2.setNumThreads(threads)
    try:
        import torch
    except ImportError:
        return
    torch.set_num_threads(threads)


class _Terminated(KeyboardInterrupt):
    """SIGTERM turned into an interrupt so the same flush-and-stop path runs."""


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return versions


def git_commit() -> str | None:
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        if out.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=here, capture_output=True, text=True, timeout=5)
        return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


class _ImageCache:
    """Prepared images of one method, keyed by the image's key; errors are cached too."""

    def __init__(self, aligner: Aligner):
        self.aligner = aligner
        self.items: dict[str, tuple[Any, float] | DataError] = {}

    def get(self, ref: ImageRef) -> tuple[Any, float]:
        if ref.key not in self.items:
            try:
                img = ref.load(color=self.aligner.color)
            except DataError as err:
                self.items[ref.key] = err
            else:
                start = time.perf_counter()
                prepared = freeze_arrays(self.aligner.prepare(img))  # shared by many pairs: no method may write to it
                self.items[ref.key] = (prepared, (time.perf_counter() - start) * 1000)
        item = self.items[ref.key]
        if isinstance(item, DataError):
            raise item
        return item


def _row(dataset_name: str, method: str, pair: Pair) -> dict[str, Any]:
    return {
        "dataset": dataset_name,
        "method": method,
        "pair_id": pair.id,
        "condition": pair.condition,
        "sequence": pair.sequence,
        "position": pair.position,
        "tags": ";".join(pair.tags),
        "gt": pair.gt_shift,
        "map_path": str(pair.map_image.key),
        "live_path": str(pair.live_image.key),
    }


def evaluate_pair(aligner: Aligner, cache: _ImageCache, dataset_name: str, pair: Pair) -> dict[str, Any]:
    row = _row(dataset_name, aligner.name, pair)
    try:
        map_prep, map_ms = cache.get(pair.map_image)
        live_prep, live_ms = cache.get(pair.live_image)
    except DataError as err:
        row.update(status="error", reason=str(err), finished_at=time.time())
        return row
    except Exception as err:  # a method that crashes on an image has failed on this pair
        row.update(status="no-estimate", reason=f"method raised {type(err).__name__}: {err}", finished_at=time.time())
        return row
    start = time.perf_counter()
    try:
        estimate = aligner.compare(map_prep, live_prep)
    except Exception as err:
        row.update(status="no-estimate", reason=f"method raised {type(err).__name__}: {err}", finished_at=time.time())
        return row
    compare_ms = (time.perf_counter() - start) * 1000
    error = None
    if estimate.shift is not None and pair.gt_shift is not None:
        error = abs(estimate.shift - pair.gt_shift)
    row.update(
        estimate=estimate.shift,
        abs_error=error,
        status="ok" if estimate.found else "no-estimate",
        reason=estimate.reason,
        matches=estimate.n_matches,
        inliers=estimate.n_inliers,
        score=estimate.score,
        confidence=estimate.confidence,
        runtime_ms=map_ms + live_ms + compare_ms,
        prepare_map_ms=map_ms,
        prepare_live_ms=live_ms,
        compare_ms=compare_ms,
        backend=str(estimate.info.get("backend", "")),
        finished_at=time.time(),
    )
    return row


def evaluate(
    datasets: Iterable[Dataset],
    methods: Iterable[str],
    out: str | Path,
    command: str | None = None,
    threads: int = 1,
    flush_seconds: float = 2.0,
    progress: Callable[[int, int, str], None] | None = None,
    on_start: Callable[[int], None] | None = None,
    jobs: int = 1,
    provenance: dict[str, Any] | None = None,
) -> RunReport:
    """Run every method on every pair of every data set, storing results under ``out``.

    ``jobs > 1`` spreads the pairs over that many worker processes (``threads`` each); an
    image is then prepared at most once per worker rather than once per run. ``provenance``
    (e.g. the experiment file's content) is kept with this invocation's record in ``meta.json``.
    """
    datasets = list(datasets)
    check_unique_ids(datasets)
    pin_threads(threads)
    aligners = {spec: make_method(spec) for spec in methods}
    store = RunStore(out)
    with store.locked():  # one writer per run folder: meta.json and the compaction are not shared
        store.begin(
            {ds.name: dataset_record(ds) for ds in datasets},
            {spec: json.loads(json.dumps(a.config(), default=str)) for spec, a in aligners.items()},
            {**invocation_record(command, threads, jobs), **(provenance or {})},
        )
        store.check_writable()  # fail now, not at the first flush with pairs computed and lost
        return _run(store, datasets, aligners, threads, flush_seconds, progress, on_start, jobs)


def dataset_record(ds: Dataset) -> dict[str, Any]:
    """What ``meta.json`` keeps of a data set: enough to tell whether a later run loads the same pairs."""
    return {
        "root": str(ds.root),
        "loader": ds.loader,
        "options": json.loads(json.dumps(ds.options, default=str)),
        "pairs": len(ds),
        "sha256": ds.checksum(),
        "problems": [str(p) for p in ds.problems],
    }


def invocation_record(command: str | None, threads: int, jobs: int) -> dict[str, Any]:
    return {
        "command": command or " ".join(sys.argv),
        "started": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "pid": os.getpid(),
        "git_commit": git_commit(),
        "versions": package_versions(),
        "threads": threads,
        "jobs": jobs,
        "host": platform.node(),
    }


def _run(
    store: RunStore,
    datasets: list[Dataset],
    aligners: dict[str, Aligner],
    threads: int,
    flush_seconds: float,
    progress: Callable[[int, int, str], None] | None,
    on_start: Callable[[int], None] | None,
    jobs: int,
) -> RunReport:
    done = store.finished_keys()
    report = RunReport()
    todo: list[tuple[str, Dataset, Pair]] = []
    for spec in aligners:
        for ds in datasets:
            for pair in sorted(ds.pairs, key=lambda p: p.map_image.key):
                if (ds.name, spec, pair.id) in done:
                    report.skipped += 1
                else:
                    todo.append((spec, ds, pair))
    if on_start:
        on_start(len(todo))

    previous = signal.getsignal(signal.SIGTERM)

    def on_term(signum: int, frame: Any) -> None:
        raise _Terminated()

    try:
        signal.signal(signal.SIGTERM, on_term)
    except ValueError:  # not in the main thread
        previous = None
    buffer: list[dict[str, Any]] = []
    last_flush = time.monotonic()
    rows = _serial_rows(todo, aligners) if jobs <= 1 else _parallel_rows(todo, jobs, threads)
    try:
        for index, row in enumerate(rows):
            if row["status"] == "error":
                report.errors.append(f"{row['dataset']} {row['pair_id']}: {row['reason']}")
            buffer.append(row)
            report.attempted += 1
            if time.monotonic() - last_flush >= flush_seconds:
                store.append(buffer)
                buffer, last_flush = [], time.monotonic()
            if progress:
                progress(index + 1, len(todo), f"{row['method']} on {row['dataset']}")
    except KeyboardInterrupt:
        report.interrupted = True
    finally:
        rows.close()  # stops the workers of a parallel run
        store.append(buffer)
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if not report.interrupted:
        store.compact()
    return report


def _serial_rows(todo: list[tuple[str, Dataset, Pair]], aligners: dict[str, Aligner]) -> Iterator[dict[str, Any]]:
    caches: dict[str, _ImageCache] = {}
    for spec, ds, pair in todo:
        # One method's cache at a time: memory stays bounded by one method's features.
        if spec not in caches:
            caches.clear()
            caches[spec] = _ImageCache(aligners[spec])
        yield evaluate_pair(aligners[spec], caches[spec], ds.name, pair)


# --- parallel runs: persistent worker processes, each with its own per-image cache ---

_WORKER: dict[str, Any] = {}


def _init_worker(threads: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    pin_threads(threads)


def _evaluate_chunk(spec: str, dataset_name: str, pairs: list[Pair]) -> list[dict[str, Any]]:
    if _WORKER.get("spec") != spec:
        aligner = make_method(spec)
        _WORKER.update(spec=spec, aligner=aligner, cache=_ImageCache(aligner))
    return [evaluate_pair(_WORKER["aligner"], _WORKER["cache"], dataset_name, pair) for pair in pairs]


def _parallel_rows(todo: list[tuple[str, Dataset, Pair]], jobs: int, threads: int) -> Iterator[dict[str, Any]]:
    """Rows from ``jobs`` worker processes, in completion order.

    Work goes out in small chunks of one method and data set, in map-image order, so that
    an interrupt loses little and each worker's cache sees the same images again; an image
    is prepared at most once per worker.
    """
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from itertools import groupby
    from multiprocessing import get_context

    chunk_size = min(16, max(1, len(todo) // (jobs * 8)))
    chunks: list[tuple[str, str, list[Pair]]] = []
    for (spec, name), group in groupby(todo, key=lambda t: (t[0], t[1].name)):
        pairs = [pair for _, _, pair in group]
        chunks += [(spec, name, pairs[i : i + chunk_size]) for i in range(0, len(pairs), chunk_size)]
    # spawn, not fork: forking a process that already started torch/OpenCV threads can hang.
    executor = ProcessPoolExecutor(jobs, mp_context=get_context("spawn"), initializer=_init_worker, initargs=(threads,))
    pending = {executor.submit(_evaluate_chunk, *chunk) for chunk in chunks}
    try:
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                yield from future.result()
    finally:
        executor.shutdown(wait=False, cancel_futures=True)


def load_results(run_dir: str | Path):  # -> pandas.DataFrame
    store = RunStore(run_dir)
    if not store.exists():
        raise TralignError(f"{run_dir}: not a run folder (no meta.json or results/)")
    return store.read()
