"""Selective Search density maps: range, counts, blur, and the on-disk box cache."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import textured_image
from tralign.errors import ConfigError
from tralign.heatmaps.cache import ArrayCache, cache_root
from tralign.heatmaps.selective_search import SelectiveSearchConfig, density_map, selective_search_boxes, selective_search_map


def test_density_counts_boxes_and_normalises_to_unit_range() -> None:
    boxes = np.array([[0, 0, 10, 10], [5, 5, 10, 10]], np.float32)  # x, y, w, h
    m = density_map(boxes, (20, 20))
    assert m.dtype == np.float32 and m.shape == (20, 20)
    assert m.min() == 0.0 and m.max() == 1.0
    assert m[7, 7] == 1.0  # covered by both
    assert m[2, 2] == pytest.approx(0.5)  # covered by one
    assert m[17, 17] == 0.0 and m[2, 17] == 0.0  # by none
    # The count is exactly the brute-force one.
    brute = np.zeros((20, 20))
    for x, y, w, h in boxes.astype(int):
        brute[y : y + h, x : x + w] += 1
    assert np.allclose(m, brute / brute.max())


def test_no_contrast_gives_ones_not_zeros() -> None:
    assert np.all(density_map(np.zeros((0, 4), np.float32), (8, 9)) == 1.0)
    assert np.all(density_map(np.array([[0, 0, 9, 8]], np.float32), (8, 9)) == 1.0)


def test_blur_zero_is_none_and_blur_smooths_within_range() -> None:
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 180, (60, 2))
    wh = rng.uniform(5, 60, (60, 2))
    boxes = np.hstack([xy, wh]).astype(np.float32)
    sharp = density_map(boxes, (200, 240), blur_sigma=0)
    assert np.array_equal(sharp, density_map(boxes, (200, 240)))
    blurred = density_map(boxes, (200, 240), blur_sigma=6)
    assert blurred.min() >= 0.0 and blurred.max() <= 1.0
    assert blurred.max() == pytest.approx(1.0) and blurred.min() == pytest.approx(0.0)
    steepest = lambda m: float(np.abs(np.diff(m, axis=1)).max())  # noqa: E731
    assert steepest(blurred) < 0.5 * steepest(sharp)


def test_selective_search_boxes_are_in_input_pixels() -> None:
    img = textured_image(width=400, height=150, seed=1)
    boxes = selective_search_boxes(img, SelectiveSearchConfig(width=200))
    assert len(boxes) > 10
    assert boxes[:, 0].min() >= 0 and boxes[:, 1].min() >= 0
    assert (boxes[:, 0] + boxes[:, 2]).max() <= 400 + 1e-3 and (boxes[:, 1] + boxes[:, 3]).max() <= 150 + 1e-3
    # At least one box spans (nearly) the whole image: the last merge covers everything.
    assert (boxes[:, 2] * boxes[:, 3]).max() >= 0.9 * 400 * 150


def test_single_mode_uses_the_thesis_strategies() -> None:
    img = textured_image(width=240, height=100, seed=2)
    cfg = SelectiveSearchConfig(mode="single", width=None, strategies=("color", "texture", "size", "fill"))
    assert len(selective_search_boxes(img, cfg)) > 5
    with pytest.raises(ConfigError):
        SelectiveSearchConfig(strategies=("colour",))
    with pytest.raises(ConfigError):
        SelectiveSearchConfig(mode="slow")


def test_maps_are_cached_on_disk_and_reused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TRALIGN_CACHE", str(tmp_path))
    assert cache_root() == tmp_path
    img = textured_image(width=300, height=120, seed=4)
    cfg = SelectiveSearchConfig(width=150)
    first = selective_search_map(img, cfg, blur_sigma=3)
    files = list(tmp_path.glob("selsearch/*/*/*.npy"))
    assert len(files) == 1
    calls = []
    store = ArrayCache("selsearch", cfg.as_dict())
    again = store.get_or_compute(img, lambda im: calls.append(1) or selective_search_boxes(im, cfg))
    assert calls == [] and store.hits == 1
    assert np.allclose(density_map(again, img.shape, 3), first)
    # Another blur reuses the boxes; another search configuration does not.
    selective_search_map(img, cfg, blur_sigma=0)
    assert len(list(tmp_path.glob("selsearch/*/*/*.npy"))) == 1
    selective_search_map(img, SelectiveSearchConfig(width=100))
    assert len(list(tmp_path.glob("selsearch/*/*/*.npy"))) == 2


def test_corrupt_cache_entry_is_recomputed(tmp_path: Path) -> None:
    store = ArrayCache("demo", {"a": 1}, root=tmp_path)
    img = np.arange(12, dtype=np.uint8).reshape(3, 4)
    store.get_or_compute(img, lambda im: np.ones(3))
    store.path(img).write_bytes(b"not a numpy file")
    value = store.get_or_compute(img, lambda im: np.full(3, 7.0))
    assert np.array_equal(value, np.full(3, 7.0)) and store.misses == 2


def test_negative_max_boxes_and_blur_are_refused() -> None:
    """max_boxes=-5 kept all boxes but the last five (boxes[:-5]); blur=-3 was no blur; both silently."""
    from tralign.methods import make_method

    with pytest.raises(ConfigError, match="max_boxes"):
        SelectiveSearchConfig(max_boxes=-5)
    with pytest.raises(ConfigError, match="blur"):
        density_map(np.zeros((0, 4), np.float32), (8, 8), blur_sigma=-3)
    for spec in ("sift+selsearch:max_boxes=-5", "sift+selsearch:blur=-3"):
        with pytest.raises(ConfigError, match=r"max_boxes|blur"):
            make_method(spec)
    assert SelectiveSearchConfig(max_boxes=0).max_boxes == 0


@pytest.mark.parametrize(
    "dtype, shape", [(np.uint16, (24, 32)), (np.float64, (24, 32)), (np.uint8, (24, 32, 1)), (np.uint8, (0, 32))]
)
def test_an_image_that_is_not_uint8_gray_or_bgr_is_refused(dtype, shape, tmp_path: Path) -> None:
    """uint16, float64 and (H, W, 1) were OpenCV assertions from cvtColor."""
    img = np.full(shape, 7, dtype)
    with pytest.raises(ConfigError, match="uint8 grayscale or BGR"):
        selective_search_map(img, cache=tmp_path)


def test_a_damaged_entry_in_a_read_only_cache_is_recomputed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Removing the damaged entry raised PermissionError out of get_or_compute, though a
    read-only cache is meant to cost speed only (writes there are already ignored)."""
    store = ArrayCache("demo", {"a": 1}, root=tmp_path)
    img = np.arange(12, dtype=np.uint8).reshape(3, 4)
    store.get_or_compute(img, lambda im: np.ones(3))
    store.path(img).write_bytes(b"not a numpy file")

    def refuse(self: Path, missing_ok: bool = False) -> None:
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "unlink", refuse)
    monkeypatch.setattr("tralign.heatmaps.cache.write_entry", lambda path, payload: refuse(path))
    assert np.array_equal(store.get_or_compute(img, lambda im: np.full(3, 7.0)), np.full(3, 7.0))


