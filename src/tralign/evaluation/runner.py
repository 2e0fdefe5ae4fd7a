"""Evaluate methods on data sets, resumably: :func:`evaluate`.

Every method runs on every pair. The per-image part of a method (features, embeddings)
is computed once per image and reused by all pairs containing that image; its time is
still charged to each pair (``runtime_ms = prepare(map) + prepare(live) + compare``), so
``ms_per_pair`` is what one standalone alignment costs. Finished pairs already in the run
folder are skipped, so re-running the same command resumes an interrupted run.

One evaluation, layer by layer: the work list (:mod:`~tralign.evaluation.worklist`) goes to
the task graph (:mod:`~tralign.evaluation.graph`, :mod:`~tralign.evaluation.remote`), which
submits the tasks (:mod:`~tralign.evaluation.tasks`) to an executor
(:mod:`~tralign.evaluation.executors`); the rows go to the run folder
(:mod:`~tralign.evaluation.store`). How it runs is one :class:`ExecutionOptions`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Generator, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tralign.datasets import Dataset
from tralign.datasets.base import check_unique_ids
from tralign.errors import ConfigError
from tralign.evaluation import tracks
from tralign.evaluation.executors import check_parallelism, make_executor, pin_threads, set_up_evaluation_process
from tralign.evaluation.folder_checks import check_run_folder
from tralign.evaluation.graph import GraphStats, LocalScheduler
from tralign.evaluation.inputs import commit_inputs, find_changes
from tralign.evaluation.interrupts import guarded
from tralign.evaluation.meta import dataset_record, invocation_record
from tralign.evaluation.options import ExecutionOptions
from tralign.evaluation.remote import RemoteScheduler
from tralign.evaluation.rows import ResultRow
from tralign.evaluation.store import RunStore, load_results
from tralign.evaluation.tasks import TaskSettings, Workbench
from tralign.evaluation.worklist import make_worklist
from tralign.methods import make_method
from tralign.methods.base import Aligner


@dataclass
class RunReport:
    attempted: int = 0
    skipped: int = 0
    errors: list[str] = field(default_factory=list)
    interrupted: bool = False
    cache: GraphStats = field(default_factory=GraphStats)
    rerun_changed: int = 0  # stored results made input errors because their data changed (rerun_changed)
    data_problems: int = 0  # loader problems (rows left out of the data sets); set by the CLI, which loads them
    while_stopping: int = 0  # Ctrl-C / SIGTERM that came while an interrupted run was saving its rows


def _as_lists(datasets: Dataset | Iterable[Dataset], methods: str | Iterable[str]) -> tuple[list[Dataset], list[str]]:
    """The data sets and method specs as lists; one Dataset or one spec string is taken as
    one. Otherwise a Dataset is iterated as its pairs (an AttributeError on ``Pair``) and a
    string as its characters (``unknown method 's'``): neither said what was wrong."""
    listed = [datasets] if isinstance(datasets, Dataset) else list(datasets)
    for ds in listed:
        if not isinstance(ds, Dataset):
            raise ConfigError(f"evaluate takes data sets (tralign.datasets.open_dataset(path)), not {type(ds).__name__}")
    specs = [methods] if isinstance(methods, str) else list(methods)
    for spec in specs:
        if not isinstance(spec, str):
            raise ConfigError(f"evaluate takes method specs as strings (e.g. 'star-brief'), not {spec!r}")
    return listed, specs


def evaluate(
    datasets: Dataset | Iterable[Dataset],
    methods: str | Iterable[str],
    out: str | Path,
    options: ExecutionOptions | None = None,
    *,
    command: str | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    on_start: Callable[[int], None] | None = None,
    provenance: dict[str, Any] | None = None,
    built: dict[str, Aligner] | None = None,
    rerun_changed: bool = False,
    **settings: Any,
) -> RunReport:
    """Run every method on every pair of every data set, storing results under ``out``.

    ``datasets``: data sets from :func:`tralign.datasets.open_dataset` (or one); ``methods``:
    method specs (or one, ``"star-brief"``).

    How (workers, threads, caches, ...) is ``options``, with any of its fields also given as
    a keyword (``evaluate(ds, ["sift"], out, jobs=2)``); the results do not depend on it.
    ``progress(done, total, what)`` is called after each pair, ``on_start(total)`` once the
    pairs left to do are known. ``provenance`` (e.g. the experiment, as ``{"experiment":
    Experiment.to_dict()}``) is kept with this invocation's record in ``meta.json``.
    ``built``: methods already built for some of the specs (e.g. by
    ``Experiment.build_methods``), used as they are instead of being built (and their weights
    loaded) again. When the data changed since results already in ``out`` were computed (an
    image's content, a pair's ground truth), the run is refused naming what changed, unless
    ``rerun_changed``: then those pairs are computed again (:mod:`tralign.evaluation.inputs`).
    """
    datasets, methods = _as_lists(datasets, methods)
    options = (options or ExecutionOptions()).with_settings(**settings)
    out = check_run_folder(out)
    check_parallelism(options.jobs, options.threads)
    _check_cache_folder(options.cache_dir)
    check_unique_ids(datasets)
    set_up_evaluation_process(options.threads)  # the serial run prepares images in this process
    aligners = {spec: (built or {}).get(spec) or make_method(spec) for spec in methods}
    # a data set on a track (multi-experience, sequence) is evaluated by tralign.evaluation.tracks
    on_tracks = tracks.track_aligners(datasets, aligners)
    pin_threads(options.threads)  # again: building a method may have imported torch
    sums = {ds.name: ds.file_checksums() for ds in datasets}
    records = (
        {ds.name: dataset_record(ds, sums[ds.name]) for ds in datasets},
        {spec: json.loads(json.dumps(a.config(), default=str)) for spec, a in {**aligners, **on_tracks}.items()},
        {**invocation_record(command, options.threads, options.jobs), **(provenance or {})},
    )
    store = RunStore(out)
    report = RunReport()

    def check_inputs() -> Callable[[], object]:  # data changed since the stored results? (holding the lock)
        inputs, changes = find_changes(store, datasets, sums, rerun_changed)
        return lambda: setattr(report, "rerun_changed", commit_inputs(store, inputs, changes))

    # Interrupts and the executor first: a bad --dask address or start method is refused before the run
    # folder is created or an invocation recorded in it; a signal then never cuts a row's writing short
    with guarded() as guard, make_executor(options) as executor:  # closing it stops the workers
        with store.writing(*records, flush_seconds=options.flush_seconds, check_inputs=check_inputs) as writer:

            def flush_if_due() -> None:  # between images and while waiting for workers
                with guard.deferred():
                    writer.flush_if_due()

            track_work, track_skipped = tracks.track_jobs(datasets, list(aligners), writer.finished)
            todo, skipped = make_worklist([ds for ds in datasets if ds.track is None], aligners, writer.finished)
            report.skipped = skipped + track_skipped
            total = len(todo) + sum(len(job.pairs) for job in track_work)
            if on_start:
                on_start(total)
            # A task run in this process gets the methods built here; a worker builds its own.
            task_settings = TaskSettings.of(options)
            bench = Workbench(task_settings, aligners, tick=flush_if_due) if executor.runs_here else task_settings
            scheduler = (RemoteScheduler if executor.keeps_results else LocalScheduler)(
                todo, executor, bench, options, report.cache, tick=flush_if_due
            )
            rows = _rows(
                scheduler.rows(), tracks.track_rows(track_work, on_tracks, options.cache_dir, options.max_pixels, report.cache)
            )
            try:
                for row in rows:
                    with guard.deferred():  # a row is on its way to disk and counted, or neither
                        writer.add(row)
                        report.attempted += 1
                        if row.status == "error":
                            report.errors.append(f"{row.dataset} {row.pair_id}: {row.reason}")
                    if progress:
                        progress(report.attempted, total, f"{row.method} on {row.dataset}")
                with guard.deferred():  # every row is in: a Ctrl-C now waits for the compaction
                    writer.complete()
            except KeyboardInterrupt:
                guard.stop()  # what follows keeps the rows: a second Ctrl-C must not cut it short
                report.interrupted = True
            finally:
                rows.close()
            if report.interrupted:
                executor.stop_now()  # the tasks in flight would be thrown away: do not wait for them
    report.while_stopping = guard.while_stopping
    return report


def _rows(pairs: Generator[ResultRow, None, None], on_tracks: Iterator[ResultRow]) -> Generator[ResultRow, None, None]:
    """The single-pair rows, then the track rows; closing it closes the graph (its workers)."""
    try:
        yield from pairs
    finally:
        pairs.close()
    yield from on_tracks


def _check_cache_folder(cache_dir: str | Path | None) -> None:
    """A ConfigError when ``--cache`` names something that is not a folder: a cache that cannot be
    written costs only speed, but this one would never hold an entry and nothing would say so."""
    if cache_dir is None:
        return
    path = Path(cache_dir).expanduser()
    if path.exists() and not path.is_dir():
        raise ConfigError(f"--cache {cache_dir}: exists and is not a folder; name a folder for the prepared images")


# load_results lives in the store; reporting/, docs/ and scripts/ still import it from here.
__all__ = ["RunReport", "evaluate", "load_results"]
