"""``tralign compare``: paired statistical comparison of methods in a run folder."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import typer

from tralign.cli.app import app
from tralign.cli.common import Alternative, Statistic, choices
from tralign.evaluation.metrics import DEFAULT_THRESHOLD, GROUPINGS
from tralign.evaluation.runner import load_results
from tralign.reporting.tables import clean_value

FORMATS = ("table", "json", "csv", "markdown")


def _num(value: Any, spec: str) -> str:
    return "–" if value is None else format(value, spec)


@app.command("compare")
def compare_command(
    run_dir: Path = typer.Argument(..., help="Run folder written by `tralign evaluate`."),
    baseline: list[str] = typer.Option(..., "--baseline", "-a", help="Reference method; repeat for several: the best "
                                       "of them by --select is used (the thesis's 'best reference')."),
    method: list[str] = typer.Option(..., "--method", "-b", help="Method compared against the baseline; repeat for several "
                                     "(each is compared, Holm-corrected; with --best only the best one)."),
    by: choices([*GROUPINGS, "none"]) = typer.Option("condition", "--by", help="Also test per group of these (none: only over all pairs)."),
    alternative: Alternative = typer.Option("method-smaller", "--alternative", help="h1 about d = e_method - e_baseline: "
                                    "method-smaller (default), method-larger or two-sided."),
    select: Statistic = typer.Option("mean", "--select", help="Statistic that picks the best of several methods: mean, median, rmse, "
                               "std or fail_rate."),
    best: bool = typer.Option(False, "--best", help="Compare only the best --method (best proposed vs best reference)."),
    threshold: float = typer.Option(DEFAULT_THRESHOLD, help="Failure threshold in px (used by --select fail_rate)."),
    fmt: choices(FORMATS) = typer.Option("table", "--format", "-f", help="Output format."),
) -> None:
    """One-sided Wilcoxon signed-rank test of METHOD against BASELINE on the pairs where both
    produced an estimate (pairs where only one did are counted), with W, p, Holm-corrected p,
    the rank-biserial effect size and, where the differences look normal, a paired t-test."""
    if fmt not in FORMATS:
        raise typer.BadParameter(f"--format must be one of {', '.join(FORMATS)}")
    group = None if by == "none" else by
    if group is not None and group not in GROUPINGS:
        raise typer.BadParameter(f"--by must be one of {', '.join(GROUPINGS)} or none")
    from tralign.evaluation import stats  # scipy.stats is slow to import: only when needed

    if alternative not in stats.ALTERNATIVES:
        raise typer.BadParameter(f"--alternative must be one of {', '.join(stats.ALTERNATIVES)}")
    results = load_results(run_dir)
    rows = stats.compare_methods(results, baseline, method, by=group, alternative=alternative, select=select,
                                 best_method_only=best, threshold=threshold)
    records = [{k: clean_value(v) for k, v in r.as_dict().items()} for r in rows]
    if fmt == "json":
        print(json.dumps(records, indent=2))
        return
    frame = stats.paired_frame(rows)
    if fmt == "csv":
        buffer = io.StringIO()
        frame.to_csv(buffer, index=False)
        print(buffer.getvalue(), end="")
        return
    columns = ["dataset", "group", "baseline", "method", "n", "only baseline", "only method", "median base", "median meth",
               "W", "p", "p Holm", "r", "t-test p"]
    lines = []
    for r in records:
        lines.append([r["dataset"], r["group"], r["baseline"], r["method"], str(r["n"]), str(r["only_baseline"]),
                      str(r["only_method"]), _num(r["median_baseline"], ".1f"), _num(r["median_method"], ".1f"),
                      _num(r["w"], "g"), _num(r["p"], ".3g"), _num(r["p_holm"], ".3g"), _num(r["effect"], ".2f"),
                      _num(r["p_t"], ".3g") if r["p_t"] is not None else "not run"])
    footer = (f"h1 ({alternative}): d = e_method - e_baseline; W = sum of ranks of positive d (one-sided). "
              "r = rank-biserial correlation (< 0: method's errors smaller). t-test only where differences look normal.")
    if fmt == "markdown":
        print("| " + " | ".join(columns) + " |")
        print("|" + "|".join("---" if i < 4 else "---:" for i in range(len(columns))) + "|")
        for line in lines:
            print("| " + " | ".join(s.replace("|", "\\|") for s in line) + " |")
        print(f"\n{footer}")
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(caption=footer)
    for i, c in enumerate(columns):
        table.add_column(c, justify="left" if i < 4 else "right")
    for line in lines:
        table.add_row(*line)
    Console(width=180).print(table)
