"""+flat: both images divided by their own large-scale illumination before they are prepared."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shifted_pair
from tralign.errors import ConfigError
from tralign.methods import make_method
from tralign.methods.flat import FlatAligner, flatten


def lit(img: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """``img`` under an uneven light: its linear values times ``gain`` (per column), re-encoded."""
    lin = (img.astype(np.float64) / 255.0) ** 2.2 * gain[None, :]
    return np.clip(np.rint(255.0 * np.clip(lin, 0, 1) ** (1 / 2.2)), 0, 255).astype(np.uint8)


def test_a_smooth_light_falloff_is_removed(texture):
    """A light falling to a quarter across the image (smooth, far wider than the window) leaves the flattened image
    close to the flattened evenly lit one: the falloff is gone, the texture stays."""
    img = texture[:, :1024]
    falloff = np.linspace(1.0, 0.25, img.shape[1])
    even, uneven = flatten(img).astype(float), flatten(lit(img, falloff)).astype(float)
    raw_left, raw_right = lit(img, falloff)[:, :200].mean(), lit(img, falloff)[:, -200:].mean()
    assert raw_left - raw_right > 40  # the uneven image is much darker on the right
    assert abs(uneven[:, :200].mean() - uneven[:, -200:].mean()) < 10
    assert np.corrcoef(even.ravel(), uneven.ravel())[0, 1] > 0.95


@pytest.mark.parametrize("shift", [-37, 23])
def test_the_shift_keeps_its_sign_under_a_torch_like_falloff(texture, shift):
    map_img, live_img = shifted_pair(shift, base=texture)
    falloff = np.exp(-(((np.arange(live_img.shape[1]) - 512) / 300.0) ** 2)) + 0.1
    aligner = make_method("star-brief+flat")
    first, again = aligner.align(map_img, lit(live_img, falloff)), aligner.align(map_img, lit(live_img, falloff))
    assert first.shift == pytest.approx(shift, abs=2.0) and first.shift == again.shift


def test_bad_parameters_and_images_are_refused():
    with pytest.raises(ConfigError):
        FlatAligner(make_method("star-brief"), window=0)
    with pytest.raises(ConfigError):
        flatten(np.zeros((8, 8), np.float32))


def test_colour_channels_share_one_gain(texture):
    """The gain comes from the grey image and multiplies every channel alike: channel ratios are kept (in linear
    light) wherever nothing clips."""
    img = np.dstack([texture, texture // 2, texture // 3])[:, :1024]
    out = flatten(img).astype(float)
    lin = (out / 255.0) ** 2.2
    ok = (out[..., 0] < 250) & (out[..., 2] > 30)
    ratio_in = ((img[..., 0] / 255.0) ** 2.2 / np.maximum((img[..., 2] / 255.0) ** 2.2, 1e-6))[ok]
    ratio_out = (lin[..., 0] / np.maximum(lin[..., 2], 1e-6))[ok]
    assert np.median(np.abs(np.log(ratio_out / ratio_in))) < 0.05
