"""``tralign summary``: error statistics of a run folder."""

from __future__ import annotations

from pathlib import Path

import typer

from tralign.cli.app import app
from tralign.evaluation.metrics import DEFAULT_THRESHOLD, GROUPINGS, summarize
from tralign.evaluation.runner import load_results
from tralign.reporting.tables import FORMATS, format_summary


@app.command("summary")
def summary_command(
    run_dir: Path = typer.Argument(..., help="Run folder written by `tralign evaluate`."),
    by: str = typer.Option(None, "--by", help=f"Also break down by one of: {', '.join(GROUPINGS)}."),
    fmt: str = typer.Option("table", "--format", "-f", help=f"One of: {', '.join(FORMATS)}."),
    threshold: float = typer.Option(DEFAULT_THRESHOLD, help="Failure threshold on |error| in px."),
    calibration: list[Path] = typer.Option([], "--calibration", help="Calibration file(s) from `tralign calibrate`, "
                                           "applied to their method's confidence before AURC and ECE (a monotone map: the ranking is kept up to ties)."),
) -> None:
    """N, mean, median, RMSE, std of |error|, failure rate, coverage and ms per pair, and the
    confidence's AURC, failure rate at 90 % coverage and ECE (JSON/CSV).

    Pairs without an estimate count as failures and are excluded from the error moments.
    """
    if by is not None and by not in GROUPINGS:
        raise typer.BadParameter(f"--by must be one of {', '.join(GROUPINGS)}")
    if fmt not in FORMATS:
        raise typer.BadParameter(f"--format must be one of {', '.join(FORMATS)}")
    from tralign.evaluation.confidence import Calibration, add_confidence_columns

    results = load_results(run_dir)
    calibrations = {cal.method: cal for cal in map(Calibration.load, calibration)}
    table = add_confidence_columns(summarize(results, by=by, threshold=threshold), results, by, threshold, calibrations)
    print(format_summary(table, fmt, threshold=threshold))
