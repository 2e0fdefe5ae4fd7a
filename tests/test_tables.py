"""The one table model: each renderer escapes for its target, intervals and unknown columns show."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from tralign.reporting import tables as T

EVIL = '<b>x|y</b> & 50% $_'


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
    term = T.table_terminal(table)
    assert "<b>x|y</b>" in term  # rich markup in data is shown, not interpreted


def test_interval_cells_format_and_sort_by_their_lower_end():
    table = _table()
    assert table.rows()[0][2][0] == "[0.5, 2.0]" and table.rows()[1][2][0] == "–"
    assert T.numeric(T.Span(0.5, 2.0)) == 0.5 and T.numeric(T.Span(None, 1.0)) is None
    assert 'data-v="0.5"' in T.table_html(table)
    assert T.fmt_span(100.0)(T.Span(0.1, 0.25)) == "[10.0, 25.0]"


def test_summary_table_shows_intervals_beside_their_statistic_and_unknown_columns():
    summary = pd.DataFrame({"dataset": ["d"], "method": ["m"], "group": ["all"], "n": [10], "mean": [5.0], "mean_lo": [4.0],
                            "mean_hi": [6.5], "fail_rate": [0.2], "fail_rate_lo": [0.1], "fail_rate_hi": [0.3],
                            "aurc": [0.0123]})
    table = T.summary_table(summary, threshold=35)
    cols = list(table.frame.columns)
    assert cols == ["dataset", "method", "group", "N", "mean px", "mean 95% CI", "fail % (>35 px)", "fail 95% CI", "aurc"]
    texts = [t for t, _ in table.rows()[0]]
    assert texts[5] == "[4.0, 6.5]" and texts[7] == "[10.0, 30.0]" and texts[8] == "0.0123"
    raw = json.loads(T.format_summary(summary, "json"))
    assert raw[0]["mean_lo"] == 4.0 and "mean 95% CI" not in raw[0]  # machines get the raw columns


def test_terminal_never_cuts_a_cell():
    frame = pd.DataFrame({f"column number {i}": ["a-long-data-set-name"] for i in range(12)})
    out = T.table_terminal(T.Table("", frame))
    assert out.count("a-long-data-set-name") == 12 and "…" not in out


def test_rows_are_formatted_once_per_frame():
    calls = []
    table = T.Table("", pd.DataFrame({"x": [1.0, 2.0]}), {"x": lambda v: calls.append(v) or str(v)})
    T.table_html(table), T.table_markdown(table), T.table_latex(table)
    assert len(calls) == 2
    table.frame = pd.DataFrame({"x": [3.0]})
    assert table.rows()[0][0][0] == "3.0"  # a new frame is formatted anew