def test_the_first_max_boxes_are_the_same_on_every_call() -> None:
    img = textured_image(width=256, height=96, seed=4)
    assert len(selective_search_boxes(img)) > 20
    cfg = SelectiveSearchConfig(max_boxes=8)
    first = selective_search_boxes(img, cfg)
    selective_search_boxes(textured_image(width=256, height=96, seed=5), cfg)  # draws from rand() in between
    again = selective_search_boxes(img, cfg)
    assert len(first) == 8 and np.array_equal(first, again)


def test_options_of_the_single_mode_are_refused_with_the_presets_that_ignore_them() -> None:
    """ss_mode=quality,strategies=color/size (or k=, sigma= with fast) searched exactly as without them."""
    from tralign.methods import make_method

    for kw in ({"k": 300.0}, {"sigma": 2.0}, {"strategies": ("color", "size")}):
        for mode in ("fast", "quality"):
            with pytest.raises(ConfigError, match=r"read by mode single only \(ss_mode=single"):
                SelectiveSearchConfig(mode=mode, **kw)
        assert SelectiveSearchConfig(mode="single", **kw)
    assert SelectiveSearchConfig(strategies=("fill", "size", "texture", "color"))  # all of them, in any order: the default
    with pytest.raises(ConfigError, match="ss_mode=single"):
        make_method("sift+selsearch:ss_mode=quality,strategies=color/size")
    with pytest.raises(ConfigError, match="k and sigma must be >= 0"):
        SelectiveSearchConfig(mode="single", sigma=-1.0)  # OpenCV took it for 0
