"""``tralign report``: a self-contained HTML report plus Markdown and LaTeX tables."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from tralign.cli.app import app
from tralign.cli.common import (
    CLUSTER_OPTION,
    RESAMPLES_OPTION,
    SEED_OPTION,
    Alternative,
    ClusterName,
    SelectBy,
    alpha_option,
    check_cluster,
    console,
    number_range,
    throttled_progress,
)
from tralign.evaluation.protocol import DEFAULT_THRESHOLD, THRESHOLD_HELP


@app.command("report")
def report_command(
    run_dir: Path = typer.Argument(..., help="Run folder written by `tralign evaluate`."),
    out: Path = typer.Option(None, "--out", "-o", help="Output folder (default RUN_DIR/report); index.html goes there."),
    baseline: list[str] = typer.Option(
        [],
        "--baseline",
        "-a",
        help="The report's reference method: every other method "
        "(or each --method) is tested against it. Repeat for several: the best of them by "
        "--select is used. Default: the best-ranked method vs each other one.",
    ),
    method: list[str] = typer.Option(
        [],
        "--method",
        "-b",
        help="Method(s) tested against the baseline, or without --baseline against the best-ranked method (default: all others).",
    ),
    alternative: Alternative = typer.Option(
        "method-smaller", "--alternative", help="With --baseline: method-smaller, method-larger or two-sided."
    ),
    select: SelectBy = typer.Option(
        "rank",
        "--select",
        help="What picks the best method: rank (failure rate, then median "
        "error: counts missing estimates), or mean, median, rmse, std, fail_rate.",
    ),
    threshold: float = typer.Option(DEFAULT_THRESHOLD, help=THRESHOLD_HELP, callback=number_range(0, low_open=True)),
    alpha: float = alpha_option(),
    cluster: ClusterName = CLUSTER_OPTION,
    resamples: int = RESAMPLES_OPTION,
    seed: int = SEED_OPTION,
    match_views: bool = typer.Option(
        True,
        "--match-views/--no-match-views",
        help="Re-run the best feature matcher on two pairs per data set to draw its matches (needs the images).",
    ),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Draw the figures (most of the report's cost)."),
    jobs: int = typer.Option(
        None,
        "--jobs",
        "-j",
        min=1,
        help="Processes: with 2 or more, one worker draws the figures "
        "while this process computes the tables (more than 2 are not used). Default: 2 where more "
        "than one core is free to use, else 1 (everything in this process). Same files either way.",
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Write RUN_DIR's report: index.html (tables, figures, run metadata), tables.md, tables.tex, figures/."""
    from tralign.cli.lifecycle import end_now, settle_imports
    from tralign.evaluation import stats  # scipy.stats is slow to import: only when needed
    from tralign.reporting.report import build_report

    settle_imports()

    if alternative not in stats.ALTERNATIVES:
        raise typer.BadParameter(f"--alternative must be one of {', '.join(stats.ALTERNATIVES)}")
    check_cluster(cluster)
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    # a bar nobody sees (output to a file or pipe) still renders on every refresh: off there.
    # Refreshed by the report (throttled_progress), so that the figure worker can be forked.
    with Progress(*columns, console=console, disable=quiet or not console.is_terminal, transient=True, auto_refresh=False) as bar:
        task = bar.add_task("report", total=None)
        index = build_report(
            run_dir,
            out,
            baselines=baseline,
            methods=method,
            alternative=alternative,
            select=select,
            threshold=threshold,
            match_views=match_views,
            figures_too=figures,
            alpha=alpha,
            n_resamples=resamples,
            seed=seed,
            cluster=cluster,
            progress=throttled_progress(bar, task, 0.25),
            jobs=jobs,
        )
    console.print(f"report written to {index}", markup=False)
    print(index)
    end_now()
