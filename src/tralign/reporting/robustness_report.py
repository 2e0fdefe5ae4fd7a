"""The robustness section of ``tralign report``: for a run with clean and synthetic pairs, the
cell table (fail %, median, AURC per condition and severity, with bootstrap intervals), the
robustness ratios, the curves of fail % against severity and one summary figure per method.

:func:`robustness_section` gives the tables, :func:`robustness_figure_files` draws the figures;
``reporting.report`` calls both only when :func:`~tralign.evaluation.robustness.is_robustness_run`.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import pandas as pd

from tralign.evaluation.robustness import CLEAN, is_robustness_run, with_cells
from tralign.evaluation.robustness_summary import RATIO_RULE, RobustnessSummary, common_pairs, robustness_summary
from tralign.reporting.stats_tables import interval_note
from tralign.reporting.summary import summary_table
from tralign.reporting.tables import Span, Table, clean_value, fmt_2, fmt_int, fmt_pct, fmt_span, fmt_text


class Resampling(NamedTuple):
    """The bootstrap of a report's intervals: resamples, seed and what is resampled (``tralign report --resamples
    --seed --cluster``), in :func:`robustness_summary`'s order."""

    n_resamples: int = 999
    seed: int = 0
    cluster: str | None = "auto"


DEFAULT_RESAMPLING = Resampling()
CELL_KEEP = ("method", "condition", "severity")
CELL_SHOWN = ["n", "fail_rate", "fail_rate_lo", "fail_rate_hi", "median", "median_lo", "median_hi", "aurc", "ci_clusters"]


def cell_tables(summary: RobustnessSummary, n_resamples: int, seed: int) -> list[Table]:
    """One table per data set: a row per (method, condition, severity), clean first."""
    out = []
    for dataset, frame in summary.cells.groupby("dataset", sort=False):
        shown = frame[[*CELL_KEEP, *CELL_SHOWN]].copy()
        shown["severity"] = [
            ("–" if c == CLEAN else f"{float(s):g}") for c, s in zip(shown["condition"], shown["severity"], strict=True)
        ]
        table = summary_table(shown.drop(columns=["ci_clusters"]), summary.threshold, keep=CELL_KEEP)
        table.title = f"{dataset}: robustness by condition and severity"
        clusters = str(frame["ci_clusters"].dropna().iloc[0]) if frame["ci_clusters"].notna().any() else "pairs"
        table.note = (
            "Synthetic conditions render the live image of every pair (deterministic per pair and seed); "
            "clean = the real pairs. " + interval_note(0.95, n_resamples, seed, clusters)
        )
        table.ident = f"{dataset}-robustness"
        table.collapsed = len(shown) > 40
        out.append(table)
    return out


def ratio_tables(summary: RobustnessSummary) -> list[Table]:
    """One table per data set: a row per method with its clean and grid failure rates, the
    robustness ratio with its interval, the worst cell and the ratio per condition."""
    out = []
    for dataset, frame in summary.ratios.groupby("dataset", sort=False):
        conditions = [c[len("ratio_") :] for c in frame.columns if c.startswith("ratio_") and c not in ("ratio_lo", "ratio_hi")]
        columns: dict[str, object] = {
            "method": frame["method"].to_numpy(),
            "clean fail %": frame["clean_fail_rate"].to_numpy(),
            "grid fail %": frame["grid_fail_rate"].to_numpy(),
            "ratio": frame["ratio"].to_numpy(),
            "ratio 95% CI": [
                Span(clean_value(a), clean_value(b)) for a, b in zip(frame["ratio_lo"], frame["ratio_hi"], strict=True)
            ],
            "smoothed": frame["smoothed"].to_numpy(),
            "worst cell": [
                "–" if pd.isna(c) else f"{c} {float(s):g}: {100 * float(f):.1f} %"
                for c, s, f in zip(frame["worst_condition"], frame["worst_severity"], frame["worst_fail_rate"], strict=True)
            ],
        }
        formats = {"clean fail %": fmt_pct, "grid fail %": fmt_pct, "ratio": fmt_2, "ratio 95% CI": fmt_span(1.0, ".2f")}
        for condition in conditions:
            columns[f"ratio {condition}"] = frame[f"ratio_{condition}"].to_numpy()
            formats[f"ratio {condition}"] = fmt_2
        columns["cells"] = frame["cells"].to_numpy()
        formats.update(method=fmt_text, cells=fmt_int)
        table = Table(f"{dataset}: robustness ratio", pd.DataFrame(columns), formats, ident=f"{dataset}-robustness-ratio")
        table.note = f"The {RATIO_RULE}. Interval: cluster bootstrap (percentile) of the ratio."
        out.append(table)
    return out


