"""Peak picking and the thesis's curve transforms."""

from __future__ import annotations

import numpy as np
import pytest

from tralign.errors import ConfigError
from tralign.nn.peaks import PEAK_TRANSFORMS, find_peak, transform_curve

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
    xs, ys = transform_curve(SHIFTS, gaussian_curve(0.0), "spline")
    assert np.allclose(np.diff(xs), 1.0) and len(xs) == 641


def test_unknown_transform():
    with pytest.raises(ConfigError):
        transform_curve(SHIFTS, gaussian_curve(0.0), "median")
