"""Condition renderers: deterministic for a seed, shape/dtype kept, scene not moved."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shifted_pair, textured_image
from tralign.errors import ConfigError
from tralign.images.conditions import CONDITIONS, TRANSFORMS
from tralign.methods import make_method

NAMES = sorted(CONDITIONS)


@pytest.fixture(scope="module")
def small() -> np.ndarray:
    return textured_image(width=320, height=120, seed=3)


@pytest.mark.parametrize("name", NAMES)
def test_registered_and_deterministic(name: str, small: np.ndarray) -> None:
    fn = TRANSFORMS.get(name)
    a = fn(small, rng=np.random.default_rng(7))
    b = fn(small, rng=np.random.default_rng(7))
    assert a.dtype == np.uint8 and a.shape == small.shape
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, small), f"{name} left the image unchanged"


@pytest.mark.parametrize("name", [n for n in NAMES if n != "jpeg"])
def test_seed_changes_random_parts(name: str, small: np.ndarray) -> None:
    fn = TRANSFORMS.get(name)
    a, c = fn(small, rng=np.random.default_rng(1)), fn(small, rng=np.random.default_rng(2))
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("name", NAMES)
def test_colour_images_keep_shape(name: str, small: np.ndarray) -> None:
    bgr = np.dstack([small, np.roll(small, 5, axis=1), 255 - small])
    out = TRANSFORMS.get(name)(bgr, rng=np.random.default_rng(0), severity=0.9)
    assert out.shape == bgr.shape and out.dtype == np.uint8


def test_severity_orders_the_damage(small: np.ndarray) -> None:
    # Night gets darker and noisier with severity: the mean brightness falls.
    means = [TRANSFORMS.get("night")(small, rng=np.random.default_rng(0), severity=s).mean() for s in (0.1, 0.5, 0.9)]
    assert means[0] > means[1] > means[2]
    # Fog: contrast falls with severity.
    stds = [TRANSFORMS.get("fog")(small, rng=np.random.default_rng(0), severity=s).std() for s in (0.1, 0.5, 0.9)]
    assert stds[0] > stds[1] > stds[2]


def test_bad_input_is_a_clear_error(small: np.ndarray) -> None:
    with pytest.raises(ConfigError, match="severity"):
        TRANSFORMS.get("night")(small, rng=np.random.default_rng(0), severity=1.5)
    with pytest.raises(ConfigError, match="uint8"):
        TRANSFORMS.get("fog")(small.astype(np.float32), rng=np.random.default_rng(0))


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("shape", [(20, 30, 1), (20, 30, 4), (20, 30, 2), (0, 30), (10, 0, 3)])
def test_neither_grayscale_nor_bgr_is_refused(name: str, shape: tuple[int, ...]) -> None:
    """(H, W, 1), BGRA or empty arrays came back reshaped ((H, W), (H, W, 3)) or as tracebacks."""
    img = np.full(shape, 100, np.uint8)
    with pytest.raises(ConfigError, match="grayscale or BGR"):
        TRANSFORMS.get(name)(img, rng=np.random.default_rng(0), severity=0.5)


@pytest.mark.parametrize(
    "name, params",
    [
        ("motion-blur", {"length": -10}),
        ("motion-blur", {"length": float("nan")}),
        ("motion-blur", {"length": 1e6}),
        ("motion-blur", {"angle": float("nan")}),
        ("jpeg", {"quality": float("nan")}),
        ("fog", {"airlight": float("nan")}),
        ("night", {"target_mean": float("nan")}),
        ("night", {"torch": -1}),
        ("transition", {"warmth": float("nan")}),
    ],
)
def test_a_bad_explicit_parameter_is_a_clear_error(name: str, params: dict, small: np.ndarray) -> None:
    """length=-10 / NaN and NaN angles or qualities were numpy ValueErrors, length=1e6 a 58 TiB
    allocation; a NaN airlight, target mean or warmth rendered an all-black image."""
    bgr = np.dstack([small] * 3)
    with pytest.raises(ConfigError, match=next(iter(params))):
        TRANSFORMS.get(name)(bgr, rng=np.random.default_rng(0), **params)


@pytest.mark.parametrize("name", NAMES)
def test_geometry_preserved(name: str) -> None:
    """A shift estimated on the clean pair and on the pair with a transformed live image agree."""
    base = textured_image(width=900, height=240, seed=11)
    map_img, live_img = shifted_pair(37, width=700, base=base)
    aligner = make_method("sift")
    clean = aligner.align(map_img, live_img)
    assert clean.found and abs(clean.shift - 37) <= 2
    hard = aligner.align(map_img, TRANSFORMS.get(name)(live_img, rng=np.random.default_rng(5), severity=0.4))
    assert hard.found, f"{name}: no estimate ({hard.reason})"
    assert abs(hard.shift - clean.shift) <= 3, f"{name} moved the scene: {clean.shift} -> {hard.shift}"


def test_severity_zero_is_the_mildest_rendition_not_the_clean_image(small: np.ndarray) -> None:
    """The module said 0 = almost no change; night at 0 is 1.7 stops under-exposed (docs/datasets.md says so now)."""
    render = {name: TRANSFORMS.get(name)(small, rng=np.random.default_rng(0), severity=0.0) for name in NAMES}
    assert render["night"].mean() < 0.6 * small.mean()
    top = slice(0, 10)  # the far field, where fog keeps 67 %
    assert abs(render["fog"][top].astype(float).std() - 0.67 * small[top].std()) < 0.1 * small[top].std()
    assert np.abs(render["transition"].astype(int) - small).mean() < 3  # the one near no-op
