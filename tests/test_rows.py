"""ResultRow: the run folder's columns, and what a compared and an uncompared pair write."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from tralign.evaluation.rows import COLUMNS, TEXT_COLUMNS, ResultRow
from tralign.evaluation.store import RunStore
from tralign.types import Estimate, ImageRef, Pair

PAIR = Pair("p1", ImageRef(Path("a.png")), ImageRef(Path("b.png")), gt_shift=10.0, condition="night", sequence="s", position=3)


def test_the_columns_are_those_run_folders_have_always_had_in_their_order():
    assert COLUMNS == [
        "dataset", "method", "pair_id", "condition", "sequence", "position", "tags", "gt", "estimate", "abs_error",
        "status", "reason", "matches", "inliers", "score", "confidence", "runtime_ms", "prepare_map_ms",
        "prepare_live_ms", "compare_ms", "backend", "map_path", "live_path", "finished_at",
    ]  # fmt: skip
    assert TEXT_COLUMNS == [
        "dataset", "method", "pair_id", "condition", "sequence", "tags", "status", "reason", "backend", "map_path", "live_path",
    ]  # fmt: skip


def test_a_measured_row_has_its_error_and_cost_in_the_sign_convention():
    # the scene moved 7 px right in the live image: estimate +7, ground truth +10
    row = ResultRow.of("ds", "ncc", PAIR).measured(Estimate(7.0, score=0.5, confidence=0.8, n_matches=4), 1.0, 2.0, 3.0)
    record = row.record()
    assert list(record) == COLUMNS
    assert record["estimate"] == 7.0 and record["abs_error"] == 3.0 and record["status"] == "ok"
    assert record["runtime_ms"] == 6.0 and record["matches"] == 4 and record["confidence"] == 0.8
    assert record["map_path"] == "a.png" and record["position"] == 3 and record["tags"] == ""
    none = ResultRow.of("ds", "ncc", PAIR).measured(Estimate.none("no peak"), 1.0, 1.0, 1.0).record()
    assert none["status"] == "no-estimate" and none["estimate"] is None and none["abs_error"] is None


def test_a_pair_never_compared_writes_no_measurements(tmp_path):
    failed = ResultRow.of("ds", "ncc", PAIR).failed("error", "cannot read a.png")
    assert not failed.compared and "estimate" not in failed.record() and "runtime_ms" not in failed.record()
    store = RunStore(tmp_path)
    store.append([failed.record()])
    frame = store.read()
    assert list(frame.columns) == COLUMNS
    # missing numbers are NaN doubles, as in every run folder before (not Python None objects)
    assert frame["estimate"].dtype == "float64" and pd.isna(frame["estimate"].iloc[0])
    assert frame["reason"].iloc[0] == "cannot read a.png"
