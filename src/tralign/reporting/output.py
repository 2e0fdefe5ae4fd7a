"""A table in the format a user picks with ``--format``: the one place that knows every renderer.

It sits above :mod:`tralign.reporting.tables` (the model and its file renderers) and
:mod:`tralign.reporting.terminal` (the terminal renderer, which reads the model), so neither of
those imports the other back.
"""

from __future__ import annotations

import io
import json

import pandas as pd

from tralign.reporting.formats import FORMATS
from tralign.reporting.tables import Table, records, table_markdown
from tralign.reporting.terminal import table_terminal


def render(table: Table, fmt: str, raw: pd.DataFrame | None = None) -> str:
    """``table`` as ``fmt`` (one of :data:`FORMATS`); JSON and CSV write ``raw`` (default: the
    table's own frame) so machines get unformatted numbers."""
    data = table.frame if raw is None else raw
    if fmt == "json":
        return json.dumps(records(data), indent=2, default=str)
    if fmt == "csv":
        buffer = io.StringIO()
        data.to_csv(buffer, index=False)
        return buffer.getvalue()
    if fmt == "markdown":
        return table_markdown(table, heading=False)
    if fmt == "table":
        return table_terminal(table)
    raise ValueError(f"format must be one of {', '.join(FORMATS)}")
