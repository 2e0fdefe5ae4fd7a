"""Photometric modifiers (+gamma, +clahe, +denoise): no-ops on well-exposed clean images, active on
dark or noisy ones, deterministic, and usable inside a fusion member."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import shifted_pair
from tralign.errors import ConfigError
from tralign.images import load_image
from tralign.methods import make_method
from tralign.methods.photometric import (
    PreprocessedAligner,
    clahe_transform,
    denoise_transform,
    gamma_transform,
    noise_sigma,
)

SAMPLE = Path(__file__).resolve().parents[1] / "src" / "tralign" / "datasets" / "sample" / "stromovka"


@pytest.fixture(scope="module")
def photo() -> np.ndarray:
    """A real, well-exposed JPEG (the shipped sample)."""
    return load_image(SAMPLE / "season_00" / "000000000.jpg")


def dark_noisy(img: np.ndarray, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = img.astype(np.float32) * 0.2 + rng.normal(0.0, 8.0, img.shape)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def test_noise_sigma_measures_added_gaussian_noise():
    rng = np.random.default_rng(1)
    flat = np.full((200, 300), 128.0)
    for sigma in (3.0, 10.0):
        noisy = np.clip(np.rint(flat + rng.normal(0, sigma, flat.shape)), 0, 255).astype(np.uint8)
        assert noise_sigma(noisy) == pytest.approx(sigma, rel=0.1)
    assert noise_sigma(flat.astype(np.uint8)) == 0.0


def test_every_modifier_is_a_no_op_on_a_well_exposed_clean_photo(photo):
    assert photo.mean() / 255 > 0.3 and noise_sigma(photo) < 4.0  # what "well exposed, clean" means here
    for transform in (gamma_transform(), clahe_transform(below=0.25), denoise_transform(method="nlm")):
        assert np.array_equal(transform(photo), photo)


def test_gamma_brings_a_dark_image_to_the_target_mean(photo):
    dark = np.clip(photo.astype(np.float32) * 0.2, 0, 255).astype(np.uint8)
    out = gamma_transform(target=0.45)(dark)
    assert abs(out.mean() / 255 - 0.45) < 0.06
    # monotonic: the order of grey levels (what binary descriptors compare) is kept
    order = np.argsort(dark.ravel(), kind="stable")
    assert np.all(np.diff(out.ravel()[order].astype(int)) >= 0)


def test_clahe_and_denoise_act_on_dark_noisy_images(photo):
    dark = dark_noisy(photo)
    assert not np.array_equal(clahe_transform(below=0.25)(dark), dark)
    for method in ("nlm", "bilateral", "gaussian", "median"):
        out = denoise_transform(method=method)(dark)
        assert noise_sigma(out) < 0.7 * noise_sigma(dark), method


def test_transforms_are_deterministic(photo):
    dark = dark_noisy(photo)
    for transform in (
        gamma_transform(),
        clahe_transform(),
        denoise_transform(method="nlm"),
        denoise_transform(method="bilateral"),
    ):
        assert np.array_equal(transform(dark), transform(dark.copy()))


def test_colour_images_stay_colour_and_a_grey_aligner_gets_grey(photo):
    colour = cv2.cvtColor(dark_noisy(photo), cv2.COLOR_GRAY2BGR)
    assert gamma_transform()(colour).shape == colour.shape
    aligner = make_method("star-brief+gamma")
    assert isinstance(aligner, PreprocessedAligner) and not aligner.color
    feats = aligner.prepare(colour)  # the inner STAR/BRIEF gets one channel
    assert len(feats) > 0


@pytest.mark.parametrize("spec", ["star-brief+gamma", "star-brief+clahe:below=0.5", "star-brief+denoise:method=bilateral"])
def test_modified_aligner_recovers_a_known_shift_on_dark_noisy_images(spec, texture):
    aligner = make_method(spec)
    for shift in (-37, 23):
        map_img, live_img = shifted_pair(shift, base=dark_noisy(texture, seed=3))
        est = aligner.align(map_img, live_img)
        assert est.shift == pytest.approx(shift, abs=2.0), spec


def test_a_modifier_inside_a_fusion_member_is_written_with_ampersand():
    fused = make_method("fuse:members=star-brief&denoise:method=median;floor=0|star-brief")
    first = fused.members[0]
    assert isinstance(first, PreprocessedAligner) and first.params["method"] == "median" and first.params["floor"] == 0.0
    assert fused.member_specs[0] == "star-brief+denoise:method=median,floor=0"


def test_bad_parameters_are_config_errors():
    with pytest.raises(ConfigError, match="target"):
        make_method("star-brief+gamma:target=0")
    with pytest.raises(ConfigError, match="method"):
        make_method("star-brief+denoise:method=wavelet")
    with pytest.raises(ConfigError, match="clip"):
        make_method("star-brief+clahe:clip=0")
