"""The summary of ``metrics.summarize`` as a :class:`~tralign.reporting.tables.Table`: known columns
named and formatted (``fail_rate`` as ``fail %``...), bootstrap intervals as one ``[low, high]``
cell next to their statistic, and any other column (e.g. one another module adds) as it is.
``summary``, ``demo``, ``compare`` and the report show it through here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import pandas as pd

from tralign.reporting.formats import FORMATS
from tralign.reporting.output import render
from tralign.reporting.tables import (
    Formatter,
    Span,
    Table,
    clean_value,
    default_format,
    fmt_int,
    fmt_ms,
    fmt_pct,
    fmt_px,
    fmt_span,
)

SUMMARY_FORMATS: dict[str, Formatter] = {
    "rank": fmt_int,
    "n": fmt_int,
    "n_estimated": fmt_int,
    "mean": fmt_px,
    "median": fmt_px,
    "rmse": fmt_px,
    "std": fmt_px,
    "fail_rate": fmt_pct,
    "coverage": fmt_pct,
    "ms_per_pair": fmt_ms,
    "n_input_errors": fmt_int,
    "aurc": fmt_pct,
    "fail_at_90": fmt_pct,
}
SUMMARY_NAMES = {
    "rank": "rank",
    "n": "N",
    "n_estimated": "est.",
    "mean": "mean px",
    "median": "median px",
    "rmse": "RMSE px",
    "std": "std px",
    "fail_rate": "fail %",
    "coverage": "coverage %",
    "ms_per_pair": "ms/pair",
    "n_input_errors": "input errors",
    "aurc": "AURC %",
    "fail_at_90": "fail@90 %",
}
#: interval columns of ``metrics.summarize(ci=True)``, shown as one ``[low, high]`` cell after their statistic
INTERVALS = {
    "mean": ("mean_lo", "mean_hi", 1.0),
    "median": ("median_lo", "median_hi", 1.0),
    "fail_rate": ("fail_rate_lo", "fail_rate_hi", 100.0),
}


def summary_table(
    summary: pd.DataFrame,
    threshold: float | None = None,
    title: str = "",
    keep: Sequence[str] = ("dataset", "method", "group"),
    rename_group: str | None = None,
    confidence: float = 0.95,
) -> Table:
    """The summary of ``metrics.summarize`` as a :class:`Table`: known columns named and
    formatted, intervals (when present) as ``[low, high]`` next to their statistic, and any
    other column (e.g. one added by another module) shown as it is."""
    hidden = {lo for lo, _, _ in INTERVALS.values()} | {hi for _, hi, _ in INTERVALS.values()} | {"dataset", "method", "group"}
    hidden.add("ci_clusters")  # what the intervals resampled: the table's note says it in words
    columns: dict[str, Any] = {c: summary[c].to_numpy() for c in keep if c in summary}
    formats: dict[str, Formatter] = {}
    names = dict(SUMMARY_NAMES)
    if threshold is not None:
        names["fail_rate"] = f"fail % (>{threshold:g} px)"
    level = f"{100 * confidence:g}% CI"
    for col in summary.columns:
        if col in hidden or col in keep:
            continue
        name = names.get(col, col)
        columns[name] = summary[col].to_numpy()
        formats[name] = SUMMARY_FORMATS.get(col, default_format)
        if col in INTERVALS and INTERVALS[col][0] in summary:
            lo, hi, scale = INTERVALS[col]
            ci_name = f"{'fail' if col == 'fail_rate' else col} {level}"
            columns[ci_name] = [Span(clean_value(a), clean_value(b)) for a, b in zip(summary[lo], summary[hi], strict=False)]
            formats[ci_name] = fmt_span(scale)
    frame = pd.DataFrame(columns)
    if rename_group and "group" in frame:
        frame = frame.rename(columns={"group": rename_group})
    n_text = len([c for c in keep if c in summary])
    return Table(title, frame, formats, n_text_columns=n_text)


def format_summary(
    summary: pd.DataFrame, fmt: str = "table", threshold: float | None = None, note: str = "", confidence: float = 0.95
) -> str:
    """``summary`` as text; JSON and CSV keep every raw column (intervals as ``*_lo`` / ``*_hi``).
    ``confidence``: the level the intervals were computed at, for their column names."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}")
    table = summary_table(summary, threshold, confidence=confidence)
    table.note = note
    return render(table, fmt, raw=summary)
