"""Sky detector (Shen & Wang 2013) on synthetic images whose sky is known."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from conftest import textured_image
from tralign.heatmaps.sky import SkyConfig, detect_sky, sky_mask


def _scene(horizon: np.ndarray, seed: int = 0, color: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """A smooth bright sky above ``horizon[x]`` and textured ground below; returns (img, true sky)."""
    h, w = 384, len(horizon)
    ground = textured_image(width=w, height=h, seed=seed).astype(np.float32) * 0.6
    rows = np.arange(h, dtype=np.float32)[:, None]
    # A gentle vertical gradient and slight noise, as in a real clear sky.
    rng = np.random.default_rng(seed)
    sky = 235 - 0.08 * rows + rng.normal(0, 1.0, (h, w)).astype(np.float32)
    true_sky = rows < horizon[None, :]
    img = np.where(true_sky, sky, ground).clip(0, 255).astype(np.uint8)
    if color:
        img = cv2.merge(
            [img, np.clip(img.astype(int) - 15, 0, 255).astype(np.uint8), np.clip(img.astype(int) - 40, 0, 255).astype(np.uint8)]
        )
    return img, true_sky


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.logical_and(a, b).sum() / max(np.logical_or(a, b).sum(), 1))


@pytest.mark.parametrize("color", [False, True])
@pytest.mark.parametrize("shape", ["flat", "wavy", "slope"])
def test_sky_found_with_known_horizon(shape: str, color: bool) -> None:
    w = 1024
    x = np.arange(w)
    horizon = {
        "flat": np.full(w, 140.0),
        "wavy": 150 + 40 * np.sin(2 * np.pi * x / w * 1.5),
        "slope": 90 + 0.12 * x,
    }[shape]
    img, true_sky = _scene(horizon, color=color)
    result = detect_sky(img)
    assert result.has_sky, result.reason
    assert _iou(result.mask == 0, true_sky) >= 0.9
    assert result.mask.dtype == np.uint8 and set(np.unique(result.mask)) <= {0, 1}


def test_no_sky_in_a_fully_textured_image() -> None:
    img = textured_image(width=1024, height=384, seed=3)
    result = detect_sky(img)
    assert not result.has_sky
    assert result.reason
    assert np.all(result.mask == 1)
    assert np.all(sky_mask(img) == 1.0)


def test_partial_sky_is_refined_around_a_tall_uniform_building() -> None:
    w = 1024
    horizon = np.full(w, 150.0)
    img, true_sky = _scene(horizon, seed=1)
    # A dark, featureless building that reaches the top edge between columns 400 and 600:
    # its inside has no gradient, so the raw border puts its whole front into the sky.
    img[:200, 400:600] = 60
    true_sky[:, 400:600] = False
    raw = detect_sky(img, SkyConfig(refine=False))
    refined = detect_sky(img)
    assert refined.refined
    assert _iou(refined.mask == 0, true_sky) >= 0.9
    assert _iou(refined.mask == 0, true_sky) > _iou(raw.mask == 0, true_sky)


def test_deterministic_and_full_resolution_mode_agree() -> None:
    img, true_sky = _scene(150 + 30 * np.cos(np.arange(1024) / 100), seed=2)
    a, b = detect_sky(img), detect_sky(img.copy())
    assert np.array_equal(a.mask, b.mask) and a.threshold == b.threshold
    full = detect_sky(img, SkyConfig(work_width=None))
    assert _iou(full.mask == 0, true_sky) >= 0.9


def test_bad_input_is_a_clear_error() -> None:
    from tralign.errors import ConfigError

    with pytest.raises(ConfigError):
        detect_sky(np.zeros((2, 2), np.uint8))
    with pytest.raises(ConfigError):
        SkyConfig(t_min=10, t_max=5)


@pytest.mark.parametrize("work_width", [-5, 1])
def test_a_working_width_below_two_columns_is_refused(work_width: int) -> None:
    """-5 was an OpenCV assertion from cv2.resize (`sift+sky:work_width=-5`); 1 a one-column copy
    that called half of a sky-less image sky."""
    from tralign.errors import ConfigError
    from tralign.methods import make_method

    with pytest.raises(ConfigError, match="work_width"):
        SkyConfig(work_width=work_width)
    with pytest.raises(ConfigError, match="work_width"):
        make_method(f"sift+sky:work_width={work_width}")
    assert SkyConfig(work_width=0).work_width == 0 and SkyConfig(work_width=None).work_width is None


@pytest.mark.parametrize("kind", ["float", "uint16", "hw1", "nan"])
def test_an_image_that_is_not_uint8_gray_or_bgr_is_refused(kind: str) -> None:
    """The thresholds are 8-bit gradients: the float copy of a scene with sky came back "no sky"
    without a word, uint16 the same, NaN was an IndexError, (H, W, 1) an OpenCV channel error."""
    from tralign.errors import ConfigError

    img, _ = _scene(np.full(256, 120))
    assert detect_sky(img).has_sky
    bad = {
        "float": img.astype(np.float32) / 255,
        "uint16": img.astype(np.uint16) * 257,
        "hw1": img[:, :, None],
        "nan": np.full(img.shape, np.nan, np.float32),
    }[kind]
    with pytest.raises(ConfigError, match="uint8 grayscale or BGR"):
        sky_mask(bad)
