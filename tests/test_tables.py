"""The one table model: each renderer escapes for its target, intervals and unknown columns show."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from tralign.reporting import tables as T
from tralign.reporting.tables import FORMATS, format_summary, markdown_table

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
    term = T.table_terminal(table)
    assert "<b>x|y</b>" in term  # rich markup in data is shown, not interpreted


def test_interval_cells_format_and_sort_by_their_lower_end():
    table = _table()
    assert table.rows()[0][2][0] == "[0.5, 2.0]" and table.rows()[1][2][0] == "–"
    assert T.numeric(T.Span(0.5, 2.0)) == 0.5 and T.numeric(T.Span(None, 1.0)) is None
    assert 'data-v="0.5"' in T.table_html(table)
    assert T.fmt_span(100.0)(T.Span(0.1, 0.25)) == "[10.0, 25.0]"


def test_summary_table_shows_intervals_beside_their_statistic_and_unknown_columns():
    summary = pd.DataFrame(
        {
            "dataset": ["d"],
            "method": ["m"],
            "group": ["all"],
            "n": [10],
            "mean": [5.0],
            "mean_lo": [4.0],
            "mean_hi": [6.5],
            "fail_rate": [0.2],
            "fail_rate_lo": [0.1],
            "fail_rate_hi": [0.3],
            "extra_score": [0.0123],
        }
    )
    table = T.summary_table(summary, threshold=35)
    cols = list(table.frame.columns)
    assert cols == ["dataset", "method", "group", "N", "mean px", "mean 95% CI", "fail % (>35 px)", "fail 95% CI", "extra_score"]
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


# --- summary formats (JSON keeps fractions, text shows percentages) ---

SUMMARY = pd.DataFrame(
    [
        {
            "dataset": "d",
            "method": "sift",
            "group": "all",
            "n": 10,
            "n_estimated": 0,
            "mean": float("nan"),
            "median": float("nan"),
            "rmse": float("nan"),
            "std": float("nan"),
            "fail_rate": 1.0,
            "coverage": 0.0,
            "ms_per_pair": 483.64,
        },
        {
            "dataset": "d",
            "method": "ncc",
            "group": "all",
            "n": 10,
            "n_estimated": 10,
            "mean": 1.26,
            "median": 1.0,
            "rmse": 2.0,
            "std": 0.5,
            "fail_rate": 0.1,
            "coverage": 1.0,
            "ms_per_pair": 9.6,
        },
    ]
)


def test_json_keeps_fractions_and_turns_nan_into_null():
    rows = json.loads(format_summary(SUMMARY, "json"))
    assert rows[0]["mean"] is None and rows[0]["fail_rate"] == 1.0 and rows[1]["coverage"] == 1.0


def test_markdown_shows_percent_rounded_values_and_a_dash_for_missing():
    lines = format_summary(SUMMARY, "markdown", threshold=35).splitlines()
    assert "fail % (>35 px)" in lines[0] and lines[1].startswith("|---|---|---|---:")
    assert lines[2] == "| d | sift | all | 10 | 0 | – | – | – | – | 100.0 | 0.0 | 484 |"
    assert lines[3] == "| d | ncc | all | 10 | 10 | 1.3 | 1.0 | 2.0 | 0.5 | 10.0 | 100.0 | 10 |"


def test_every_format_renders_and_an_unknown_one_is_refused():
    for fmt in FORMATS:
        assert "ncc" in format_summary(SUMMARY, fmt)
    with pytest.raises(ValueError, match="format must be one of"):
        format_summary(SUMMARY, "xml")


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
    for row, want in zip(got, expected):
        for (_, raw), (_, ref) in zip(row, want):
            assert type(raw) is type(ref) and ((T._missing(raw) and T._missing(ref)) or raw == ref)
    numbers = [T.numeric(v) for row in frame.itertuples(index=False) for v in row]
    assert T.table_html(table).count('class="num"') == sum(n is not None for n in numbers) == 9
