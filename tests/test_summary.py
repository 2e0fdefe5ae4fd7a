"""The summary as a table: named and formatted columns, intervals beside their statistic, raw JSON/CSV."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from tralign.reporting.formats import FORMATS
from tralign.reporting.summary import format_summary, summary_table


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
    table = summary_table(summary, threshold=35)
    cols = list(table.frame.columns)
    assert cols == ["dataset", "method", "group", "N", "mean px", "mean 95% CI", "fail % (>35 px)", "fail 95% CI", "extra_score"]
    texts = [t for t, _ in table.rows()[0]]
    assert texts[5] == "[4.0, 6.5]" and texts[7] == "[10.0, 30.0]" and texts[8] == "0.0123"
    raw = json.loads(format_summary(summary, "json"))
    assert raw[0]["mean_lo"] == 4.0 and "mean 95% CI" not in raw[0]  # machines get the raw columns


# JSON keeps fractions, text shows percentages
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
