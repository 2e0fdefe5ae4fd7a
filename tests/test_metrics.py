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
    frame = _frame(
        [
            {"pair_id": "a", "gt": 0.0, "estimate": 3.0, "abs_error": 3.0, "status": "ok"},
            {"pair_id": "b", "gt": 0.0, "estimate": -4.0, "abs_error": 4.0, "status": "ok"},
            {"pair_id": "c", "gt": 10.0, "estimate": 60.0, "abs_error": 50.0, "status": "ok", "condition": "night"},
            {"pair_id": "d", "gt": 5.0, "estimate": None, "abs_error": None, "status": "no-estimate", "condition": "night"},
            {"pair_id": "e", "gt": 5.0, "estimate": None, "abs_error": None, "status": "error", "runtime_ms": None},
            {"pair_id": "f", "gt": None, "estimate": 7.0, "abs_error": None, "status": "ok"},
        ]
    )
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
    frame = _frame(
        [
            {"pair_id": "a", "gt": 0.0, "estimate": 20.0, "abs_error": 20.0, "status": "ok"},
            {
                "pair_id": "b",
                "gt": 0.0,
                "estimate": 40.0,
                "abs_error": 40.0,
                "status": "ok",
                "condition": "night",
                "tags": "uncertain;blur",
            },
        ]
    )
    table = summarize(frame, by="condition", threshold=10)
    assert table["group"].tolist() == ["all", "day", "night"]
    assert table.set_index("group").loc["all", "fail_rate"] == 1.0
    tags = summarize(frame, by="tag").set_index("group")
    assert tags.loc["uncertain", "n"] == 1 and tags.loc["blur", "mean"] == 40.0


def test_a_method_with_no_estimates_fails_everywhere():
    frame = _frame([{"pair_id": "a", "gt": 0.0, "estimate": None, "abs_error": None, "status": "no-estimate"}])
    row = summarize(frame).iloc[0]
    assert row["fail_rate"] == 1.0 and row["coverage"] == 0.0 and pd.isna(row["mean"])


def _toy_run():
    """'quiet' answers 3 of 10 pairs, very accurately; 'steady' answers all with moderate error."""
    rows = []
    for i in range(10):
        e_quiet = 1.0 if i < 3 else None
        rows.append(
            {
                "method": "quiet",
                "pair_id": f"p{i}",
                "position": i,
                "gt": 0.0,
                "estimate": e_quiet,
                "abs_error": e_quiet,
                "status": "ok" if e_quiet is not None else "no-estimate",
            }
        )
        rows.append(
            {
                "method": "steady",
                "pair_id": f"p{i}",
                "position": i,
                "gt": 0.0,
                "estimate": 8.0 + i,
                "abs_error": 8.0 + i,
                "status": "ok",
            }
        )
    return _frame(rows)


def test_a_low_mean_low_coverage_method_is_not_ranked_first():
    from tralign.evaluation.metrics import RANKING_RULE, rank_methods

    summary = summarize(_toy_run())
    assert summary.set_index("method").loc["quiet", "mean"] < summary.set_index("method").loc["steady", "mean"]
    ranked = rank_methods(summary).set_index("method")
    assert ranked.loc["steady", "rank"] == 1 and ranked.loc["quiet", "rank"] == 2
    assert "failure rate" in RANKING_RULE


def test_rank_breaks_failure_ties_by_median_then_coverage():
    from tralign.evaluation.metrics import rank_methods

    summary = pd.DataFrame(
        {
            "dataset": "d",
            "method": ["a", "b", "c"],
            "group": "all",
            "fail_rate": [0.1, 0.1, 0.1],
            "median": [5.0, 4.0, 4.0],
            "coverage": [1.0, 0.9, 1.0],
        }
    )
    assert rank_methods(summary).set_index("method")["rank"].to_dict() == {"a": 3, "b": 2, "c": 1}


def test_summary_intervals_contain_the_point_estimates():
    summary = summarize(_toy_run(), ci=True, n_resamples=199)
    steady = summary.set_index("method").loc["steady"]
    assert steady["median_lo"] <= steady["median"] <= steady["median_hi"]
    assert steady["mean_lo"] < steady["mean"] < steady["mean_hi"]
    assert steady["ci_clusters"] == "10 places"
    quiet = summary.set_index("method").loc["quiet"]
    assert quiet["fail_rate_lo"] < 0.7 < quiet["fail_rate_hi"]
    one_place = summarize(_toy_run().assign(position=1), ci=True, n_resamples=199).set_index("method")
    assert pd.isna(one_place.loc["quiet", "fail_rate_lo"])  # one place: nothing to resample
    independent = summarize(_toy_run().assign(position=1), ci=True, cluster="none", n_resamples=199).set_index("method")
    assert (independent.loc["quiet", "fail_rate_lo"], independent.loc["quiet", "fail_rate_hi"]) == pytest.approx(
        (quiet["fail_rate_lo"], quiet["fail_rate_hi"])
    )


def test_a_condition_called_all_is_not_merged_into_the_overall_row():
    frame = _toy_run()
    frame["condition"] = ["all" if p % 2 == 0 else "day" for p in frame["position"]]
    table = summarize(frame, by="condition", ci=True, n_resamples=99)
    steady = table[table["method"] == "steady"]
    assert steady["group"].tolist() == ["all", "all", "day"] and steady["n"].tolist() == [10, 5, 5]
    assert steady["fail_rate_lo"].notna().all()


def test_a_track_is_ranked_among_its_own_rows():
    from tralign.evaluation.metrics import rank_methods
    from tralign.evaluation.protocol import track_of

    assert [track_of(m) for m in ("fuse", "fuse [sequence]", "multi:inner=fuse [multi-experience]")] == [
        "single",
        "sequence",
        "multi-experience",
    ]
    summary = pd.DataFrame(
        {
            "dataset": "d",
            "method": ["a", "b", "a [sequence]", "b [sequence]"],
            "group": "all",
            "fail_rate": [0.2, 0.1, 0.05, 0.3],
            "median": 4.0,
            "coverage": 1.0,
        }
    )
    ranks = rank_methods(summary).set_index("method")["rank"].to_dict()
    assert ranks == {"a": 2, "b": 1, "a [sequence]": 1, "b [sequence]": 2}


def test_group_names_are_the_groups_iter_groups_yields():
    from tralign.errors import ConfigError
    from tralign.evaluation.metrics import group_names, iter_groups

    frame = _frame(
        [
            {"pair_id": f"p{i}", "position": p, "tags": t, "condition": c, "abs_error": 1.0, "status": "ok", "gt": 0.0}
            for i, (p, t, c) in enumerate([(10, "a;b", "night"), (9, "", "day"), (2, "b", "dusk"), (9, "c", "day")])
        ]
    )
    for by in ("position", "tag", "condition", None):
        assert group_names(frame, by) == [g for g, _ in iter_groups(frame, by)][1:]
    assert group_names(frame, "position") == ["2", "9", "10"]  # numbers in numeric order
    assert group_names(frame, "tag") == ["a", "b", "c"]
    with pytest.raises(ConfigError):
        group_names(frame, "colour")
