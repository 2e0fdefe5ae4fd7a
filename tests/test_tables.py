"""The one table model: each renderer escapes for its target, intervals and unknown columns show."""

from __future__ import annotations

import numpy as np
import pandas as pd

from tralign.reporting import tables as T
from tralign.reporting.tables import markdown_table

EVIL = "<b>x|y</b> & 50% $_"


def _table() -> T.Table:
    frame = pd.DataFrame({"method": [EVIL, "plain"], "mean": [1.234, np.nan], "ci": [T.Span(0.5, 2.0), T.Span(None, None)]})
    return T.Table("title " + EVIL, frame, {"mean": T.fmt_px, "ci": T.fmt_span()}, note="n " + EVIL)


def test_each_renderer_escapes_for_its_target():
    table = _table()
    page = T.table_html(table)
    assert "<b>x" not in page and "&lt;b&gt;x|y&lt;/b&gt; &amp; 50%" in page
    md = T.table_markdown(table)
    assert "x\\|y" in md and "| plain | – | – |" in md
    tex = T.table_latex(table)
    assert r"\textless{}b\textgreater{}x|y" in tex and r"50\% \$\_" in tex


def test_interval_cells_format_and_sort_by_their_lower_end():
    table = _table()
    assert table.rows()[0][2][0] == "[0.5, 2.0]" and table.rows()[1][2][0] == "–"
    assert T.numeric(T.Span(0.5, 2.0)) == 0.5 and T.numeric(T.Span(None, 1.0)) is None
    assert 'data-v="0.5"' in T.table_html(table)
    assert T.fmt_span(100.0)(T.Span(0.1, 0.25)) == "[10.0, 25.0]"


def test_rows_are_formatted_once_per_frame():
    calls = []
    table = T.Table("", pd.DataFrame({"x": [1.0, 2.0]}), {"x": lambda v: calls.append(v) or str(v)})
    T.table_html(table), T.table_markdown(table), T.table_latex(table)
    assert len(calls) == 2
    table.frame = pd.DataFrame({"x": [3.0]})
    assert table.rows()[0][0][0] == "3.0"  # a new frame is formatted anew


def test_markdown_table_right_aligns_numbers():
    text = markdown_table(pd.DataFrame({"a": ["x"], "b": [1.234]}), n_text_columns=1)
    assert text.splitlines() == ["| a | b |", "|---|---:|", "| x | 1.23 |"]


def test_rows_of_arrow_backed_and_numpy_columns_are_the_cells_iteration_gives():
    # the rows are converted a column at a time; the cells must be what iterating the frame gives
    frame = pd.DataFrame(
        {
            "text": pd.array(["a", None, "c<"], dtype="str"),
            "arrow": pd.array([1.5, None, 3.0], dtype="float64[pyarrow]"),
            "ints": pd.array([1, None, 3], dtype="int64[pyarrow]"),
            "masked": pd.array([1, None, 3], dtype="Int64"),
            "floats": [0.25, np.nan, 2.0],
            "objects": [T.Span(0.5, 1.0), None, "x"],
            "flags": [True, False, True],
        }
    )
    table = T.Table("", frame)
    expected = [[(T.default_format(v), v) for v in row] for row in frame.itertuples(index=False)]
    got = table.rows()
    assert [[text for text, _ in row] for row in got] == [[text for text, _ in row] for row in expected]
    for row, want in zip(got, expected, strict=False):
        for (_, raw), (_, ref) in zip(row, want, strict=False):
            assert type(raw) is type(ref) and ((T._missing(raw) and T._missing(ref)) or raw == ref)
    numbers = [T.numeric(v) for row in frame.itertuples(index=False) for v in row]
    assert T.table_html(table).count('class="num"') == sum(n is not None for n in numbers) == 9