def robustness_section(
    results: pd.DataFrame, threshold: float, n_resamples: int, seed: int, cluster: str | None
) -> list[tuple[str, list[Table]]]:
    """``[("Robustness", tables)]`` for a robustness run, else nothing."""
    if not is_robustness_run(results):
        return []
    paired, notes = _paired(results)
    summary = robustness_summary(paired, threshold, n_resamples, seed, cluster)
    tables = [*ratio_tables(summary), *cell_tables(summary, n_resamples, seed)]
    for table in tables:
        note = next((n for dataset, n in notes.items() if table.title.startswith(f"{dataset}: ")), "")
        table.note = f"{note} {table.note or ''}".strip()
    return [("Robustness", tables)]


def _paired(results: pd.DataFrame) -> tuple[pd.DataFrame, dict[str, str]]:
    """The rows of the pairs every method of a data set has, and per data set where that drops
    some (a method run on a ``--sample`` beside one run on every pair) a note saying so: the
    section compares methods on the same pairs."""
    kept, notes = [], {}
    for dataset, frame in results.groupby("dataset", sort=False):
        common = common_pairs(frame)
        kept.append(common)
        if len(common) < len(frame):
            n_common, n_all = (f["pair_id"].astype(str).str.split("@").str[0].nunique() for f in (common, frame))
            note = f"Compared on the {n_common} pairs (in every cell) that every method was evaluated on, of {n_all}."
            # a cell some method lacks (a grid interrupted, a cell never run) goes for every method
            # with its pairs: the count of pairs alone then reads as if nothing were left out
            dropped = _cells(frame) - _cells(common)
            if dropped:
                names = ", ".join(f"{c} {s:g}" for c, s in sorted(dropped))
                note += f" Left out: the cell{'s' if len(dropped) > 1 else ''} {names}, which not every method has."
            notes[str(dataset)] = note
    return pd.concat(kept), notes


def _cells(frame: pd.DataFrame) -> set[tuple[str, float]]:
    """The synthetic (condition, severity) cells ``frame`` has rows of."""
    cells = with_cells(frame)
    return {(str(c), float(v)) for c, v in zip(cells["cell_condition"], cells["cell_severity"], strict=True) if c != CLEAN}


def robustness_figure_files(
    results: pd.DataFrame,
    dataset: str,
    fig_dir: Path,
    slug: str,
    threshold: float,
    resampling: Resampling = DEFAULT_RESAMPLING,
) -> list[tuple[str, str, str]]:
    """Draw the robustness figures of one data set of a robustness run; ``(title, stem, caption)`` of each.

    ``resampling`` is the report's, so that the figures' bars are the intervals of its tables."""
    from tralign.reporting import figures
    from tralign.reporting.robustness_figures import method_summary_figure, ratio_figure, robustness_curves_figure

    subset = results[results["dataset"] == dataset]
    if not is_robustness_run(subset):
        return []
    summary = robustness_summary(_paired(subset)[0], threshold, *resampling)
    items = []
    stem = f"{slug}-robustness-curves"
    figures.save(robustness_curves_figure(summary.cells, dataset), fig_dir / stem)
    items.append(
        (
            f"{dataset}: robustness curves",
            stem,
            "Fail % against severity per synthetic condition (severity 0: the clean pairs); bars: bootstrap intervals.",
        )
    )
    stem = f"{slug}-robustness-ratio"
    figures.save(ratio_figure(summary.ratios), fig_dir / stem)
    items.append((f"{dataset}: robustness ratio", stem, f"The {RATIO_RULE}; bars: cluster-bootstrap intervals."))
    for k, method in enumerate(dict.fromkeys(summary.cells["method"])):
        stem = f"{slug}-robustness-m{k}"
        figures.save(method_summary_figure(summary.cells, summary.ratios, str(method)), fig_dir / stem)
        items.append(
            (
                f"{dataset}: robustness of {method}",
                stem,
                "Fail % per condition and severity, its ratio to the clean fail % (colour); the robustness ratio in the title.",
            )
        )
    return items
