"""Peaks over shift: the histogram vote, curve transforms and peak picking, and peak distinctness."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shifted_pair
from tralign.errors import ConfigError
from tralign.methods import make_method
from tralign.methods.peaks import (
    PEAK_TRANSFORMS,
    OffsetHistogram,
    find_peak,
    peak_distinctness,
    transform_curve,
    vote_histogram,
    vote_offsets,
)

SHIFTS = np.arange(-320, 321, 8.0)


def gaussian_curve(centre: float, width: float = 20.0, background: np.ndarray | None = None) -> np.ndarray:
    curve = np.exp(-0.5 * ((SHIFTS - centre) / width) ** 2)
    return curve if background is None else curve + background


@pytest.mark.parametrize("transform", PEAK_TRANSFORMS)
def test_every_transform_finds_an_isolated_peak_between_samples(transform):
    shift, _ = find_peak(SHIFTS, gaussian_curve(37.0), transform)
    assert abs(shift - 37.0) < 3.0


def test_subpixel_beats_the_sample_grid():
    coarse, _ = find_peak(SHIFTS, gaussian_curve(37.0), "none", subpixel=False)
    fine, _ = find_peak(SHIFTS, gaussian_curve(37.0), "none", subpixel=True)
    assert coarse == 40.0 and abs(fine - 37.0) < abs(coarse - 37.0)


def test_tophat_prefers_a_narrow_peak_over_a_broad_hump():
    broad = 1.2 * np.exp(-0.5 * ((SHIFTS + 150) / 120) ** 2)
    curve = 0.5 * np.exp(-0.5 * ((SHIFTS - 100) / 8) ** 2) + broad
    assert find_peak(SHIFTS, curve, "none")[0] < -50  # plain argmax takes the hump
    assert abs(find_peak(SHIFTS, curve, "tophat")[0] - 100) < 8


def test_gauss_removes_a_single_sample_spike():
    curve = gaussian_curve(-60.0, 30.0) * 0.8
    curve[np.searchsorted(SHIFTS, 200)] = 1.0
    assert find_peak(SHIFTS, curve, "none")[0] == pytest.approx(200, abs=8)
    assert abs(find_peak(SHIFTS, curve, "gauss", sigma=2)[0] + 60) < 8


def test_spline_is_on_a_one_px_grid():
    xs, _ys = transform_curve(SHIFTS, gaussian_curve(0.0), "spline")
    assert np.allclose(np.diff(xs), 1.0) and len(xs) == 641


def test_unknown_transform():
    with pytest.raises(ConfigError):
        transform_curve(SHIFTS, gaussian_curve(0.0), "median")


def test_vote_picks_the_mode_and_averages_its_bin():
    dx = np.array([-300.0, 12.0, 14.0, 15.0, 17.0, 250.0, 251.0])
    vote = vote_histogram(dx, bin_width=20, vote_range=1000)
    # bins start at -1000, so [0, 20) holds 12, 14, 15, 17
    assert vote.shift == pytest.approx(np.mean([12, 14, 15, 17]))
    assert vote.inliers.sum() == 4


def test_sub_bin_offsets_recover_a_cluster_split_by_an_edge():
    dx = np.array([18.0, 19.0, 21.0, 22.0, 100.0, 101.0, 102.0])  # the 4 cluster straddles 20
    plain = vote_histogram(dx, bin_width=20, vote_range=1000, n_offsets=1)
    shifted = vote_histogram(dx, bin_width=20, vote_range=1000, n_offsets=20)
    assert plain.shift == pytest.approx(101.0)  # the split cluster loses without offsets
    assert shifted.shift == pytest.approx(20.0)


def test_inlier_radius_takes_matches_around_the_peak_centre():
    dx = np.array([0.0, 5.0, 9.0, 25.0, 38.0, 300.0])
    vote = vote_histogram(dx, bin_width=20, vote_range=410, inlier_radius=30)
    # winning bin: [-10, 10) centre 0 -> inliers within 30 px: 0, 5, 9, 25
    assert vote.inliers.tolist() == [True, True, True, True, False, False]
    assert vote.shift == pytest.approx(np.mean([0, 5, 9, 25]))


def test_votes_outside_the_range_are_ignored():
    vote = vote_histogram(np.array([5000.0, 6000.0]), bin_width=20, vote_range=1000)
    assert vote.shift is None


def test_a_vote_on_the_range_edge_is_counted_and_is_the_answer():
    # np.histogram's last bin is closed: the vote it counts there must be the bin's inlier too
    vote = vote_histogram(np.array([1000.0]), 5.0, 1000.0)
    assert vote.shift == 1000.0 and vote.inliers.tolist() == [True]


def test_peak_distinctness_sees_a_competing_peak_and_ignores_the_background():
    xs = np.arange(-100.0, 101.0)
    one = 0.5 + np.exp(-0.5 * (xs / 5) ** 2)
    two = one + 0.8 * np.exp(-0.5 * ((xs - 60) / 5) ** 2)
    assert peak_distinctness(xs, one, 0.0) > 0.95
    assert peak_distinctness(xs, two, 0.0) == pytest.approx(0.2, abs=0.02)
    # votes: one vote alone is not certain
    assert peak_distinctness(xs, (xs == 0).astype(float), 0.0, prior=1.0) == pytest.approx(0.5)


# --- all-offsets vote counts equal np.histogram's, edge cases included


@pytest.mark.parametrize("n_offsets", [1, 3, 20])
def test_counts_equal_numpy_histogram_at_every_offset(n_offsets):
    edges, counter = vote_offsets(20.0, 1000.0, n_offsets)
    rng = np.random.default_rng(0)
    values = np.concatenate(
        [
            rng.normal(0, 300, 2000),
            edges.ravel(),  # every edge exactly: left-closed bins, the last one closed on the right
            [-1000.0, 1000.0, -1000.5, 1000.5, 1e9, -1e9],
            np.nextafter(edges.ravel(), np.inf),
            np.nextafter(edges.ravel(), -np.inf),
        ]
    )
    got = counter.counts(values)
    for k in range(n_offsets):
        want, _ = np.histogram(values, edges[k])
        assert np.array_equal(got[k], want)
        assert got.dtype == want.dtype


def test_empty_and_nan_values():
    edges, counter = vote_offsets(10.0, 50.0, 4)
    assert counter.counts(np.zeros(0)).sum() == 0
    got = counter.counts(np.array([np.nan, 1.0]))
    assert got.sum() == 4 and all(np.array_equal(got[k], np.histogram([1.0], edges[k])[0]) for k in range(4))


def test_the_edges_are_vote_histograms_own():
    # vote_histogram computed each offset's edges as start + width * arange: the same floats
    edges, _ = vote_offsets(20.0, 1000.0, 20)
    for k in range(20):
        assert np.array_equal(edges[k], (-1000.0 + k * 20.0 / 20) + 20.0 * np.arange(101))


def test_rows_must_increase():
    with pytest.raises(ValueError):
        OffsetHistogram(np.array([[0.0, 1.0, 1.0]]))


def test_an_inlier_radius_that_holds_no_vote_gives_no_estimate_not_nan():
    # the winning bin [0, 20) holds 1 and 2, none within 5 px of its centre 10: the mean of nothing was nan
    for weights in (None, np.ones(3)):
        vote = vote_histogram(np.array([1.0, 2.0, 50.0]), 20, 100, inlier_radius=5, weights=weights)
        assert vote.shift is None and not vote.inliers.any()


def test_a_feature_aligner_without_a_minimum_of_inliers_never_answers_nan(texture):
    est = make_method("star-brief:inlier_radius=0.1,min_inliers=0").align(*shifted_pair(3, base=texture))
    assert est.shift is None and est.reason == "0 inliers (< 1)"
