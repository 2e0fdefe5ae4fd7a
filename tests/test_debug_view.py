"""What the repeat node shows per frame: the evidence curve and the picture of the kept matches."""

from __future__ import annotations

import numpy as np
import pytest

import tralign
from conftest import shifted_pair
from tralign.nav.debug_view import debug_image, match_points, vote_curve
from tralign.types import Estimate


@pytest.mark.parametrize("shift", [-35, 20])
def test_kept_matches_join_map_points_to_live_points_shift_px_to_the_right(texture: np.ndarray, shift: int) -> None:
    map_img, live_img = shifted_pair(shift, base=texture)
    aligner = tralign.load_method("star-brief")
    prepared = aligner.prepare_map(map_img)
    aligner.use_map(prepared)
    estimate = aligner.align(live_img)
    map_xy, live_xy, kept = match_points(estimate, prepared.prepared, aligner.prepare_map(live_img).prepared)
    assert kept.sum() == estimate.n_inliers > 20
    assert np.median(live_xy[kept, 0] - map_xy[kept, 0]) == pytest.approx(shift, abs=1)  # x_live - x_map
    shifts, votes = vote_curve(estimate)
    assert abs(shifts[int(np.argmax(votes))] - shift) <= 10
    picture = debug_image(map_img, live_img, estimate, (map_xy, live_xy, kept), caption="place 3")
    assert picture.shape == (2 * map_img.shape[0], map_img.shape[1], 3)
    green = (picture[:, :, 1] > 200) & (picture[:, :, 0] < 50) & (picture[:, :, 2] < 50)
    assert green.sum() > 500, "the kept matches are drawn"


def test_a_curve_or_nothing_and_no_estimate_is_captioned() -> None:
    curve = Estimate(1.0, curve=(np.array([-2.0, 0.0, 2.0]), np.array([0.1, 0.9, 0.2])))
    assert vote_curve(curve)[1].tolist() == [0.1, 0.9, 0.2]
    assert vote_curve(Estimate(1.0)) is None
    none = Estimate.none("3 inliers (< 5)")
    assert match_points(none, object(), object()) is None
    img = np.full((60, 80), 128, np.uint8)
    picture = debug_image(img, img, none)
    assert picture.shape == (120, 80, 3) and (picture != 128).any(), "the reason is written on the picture"
