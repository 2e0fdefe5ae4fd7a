"""``tralign evaluate``: run methods on data sets into a resumable run folder."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from tralign.cli.app import app
from tralign.cli.common import ConditionName, LoaderName, Protocol, command_line, console, number_range, throttled_progress
from tralign.errors import ConfigError
from tralign.evaluation.experiment import DatasetSpec, Experiment
from tralign.evaluation.runner import evaluate
from tralign.evaluation.store import check_run_folder


def run_with_progress(
    datasets,
    methods,
    out: Path,
    threads: int = 1,
    quiet: bool = False,
    flush_seconds: float = 2.0,
    jobs: int = 1,
    provenance: dict | None = None,
    **execution,
):
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())
    # refreshed by the run (throttled_progress), so that --jobs can fork its workers
    with Progress(*columns, console=console, disable=quiet, transient=False, auto_refresh=False) as bar:
        task = bar.add_task("evaluating", total=None)

        def on_start(total: int) -> None:
            bar.update(task, total=total, refresh=True)

        report = evaluate(
            datasets,
            methods,
            out,
            command=command_line(),
            threads=threads,
            flush_seconds=flush_seconds,
            progress=throttled_progress(bar, task, 0.1),
            on_start=on_start,
            jobs=jobs,
            provenance=provenance,
            **execution,
        )
    if report.skipped:
        console.print(f"skipped {report.skipped} pairs already finished in {out}")
    if report.rerun_changed:
        console.print(
            f"[yellow]data changed:[/] {report.rerun_changed} stored result(s) of changed pairs became input errors; "
            "this run computes them again for its methods",
            highlight=False,
        )
    for line in report.errors:
        console.print(f"[red]input error:[/] {line}", highlight=False)
    if report.interrupted:
        console.print(f"[yellow]interrupted[/]: {report.attempted} pairs saved in {out}; run the same command again to resume")
        raise typer.Exit(130)
    return report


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
    protocol: Protocol = typer.Option(
        None, help="grief-places: all-pairs | first-session; grief-seasons: reference | all-pairs."
    ),
    loader: LoaderName = typer.Option(None, help="Data-set layout (default: detect)."),
    reference: str = typer.Option(None, help="grief-seasons: reference season folder (default: the first)."),
    include_uncertain: bool = typer.Option(False, help="manifest: keep pairs tagged 'uncertain'."),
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
    rerun_changed: bool = typer.Option(
        False,
        "--rerun-changed",
        help="When images or ground truth changed since results in OUT were computed, compute those pairs again "
        "(default: refuse, naming the changed files).",
    ),
) -> None:
    """Evaluate every METHOD on every pair of every DATASET; results go to OUT as Parquet."""
    out_folder = None if out is None else check_run_folder(out)  # as text: -o "" must not become "."
    if config is not None:
        if datasets or method or protocol or loader or reference or include_uncertain or condition:
            raise ConfigError(
                "give data sets, methods and their options either in --config or on the command line, not both "
                "(--out, --limit, --sample, --seed, --jobs, --threads, --flush-seconds may override the file)"
            )
        experiment = Experiment.from_file(config)
    else:
        if not datasets or not method or out_folder is None:
            raise typer.BadParameter("name data sets, at least one --method and --out (or an experiment file with --config)")
        spec = {"loader": loader, "protocol": protocol, "reference": reference, "include_uncertain": include_uncertain}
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
    execution = {
        "dask": dask,
        "cache_dir": cache,
        "memory_bytes": memory_mb << 20,
        "max_pixels": int(max_pixels) or None,
        "rerun_changed": rerun_changed,
    }
    run_experiment(experiment, quiet=quiet, execution=execution)


def run_experiment(experiment: Experiment, quiet: bool = False, execution: dict | None = None, built: dict | None = None):
    """Build the methods, then load the data sets, then evaluate: a typo fails before any data is read.

    ``execution``: ``dask``, ``cache_dir``, ``memory_bytes``, ``max_pixels`` of :func:`~tralign.evaluation.runner.evaluate`.
    ``built``: the experiment's methods, already built (by ``tralign run``'s check of every file).
    """
    built = built or experiment.build_methods()
    loaded = experiment.load()
    for ds in loaded:
        for problem in ds.problems:
            console.print(f"[yellow]data problem:[/] {problem}", highlight=False)
        protocol = ds.options.get("protocol")
        console.print(f"{ds.name}: {len(ds)} pairs ({ds.loader}{', ' + str(protocol) if protocol else ''})")
    report = run_with_progress(
        loaded,
        experiment.methods,
        experiment.out,
        threads=experiment.threads,
        quiet=quiet,
        flush_seconds=experiment.flush_seconds,
        jobs=experiment.jobs,
        provenance={"experiment": experiment.to_dict()},
        built=built,
        **(execution or {}),
    )
    stats = report.cache
    console.print(
        f"images: {stats.images_prepared} prepared, {stats.images_from_disk} from the disk cache, {stats.image_failures} failed"
    )
    save_folder_experiment(experiment)
    console.print(f"done: {report.attempted} pairs evaluated, results in {experiment.out}")
    return report


def save_folder_experiment(experiment: Experiment) -> Path:
    """Write OUT/experiment.yaml: this experiment with the methods of every invocation in the
    folder, so that ``tralign evaluate --config OUT/experiment.yaml`` re-creates the whole folder."""
    from dataclasses import replace

    from tralign.evaluation.store import RunStore

    store = RunStore(experiment.out)
    methods: list[str] = []
    for invocation in store.read_meta().get("invocations", []):
        methods += [m for m in invocation.get("experiment", {}).get("methods", invocation.get("methods", [])) if m not in methods]
    methods += [m for m in experiment.methods if m not in methods]
    path = store.dir / "experiment.yaml"
    store.write_text(path.name, replace(experiment, methods=methods).to_yaml())
    return path
