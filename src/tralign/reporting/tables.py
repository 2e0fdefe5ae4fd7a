"""One table model for every table tralign prints or writes, and its renderers.

A :class:`Table` keeps the raw values of its cells (for sorting, JSON and CSV) and a formatter
per column (for people). The same table renders to the terminal (rich, in
:mod:`tralign.reporting.terminal`), Markdown, LaTeX and HTML (:func:`tralign.reporting.output.render`
picks one by ``--format``), so ``summary``, ``compare``, ``nav`` and the report agree on every number they show.
Columns a table does not know (e.g. a new summary statistic) just appear, with the default
formatter. Every string that comes from the user or the data is escaped by the renderer of
its target (HTML entities, :func:`latex_escape`, :func:`markdown_escape`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

Formatter = Callable[[Any], str]


# --- values ------------------------------------------------------------------------------


def _missing(value: Any) -> bool:
    return value is None or value is pd.NA or (isinstance(value, float) and math.isnan(value))


def clean_value(value: Any) -> Any:
    """A JSON-friendly Python scalar: NaN becomes None, numpy scalars plain numbers."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if value is pd.NA:
        return None
    if hasattr(value, "item"):
        return value.item()
    return value


def records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    return [{k: clean_value(v) for k, v in row.items()} for row in frame.to_dict(orient="records")]


@dataclass(frozen=True)
class Span:
    """A confidence interval as one cell; sorts by its lower end."""

    low: float | None
    high: float | None

    @property
    def known(self) -> bool:
        return not (_missing(self.low) or _missing(self.high))


def fmt_px(value: Any) -> str:
    return "–" if _missing(value) else f"{float(value):.1f}"


def fmt_pct(value: Any) -> str:
    return "–" if _missing(value) else f"{100 * float(value):.1f}"


def fmt_int(value: Any) -> str:
    return "–" if _missing(value) else str(int(value))


def fmt_2(value: Any) -> str:
    return "–" if _missing(value) else f"{float(value):.2f}"


def fmt_ms(value: Any) -> str:
    return "–" if _missing(value) else f"{float(value):.0f}"


def fmt_p(value: Any) -> str:
    if _missing(value):
        return "–"
    value = float(value)
    return f"{value:.2g}" if value < 0.001 else f"{value:.3f}"


def fmt_text(value: Any) -> str:
    return "–" if _missing(value) else str(value)


def fmt_w(value: Any) -> str:
    return "–" if _missing(value) else f"{float(value):g}"


def fmt_span(scale: float = 1.0, spec: str = ".1f") -> Formatter:
    """``[low, high]`` of a :class:`Span`, values times ``scale`` (100 for percentages)."""

    def text(value: Any) -> str:
        if not isinstance(value, Span) or not value.known:
            return "–"
        return f"[{scale * float(value.low):{spec}}, {scale * float(value.high):{spec}}]"  # type: ignore[arg-type]

    return text


def default_format(value: Any) -> str:
    if isinstance(value, Span):
        return fmt_span()(value)
    if _missing(value):
        return "–"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.1f}" if abs(float(value)) >= 0.1 or value == 0 else f"{float(value):.3g}"
    return str(value)


def numeric(value: Any) -> float | None:
    """The number a cell sorts by, or None for text."""
    kind = type(value)
    if kind is float:  # most cells: skip the checks below
        return None if math.isnan(value) else value
    if kind is str:
        return None
    if isinstance(value, Span):
        return float(value.low) if value.known else None  # type: ignore[arg-type]
    if _missing(value) or isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value)
    return None


# --- the model ---------------------------------------------------------------------------


@dataclass
class Table:
    """A titled table; cells keep their raw values (for sorting) and a formatter per column."""

    title: str
    frame: pd.DataFrame
    formats: dict[str, Formatter] = field(default_factory=dict)
    note: str = ""
    collapsed: bool = False
    ident: str = ""
    n_text_columns: int | None = None  # left-aligned leading columns in the terminal; None: by content

    def cell(self, column: str, value: Any) -> str:
        return self.formats.get(column, default_format)(value)

    def rows(self) -> list[list[tuple[str, Any]]]:
        """(text, raw value) per cell; formatted once per frame, since a report renders each table three times."""
        cells = self._cells()
        if cells.rows is None:
            raws = zip(*cells.raws, strict=False) if cells.raws else [()] * len(self.frame)
            cells.rows = [list(zip(t, r, strict=False)) for t, r in zip(self.row_texts(), raws, strict=False)]
        return cells.rows

    def row_texts(self) -> list[tuple[str, ...]]:
        """The formatted cells, row by row."""
        texts = self._cells().texts
        return list(zip(*texts, strict=False)) if texts else [()] * len(self.frame)

    def sort_numbers(self) -> list[list[float | None]]:
        """Per column, the number each cell sorts by (see :func:`numeric`)."""
        return self._cells().numbers

    def numeric_columns(self) -> list[bool]:
        if self.n_text_columns is not None:
            return [i >= self.n_text_columns for i in range(len(self.frame.columns))]
        return [any(n is not None for n in column) for column in self.sort_numbers()]

    def _cells(self) -> _Cells:
        cached = self.__dict__.get("_cells_cache")
        if cached is not None and cached.frame is self.frame:
            return cached
        texts, raws = [], []
        for k, column in enumerate(self.frame.columns):
            values = column_values(self.frame.iloc[:, k])
            fmt = self.formats.get(column, default_format)
            texts.append([fmt(v) for v in values])
            raws.append(values)
        cached = _Cells(self.frame, texts, raws, [[numeric(v) for v in column] for column in raws])
        self.__dict__["_cells_cache"] = cached
        return cached


