"""``tralign report``: a self-contained HTML report plus Markdown and LaTeX tables."""

from __future__ import annotations

from pathlib import Path

import typer

from tralign.cli.app import app
from tralign.cli.common import Alternative, Statistic
from tralign.cli.common import console
from tralign.evaluation.metrics import DEFAULT_THRESHOLD


@app.command("report")
def report_command(
    run_dir: Path = typer.Argument(..., help="Run folder written by `tralign evaluate`."),
    out: Path = typer.Option(None, "--out", "-o", help="Output folder (default RUN_DIR/report); index.html goes there."),
    baseline: list[str] = typer.Option([], "--baseline", "-a", help="Reference method(s): the paired test is then best "
                                       "--method vs best baseline. Default: best method vs each other one."),
    method: list[str] = typer.Option([], "--method", "-b", help="Proposed method(s) (default: all but the baselines)."),
    alternative: Alternative = typer.Option("method-smaller", "--alternative", help="With --baseline: method-smaller, "
                                    "method-larger or two-sided."),
    select: Statistic = typer.Option("mean", "--select", help="Statistic that picks the best method: mean, median, rmse, std, fail_rate."),
    threshold: float = typer.Option(DEFAULT_THRESHOLD, help="Failure threshold on |error| in px."),
    match_views: bool = typer.Option(True, "--match-views/--no-match-views", help="Re-run the best method on two pairs "
                                     "per data set to draw its matches (needs the images)."),
) -> None:
    """Write RUN_DIR's report: index.html (tables, figures, run metadata), tables.md, tables.tex, figures/."""
    from tralign.reporting.report import build_report

    from tralign.evaluation import stats  # scipy.stats is slow to import: only when needed

    if alternative not in stats.ALTERNATIVES:
        raise typer.BadParameter(f"--alternative must be one of {', '.join(stats.ALTERNATIVES)}")
    index = build_report(run_dir, out, baselines=baseline, methods=method, alternative=alternative, select=select,
                         threshold=threshold, match_views=match_views)
    console.print(f"report written to {index}")
    print(index)
