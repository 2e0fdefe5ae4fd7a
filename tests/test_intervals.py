"""Bootstrap intervals: agreement with scipy, coverage on simulated data, cluster widening."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from tralign.errors import ConfigError
from tralign.evaluation import intervals as iv


def test_independent_pairs_give_scipys_bca_interval():
    x = np.random.default_rng(4).exponential(20, 120)
    for name, fn in (("mean", np.mean), ("median", np.median)):
        ours = iv.bootstrap_interval(x, name, n_resamples=499, seed=3)
        ref = sps.bootstrap((x,), fn, n_resamples=499, method="BCa", rng=np.random.default_rng(3)).confidence_interval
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
    labels = pd.factorize(clusters)[0]
    n = labels.max() + 1
    for name, ref in (("median", np.median), ("mean", np.mean)):
        with pytest.raises(RuntimeError, match="captured"):
            iv.bootstrap_interval(x, name, clusters)
        for draws in (rng.integers(0, n, (40, n)), np.array([np.delete(np.arange(n), k) for k in range(n)])):
            got = seen["statistic"](draws, axis=-1)
            for row, value in zip(draws, got, strict=False):
                drawn = np.concatenate([x[labels == c] for c in row])
                if name == "median":
                    assert value == ref(drawn)
                else:
                    assert value == pytest.approx(ref(drawn), rel=1e-12)
