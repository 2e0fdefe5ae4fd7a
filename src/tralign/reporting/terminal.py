"""Tables in a terminal: fitted to its width, never cutting a cell.

:func:`table_terminal` renders a :class:`~tralign.reporting.tables.Table` with rich. In a
terminal (or with ``$COLUMNS``) the table fits the width: text wraps at spaces inside its cell,
numbers never break, and a table still too wide is printed in parts of columns, each repeating
the leading text columns. ``summary``, ``compare``, ``nav`` and ``demo`` print through here.
"""

from __future__ import annotations

import io
import textwrap
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pandas stays unimported for `tralign list`, which only asks the width
    from tralign.reporting.tables import Table


def output_width() -> int | None:
    """The columns terminal tables are fitted to: ``$COLUMNS`` if set, else the terminal's width
    when standard output is one; None for a pipe or a file (the table keeps its natural width)."""
    import os
    import shutil
    import sys

    env = os.environ.get("COLUMNS", "")
    if env.isdigit() and int(env) > 0:
        return int(env)
    return shutil.get_terminal_size().columns if sys.stdout.isatty() else None


@dataclass(frozen=True)
class _Column:
    """How one column is laid out: ``whole`` columns (numbers, intervals, names: cells without
    spaces) never break and get their header wrapped to their width; the others wrap at spaces."""

    index: int
    header: str
    whole: bool
    width: int  # the narrowest it can be: its widest cell when whole, else its longest word
    natural: int  # its width with nothing wrapped


def _layout(table: Table, wrap_headers: bool = True) -> list[_Column]:
    texts = table.row_texts()
    numeric = table.numeric_columns()
    out = []
    for k, name in enumerate(table.frame.columns):
        cells = [row[k] for row in texts]
        header = str(name)
        whole = numeric[k] or not any(" " in c for c in cells)
        words = [w for c in (*cells, header) for w in c.split()] or [""]
        natural = max(len(header), *map(len, cells or [""]))
        if not wrap_headers:
            width = natural
        elif whole:
            widest = max([len(c) for c in cells] or [0])
            # a header may take a few more columns than its cells ("fail %" over "(>35 px)"), not one word a line
            header = (
                "\n".join(textwrap.wrap(header, max(widest, min(len(header), 9), *map(len, header.split() or [""])))) or header
            )
            width = max(widest, *map(len, header.splitlines() or [""]))
        else:
            width = max(map(len, words))
        out.append(_Column(k, header, whole, width, natural))
    return out


def _width_of(columns: list[_Column]) -> int:
    return sum(c.width for c in columns) + 3 * len(columns) + 1  # a space either side, one border between


def _rich_table(table: Table, columns: list[_Column], title: str, caption: str, squeezed: bool = False) -> Any:
    """The rich table of ``columns``; ``squeezed``: they cannot fit, so every cell may fold (break
    inside a word) rather than be cropped."""
    from rich.table import Table as RichTable
    from rich.text import Text

    shown = RichTable(title=title or None, caption=caption or None, show_lines=False, caption_justify="left")
    numeric = table.numeric_columns()
    for c in columns:
        shown.add_column(
            c.header, justify="right" if numeric[c.index] else "left", no_wrap=c.whole and not squeezed, overflow="fold"
        )
    for row in table.row_texts():
        shown.add_row(*[Text(row[c.index]) for c in columns])  # Text: data never read as rich markup
    return shown


def _column_parts(table: Table, width: int) -> list[list[_Column]]:
    """The columns of each part of a table printed in ``width`` columns: all in one where they fit
    (wrapped at spaces), else as many as fit per part, each part repeating the leading text columns."""
    columns = _layout(table)
    numeric = table.numeric_columns()
    n_keys = next((k for k, is_num in enumerate(numeric) if is_num), len(numeric))
    keys, rest = columns[:n_keys], columns[n_keys:]
    parts: list[list[_Column]] = []
    current: list[_Column] = []
    for column in rest:
        if current and _width_of(keys + current + [column]) > width:
            parts.append(current)
            current = []
        current.append(column)
    return [keys + part for part in [*parts, current]]


def table_terminal(table: Table, width: int | None = None) -> str:
    """The table as text for a terminal ``width`` columns wide (default :func:`output_width`).

    Text wraps at spaces inside its cell and numbers never break; a table too wide even so is
    printed in parts, each with as many columns as fit and the leading text columns (method, data
    set...) repeated. Without a width (a pipe or a file) the table keeps its natural width, up to
    400 columns. A cell is never cut short ("stro…")."""
    from rich.console import Console

    width = output_width() if width is None else width
    whole_table = _layout(table, wrap_headers=False)
    if width is None or _width_of(whole_table) <= width:
        shown = _rich_table(table, whole_table, table.title, table.note)
        width = width or min(Console(width=10_000, file=io.StringIO()).measure(shown).maximum, 400)
        parts = [shown]
    else:
        columns = _column_parts(table, width)
        parts = [
            _rich_table(
                table,
                cols,
                table.title if k == 0 else (f"{table.title} (continued)" if table.title else ""),
                table.note if k == len(columns) - 1 else "",
                squeezed=_width_of(cols) > width,
            )
            for k, cols in enumerate(columns)
        ]
    console = Console(record=True, width=width, file=io.StringIO())
    for k, shown in enumerate(parts):
        if k:
            console.print()
        console.print(shown)
    return console.export_text()
