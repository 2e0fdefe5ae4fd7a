"""Bootstrap intervals: agreement with scipy, coverage on simulated data, cluster widening."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from robustness_helpers import toy_results
from tralign.errors import ConfigError
from tralign.evaluation import intervals as iv
from tralign.evaluation.metrics import summarize
from tralign.evaluation.robustness_summary import robustness_summary
from tralign.evaluation.stats import compare_methods, paired_frame


def test_independent_pairs_give_scipys_bca_interval():
    x = np.random.default_rng(4).exponential(20, 120)
    for name, fn in (("mean", np.mean), ("median", np.median)):
        ours = iv.bootstrap_interval(x, name, n_resamples=499, seed=3)
        # the values in their canonical order (sorted: the interval must not depend on the rows' order)
        ref = sps.bootstrap((np.sort(x),), fn, n_resamples=499, method="BCa", rng=np.random.default_rng(3)).confidence_interval
        assert ours.method == "BCa"
        assert (ours.low, ours.high) == pytest.approx((ref.low, ref.high))


def test_weighted_median_of_clusters_is_the_median_of_the_drawn_pairs():
    # two clusters {1, 2, 3} and {10}: every resample of 2 clusters is one of three multisets
    x, clusters = np.array([1.0, 2.0, 3.0, 10.0]), np.array(["a", "a", "a", "b"])
    res = iv.bootstrap_interval(x, "median", clusters, n_resamples=2000, confidence=0.99, method="percentile")
    possible = [np.median([1, 2, 3, 1, 2, 3]), np.median([1, 2, 3, 10]), np.median([10, 10])]
    assert res.low == pytest.approx(min(possible)) and res.high == pytest.approx(max(possible))


def test_failure_rate_interval_covers_the_true_rate_about_95_percent():
    rng = np.random.default_rng(11)
    true_rate, n, hits = 0.3, 80, 0
    for rep in range(200):
        flags = (rng.random(n) < true_rate).astype(float)
        ci = iv.bootstrap_interval(flags, "mean", n_resamples=199, seed=rep)
        hits += ci.low <= true_rate <= ci.high
    # binomial sd of the hit share at 95 % over 200 replications is 1.5 points
    assert 0.89 <= hits / 200 <= 0.99


def test_cluster_bootstrap_widens_the_interval_when_pairs_share_places():
    rng = np.random.default_rng(2)
    places = np.repeat(np.arange(12), 25)
    # some places are hard: failures are correlated within a place
    place_rate = rng.choice([0.05, 0.6], size=12)
    flags = (rng.random(len(places)) < place_rate[places]).astype(float)
    iid = iv.bootstrap_interval(flags, "mean", n_resamples=999)
    clustered = iv.bootstrap_interval(flags, "mean", places, n_resamples=999)
    assert (clustered.high - clustered.low) > 1.5 * (iid.high - iid.low)
    # and with one pair per place the two agree
    one_each = iv.bootstrap_interval(flags, "mean", np.arange(len(flags)), n_resamples=999)
    assert (one_each.low, one_each.high) == pytest.approx((iid.low, iid.high))


def test_degenerate_inputs_say_why():
    assert iv.bootstrap_interval(np.array([5.0]), "mean").low is None
    assert iv.bootstrap_interval(np.array([1.0, 2.0]), "mean", np.array([0, 0])).method.startswith("1 cluster")
    const = iv.bootstrap_interval(np.zeros(10), "mean")
    assert (const.low, const.high) == (0.0, 0.0)
    assert iv.Interval(-2.0, -1.0, "BCa").excludes(0) and not iv.Interval(-1.0, 1.0, "BCa").excludes(0)


def test_cluster_labels_auto_uses_places_and_keeps_data_sets_apart():
    frame = pd.DataFrame({"dataset": ["a", "a", "b"], "position": [1, 1, 1], "sequence": ["s", "t", "s"]})
    labels, name = iv.cluster_labels(frame)
    assert name == "places" and len(set(labels)) == 2
    assert iv.cluster_labels(frame.assign(position=None))[0] is None
    assert iv.cluster_labels(frame, "none")[0] is None
    assert iv.cluster_labels(frame, "sequence")[1] == "traversals"
    with pytest.raises(ConfigError):
        iv.cluster_labels(frame, "colour")


@pytest.mark.parametrize("n_values", [10, 64, 90])  # within one block of sorted values, whole blocks, a padded block
def test_weighted_statistics_equal_the_statistic_of_the_drawn_values(monkeypatch, n_values):
    # the vectorised statistic sees cluster indices; it must give exactly (==) the mean or median
    # of the values of the drawn clusters, for bootstrap resamples (n draws) and jackknife ones (n - 1)
    rng = np.random.default_rng(7)
    x = np.round(rng.exponential(10, n_values), 1)  # ties too
    clusters = rng.integers(0, n_values // 3, len(x))
    seen = {}

    def capture(data, statistic, *args):
        seen["statistic"] = statistic
        raise RuntimeError("captured")

    monkeypatch.setattr(iv, "_scipy_bootstrap", capture)
    # the numbering bootstrap_interval gives the clusters (independent of the rows' order)
    xs, labels = iv._canonical(x, np.unique(clusters.astype(str), return_inverse=True)[1])
    n = labels.max() + 1
    for name, ref in (("median", np.median), ("mean", np.mean)):
        with pytest.raises(RuntimeError, match="captured"):
            iv.bootstrap_interval(x, name, clusters)
        for draws in (rng.integers(0, n, (40, n)), np.array([np.delete(np.arange(n), k) for k in range(n)])):
            got = seen["statistic"](draws, axis=-1)
            for row, value in zip(draws, got, strict=False):
                drawn = np.concatenate([xs[labels == c] for c in row])
                if name == "median":
                    assert value == ref(drawn)
                else:
                    assert value == pytest.approx(ref(drawn), rel=1e-12)


@pytest.mark.parametrize("statistic", ["mean", "median"])
@pytest.mark.parametrize("clustered", [False, True])
def test_the_interval_does_not_depend_on_the_order_of_the_rows(statistic, clustered):
    # the same results written in another order gave [35.6, 55.4] and [35.6, 54.5] for one
    # robustness cell with the same seed: the bootstrap numbered clusters by first appearance
    rng = np.random.default_rng(5)
    x = np.round(rng.exponential(10, 60), 1)
    clusters = np.array([f"place{i}" for i in rng.integers(0, 15, 60)]) if clustered else None
    first = iv.bootstrap_interval(x, statistic, clusters, n_resamples=199)
    for rep in range(3):
        order = np.random.default_rng(rep).permutation(len(x))
        again = iv.bootstrap_interval(x[order], statistic, None if clusters is None else clusters[order], n_resamples=199)
        assert (again.low, again.high, again.method) == (first.low, first.high, first.method)


def test_summary_compare_and_robustness_intervals_do_not_depend_on_row_order():
    results = toy_results()
    results["abs_error"] = results["abs_error"] + np.where(results["method"] == "B", 0.5, 0.0) * np.arange(len(results)) % 7
    shuffled = results.sample(frac=1, random_state=1).reset_index(drop=True)
    for cluster in ("none", "auto"):
        keys = ["dataset", "method", "group"]
        a = summarize(results, by="condition", ci=True, cluster=cluster, n_resamples=199).sort_values(keys, kind="stable")
        b = summarize(shuffled, by="condition", ci=True, cluster=cluster, n_resamples=199).sort_values(keys, kind="stable")
        pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True))
        ca = paired_frame(compare_methods(results, ["A"], ["B"], by="condition", cluster=cluster, n_resamples=199))
        cb = paired_frame(compare_methods(shuffled, ["A"], ["B"], by="condition", cluster=cluster, n_resamples=199))
        pd.testing.assert_frame_equal(
            ca.sort_values("group").reset_index(drop=True), cb.sort_values("group").reset_index(drop=True)
        )
    ra, rb = robustness_summary(results, n_resamples=199), robustness_summary(shuffled, n_resamples=199)
    cell_keys = ["dataset", "method", "condition", "severity"]
    pd.testing.assert_frame_equal(
        ra.cells.sort_values(cell_keys).reset_index(drop=True), rb.cells.sort_values(cell_keys).reset_index(drop=True)
    )
    pd.testing.assert_frame_equal(
        ra.ratios.sort_values("method").reset_index(drop=True), rb.ratios.sort_values("method").reset_index(drop=True)
    )
