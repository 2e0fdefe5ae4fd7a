"""Summary statistics against hand-computed values."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from tralign.evaluation.metrics import summarize


def _frame(rows):
    base = {"dataset": "d", "method": "m", "condition": "day", "sequence": "", "position": 1, "tags": "", "runtime_ms": 10.0}
    return pd.DataFrame([{**base, **r} for r in rows])


def test_summary_matches_hand_computation():
    frame = _frame([
        {"pair_id": "a", "gt": 0.0, "estimate": 3.0, "abs_error": 3.0, "status": "ok"},
        {"pair_id": "b", "gt": 0.0, "estimate": -4.0, "abs_error": 4.0, "status": "ok"},
        {"pair_id": "c", "gt": 10.0, "estimate": 60.0, "abs_error": 50.0, "status": "ok", "condition": "night"},
        {"pair_id": "d", "gt": 5.0, "estimate": None, "abs_error": None, "status": "no-estimate", "condition": "night"},
        {"pair_id": "e", "gt": 5.0, "estimate": None, "abs_error": None, "status": "error", "runtime_ms": None},
        {"pair_id": "f", "gt": None, "estimate": 7.0, "abs_error": None, "status": "ok"},
    ])
    row = summarize(frame).iloc[0]
    errors = [3.0, 4.0, 50.0]
    assert row["n"] == 4 and row["n_estimated"] == 3 and row["n_input_errors"] == 1
    assert row["mean"] == pytest.approx(19.0)
    assert row["median"] == pytest.approx(4.0)
    assert row["rmse"] == pytest.approx(math.sqrt(sum(e * e for e in errors) / 3))
    assert row["std"] == pytest.approx(math.sqrt(sum((e - 19) ** 2 for e in errors) / 3))
    assert row["fail_rate"] == pytest.approx(2 / 4)  # 50 px > 35 and the pair with no estimate
    assert row["coverage"] == pytest.approx(3 / 4)
    assert row["rmse"] ** 2 == pytest.approx(row["mean"] ** 2 + row["std"] ** 2)


def test_threshold_and_grouping():
    frame = _frame([
        {"pair_id": "a", "gt": 0.0, "estimate": 20.0, "abs_error": 20.0, "status": "ok"},
        {"pair_id": "b", "gt": 0.0, "estimate": 40.0, "abs_error": 40.0, "status": "ok", "condition": "night", "tags": "uncertain;blur"},
    ])
    table = summarize(frame, by="condition", threshold=10)
    assert table["group"].tolist() == ["all", "day", "night"]
    assert table.set_index("group").loc["all", "fail_rate"] == 1.0
    tags = summarize(frame, by="tag").set_index("group")
    assert tags.loc["uncertain", "n"] == 1 and tags.loc["blur", "mean"] == 40.0


def test_a_method_with_no_estimates_fails_everywhere():
    frame = _frame([{"pair_id": "a", "gt": 0.0, "estimate": None, "abs_error": None, "status": "no-estimate"}])
    row = summarize(frame).iloc[0]
    assert row["fail_rate"] == 1.0 and row["coverage"] == 0.0 and row["mean"] is None
