"""The robustness ratio and the summary JSON, exact on a toy run with known results."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from robustness_helpers import RATIOS, toy_results
from tralign.evaluation.robustness_summary import common_pairs, ratio_table, robustness_ratio, robustness_summary, summary_record


def test_ratio_is_the_mean_grid_rate_over_the_clean_rate():
    assert robustness_ratio((2, 10), [(4, 10), (6, 10)]) == (pytest.approx(2.5), False)
    # cells weigh the same whatever their size
    assert robustness_ratio((1, 10), [(1, 2), (0, 8)])[0] == pytest.approx(0.25 / 0.1)


def test_no_clean_failure_adds_one_pseudo_failure_everywhere():
    ratio, smoothed = robustness_ratio((0, 10), [(1, 10), (3, 10)])
    assert smoothed and ratio == pytest.approx(((2 / 10 + 4 / 10) / 2) / (1 / 10))  # 3.0
    assert robustness_ratio((0, 10), [(0, 10), (0, 10)]) == (pytest.approx(1.0), True)  # never fails: 1, not 0/0
    assert robustness_ratio((0, 0), [(1, 10)]) == (None, False)
    assert robustness_ratio((1, 10), []) == (None, False)


def test_ratio_table_on_a_toy_run():
    summary = robustness_summary(toy_results(), n_resamples=199)
    ratios = summary.ratios.set_index("method")
    assert ratios.loc["A", "ratio"] == pytest.approx(RATIOS["A"]) and not ratios.loc["A", "smoothed"]
    assert ratios.loc["B", "ratio"] == pytest.approx(RATIOS["B"]) and ratios.loc["B", "smoothed"]
    assert ratios.loc["A", "clean_fail_rate"] == pytest.approx(0.1)
    assert ratios.loc["A", "grid_fail_rate"] == pytest.approx(11 / 40)
    assert (ratios.loc["A", "worst_condition"], ratios.loc["A", "worst_severity"]) == ("night", 0.9)
    assert ratios.loc["A", "ratio_night"] == pytest.approx((0.2 + 0.5) / 2 / 0.1)
    assert ratios.loc["B", "ratio_fog"] == pytest.approx(((0 + 1) / 10 + (2 + 1) / 10) / 2 / 0.1)
    for method in "AB":
        assert ratios.loc[method, "ratio_lo"] <= ratios.loc[method, "ratio"] <= ratios.loc[method, "ratio_hi"]
    assert (ratios["cells"] == 4).all() and (ratios["cells_missing"] == 0).all()


def test_a_method_with_cells_still_to_run_says_so():
    results = toy_results()
    partial = results[~((results["method"] == "B") & results["condition"].str.startswith("fog"))]
    summary = robustness_summary(partial, ci=False)
    row = summary.ratios.set_index("method").loc["B"]
    assert row["cells"] == 2 and row["cells_missing"] == 2
    assert ratio_table(summary.cells).set_index("method").loc["A", "cells_missing"] == 0


def test_summary_record_is_json_with_cells_and_ratios():
    record = summary_record(
        robustness_summary(toy_results(), n_resamples=99),
        {
            "datasets": {"toy": {"pairs": 50, "root": "/x"}},
            "invocations": [{"command": "c", "experiment": {"severities": [0.3, 0.9]}}],
        },
    )
    text = json.dumps(record)
    back = json.loads(text)
    assert back["kind"] == "tralign-robustness" and back["severities"] == [0.3, 0.9] and back["commands"] == ["c"]
    assert len(back["cells"]) == 10 and len(back["ratios"]) == 2 and back["threshold"] == 35.0


def test_common_pairs_keeps_the_pairs_every_method_has():
    results = toy_results()
    cut = results[~((results["method"] == "B") & results["pair_id"].str.startswith("p3"))]
    kept = common_pairs(cut)
    assert len(kept) == 2 * 5 * 9 and not kept["pair_id"].str.startswith("p3").any()
    assert len(common_pairs(results)) == len(results)
    other = toy_results("other")  # a pair id is a pair of its data set only
    both = pd.concat([cut, other[other["method"] == "A"]])
    assert set(common_pairs(both)["dataset"]) == {"toy"}


def test_the_ratio_interval_keeps_a_clean_pair_with_its_renditions_for_every_cluster():
    # --cluster condition made every cell (labelled by its condition) a cluster of its own:
    # one clean condition gave A [0, 4.0] (resamples without the clean cell counted as ratio 0)
    # instead of no interval, five gave [0.69, 5.61] instead of the places' [1.17, 4.0]; a
    # rendition now belongs to its clean pair's cluster
    results = toy_results()
    one_condition = robustness_summary(results, n_resamples=199, cluster="condition").ratios
    assert one_condition["ratio_lo"].isna().all() and one_condition["ratio_hi"].isna().all()
    clean = ~results["condition"].str.contains("synthetic")
    results.loc[clean, "condition"] = "c" + results.loc[clean, "position"].astype(str)  # one condition per place
    by_place = robustness_summary(results, n_resamples=199, cluster="position").ratios.set_index("method")
    by_condition = robustness_summary(results, n_resamples=199, cluster="condition").ratios.set_index("method")
    for method in "AB":
        assert by_condition.loc[method, "ratio_lo"] <= by_condition.loc[method, "ratio"] <= by_condition.loc[method, "ratio_hi"]
        assert (by_condition.loc[method, "ratio_lo"], by_condition.loc[method, "ratio_hi"]) == pytest.approx(
            (by_place.loc[method, "ratio_lo"], by_place.loc[method, "ratio_hi"])
        )
