"""``tralign evaluate``: run methods on data sets into a resumable run folder."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from tralign.cli.app import app
from tralign.cli.common import command_line, console, load_datasets
from tralign.evaluation.runner import evaluate


def run_with_progress(  # noqa: ANN201
    datasets, methods, out: Path, threads: int = 1, quiet: bool = False, flush_seconds: float = 2.0, jobs: int = 1,  # noqa: ANN001
    **execution,  # noqa: ANN003 - dask, cache_dir, memory_bytes, max_pixels: see runner.evaluate
):
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns, console=console, disable=quiet, transient=False) as bar:
        task = bar.add_task("evaluating", total=None)

        def on_start(total: int) -> None:
            bar.update(task, total=total)

        def progress(done: int, total: int, what: str) -> None:
            bar.update(task, completed=done, description=what)

        report = evaluate(
            datasets, methods, out, command=command_line(), threads=threads, flush_seconds=flush_seconds, progress=progress, on_start=on_start,
            jobs=jobs, **execution,
        )
    if report.skipped:
        console.print(f"skipped {report.skipped} pairs already finished in {out}")
    for line in report.errors:
        console.print(f"[red]input error:[/] {line}", highlight=False)
    if report.interrupted:
        console.print(f"[yellow]interrupted[/]: {report.attempted} pairs saved in {out}; run the same command again to resume")
        raise typer.Exit(130)
    return report


@app.command("evaluate")
def evaluate_command(
    datasets: list[Path] = typer.Argument(..., help="Data-set folders or manifest files (layout detected unless --loader)."),
    method: list[str] = typer.Option(..., "--method", "-m", help="Method spec; repeat for several (see `tralign list`)."),
    out: Path = typer.Option(..., "--out", "-o", help="Run folder (created; re-running resumes)."),
    protocol: str = typer.Option(None, help="grief-places: all-pairs | first-session; grief-seasons: reference | all-pairs."),
    loader: str = typer.Option(None, help="grief-seasons | grief-places | manifest (default: detect)."),
    reference: str = typer.Option(None, help="grief-seasons: reference season folder (default: the first)."),
    include_uncertain: bool = typer.Option(False, help="manifest: keep pairs tagged 'uncertain'."),
    threads: int = typer.Option(1, help="Threads per worker for OpenCV/torch (1 keeps timings comparable)."),
    jobs: int = typer.Option(1, "--jobs", "-j", help="Worker processes (each prepares an image at most once)."),
    dask: str = typer.Option(None, "--dask", help="Run on a Dask cluster: a scheduler address (tcp://host:8786) or 'local' "
                             "(a LocalCluster of --jobs workers). Workers must see the data paths."),
    cache: Path = typer.Option(None, "--cache", help="Keep prepared images (features...) in this folder for later runs; "
                               "your own folder only (entries are pickles). See `tralign cache`."),
    memory_mb: int = typer.Option(1024, "--memory-mb", help="Bound of the in-memory cache of prepared images, in MB."),
    max_pixels: float = typer.Option(24e6, "--max-pixels", help="Refuse larger images (width x height) as bad input; 0: no limit."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    flush_seconds: float = typer.Option(2.0, help="Write results to disk at least this often (a kill loses at most this much)."),
    condition: list[str] = typer.Option(
        [], "--condition", help="Render live images under a synthetic condition (night, transition, fog, motion-blur, glare, jpeg); "
        "repeat for several; 'clean' keeps the real pairs too. Pairs are labelled e.g. night(synthetic)."),
    severity: float = typer.Option(None, help="Severity in [0, 1] of the --condition renditions (default 0.6)."),
    condition_seed: int = typer.Option(0, help="Seed of the --condition renditions (per pair, deterministic)."),
) -> None:
    """Evaluate every METHOD on every pair of every DATASET; results go to OUT as Parquet."""
    loaded = load_datasets(datasets, loader=loader, protocol=protocol, reference=reference, include_uncertain=include_uncertain)
    if condition:
        from tralign.datasets.conditions import apply_conditions

        loaded = [apply_conditions(ds, condition, severity=severity, seed=condition_seed) for ds in loaded]
    for ds in loaded:
        console.print(f"{ds.name}: {len(ds)} pairs ({ds.loader}{', ' + str(ds.options.get('protocol')) if ds.options.get('protocol') else ''})")
    report = run_with_progress(
        loaded, method, out, threads=threads, quiet=quiet, flush_seconds=flush_seconds, jobs=jobs,
        dask=dask, cache_dir=cache, memory_bytes=memory_mb << 20, max_pixels=int(max_pixels) or None,
    )
    stats = report.cache
    console.print(f"images: {stats.images_prepared} prepared, {stats.images_from_disk} from the disk cache, {stats.image_failures} failed")
    console.print(f"done: {report.attempted} pairs evaluated, results in {out}")