@dataclass
class _Cells:
    """A table's cells, kept by column: renderers walk the columns, and a table of thousands
    of rows kept as (text, value) tuples per cell is tens of thousands of objects for the
    garbage collector to scan again and again."""

    frame: pd.DataFrame
    texts: list[list[str]]
    raws: list[list[Any]]
    numbers: list[list[float | None]]
    rows: list[list[tuple[str, Any]]] | None = None


def column_values(column: pd.Series) -> list[Any]:
    """The cells of ``column`` as iterating it gives them, converted in one call: iterating an
    Arrow-backed column boxes one cell at a time, which dominated the rendering of long tables."""
    dtype = column.dtype
    if isinstance(dtype, pd.ArrowDtype) or (isinstance(dtype, pd.StringDtype) and dtype.storage == "pyarrow"):
        import pyarrow as pa

        data = column.array.__arrow_array__()
        if not (pa.types.is_timestamp(data.type) or pa.types.is_duration(data.type)):  # those iterate as pandas objects
            return [dtype.na_value if v is None else v for v in data.to_pylist()]
    if isinstance(dtype, np.dtype):
        return column.to_numpy().tolist()  # Python scalars, as iteration gives (``ndarray.item``)
    return list(column.array)


# --- renderers ---------------------------------------------------------------------------


_HTML_ESCAPES = str.maketrans({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#x27;"})


def _html_escape(text: str) -> str:
    """``html.escape(text)`` in one pass over the text (it is called for every cell)."""
    return text.translate(_HTML_ESCAPES)


def table_html(table: Table) -> str:
    esc = _html_escape
    head = "".join(f"<th>{esc(str(c))}</th>" for c in table.frame.columns)
    numbers = table.sort_numbers()
    body = []
    for texts, nums in zip(table.row_texts(), zip(*numbers, strict=False) if numbers else [()] * len(table.frame), strict=False):
        cells = [
            f'<td data-v="{num!r}" class="num">{esc(text)}</td>' if num is not None else f"<td>{esc(text)}</td>"
            for text, num in zip(texts, nums, strict=False)
        ]
        body.append("<tr>" + "".join(cells) + "</tr>")
    note = f'<p class="note">{esc(table.note)}</p>' if table.note else ""
    inner = f'<table class="sortable"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table>'
    ident = f' id="{esc(table.ident)}"' if table.ident else ""
    if table.collapsed:
        return (
            f"<details{ident}><summary>{esc(table.title)} ({len(table.frame)} rows)</summary>{note}"
            f'<div class="scroll">{inner}</div></details>'
        )
    return f'<section{ident}><h3>{esc(table.title)}</h3>{note}<div class="scroll">{inner}</div></section>'


#: Markdown passes HTML through, so ``<script>`` in a name would run where tables.md is shown:
#: ``<`` (which opens every tag) and ``&`` become entities (``>`` alone opens nothing and stays
#: readable: "fail % (>5 px)"); ``|`` would split a cell, ``[ ] ` `` start links and code spans.
_MD_ESCAPES = str.maketrans({"&": "&amp;", "<": "&lt;", "|": "\\|", "[": "\\[", "]": "\\]", "`": "\\`", "\n": " ", "\r": " "})


def markdown_escape(text: str) -> str:
    """``text`` shown as itself in Markdown: no HTML, no link, no table cell split, one line."""
    return text.translate(_MD_ESCAPES)


def _md_cell(text: str) -> str:
    return markdown_escape(text)


def table_markdown(table: Table, heading: bool = True) -> str:
    cols = list(table.frame.columns)
    numeric_cols = table.numeric_columns()
    lines = [f"### {_md_cell(table.title)}", ""] if heading and table.title else []
    if table.note and heading:
        lines += [markdown_escape(table.note), ""]
    lines.append("| " + " | ".join(_md_cell(str(c)) for c in cols) + " |")
    lines.append("|" + "|".join("---:" if n else "---" for n in numeric_cols) + "|")
    lines += ["| " + " | ".join(map(_md_cell, texts)) + " |" for texts in table.row_texts()]
    if table.note and not heading:
        lines += ["", markdown_escape(table.note)]
    return "\n".join(lines) + "\n"


_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "<": r"\textless{}",
    ">": r"\textgreater{}",
}


_LATEX_TABLE = str.maketrans(_LATEX_SPECIAL)


def latex_escape(text: str) -> str:
    return text.translate(_LATEX_TABLE)


def table_latex(table: Table) -> str:
    cols = list(table.frame.columns)
    spec = "".join("r" if n else "l" for n in table.numeric_columns())
    lines = [
        "\\begin{table}[ht]",
        "\\centering",
        "\\small",
        f"\\caption{{{latex_escape(table.title)}}}",
        f"\\begin{{tabular}}{{{spec}}}",
        "\\hline",
        " & ".join(latex_escape(str(c)) for c in cols) + " \\\\",
        "\\hline",
    ]
    lines += [" & ".join(map(latex_escape, texts)) + " \\\\" for texts in table.row_texts()]
    lines += ["\\hline", "\\end{tabular}", "\\end{table}"]
    return "\n".join(lines) + "\n"


def markdown_table(frame: pd.DataFrame, n_text_columns: int = 1, float_format: str = "{:.2f}") -> str:
    """A GitHub-style Markdown table of a plain frame; columns after the first ``n_text_columns`` right-aligned."""

    def text(value: Any) -> str:
        value = clean_value(value)
        if value is None:
            return "–"
        return float_format.format(value) if isinstance(value, float) else str(value)  # table_markdown escapes cells

    table = Table("", frame, {c: text for c in frame.columns}, n_text_columns=n_text_columns)
    return table_markdown(table, heading=False).rstrip("\n")
