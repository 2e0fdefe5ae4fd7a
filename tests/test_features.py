"""The feature-matching engine: voting, matching, selection and "no estimate"."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shifted_pair

from tralign.errors import ConfigError
from tralign.methods import make_method
from tralign.methods.features import FeatureConfig, extract_features, vote_histogram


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


@pytest.mark.parametrize("selection", ["response", "threshold"])
def test_selection_keeps_about_n_features(texture, selection):
    img = texture[:, :1024]
    feats = extract_features(FeatureConfig(detector="sift", descriptor="sift", n_features=300, selection=selection), img)
    assert 250 <= len(feats) <= 300
    assert feats.descriptors.shape == (len(feats), 128) and not feats.binary


def test_binary_descriptors_use_hamming(texture):
    feats = extract_features(FeatureConfig(detector="orb", descriptor="orb", n_features=200), texture[:, :1024])
    assert feats.binary and feats.descriptors.dtype == np.uint8


def test_blank_images_give_no_estimate_not_zero():
    blank = np.full((384, 1024), 128, np.uint8)
    estimate = make_method("sift").align(blank, blank)
    assert estimate.shift is None and not estimate.found
    assert "matches" in estimate.reason


def test_min_inliers_turns_weak_votes_into_no_estimate(texture):
    map_img, live_img = shifted_pair(40, base=texture)
    strict = make_method("orb:n_features=20,min_inliers=1000").align(map_img, live_img)
    assert strict.shift is None and "inliers" in strict.reason


def test_the_shift_sign_is_live_minus_map(texture):
    for shift in (-60, 45):
        map_img, live_img = shifted_pair(shift, base=texture)
        assert make_method("sift").align(map_img, live_img).shift == pytest.approx(shift, abs=1)


def test_vertical_gate_drops_matches(texture):
    map_img = texture[:300, 200:1224]
    live_img = texture[60:360, 200:1224]  # scene moved up by 60 px, no horizontal shift
    gated = make_method("sift:max_dy=50").align(map_img, live_img)
    open_gate = make_method("sift:max_dy=100").align(map_img, live_img)
    assert gated.n_matches < 10 < open_gate.n_matches
    assert open_gate.shift == pytest.approx(0, abs=1)


def test_unknown_parameters_and_bad_values_are_config_errors():
    with pytest.raises(ConfigError, match="unknown parameter"):
        make_method("sift:n_feature=3")
    with pytest.raises(ConfigError):
        make_method("sift:selection=magic")
    with pytest.raises(ConfigError, match="unknown method"):
        make_method("no-such-method")
