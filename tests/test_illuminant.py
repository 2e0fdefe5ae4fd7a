"""+illuminv: the illumination-invariant image log(G) - a log(B) - (1 - a) log(R)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import shifted_pair
from tralign.errors import ConfigError
from tralign.images import load_image
from tralign.methods import make_method
from tralign.methods.illuminant import illuminv_transform, invariant_image

SAMPLE = Path(__file__).resolve().parents[1] / "src" / "tralign" / "datasets" / "sample" / "stromovka"


@pytest.fixture(scope="module")
def photo() -> np.ndarray:
    return load_image(SAMPLE / "season_00" / "000000000.jpg", color=True)


def colour_texture(texture: np.ndarray) -> np.ndarray:
    """Three channels with different (but co-located) structure: chromaticity varies in space."""
    b = texture
    g = cv2.GaussianBlur(texture, (0, 0), 3)
    r = 255 - texture
    return np.dstack([b, g, r]).astype(np.uint8)


def test_a_change_of_light_intensity_cancels(photo):
    # darker light scales every channel alike: the invariant moves by at most the rounding of the scaled pixels
    bright = photo[photo.min(axis=2) > 60]  # away from the half-level offset, where rounding dominates
    dim = np.rint(bright.astype(np.float64) * 0.5)
    a = 0.48
    inv = invariant_image(bright[None], a)[0]
    inv_dim = invariant_image(dim.astype(np.uint8)[None], a)[0]
    assert np.median(np.abs(inv - inv_dim)) < 0.02
    assert np.std(inv) > 5 * np.median(np.abs(inv - inv_dim))  # the image itself varies much more


def test_a_channel_tint_becomes_a_constant_offset(photo):
    tint = np.array([0.7, 0.9, 1.0])  # B, G, R: a warmer light
    pixels = photo[photo.min(axis=2) > 60]
    tinted = np.clip(np.rint(pixels * tint), 0, 255).astype(np.uint8)
    diff = invariant_image(tinted[None], 0.48)[0] - invariant_image(pixels[None], 0.48)[0]
    expected = np.log(0.9) - 0.48 * np.log(0.7) - 0.52 * np.log(1.0)
    assert np.median(diff) == pytest.approx(expected, abs=0.01)


def test_mix_zero_is_the_grey_image_and_the_transform_is_deterministic(photo):
    assert np.array_equal(illuminv_transform(0.48, 0.0)(photo), cv2.cvtColor(photo, cv2.COLOR_BGR2GRAY))
    once, twice = illuminv_transform(0.48, 1.0)(photo), illuminv_transform(0.48, 1.0)(photo.copy())
    assert once.dtype == np.uint8 and once.ndim == 2 and np.array_equal(once, twice)


def test_illuminv_loads_colour_and_keeps_the_sign_convention(texture):
    aligner = make_method("star-brief+illuminv")
    assert aligner.color
    base = colour_texture(texture)
    for shift in (-37, 23):
        map_img, live_img = shifted_pair(shift, base=base)
        est = aligner.align(map_img, live_img)
        assert est.shift == pytest.approx(shift, abs=2.0)


def test_grey_input_and_bad_parameters_are_config_errors(texture):
    with pytest.raises(ConfigError, match="colour"):
        make_method("star-brief+illuminv").prepare(texture)
    with pytest.raises(ConfigError, match="a and mix"):
        make_method("star-brief+illuminv:a=1.5")
