"""``tralign summary``: error statistics of a run folder."""

from __future__ import annotations

from pathlib import Path

import typer

from tralign.cli.app import app
from tralign.cli.common import choices
from tralign.evaluation.metrics import DEFAULT_THRESHOLD, GROUPINGS, summarize
from tralign.evaluation.runner import load_results
from tralign.reporting.tables import FORMATS, format_summary


@app.command("summary")
def summary_command(
    run_dir: Path = typer.Argument(..., help="Run folder written by `tralign evaluate`."),
    by: choices(GROUPINGS) = typer.Option(None, "--by", help="Also break down by this."),
    fmt: choices(FORMATS) = typer.Option("table", "--format", "-f", help="Output format."),
    threshold: float = typer.Option(DEFAULT_THRESHOLD, help="Failure threshold on |error| in px."),
) -> None:
    """N, mean, median, RMSE, std of |error|, failure rate, coverage and ms per pair.

    Pairs without an estimate count as failures and are excluded from the error moments.
    """
    if by is not None and by not in GROUPINGS:
        raise typer.BadParameter(f"--by must be one of {', '.join(GROUPINGS)}")
    if fmt not in FORMATS:
        raise typer.BadParameter(f"--format must be one of {', '.join(FORMATS)}")
    table = summarize(load_results(run_dir), by=by, threshold=threshold)
    print(format_summary(table, fmt, threshold=threshold))
