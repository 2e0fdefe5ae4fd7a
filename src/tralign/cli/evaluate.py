"""``tralign evaluate``: run methods on data sets into a resumable run folder."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from tralign.cli.app import app
from tralign.cli.common import (
    ConditionName,
    EvaluateProtocol,
    LoaderName,
    command_line,
    console,
    number_range,
    print_problems,
    rerun_changed_option,
    throttled_progress,
)
from tralign.errors import ConfigError
from tralign.evaluation.experiment import DatasetSpec, Experiment
from tralign.evaluation.options import ExecutionOptions

if TYPE_CHECKING:
    from tralign.evaluation.runner import RunReport
    from tralign.methods.base import Aligner


class ProgressBar:
    """The bar of ``tralign evaluate``, as :func:`~tralign.evaluation.runner.evaluate`'s
    ``on_start`` and ``progress`` callbacks. Refreshed by the run (``throttled_progress``),
    not by a thread of rich's, so that ``--jobs`` can fork its workers."""

    def __init__(self, bar: Progress, methods: list[str]):
        # one label for the whole run: the pairs of all methods interleave, so "the current method" would flicker
        label = f"evaluating {', '.join(methods)}"
        if len(label) > 60:  # a narrow terminal cuts the label: the count comes first
            label = f"evaluating {len(methods)} methods: {', '.join(methods)}"
        self._bar = bar
        self._task = bar.add_task(label, total=None)
        show = throttled_progress(bar, self._task, 0.1)
        self.progress = lambda done, total, what: show(done, total, label)

    def start(self, total: int) -> None:
        # nothing left to do (a finished run re-run): no "0/0" bar
        self._bar.update(self._task, total=total, visible=total > 0, refresh=True)


@contextmanager
def progress_bar(methods: list[str], quiet: bool = False) -> Iterator[ProgressBar]:
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns, console=console, disable=quiet, transient=False, auto_refresh=False) as bar:
        yield ProgressBar(bar, methods)


#: The exit status of a run that finished but could not use all of its input: some pairs were input errors
#: (stored, retried by the next run) or a loader left rows out; the results of everything else are saved.
EXIT_INCOMPLETE = 3


def exit_if_incomplete(reports: list[RunReport]) -> None:
    """Exit with :data:`EXIT_INCOMPLETE`, saying why, when any run had input errors or loader problems, so that a
    script can tell a complete run from one that left data out (both keep every result they computed)."""
    errors = sum(len(report.errors) for report in reports)
    problems = sum(report.data_problems for report in reports)
    if not errors and not problems:
        return
    parts = [f"{errors} input error{'s' * (errors != 1)}"] if errors else []
    if problems:
        parts.append(f"{problems} data problem{'s' * (problems != 1)} (rows left out)")
    console.print(
        f"[yellow]incomplete:[/] {' and '.join(parts)}; the other results are saved (exit status {EXIT_INCOMPLETE})",
        highlight=False,
    )
    raise typer.Exit(EXIT_INCOMPLETE)


def print_outcome(report: RunReport, out: Path) -> None:
    """What a run skipped and could not read; an interrupted run exits with status 130."""
    if report.skipped:
        console.print(f"skipped {report.skipped} evaluations (pair × method) already finished in {out}", markup=False)
    if report.rerun_changed:
        console.print(
            f"[yellow]data changed:[/] {report.rerun_changed} stored result(s) of changed pairs became input errors; "
            "this run computes them again for its methods",
            highlight=False,
        )
    for line in report.errors:
        console.print(f"[red]input error:[/] {escape(str(line))}", highlight=False)
    if report.interrupted:
        console.print(f"[yellow]interrupted[/]: {interrupted_line(report, out)}", highlight=False)
        raise typer.Exit(130)


def interrupted_line(report: RunReport, out: Path) -> str:
    """What an interrupted run kept, counted as the rows it wrote to ``out``, and how to go on."""
    n = report.attempted
    kept = f"{n} evaluation{'s' * (n != 1)} of this run saved in {escape(str(out))}"
    if report.skipped:
        kept += f" (besides the {report.skipped} finished before)"
    again = ""
    if report.while_stopping:
        again = " (Ctrl-C again while stopping: the results were saved first)"
    return f"{kept}{again}; run the same command again to resume"


