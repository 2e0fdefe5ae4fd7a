"""``tralign summary``: error statistics of a run folder."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from tralign.cli.app import app
from tralign.cli.common import MAX_RESAMPLES, ClusterName, FormatName, Grouping, check_cluster, number_range
from tralign.evaluation.protocol import DEFAULT_THRESHOLD, GROUPINGS, RANKING_RULE, THRESHOLD_HELP
from tralign.reporting.formats import FORMATS

if TYPE_CHECKING:
    import pandas as pd


def with_rank(summary: pd.DataFrame) -> pd.DataFrame:
    """``summary`` with the coverage-aware ``rank`` (per data set, on the ``all`` rows) after ``group``."""
    import pandas as pd

    from tralign.evaluation.metrics import overall_rows, rank_methods

    # by position, not by merging on group "all": a condition called "all" doubled every overall
    # row and got ranks of its own
    ranked = rank_methods(summary)
    overall = overall_rows(summary)
    rank = pd.array([pd.NA] * len(summary), dtype="Int64")
    rank[overall] = ranked["rank"].to_numpy()
    out = summary.reset_index(drop=True)
    out.insert(3, "rank", rank)
    return out


def checked_calibrations(paths: list[Path], results: Any, threshold: float) -> dict[str, Any]:
    """The ``--calibration`` files by method; a file for a method the run does not hold, fitted at
    another failure threshold, or a second file for one method is an error naming the file (each
    used to be skipped, applied, or to replace the first, silently)."""
    from tralign.evaluation.confidence import Calibration

    methods = set(results["method"].astype(str))
    out: dict[str, Any] = {}
    for path in paths:
        cal = Calibration.load(path)
        if cal.method not in methods:
            raise typer.BadParameter(f"{path}: a calibration of {cal.method!r}, which this run does not hold")
        if cal.threshold != threshold:
            raise typer.BadParameter(
                f"{path}: fitted for success at |error| <= {cal.threshold:g} px, this summary's threshold is {threshold:g} px"
            )
        if cal.method in out:
            raise typer.BadParameter(f"{path}: a second calibration of {cal.method!r}")
        out[cal.method] = cal
    return out


@app.command("summary")
def summary_command(
    run_dir: Path = typer.Argument(..., help="Run folder written by `tralign evaluate`."),
    by: Grouping = typer.Option(None, "--by", help="Also break down by this."),
    fmt: FormatName = typer.Option("table", "--format", "-f", help="Output format."),
    threshold: float = typer.Option(DEFAULT_THRESHOLD, help=THRESHOLD_HELP, callback=number_range(0, low_open=True)),
    ci: bool = typer.Option(False, "--ci", help="Add bootstrap intervals (BCa, seeded) of fail rate, median and mean per row."),
    cluster: ClusterName = typer.Option(
        "auto",
        "--cluster",
        help="What --ci resamples: auto (places where the data set names "
        "them, else pairs), none (independent pairs), position, sequence or condition.",
    ),
    resamples: int = typer.Option(999, "--resamples", min=1, max=MAX_RESAMPLES, help="Bootstrap resamples for --ci."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the --ci bootstrap."),
    confidence: float = typer.Option(0.95, "--confidence", help="Confidence level of --ci."),
    calibration: list[Path] = typer.Option(
        [],
        "--calibration",
        help="Calibration file(s) from `tralign calibrate`, "
        "applied to their method's confidence before AURC and ECE (a monotone map: the ranking is kept up to ties).",
    ),
) -> None:
    """N, mean, median, RMSE, std of |error|, failure rate, coverage, ms per pair and the rank,
    and the confidence's AURC, failure rate at 90 % coverage and ECE (JSON/CSV).

    Pairs without an estimate count as failures and are excluded from the error moments.
    The rank is coverage-aware: failure rate first, then median |error|, then coverage.
    """
    if by is not None and by not in GROUPINGS:
        raise typer.BadParameter(f"--by must be one of {', '.join(GROUPINGS)}")
    if fmt not in FORMATS:
        raise typer.BadParameter(f"--format must be one of {', '.join(FORMATS)}")
    check_cluster(cluster)
    if not 0 < confidence < 1:
        raise typer.BadParameter("--confidence must be between 0 and 1")
    import pandas as pd

    from tralign.evaluation.confidence import add_confidence_columns
    from tralign.evaluation.metrics import summarize
    from tralign.evaluation.store import require_results
    from tralign.reporting.summary import format_summary

    results = require_results(run_dir)
    calibrations = checked_calibrations(calibration, results, threshold)
    table = summarize(
        results, by=by, threshold=threshold, ci=ci, cluster=cluster, n_resamples=resamples, seed=seed, confidence=confidence
    )
    table = with_rank(add_confidence_columns(table, results, by, threshold, calibrations))
    if by is not None and fmt in ("table", "markdown"):
        from tralign.reporting.stats_tables import shown_groups

        # a condition called "all" was printed as "all", told from the overall row only by its empty
        # rank; shown as the report shows it. JSON and CSV keep the raw values (and the rank column)
        table = shown_groups(table, by)
    note = f"Rank: {RANKING_RULE}."
    if ci:
        resampled = ", ".join(dict.fromkeys(str(c) for c in table.get("ci_clusters", pd.Series(dtype=str)).dropna() if c))
        note += (
            f" Intervals: {100 * confidence:g}% bootstrap (BCa where possible, {resamples} resamples, seed {seed}), "
            f"resampling {'independent pairs' if cluster == 'none' else 'clusters'}"
            f"{f' ({resampled})' if resampled else ''}."
        )
    print(format_summary(table, fmt, threshold=threshold, note=note, confidence=confidence))
