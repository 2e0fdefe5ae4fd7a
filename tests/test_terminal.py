"""Terminal tables fit the terminal: no line wider than it, no cell cut or broken, wide tables in parts."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tralign.reporting.summary import summary_table
from tralign.reporting.tables import Table, fmt_px, fmt_span
from tralign.reporting.terminal import output_width, table_terminal

METHODS = ["fuse", "grief-xfeat:scale=0.5", "snn-xfeat", "grief-star-brief", "star-brief", "ncc"]


def _summary(with_intervals: bool = True) -> pd.DataFrame:
    """A summary as ``tralign summary --ci`` prints it: every column summarize writes."""
    rng = np.random.default_rng(0)
    k = len(METHODS)
    frame = pd.DataFrame(
        {
            "dataset": ["stromovka"] * k,
            "method": METHODS,
            "group": ["all"] * k,
            "rank": range(1, k + 1),
            "n": [101] * k,
            "n_estimated": [101, 100, 99, 101, 97, 101],
            "mean": rng.uniform(5, 40, k),
            "median": rng.uniform(4, 16, k),
            "rmse": rng.uniform(10, 90, k),
            "std": rng.uniform(10, 90, k),
            "fail_rate": rng.uniform(0, 0.3, k),
            "coverage": rng.uniform(0.9, 1, k),
            "ms_per_pair": rng.uniform(8, 800, k),
            "n_input_errors": [0] * k,
            "aurc": rng.uniform(0, 0.1, k),
            "fail_at_90": rng.uniform(0, 0.2, k),
            "ece": rng.uniform(0, 0.2, k),
        }
    )
    if with_intervals:
        for col in ("fail_rate", "median", "mean"):
            frame[f"{col}_lo"], frame[f"{col}_hi"] = 0.8 * frame[col], 1.3 * frame[col]
        frame["ci_clusters"] = "101 places"
    return frame


@pytest.mark.parametrize("width", [80, 120])
def test_a_wide_summary_fits_the_terminal_and_keeps_every_cell_whole(width):
    table = summary_table(_summary(), threshold=35)
    table.title, table.note = "stromovka: summary", "Rank: methods are ranked by failure rate, then by median |error|."
    out = table_terminal(table, width=width)
    lines = out.splitlines()
    assert max(len(line) for line in lines) <= width
    cells = {text for row in table.row_texts() for text in row}
    for text in cells:  # every number, interval and method name on one line, whole
        assert any(text in line for line in lines), text
    assert "…" not in out and "ci_clusters" not in out  # never cut; the raw cluster column is not shown
    # each part repeats the leading text columns: every method appears once per part
    parts = out.count("(continued)") + 1
    assert parts == out.count("grief-xfeat:scale=0.5") > 1  # 17 columns fit in neither width
    assert parts < (table_terminal(table, width=80).count("(continued)") + 1 if width > 80 else parts + 1)
    plain = summary_table(_summary(with_intervals=False), threshold=35)
    plain.frame = plain.frame[["method", "N", "median px", "fail % (>35 px)"]]
    assert "(continued)" not in table_terminal(plain, width=width)  # a table that fits is one part


def test_a_table_that_fits_is_one_part_and_text_wraps_at_spaces():
    frame = pd.DataFrame({"method": ["sift", "orb"], "verdict": ["no difference beyond noise at all", "fewer failures"]})
    out = table_terminal(Table("t", frame), width=30)
    assert max(map(len, out.splitlines())) <= 30 and "(continued)" not in out
    assert "difference" in out and "differen\n" not in out  # wrapped between words


def test_without_a_terminal_the_table_keeps_its_natural_width(monkeypatch):
    monkeypatch.delenv("COLUMNS", raising=False)
    assert output_width() is None  # pytest captures stdout: not a terminal
    frame = pd.DataFrame({f"column number {i}": ["a-long-data-set-name"] for i in range(12)})
    out = table_terminal(Table("", frame))
    assert out.count("a-long-data-set-name") == 12 and "…" not in out and len(out.splitlines()) == 5
    monkeypatch.setenv("COLUMNS", "100")
    assert output_width() == 100
    assert max(map(len, table_terminal(Table("", frame)).splitlines())) <= 100


def test_a_table_that_cannot_fit_folds_its_words_and_hides_nothing():
    frame = pd.DataFrame({"data set": ["a-very-long-data-set-name-indeed"], "method": ["grief-xfeat:scale=0.5"], "x": [1.5]})
    out = table_terminal(Table("", frame), width=40)
    assert max(map(len, out.splitlines())) <= 40 and "…" not in out
    cells = [line.split("│")[1:3] for line in out.splitlines() if line.startswith("│")]
    assert "".join(a.strip() for a, _ in cells) == "a-very-long-data-set-name-indeed"
    assert "".join(b.strip() for _, b in cells) == "grief-xfeat:scale=0.5"


def test_markup_in_data_is_shown_not_interpreted():
    frame = pd.DataFrame({"method": ["<b>x|y</b> [red]z[/]"], "mean": [1.5], "ci": [None]})
    out = table_terminal(Table("", frame, {"mean": fmt_px, "ci": fmt_span()}), width=80)
    assert "<b>x|y</b> [red]z[/]" in out
