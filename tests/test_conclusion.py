"""What a run shows, in words: ties stated as ties, differences only where the paired tests find them."""

from __future__ import annotations

import numpy as np
import pandas as pd

from test_stats import two_methods
from tralign.evaluation import stats
from tralign.evaluation.metrics import rank_methods, summarize
from tralign.reporting.conclusion import conclusion


def _paragraph(frame):
    ranked = rank_methods(summarize(frame, threshold=35, ci=True, n_resamples=199))
    rows = stats.compare_methods(frame, ["A", "B"], ["A", "B"], alternative="method-larger", n_resamples=199)
    (text,) = conclusion(ranked, rows, 35)
    return text


def test_two_methods_with_the_same_failure_rate_tie():
    rng = np.random.default_rng(4)
    a = [float(e) for e in rng.uniform(1, 30, 12)] + [100.0] * 6  # 6 of 18 fail: 33.3 %
    b = [e + float(rng.normal(0, 1)) if e < 35 else 120.0 for e in a]
    text = _paragraph(two_methods(a, b))
    assert text.startswith("d: 18 pairs, 2 methods.")
    tie = "tie for the fewest failures (no estimate or |error| > 35 px): 33.3 % each"
    assert f"A and B {tie}" in text or f"B and A {tie}" in text
    assert "cannot be told apart" in text and "rank" not in text


def test_a_clear_winner_is_named_with_its_interval_and_the_difference_beyond_noise():
    rng = np.random.default_rng(5)
    a = [float(e) for e in rng.uniform(1, 10, 40)]
    b = [e + 60.0 if i % 2 else e + 20.0 for i, e in enumerate(a)]  # half fail, all worse
    text = _paragraph(two_methods(a, b))
    assert "A has the fewest failures (no estimate or |error| > 35 px): 0.0 % (95 % CI" in text
    assert "Paired tests against A, beyond noise: B has more failures and larger errors." in text


def test_one_method_and_no_tests():
    frame = two_methods([1.0, 2.0, 50.0, None], [1.0] * 4)
    ranked = rank_methods(summarize(frame[frame["method"] == "A"], threshold=35))
    (text,) = conclusion(ranked, [], 35)
    assert text == "d: 4 pairs, 1 method. A fails on 50.0 %; median |error| 2.0 px."


def test_a_track_has_its_own_paragraph_and_rank():
    frame = two_methods([1.0, 2.0, 50.0, 60.0], [1.0] * 4)
    frame["method"] = frame["method"].map({"A": "A", "B": "A [multi-experience]"})
    ranked = rank_methods(summarize(frame, threshold=35))
    assert ranked.set_index("method")["rank"].to_dict() == {"A": 1, "A [multi-experience]": 1}  # never ranked together
    single, track = conclusion(ranked, [], 35)
    assert single.startswith("d: 4 pairs, 1 method. A fails on 50.0 %")
    assert track.startswith("d, multi-experience track: 4 pairs, 1 method. A [multi-experience] fails on 0.0 %")


def test_methods_with_fewer_pairs_are_named():
    # B stopped after 3 of 6 pairs (an interrupted run): its 0 % is not a failure rate over A's pairs
    frame = two_methods([1.0, 2.0, 50.0, 60.0, 3.0, 4.0], [1.0] * 6)
    frame = frame[(frame["method"] == "A") | frame["pair_id"].isin(frame["pair_id"].unique()[:3])]
    ranked = rank_methods(summarize(frame, threshold=35))
    (text,) = conclusion(ranked, [], 35)
    assert "d: 6 pairs, 2 methods. B has the fewest failures" in text
    assert "Not every method has all 6 pairs (B 3): each failure rate is over the method's own pairs" in text
    (full,) = conclusion(rank_methods(summarize(two_methods([1.0, 50.0], [2.0, 3.0]), threshold=35)), [], 35)
    assert "Not every method" not in full


def test_a_method_with_no_pair_to_score_is_named_not_dropped():
    # C could read none of its images: the paragraph said "2 methods" of a run of three
    frame = two_methods([1.0, 2.0, 50.0], [1.0, 3.0, 4.0])
    broken = frame[frame["method"] == "A"].assign(method="C", status="error", estimate=None, abs_error=None)
    ranked = rank_methods(summarize(pd.concat([frame, broken], ignore_index=True), threshold=35))
    (text,) = conclusion(ranked, [], 35)
    assert "d: 3 pairs, 2 methods." in text
    assert "C (3 input errors) has no pair to score (input errors or no ground truth): not counted above." in text
    (full,) = conclusion(rank_methods(summarize(frame, threshold=35)), [], 35)
    assert "no pair to score" not in full


def test_a_condition_called_all_is_not_read_as_the_overall_test():
    # the overall test says B is worse; in the condition literally named "all" (half the pairs) B is not
    a = [5.0] * 40
    b = [5.0] * 20 + [90.0] * 20
    frame = two_methods(a, b, condition=["all"] * 20 + ["x"] * 20)
    ranked = rank_methods(summarize(frame, threshold=35, ci=True, n_resamples=199))
    rows = stats.compare_methods(frame, ["A", "B"], ["A", "B"], by="condition", alternative="method-larger", n_resamples=199)
    by_condition_all = [r for r in rows if r.group == "all" and r.family.endswith("by condition")]
    assert by_condition_all, "the test needs a per-condition row named 'all'"
    (text,) = conclusion(ranked, rows, 35)
    # it also said "B cannot be told apart from A beyond noise", from the condition's row
    assert "Paired tests against A, beyond noise: B has more failures." in text and "cannot be told apart" not in text
