"""``tralign compare``: paired statistical comparison of methods in a run folder."""

from __future__ import annotations

from pathlib import Path

import typer

from tralign.cli.app import app
from tralign.cli.common import (
    CLUSTER_OPTION,
    RESAMPLES_OPTION,
    SEED_OPTION,
    Alternative,
    ClusterName,
    FormatName,
    GroupingOrNone,
    SelectBy,
    alpha_option,
    check_cluster,
    number_range,
)
from tralign.errors import ConfigError
from tralign.evaluation.protocol import DEFAULT_THRESHOLD, GROUPINGS, RANKING_RULE, THRESHOLD_HELP
from tralign.reporting.formats import FORMATS


@app.command("compare")
def compare_command(
    run_dir: Path = typer.Argument(..., help="Run folder written by `tralign evaluate`."),
    baseline: list[str] = typer.Option(
        ...,
        "--baseline",
        "-a",
        help="Reference method; repeat for several: the best of them by --select is used (the thesis's 'best reference').",
    ),
    method: list[str] = typer.Option(
        ...,
        "--method",
        "-b",
        help="Method compared against the baseline; repeat for several "
        "(each is compared, Holm-corrected within its family; with --best only the best one).",
    ),
    by: GroupingOrNone = typer.Option(
        "condition", "--by", help="Also test per group of these, or 'none'. The per-group tests form their own Holm family."
    ),
    alternative: Alternative = typer.Option(
        "method-smaller",
        "--alternative",
        help="h1 about d = e_method - e_baseline: method-smaller (default), method-larger or two-sided.",
    ),
    select: SelectBy = typer.Option(
        "rank",
        "--select",
        help="What picks the best of several methods: rank (failure rate, "
        "then median error), or mean, median, rmse, std, fail_rate.",
    ),
    best: bool = typer.Option(False, "--best", help="Compare only the best --method (best proposed vs best reference)."),
    threshold: float = typer.Option(
        DEFAULT_THRESHOLD, help=THRESHOLD_HELP + " Failure rates and the rank.", callback=number_range(0, low_open=True)
    ),
    alpha: float = alpha_option(),
    cluster: ClusterName = CLUSTER_OPTION,
    resamples: int = RESAMPLES_OPTION,
    seed: int = SEED_OPTION,
    fmt: FormatName = typer.Option("table", "--format", "-f", help="Output format."),
) -> None:
    """One-sided Wilcoxon signed-rank test of METHOD against BASELINE on the pairs where both
    produced an estimate (pairs where only one did are counted), with W, raw and Holm p per
    family, the rank-biserial effect size, bootstrap intervals of the paired differences
    (median error, failure rate) and a verdict that claims only what an interval shows."""
    if fmt not in FORMATS:
        raise typer.BadParameter(f"--format must be one of {', '.join(FORMATS)}")
    group = None if by == "none" else by
    if group is not None and group not in GROUPINGS:
        raise typer.BadParameter(f"--by must be one of {', '.join(GROUPINGS)} or none")
    check_cluster(cluster)
    from tralign.evaluation import stats  # scipy.stats is slow to import: only when needed
    from tralign.evaluation.store import require_results
    from tralign.reporting.output import render
    from tralign.reporting.stats_tables import paired_display, paired_note
    from tralign.reporting.tables import Table

    if alternative not in stats.ALTERNATIVES:
        raise typer.BadParameter(f"--alternative must be one of {', '.join(stats.ALTERNATIVES)}")
    results = require_results(run_dir)
    try:
        rows = stats.compare_methods(
            results,
            baseline,
            method,
            by=group,
            alternative=alternative,
            select=select,
            best_method_only=best,
            threshold=threshold,
            alpha=alpha,
            cluster=cluster,
            n_resamples=resamples,
            seed=seed,
        )
    except ConfigError as err:  # with several runs in a shell loop, which one lacked the method
        raise ConfigError(f"{run_dir}: {err}") from None
    shown, fmts = paired_display(rows, wide=False)
    if "dataset" not in shown:
        shown.insert(0, "dataset", [r.dataset for r in rows])
    shown = shown.drop(columns=["note"]) if fmt == "table" else shown
    note = paired_note(alternative, alpha)
    if len(baseline) > 1 or best:
        note += f" Best of several methods: {RANKING_RULE}." if select == "rank" else f" Best of several by {select}."
    clusters = sorted({r.ci_clusters for r in rows if r.ci_clusters})
    if clusters:
        note += f" Intervals: {resamples} bootstrap resamples (seed {seed}) of {', '.join(clusters)}."
    print(render(Table("", shown, fmts, note=note), fmt, raw=stats.paired_frame(rows)), end="" if fmt == "csv" else "\n")
