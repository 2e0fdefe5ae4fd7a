"""Statistics against scipy or hand-computed values on fixed vectors."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from tralign.errors import ConfigError
from tralign.evaluation import stats
from tralign.evaluation.metrics import summarize
from tralign.evaluation.store import COLUMNS


def results_frame(rows: list[dict]) -> pd.DataFrame:
    """Rows with defaults for the columns a test does not care about."""
    full = []
    for r in rows:
        row = {c: None for c in COLUMNS}
        row.update(dataset="d", condition="all", sequence="s", tags="", gt=0.0, status="ok", runtime_ms=1.0)
        row.update(r)
        if row["status"] != "ok":
            row["estimate"] = row["abs_error"] = None
        full.append(row)
    return pd.DataFrame(full, columns=COLUMNS)


def two_methods(e_a: list[float | None], e_b: list[float | None], **extra) -> pd.DataFrame:
    rows = []
    for method, errs in (("A", e_a), ("B", e_b)):
        for i, e in enumerate(errs):
            rows.append(
                {
                    "method": method,
                    "pair_id": f"p{i}",
                    "position": i,
                    "abs_error": e,
                    "estimate": e,
                    "status": "ok" if e is not None else "no-estimate",
                    **{k: v[i] for k, v in extra.items()},
                }
            )
    return results_frame(rows)


# --- moments -----------------------------------------------------------------------------


def test_moments_match_hand_computed_population_formulas():
    # x = [1, 2, 3, 4, 10]: mean 4, m2 = 10, m3 = 36, m4 = 278.8
    skew, kurt = stats.moments([1, 2, 3, 4, 10])
    assert skew == pytest.approx(36 / 10**1.5)
    assert kurt == pytest.approx(278.8 / 100 - 3)


def test_moments_match_scipy_biased_estimators_and_handle_degenerate_input():
    x = np.random.default_rng(1).exponential(10, 200)
    skew, kurt = stats.moments(x)
    assert skew == pytest.approx(sps.skew(x, bias=True))
    assert kurt == pytest.approx(sps.kurtosis(x, fisher=True, bias=True))
    assert skew != pytest.approx(sps.skew(x, bias=False))  # the thesis uses population moments
    assert stats.moments([1.0, 2.0]) == (None, None)
    assert stats.moments([3.0, 3.0, 3.0]) == (None, None)


def test_data_equal_up_to_rounding_has_no_moments_and_no_precision_warning():
    import warnings

    e = np.random.default_rng(2).uniform(10, 20, 30)
    d = (e + 5.0) - e  # 5 up to rounding: what a paired test sees for a method offset by a constant
    assert np.ptp(d) > 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # scipy's "catastrophic cancellation" warning would fail here
        assert stats.moments(d) == (None, None)
        assert stats.normality(d).skew is None
        assert stats.moments(d + np.linspace(0, 1e-6, 30)) != (None, None)  # a real spread, however small, counts


def test_normality_verdicts():
    symmetric = sps.norm.ppf(np.linspace(0.02, 0.98, 49))
    n = stats.normality(symmetric)
    assert n.plausible and "normality plausible" in n.verdict
    skewed = stats.normality(np.random.default_rng(0).exponential(1, 500))
    assert not skewed.plausible and "highly skewed (right" in skewed.verdict
    assert "cannot judge" in stats.normality([1.0]).verdict


# --- paired tests ------------------------------------------------------------------------

BASE = np.array([10.0, 12, 15, 20, 30, 8, 9, 40])
BETTER = BASE - np.array([1.0, 2, 3, 4, 5, 6, 7, 8])  # every difference negative, all ranks distinct


def test_wilcoxon_direction_both_ways_hand_computed():
    # All 8 differences negative: W+ = 0 and the exact one-sided p is 1 / 2^8.
    smaller = stats.paired_test(BASE, BETTER, "method-smaller")
    assert smaller["w"] == 0 and smaller["p"] == pytest.approx(1 / 256)
    assert smaller["effect"] == pytest.approx(-1.0)
    larger = stats.paired_test(BASE, BETTER, "method-larger")
    assert larger["w"] == 0 and larger["p"] == pytest.approx(1.0)  # W+ = 0 is the least extreme for "greater"
    # swapping the roles flips the direction
    swapped = stats.paired_test(BETTER, BASE, "method-larger")
    assert swapped["w"] == 36 and swapped["p"] == pytest.approx(1 / 256)
    two = stats.paired_test(BASE, BETTER, "two-sided")
    assert two["p"] == pytest.approx(2 / 256)


def test_wilcoxon_matches_scipy_on_mixed_signs_with_zeros():
    a = np.array([5.0, 7, 3, 9, 12, 4, 6, 8, 30, 2, 11, 5])
    b = np.array([4.0, 8, 3, 5, 10, 5, 2, 8, 10, 3, 7, 1])
    res = stats.paired_test(a, b, "less")
    ref = sps.wilcoxon(b, a, zero_method="wilcox", alternative="less")
    assert res["w"] == pytest.approx(ref.statistic) and res["p"] == pytest.approx(ref.pvalue)
    assert res["n"] == 12 and res["n_zero"] == 2
    d = (b - a)[b != a]
    ranks = sps.rankdata(np.abs(d))
    assert res["effect"] == pytest.approx((ranks[d > 0].sum() - ranks[d < 0].sum()) / ranks.sum())


def test_rank_biserial_hand_value():
    # |d| ranks 1, 2, 3; R+ = 2, R- = 4
    assert stats.rank_biserial(np.array([-1.0, 2.0, -3.0])) == pytest.approx(-1 / 3)
    assert stats.rank_biserial(np.zeros(3)) is None


def test_t_test_only_where_differences_look_normal():
    rng = np.random.default_rng(3)
    a = rng.uniform(20, 40, 41)
    d = sps.norm.ppf(np.linspace(0.02, 0.98, 41)) * 3 - 1.0
    b = a + rng.permutation(d)
    res = stats.paired_test(a, b, "method-smaller")
    ref = sps.ttest_rel(b, a, alternative="less")
    assert res["diff_normal"] and res["t"] == pytest.approx(ref.statistic) and res["p_t"] == pytest.approx(ref.pvalue)
    assert res["cohen_dz"] == pytest.approx(np.mean(b - a) / np.std(b - a, ddof=1))
    skewed = stats.paired_test(BASE, BASE - np.array([0.1, 0.2, 0.1, 0.3, 40, 0.2, 0.1, 0.2]))
    assert not skewed["diff_normal"] and skewed["t"] is None and skewed["p"] is not None


def test_paired_test_rejects_unknown_alternative_and_no_differences():
    with pytest.raises(ConfigError):
        stats.paired_test(BASE, BETTER, "smaller")
    res = stats.paired_test(BASE, BASE)
    assert res["p"] is None and "not defined" in res["note"]


def test_holm_hand_computed():
    # sorted 0.005, 0.01, 0.03, 0.04 -> 4*0.005, 3*0.01, 2*0.03, max(0.06, 1*0.04)
    adj = stats.holm([0.01, 0.04, 0.03, 0.005, None])
    assert adj[:4] == pytest.approx([0.03, 0.06, 0.06, 0.02]) and adj[4] is None
    assert stats.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])


def test_compare_pair_uses_pairs_both_estimated_and_counts_the_rest():
    e_a = [10, 12, 15, 20, 30, 8, 9, 40, None, 5, None]
    e_b = [9, 10, 12, 16, 25, 2, 2, 32, 3, None, None]
    cond = ["day"] * 5 + ["night"] * 6
    rows = stats.compare_pair(two_methods(e_a, e_b, condition=cond), "A", "B", by="condition")
    overall, day, night = rows
    assert (overall.group, day.group, night.group) == ("all", "day", "night")
    assert (overall.n, overall.only_baseline, overall.only_method, overall.neither) == (8, 1, 1, 1)
    assert overall.w == 0 and overall.p == pytest.approx(1 / 256)
    assert (day.n, night.n, night.only_baseline, night.only_method) == (5, 3, 1, 1)
    assert day.p == pytest.approx(1 / 32)


def test_compare_pair_ignores_input_errors_and_missing_gt():
    frame = two_methods([10, 12, 15, 20], [9, 10, 12, 16])
    frame.loc[(frame["method"] == "B") & (frame["pair_id"] == "p0"), "status"] = "error"
    frame.loc[frame["pair_id"] == "p1", "gt"] = None
    (row,) = stats.compare_pair(frame, "A", "B")
    assert row.n == 2 and row.only_baseline == 0  # p0 is not an attempt of B: left out, not "only baseline"


def test_select_best_and_best_vs_best():
    frame = pd.concat(
        [
            two_methods([10, 12, 15, 20, 30, 8, 9, 40], [9, 10, 12, 16, 25, 2, 2, 32]),
            two_methods([50] * 8, [1, 2, 3, 4, 5, 6, 7, 200]).replace({"method": {"A": "C", "B": "D"}}),
        ],
        ignore_index=True,
    )
    assert stats.select_best(frame, ["A", "C"]) == {"d": "A"}
    assert stats.select_best(frame, ["B", "D"]) == {"d": "B"}  # mean 13.5 < 28.5
    assert stats.select_best(frame, ["B", "D"], statistic="median") == {"d": "D"}  # 4.5 < 11
    rows = stats.compare_methods(frame, ["A", "C"], ["B", "D"], best_method_only=True)
    assert [(r.baseline, r.method) for r in rows] == [("A", "B")]
    rows = stats.compare_methods(frame, ["A"], ["B", "D"])
    assert [r.method for r in rows] == ["B", "D"]
    assert [r.p_holm for r in rows] == pytest.approx(stats.holm([r.p for r in rows]))
    with pytest.raises(ConfigError, match="not in this run"):
        stats.compare_methods(frame, ["A"], ["nope"])
    with pytest.raises(ConfigError):
        stats.select_best(frame, ["A"], statistic="dataset")


# --- curves and runs ---------------------------------------------------------------------


def test_threshold_curve_counts_no_estimate_as_failure():
    frame = results_frame(
        [
            {"method": "m", "pair_id": f"p{i}", "abs_error": e, "estimate": e, "status": "ok" if e is not None else "no-estimate"}
            for i, e in enumerate([0.0, 5.0, 10.0, 50.0, None])
        ]
    )
    curve = stats.threshold_curve(frame, [0, 4.9, 5, 10, 49, 200])
    assert curve["success"].tolist() == pytest.approx([0.2, 0.2, 0.4, 0.6, 0.6, 0.8])
    assert (curve["n"] == 5).all()
    # at 35 px the curve agrees with summarize's failure rate
    assert 1 - stats.threshold_curve(frame, [35])["success"].iloc[0] == pytest.approx(summarize(frame)["fail_rate"].iloc[0])


def test_longest_run_and_sequence_kpis():
    assert stats.longest_run([False, True, True, False, True, True, True, False]) == 3
    assert stats.longest_run([]) == 0
    # traversal s1 in shuffled row order: positions 0..5 fail at 1, 2, 3 (one by no estimate)
    errs = {0: 1.0, 1: 100.0, 2: None, 3: 36.0, 4: 2.0, 5: 50.0}
    rows = [
        {
            "method": "m",
            "sequence": "s1",
            "pair_id": f"s1/{p}",
            "position": p,
            "abs_error": e,
            "estimate": e,
            "status": "ok" if e is not None else "no-estimate",
        }
        for p, e in errs.items()
    ]
    rows += [
        {"method": "m", "sequence": "s2", "pair_id": f"s2/{p}", "position": p, "abs_error": e, "estimate": e}
        for p, e in {0: 1.0, 1: 80.0, 2: 3.0}.items()
    ]
    frame = results_frame(rows).sample(frac=1.0, random_state=0)
    runs = stats.run_lengths(frame).set_index("sequence")
    assert runs.loc["s1", "longest_run"] == 3 and runs.loc["s1", "failures"] == 4
    assert runs.loc["s2", "longest_run"] == 1
    kpi = stats.sequence_kpis(frame, ks=(1, 2, 3, 4)).iloc[0]
    assert kpi["traversals"] == 2 and kpi["max_run"] == 3
    assert (kpi["share_run_ge_1"], kpi["share_run_ge_2"], kpi["share_run_ge_3"], kpi["share_run_ge_4"]) == (1.0, 0.5, 0.5, 0.0)


def test_iter_groups_sorts_positions_numerically_and_splits_tags():
    frame = results_frame(
        [
            {"method": "m", "pair_id": f"p{i}", "position": p, "tags": t, "abs_error": 1.0}
            for i, (p, t) in enumerate([(10, "a;b"), (9, ""), (2, "b")])
        ]
    )
    assert [g for g, _ in stats.iter_groups(frame, "position")] == ["all", "2", "9", "10"]
    assert [(g, len(f)) for g, f in stats.iter_groups(frame, "tag")] == [("all", 3), ("a", 1), ("b", 2)]
    with pytest.raises(ConfigError):
        list(stats.iter_groups(frame, "colour"))


def test_thesis_table_agrees_with_summarize_and_moments():
    e = [1.0, 2.0, 3.0, 4.0, 10.0, 50.0, 7.0, None]
    frame = two_methods(e, e, condition=["day"] * 5 + ["night"] * 3)
    table = stats.thesis_table(frame[frame["method"] == "A"]).set_index("statistic")
    assert list(table.columns) == ["dataset", "method", "day", "night", "All"]
    assert table.loc["N", "All"] == 8 and table.loc["N", "night"] == 3
    assert table.loc["Mean", "day"] == pytest.approx(4.0)
    assert table.loc["Median", "day"] == pytest.approx(3.0) and table.loc["Median", "All"] == pytest.approx(4.0)
    assert table.loc["Skew", "day"] == pytest.approx(36 / 10**1.5)
    assert table.loc["RMSE", "night"] == pytest.approx(math.sqrt((50**2 + 7**2) / 2))
    assert table.loc["Fail %", "night"] == pytest.approx(100 * 2 / 3)  # 50 px and the no-estimate
    assert stats.distribution_table(frame, "condition")["n_estimated"].tolist() == [7, 5, 2, 7, 5, 2]


# --- families, reachability, intervals ---------------------------------------------------


def _sessions_run(n_sessions: int = 6, per_session: int = 5) -> pd.DataFrame:
    """B is 3 px better than A on every pair; each session (condition) holds only 5 pairs."""
    rng = np.random.default_rng(7)
    n = n_sessions * per_session
    e_a = list(rng.uniform(10, 30, n))
    e_b = [e - 3.0 - 0.01 * i for i, e in enumerate(e_a)]
    cond = [f"session_{i // per_session}" for i in range(n)]
    return two_methods(e_a, e_b, condition=cond)


def test_per_group_tests_form_their_own_family_and_small_n_cannot_reach_alpha():
    rows = stats.compare_methods(_sessions_run(), ["A"], ["B"], by="condition")
    overall = [r for r in rows if r.group == "all"]
    groups = [r for r in rows if r.group != "all"]
    assert len(overall) == 1 and len(groups) == 6
    assert overall[0].family == "d: all pairs" and {r.family for r in groups} == {"d: by condition"}
    # the overall test is its own family: its Holm p is its raw p, not six times more
    assert overall[0].p_holm == pytest.approx(overall[0].p) and overall[0].p < 1e-6
    for r in groups:
        assert r.min_p == pytest.approx(1 / 32) and r.p == pytest.approx(1 / 32)
        assert r.reachable and r.p_holm == pytest.approx(6 / 32)  # 0.031 <= 0.05: testable, Holm over 6
    strict = stats.compare_methods(_sessions_run(), ["A"], ["B"], by="condition", alpha=0.01)
    small = [r for r in strict if r.group != "all"]
    assert all(not r.reachable and r.p_holm is None and "cannot reach alpha=0.01 with n=5" in r.note for r in small)
    assert strict[0].reachable and strict[0].p_holm == pytest.approx(strict[0].p)
    assert stats.min_p_value(5, "two-sided") == pytest.approx(1 / 16) and stats.min_p_value(0) is None


def test_paired_intervals_and_the_verdict_claim_only_what_excludes_zero():
    (better,) = stats.compare_methods(_sessions_run(), ["A"], ["B"], n_resamples=299)
    assert better.median_diff_lo < better.median_diff < better.median_diff_hi < 0
    assert better.fail_diff == 0 and better.verdict == "B: smaller errors"
    assert better.ci_clusters == "30 places"
    rng = np.random.default_rng(0)
    noise = list(rng.uniform(10, 30, 40))
    (same,) = stats.compare_methods(two_methods(noise, list(rng.permutation(noise))), ["A"], ["B"], n_resamples=299)
    assert same.median_diff_lo < 0 < same.median_diff_hi and same.verdict == "no difference beyond noise"


def test_paired_failure_difference_counts_missing_estimates():
    e_a = [5.0] * 20
    e_b = [5.0] * 8 + [None] * 12  # B abstains on 12 of 20 pairs
    (row,) = stats.compare_methods(two_methods(e_a, e_b), ["A"], ["B"], n_resamples=299)
    assert row.fail_baseline == 0 and row.fail_method == pytest.approx(0.6) and row.fail_diff == pytest.approx(0.6)
    assert row.fail_diff_lo > 0 and "more failures" in row.verdict


def test_select_best_default_counts_missing_estimates():
    e_a = [20.0] * 10
    e_b = [1.0, 2.0] + [None] * 8  # lower mean, but 80 % failures
    frame = two_methods(e_a, e_b)
    assert stats.select_best(frame, ["A", "B"], statistic="mean") == {"d": "B"}
    assert stats.select_best(frame, ["A", "B"]) == {"d": "A"}
    rows = stats.compare_methods(frame, ["A", "B"], ["A", "B"])
    assert [(r.baseline, r.method) for r in rows] == [("A", "B")]


def test_an_interval_over_too_few_clusters_gives_no_verdict():
    # B better by 3 px on every pair; with 5 places a percentile interval excludes 0 whenever the 5
    # move one way, which happens by chance 0.5**5 = 3 % of the time on a side (> 2.5 %): no verdict
    e_a = [10.0 + i for i in range(25)]
    e_b = [e - 3.0 for e in e_a]
    frame = two_methods(e_a, e_b, position=[i % 5 for i in range(25)])
    (five,) = stats.compare_methods(frame, ["A"], ["B"], n_resamples=299)
    assert five.ci_clusters == "5 places" and five.median_diff_hi < 0
    assert five.verdict == "no verdict: 5 places are too few for a 95% interval"
    frame = two_methods(e_a, e_b, position=[i % 6 for i in range(25)])
    (six,) = stats.compare_methods(frame, ["A"], ["B"], n_resamples=299)
    assert six.ci_clusters == "6 places" and six.verdict == "B: smaller errors"
    assert stats.too_few_clusters(5) and not stats.too_few_clusters(6) and stats.too_few_clusters(6, 0.99)


def test_smaller_errors_need_enough_pairs_that_both_methods_estimated():
    # B answers 3 of 20 pairs, each 9 px better than A: the median difference's interval is over
    # those 3 (0.5**3 by chance on a side), but the verdict said "B: more failures, smaller errors"
    e_a = [10.0 + i % 5 for i in range(20)]
    e_b = [1.0, 2.0, 3.0] + [None] * 17
    for cluster in ("none", "auto"):
        (row,) = stats.compare_methods(two_methods(e_a, e_b), ["A"], ["B"], cluster=cluster, n_resamples=299)
        assert row.n == 3 and row.median_diff_hi < 0 and row.fail_diff_lo > 0
        assert row.verdict == "B: more failures"
    # with 6 pairs both estimated the errors speak again
    e_b = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0] + [None] * 14
    (row,) = stats.compare_methods(two_methods(e_a, e_b), ["A"], ["B"], n_resamples=299)
    assert row.n == 6 and row.verdict == "B: more failures, smaller errors"
