"""Summary tables as text: a terminal table, JSON, CSV or Markdown."""

from __future__ import annotations

import io
import json
import math
from typing import Any

import pandas as pd

FORMATS = ("table", "json", "csv", "markdown")
_DISPLAY = {
    "n": "N",
    "n_estimated": "est.",
    "mean": "mean px",
    "median": "median px",
    "rmse": "RMSE px",
    "std": "std px",
    "fail_rate": "fail %",
    "coverage": "coverage %",
    "ms_per_pair": "ms/pair",
    "aurc": "AURC %",
    "fail_at_90": "fail@90 %",
}


def clean_value(value: Any) -> Any:
    """A JSON-friendly Python scalar: NaN becomes None, numpy scalars plain numbers."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if hasattr(value, "item"):
        return value.item()
    return value


def records(summary: pd.DataFrame) -> list[dict[str, Any]]:
    return [{k: clean_value(v) for k, v in row.items()} for row in summary.to_dict(orient="records")]


def _cell(column: str, value: Any) -> str:
    value = clean_value(value)
    if value is None:
        return "–"
    if column in ("n", "n_estimated"):
        return str(int(value))
    if column in ("fail_rate", "coverage", "aurc", "fail_at_90"):
        return f"{100 * value:.1f}"
    if column == "ms_per_pair":
        return f"{value:.0f}"
    if column in ("mean", "median", "rmse", "std"):
        return f"{value:.1f}"
    return str(value)


def markdown_table(frame: pd.DataFrame, n_text_columns: int = 1, float_format: str = "{:.2f}") -> str:
    """A GitHub-style Markdown table; columns after the first ``n_text_columns`` right-aligned."""

    def text(value: Any) -> str:
        value = clean_value(value)
        if value is None:
            return "–"
        return float_format.format(value) if isinstance(value, float) else str(value)

    header = "| " + " | ".join(str(c) for c in frame.columns) + " |"
    rule = "|" + "|".join("---" if i < n_text_columns else "---:" for i in range(len(frame.columns))) + "|"
    lines = ["| " + " | ".join(text(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join([header, rule, *lines])


def display_frame(summary: pd.DataFrame, threshold: float | None = None) -> pd.DataFrame:
    columns = ["dataset", "method", "group"] + [c for c in _DISPLAY if c in summary.columns]
    shown = pd.DataFrame({c: [_cell(c, v) for v in summary[c]] for c in columns})
    names = dict(_DISPLAY)
    if threshold is not None:
        names["fail_rate"] = f"fail % (>{threshold:g} px)"
    return shown.rename(columns=names)


def format_summary(summary: pd.DataFrame, fmt: str = "table", threshold: float | None = None) -> str:
    if fmt == "json":
        return json.dumps(records(summary), indent=2)
    if fmt == "csv":
        buffer = io.StringIO()
        summary.to_csv(buffer, index=False)
        return buffer.getvalue()
    shown = display_frame(summary, threshold)
    if fmt == "markdown":
        return markdown_table(shown, n_text_columns=3)
    if fmt == "table":
        from rich.console import Console
        from rich.table import Table

        table = Table(show_lines=False)
        for i, column in enumerate(shown.columns):
            table.add_column(column, justify="left" if i < 3 else "right")
        for row in shown.itertuples(index=False):
            table.add_row(*[str(v) for v in row])
        console = Console(record=True, width=160, file=io.StringIO())
        console.print(table)
        return console.export_text()
    raise ValueError(f"format must be one of {', '.join(FORMATS)}")
