"""Confidence-weighted fusion (tralign.methods.fusion_weighting, ``fuse:...,weighting=RULE``)."""

from __future__ import annotations

import numpy as np
import pytest

from tralign.errors import ConfigError
from tralign.methods import make_method
from tralign.methods.fusion_weighting import member_weights
from tralign.types import Estimate


def votes(shift: float, confidence: float | None, n: int = 30) -> Estimate:
    """A feature-style estimate whose votes all fall near ``shift``."""
    dx = shift + np.linspace(-2.0, 2.0, n)
    return Estimate(shift=shift, confidence=confidence, info={"dx": dx, "vote_weights": None}, n_matches=n, n_inliers=n)


def fused(weighting: str) -> object:
    return make_method(f"fuse:members=star-brief|star-brief|star-brief,weighting={weighting}")


def test_a_sure_member_outweighs_two_unsure_ones_that_agree():
    estimates = [votes(50.0, 0.2), votes(50.0, 0.2), votes(-30.0, 0.9)]
    assert fused("fixed").fuse(estimates).shift == pytest.approx(50.0, abs=1.0)
    assert fused("confidence").fuse(estimates).shift == pytest.approx(-30.0, abs=1.0)
    assert fused("confidence2").fuse(estimates).shift == pytest.approx(-30.0, abs=1.0)


def test_fixed_weighting_is_the_fusion_as_before(texture):
    from conftest import shifted_pair

    map_img, live_img = shifted_pair(23, base=texture)
    plain = make_method("fuse:members=star-brief|ncc").align(map_img, live_img)
    fixed = make_method("fuse:members=star-brief|ncc,weighting=fixed").align(map_img, live_img)
    assert plain.shift == fixed.shift and plain.confidence == fixed.confidence
    assert "weighting" not in make_method("fuse:members=star-brief|ncc").config()
    assert make_method("fuse:members=star-brief|ncc,weighting=confidence").config()["weighting"] == "confidence"


def test_zero_or_missing_confidences_fall_back_to_the_fixed_weights():
    fixed = np.array([1.0, 2.0])
    assert np.array_equal(member_weights("confidence", fixed, [votes(1.0, 0.0), votes(2.0, 0.0)]), fixed)
    assert np.array_equal(member_weights("confidence", fixed, [votes(1.0, None), votes(2.0, 0.5)]), [1.0, 1.0])
    # a member without an estimate does not count towards "some weight is left"
    assert np.array_equal(member_weights("confidence", fixed, [Estimate.none("x", confidence=0.9), votes(2.0, 0.0)]), fixed)


def test_an_unknown_rule_is_a_config_error():
    with pytest.raises(ConfigError, match="weighting"):
        make_method("fuse:members=star-brief|ncc,weighting=vote")
