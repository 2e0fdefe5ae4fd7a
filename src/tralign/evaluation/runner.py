"""Evaluate methods on data sets, resumably.

Every method runs on every pair. The per-image part of a method (features, embeddings)
is computed once per image and reused by all pairs containing that image; its time is
still charged to each pair (``runtime_ms = prepare(map) + prepare(live) + compare``), so
``ms_per_pair`` is what one standalone alignment costs. Finished pairs already in the run
folder are skipped, so re-running the same command resumes an interrupted run.

How the work runs (image-then-pair graph, serial / process pool / Dask, caches) is in
:mod:`tralign.evaluation.graph`, :mod:`~tralign.evaluation.executors` and
:mod:`~tralign.evaluation.cache`; this module keeps the run folder and its metadata.
"""

from __future__ import annotations

import json
import os
import platform
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from tralign.datasets import Dataset
from tralign.datasets.base import check_unique_ids
from tralign.errors import TralignError
from tralign.evaluation import graph
from tralign.evaluation.cache import DEFAULT_MAX_PIXELS, DEFAULT_MEMORY_BYTES, MemoryCache, locality_indices
from tralign.evaluation.executors import check_parallelism, make_executor, pin_threads, set_up_evaluation_process
from tralign.evaluation.graph import GraphStats
from tralign.evaluation.inputs import commit_inputs, find_changes
from tralign.evaluation.store import RunStore, check_run_folder
from tralign.methods import make_method
from tralign.methods.base import Aligner

PACKAGES = ("tralign", "numpy", "scipy", "pandas", "pyarrow", "opencv-contrib-python-headless", "mahotas", "torch", "onnxruntime")


@dataclass
class RunReport:
    attempted: int = 0
    skipped: int = 0
    errors: list[str] = field(default_factory=list)
    interrupted: bool = False
    cache: GraphStats = field(default_factory=GraphStats)
    rerun_changed: int = 0  # stored results made input errors because their data changed (rerun_changed)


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
    dask: str | None = None,
    cache_dir: str | Path | None = None,
    memory_bytes: int = DEFAULT_MEMORY_BYTES,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
    provenance: dict[str, Any] | None = None,
    built: dict[str, Aligner] | None = None,
    rerun_changed: bool = False,
) -> RunReport:
    """Run every method on every pair of every data set, storing results under ``out``.

    The work is a two-stage graph (:mod:`tralign.evaluation.graph`): each image is prepared
    once per method, then pairs are compared. ``jobs > 1`` runs it on that many worker
    processes (``threads`` each), ``dask`` (a scheduler address, or ``"local"``) on a Dask
    cluster; the results are the same as a serial run's. Prepared images are kept in memory
    up to ``memory_bytes`` and, with ``cache_dir``, on disk for later runs. Images above
    ``max_pixels`` are refused as bad input.
    ``provenance`` (e.g. the experiment file's content) is kept with this invocation's record
    in ``meta.json``. ``built``: methods already built for some of the specs (e.g. by
    ``Experiment.build_methods``), used as they are instead of being built (and their weights
    loaded) again. When the data changed since results already in ``out`` were computed (an
    image's content, a pair's ground truth), the run is refused naming what changed, unless
    ``rerun_changed``: then those pairs are computed again (:mod:`tralign.evaluation.inputs`).
    """
    out = check_run_folder(out)
    check_parallelism(jobs, threads)
    datasets = list(datasets)
    check_unique_ids(datasets)
    set_up_evaluation_process(threads)  # the serial run prepares images in this process
    aligners = {spec: (built or {}).get(spec) or make_method(spec) for spec in methods}
    pin_threads(threads)  # again: building a method may have imported torch
    store = RunStore(out)
    with store.locked():  # one writer per run folder: meta.json and the compaction are not shared
        sums = {ds.name: ds.file_checksums() for ds in datasets}
        inputs, changes = find_changes(store, datasets, sums, rerun_changed)  # data changed since the stored results?
        store.begin(
            {ds.name: dataset_record(ds, sums[ds.name]) for ds in datasets},
            {spec: json.loads(json.dumps(a.config(), default=str)) for spec, a in aligners.items()},
            {**invocation_record(command, threads, jobs), **(provenance or {})},
        )
        store.check_writable()  # fail now, not at the first flush with pairs computed and lost
        rerun = commit_inputs(store, inputs, changes)
        execution = _Execution(jobs, threads, dask, cache_dir, memory_bytes, max_pixels)
        report = _run(store, datasets, aligners, flush_seconds, progress, on_start, execution)
        report.rerun_changed = rerun
        return report


def dataset_record(ds: Dataset, file_sums: dict[str, str] | None = None) -> dict[str, Any]:
    """What ``meta.json`` keeps of a data set: enough to tell whether a later run loads the same pairs."""
    return {
        "root": str(ds.root),
        "loader": ds.loader,
        "options": json.loads(json.dumps(ds.options, default=str)),
        "pairs": len(ds),
        "sha256": ds.checksum(file_sums),
        "problems": [str(p) for p in ds.problems],
    }


def invocation_record(command: str | None, threads: int, jobs: int) -> dict[str, Any]:
    return {
        "command": command or " ".join(sys.argv),
        "started": datetime.now(UTC).isoformat(timespec="seconds"),
        "pid": os.getpid(),
        "git_commit": git_commit(),
        "versions": package_versions(),
        "threads": threads,
        "jobs": jobs,
        "host": platform.node(),
    }


@dataclass(frozen=True)
class _Execution:
    """Where and how the graph runs: see :func:`evaluate`."""

    jobs: int
    threads: int
    dask: str | None
    cache_dir: str | Path | None
    memory_bytes: int
    max_pixels: int | None


def _run(
    store: RunStore,
    datasets: list[Dataset],
    aligners: dict[str, Aligner],
    flush_seconds: float,
    progress: Callable[[int, int, str], None] | None,
    on_start: Callable[[int], None] | None,
    execution: _Execution,
) -> RunReport:
    done = store.finished_keys()
    report = RunReport()
    todo = graph.WorkList()
    orders = [locality_indices(ds.pairs, key=lambda p: (p.map_image, p.live_image)) for ds in datasets]
    for spec in aligners:
        for ds, order in zip(datasets, orders):
            if done:
                finished = np.fromiter(
                    ((ds.name, spec, ds.pairs[i].id) in done for i in order.tolist()), dtype=bool, count=len(order)
                )
                report.skipped += int(finished.sum())
                todo.add(spec, ds.name, ds.pairs, order[~finished])
            else:
                todo.add(spec, ds.name, ds.pairs, order)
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
    executor = make_executor(execution.jobs, execution.threads, execution.dask)
    graph.register_aligners(aligners)
    memory = MemoryCache(execution.memory_bytes, size_of=graph.held_bytes)
    rows = graph.graph_rows(todo, executor, memory, execution.cache_dir, execution.max_pixels, report.cache)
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
        rows.close()
        executor.close()  # stops the workers of a parallel run
        store.append(buffer)
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if not report.interrupted:
        store.compact()
    return report


def load_results(run_dir: str | Path):  # -> pandas.DataFrame
    store = RunStore(run_dir)
    if not store.exists():
        raise TralignError(f"{run_dir}: not a run folder (no meta.json or results/)")
    return store.read()