@app.command("evaluate")
def evaluate_command(
    datasets: list[Path] = typer.Argument(None, help="Data-set folders or manifest files (layout detected unless --loader)."),
    method: list[str] = typer.Option([], "--method", "-m", help="Method spec; repeat for several (see `tralign list`)."),
    out: str = typer.Option(None, "--out", "-o", help="Run folder (created; re-running resumes)."),
    config: Path = typer.Option(
        None,
        "--config",
        "-c",
        help="Experiment file (YAML: datasets, methods, out, ...) instead of "
        "data sets, --method and loader options; see experiments/ and docs/experiments.md.",
    ),
    protocol: EvaluateProtocol = typer.Option(
        None,
        help="grief-places: all-pairs | first-session; grief-seasons: reference | all-pairs. Tracks (own rows, "
        "'METHOD [TRACK]'): multi-experience (places x sessions: the map holds the sessions before the live one), "
        "multi-experience-all (upper bound: all other sessions), sequence (sequential maps: +-k neighbours); "
        "single: the loader's default pairs. See docs/experiences.md.",
    ),
    loader: LoaderName = typer.Option(None, help="Data-set layout (default: detect)."),
    reference: str = typer.Option(None, help="grief-seasons: reference season folder (default: the first)."),
    include_uncertain: bool = typer.Option(False, help="manifest: keep pairs tagged 'uncertain'."),
    image_bits: int = typer.Option(
        None,
        "--image-bits",
        min=9,
        max=16,
        help="Significant bits of 16-bit image files (PNG, TIFF), 9 to 16: 12 for a 12-bit camera whose values run "
        "0..4095 (kept as value >> 4); the default 16 keeps the top byte (>> 8), which leaves such a camera black. "
        "8-bit files are read alike.",
    ),
    limit: int = typer.Option(None, min=1, help="Only the first N pairs of each data set (try a method quickly)."),
    sample: int = typer.Option(None, min=1, help="Only N pairs of each data set drawn at random (with --seed)."),
    seed: int = typer.Option(None, help="Seed of --sample (default 0)."),
    threads: int = typer.Option(None, min=1, help="Threads per worker for OpenCV/torch (default 1: keeps timings comparable)."),
    jobs: int = typer.Option(
        None, "--jobs", "-j", min=1, help="Worker processes (default 1; each prepares an image at most once)."
    ),
    dask: str = typer.Option(
        None,
        "--dask",
        help="Run on a Dask cluster: a scheduler address (tcp://host:8786) or 'local' "
        "(a LocalCluster of --jobs workers). Workers must see the data paths.",
    ),
    cache: Path = typer.Option(
        None,
        "--cache",
        help="Keep prepared images (features...) in this folder for later runs; "
        "your own folder only (entries are pickles). See `tralign cache`.",
    ),
    memory_mb: int = typer.Option(1024, "--memory-mb", min=1, help="Bound of the in-memory cache of prepared images, in MB."),
    max_pixels: float = typer.Option(
        24e6,
        "--max-pixels",
        min=0,
        callback=number_range(0),
        help="Refuse larger images (width x height) as bad input; 0: no limit.",
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    flush_seconds: float = typer.Option(
        None,
        callback=number_range(0),
        help="Write results to disk at least this often (default 2 s; a kill loses at most this much).",
    ),
    condition: list[ConditionName] = typer.Option(
        [],
        "--condition",
        help="Render live images under a synthetic condition; repeat for several; 'clean' keeps the real pairs too. "
        "Pairs are labelled e.g. night(synthetic).",
    ),
    severity: float = typer.Option(
        None,
        min=0.0,
        max=1.0,
        callback=number_range(0, 1),
        help="Severity in [0, 1] of the --condition renditions (default 0.6).",
    ),
    condition_seed: int = typer.Option(None, help="Seed of the --condition renditions (per pair, deterministic; default 0)."),
    rerun_changed: bool = rerun_changed_option("results in OUT"),
) -> None:
    """Evaluate every METHOD on every pair of every DATASET; results go to OUT as Parquet."""
    from tralign.evaluation.folder_checks import check_run_folder  # on use: pandas is slow to import

    out_folder = None if out is None else check_run_folder(out)  # as text: -o "" must not become "."
    if config is not None:
        # --severity and --condition-seed too: with a file they were silently ignored
        conditions_given = condition or severity is not None or condition_seed is not None
        if datasets or method or protocol or loader or reference or include_uncertain or image_bits or conditions_given:
            raise ConfigError(
                "give data sets, methods and their options either in --config or on the command line, not both "
                "(--out, --limit, --sample, --seed, --jobs, --threads, --flush-seconds may override the file)"
            )
        experiment = Experiment.from_file(config)
    else:
        if not datasets or not method or out_folder is None:
            raise typer.BadParameter("name data sets, at least one --method and --out (or an experiment file with --config)")
        spec = {
            "loader": loader,
            "protocol": protocol,
            "reference": reference,
            "include_uncertain": include_uncertain,
            "image_bits": image_bits or 16,
        }
        experiment = Experiment(
            datasets=[DatasetSpec(path=path, **spec) for path in datasets],
            methods=list(method),
            out=out_folder,
            conditions=[c.value for c in condition],
            severity=severity,
            condition_seed=condition_seed or 0,
        )
        experiment.validate("command line")
    experiment = experiment.with_overrides(
        out=out_folder, limit=limit, sample=sample, seed=seed, jobs=jobs, threads=threads, flush_seconds=flush_seconds
    )
    # Where and how to run, not what: not part of the experiment (its results do not depend on it).
    options = experiment.execution(dask=dask, cache_dir=cache, memory_bytes=memory_mb << 20, max_pixels=int(max_pixels) or None)
    built = experiment.build_methods(config)  # a bad spec of a file names the file
    exit_if_incomplete([run_experiment(experiment, options, quiet=quiet, built=built, rerun_changed=rerun_changed)])


def run_experiment(
    experiment: Experiment,
    options: ExecutionOptions | None = None,
    quiet: bool = False,
    built: dict[str, Aligner] | None = None,
    rerun_changed: bool = False,
) -> RunReport:
    """Build the methods, then load the data sets, then evaluate: a typo fails before any data is read.

    ``options``: how to run (default: the experiment's jobs, threads and flush interval).
    ``built``: the experiment's methods, already built (by ``tralign run``'s check of every file).
    ``rerun_changed``: compute again the pairs whose data changed since OUT's results (else refused).
    """
    from tralign.evaluation.interrupts import guarded
    from tralign.evaluation.runner import evaluate  # on use: `tralign --help` imports no evaluation engine

    built = built or experiment.build_methods()
    loaded = experiment.load()
    for ds in loaded:
        print_problems(ds)
        protocol = ds.options.get("protocol")
        track = f", {ds.track.name} track" if ds.track is not None else ""
        console.print(f"{ds.name}: {len(ds)} pairs ({ds.loader}{', ' + str(protocol) if protocol else ''}{track})", markup=False)
    # the run's own guard, held until its outcome is printed: a Ctrl-C after an interrupted run
    # returned (a second one) must not cut short the message that says what was kept
    with guarded():
        with progress_bar(experiment.methods, quiet) as bar:
            report = evaluate(
                loaded,
                experiment.methods,
                experiment.out,
                options or experiment.execution(),
                command=command_line(),
                progress=bar.progress,
                on_start=bar.start,
                provenance={"experiment": experiment.to_dict()},  # the store writes OUT/experiment.yaml from it
                built=built,
                rerun_changed=rerun_changed,
            )
        report.data_problems = sum(not problem.is_warning for ds in loaded for problem in ds.problems)
        print_outcome(report, experiment.out)
    stats = report.cache
    console.print(
        f"images: {stats.images_prepared} prepared, {stats.images_from_disk} from the disk cache, {stats.image_failures} failed"
    )
    console.print(
        done_line(report.attempted, sum(len(ds) for ds in loaded), len(experiment.methods), experiment.out), markup=False
    )
    return report


def done_line(attempted: int, pairs: int, methods: int, out: Path) -> str:
    """What a run did, counted as evaluations (one method on one pair), not as pairs."""
    total = pairs * methods
    counts = f"{pairs} pair{'s' * (pairs != 1)} × {methods} method{'s' * (methods != 1)}"
    if attempted == total:
        return f"done: {attempted} evaluations ({counts}), results in {out}"
    return f"done: {attempted} of {total} evaluations ({counts}; the others were already done), results in {out}"
