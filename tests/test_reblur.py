"""+reblur: the sharper image of a pair blurred horizontally to match the other's motion blur."""

from __future__ import annotations

import itertools
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import shifted_pair
from tralign.errors import ConfigError
from tralign.images import load_image
from tralign.images.conditions import motion_blur
from tralign.methods import make_method
from tralign.methods.reblur import (
    ReblurAligner,
    anisotropy,
    box_kernel,
    horizontal_blur,
    reduced_linear,
    relative_blur,
)

SAMPLE = Path(__file__).resolve().parents[1] / "src" / "tralign" / "datasets" / "sample"


def blurred(img: np.ndarray, length: float, angle: float = 0.0) -> np.ndarray:
    """The robustness grid's motion blur (tralign.images.conditions.motion_blur) at a fixed length and angle."""
    return motion_blur(img, np.random.default_rng(0), length=length, angle=angle)


def estimate(map_img: np.ndarray, live_img: np.ndarray) -> tuple[str | None, float]:
    return relative_blur(reduced_linear(map_img), reduced_linear(live_img))


@pytest.mark.parametrize("length", [1.0, 2.5, 7.0, 12.3, 30.0])
def test_the_box_kernel_is_normalised_point_symmetric_and_as_long_as_asked(length):
    k = box_kernel(length)[0].astype(np.float64)
    taps = np.arange(len(k)) - len(k) // 2
    assert len(k) % 2 == 1 and k.sum() == pytest.approx(1.0)
    assert np.allclose(k, k[::-1]) and float(np.sum(taps * k)) == pytest.approx(0.0, abs=1e-9)
    # a box of length L: full taps of weight 1/L (their overlaps with the box add up to L), fractional ends
    assert k.max() == pytest.approx(1.0 / length) and len(k) == 2 * int(np.ceil((length - 1) / 2)) + 1


def test_the_blur_moves_nothing():
    img = np.zeros((40, 200), np.uint8)
    img[:, 101] = 255
    out = horizontal_blur(img, 17.0).astype(np.float64)
    cols = np.arange(img.shape[1])
    assert float(np.sum(out[20] * cols) / np.sum(out[20])) == pytest.approx(101.0, abs=1e-6)
    assert np.count_nonzero(out[20]) == 17 and horizontal_blur(img, 1.0) is img


@pytest.mark.parametrize("length", [9.0, 21.0, 30.0])
def test_the_estimate_recovers_a_known_horizontal_blur(texture, length):
    """Stated tolerance: within 2 px or 15 % of the rendered length, whichever is larger, for a horizontal blur (the
    renderer's anti-aliased line is 1 px thick, which blurs vertically too and makes the estimate a little short),
    whichever image is blurred."""
    sharp = texture[:, :1024]
    side, got = estimate(sharp, blurred(sharp, length))
    assert side == "map" and got == pytest.approx(length, abs=max(2.0, 0.15 * length))
    side, got_live = estimate(blurred(sharp, length), sharp)
    assert side == "live" and got_live == pytest.approx(got)


def test_a_tilted_blur_is_estimated_short_but_not_long(texture):
    """At the renderer's largest angle (10 degrees) part of the blur is vertical, which the horizontal model does not
    see: the estimate is 60-100 % of the length, never more."""
    sharp = texture[:, :1024]
    for length in (15.0, 30.0):
        side, got = estimate(sharp, blurred(sharp, length, angle=10.0))
        assert side == "map" and 0.6 * length <= got <= 1.0 * length


def test_brightness_and_an_isotropic_blur_do_not_look_like_motion_blur(texture):
    sharp = texture[:, :1024]
    darker = np.clip(np.rint(sharp * 0.4), 0, 255).astype(np.uint8)
    lens = cv2.GaussianBlur(sharp, (0, 0), 1.4)
    for other in (darker, lens):
        _, got = estimate(sharp, other)
        assert got < 5.0
    assert estimate(sharp, sharp) == (None, 0.0)


def test_blurring_lowers_the_anisotropy_monotonically(texture):
    small = reduced_linear(texture[:, :1024])
    values = [anisotropy(reduced_linear(horizontal_blur(texture[:, :1024], length))) for length in (1, 4, 8, 16, 32)]
    assert all(a > b for a, b in itertools.pairwise(values)) and values[0] == anisotropy(small)


def photo_pairs() -> list[tuple[np.ndarray, np.ndarray]]:
    maps = sorted((SAMPLE / "stromovka" / "season_00").glob("*.jpg"))
    assert len(maps) >= 5
    return [(load_image(m), load_image(SAMPLE / "stromovka" / "season_01" / m.name)) for m in maps]


def test_on_real_pairs_without_relative_blur_it_is_the_plain_method_bit_for_bit():
    """The shipped summer/winter pairs: estimates below the default min_length (9 px), so every answer is the
    wrapped aligner's own, with the same votes."""
    plain, modified = make_method("grief-star-brief"), make_method("grief-star-brief+reblur")
    for map_img, live_img in photo_pairs():
        assert estimate(map_img, live_img)[1] < 9.0
        a, b = plain.align(map_img, live_img), modified.align(map_img, live_img)
        assert b.info["reblur"]["side"] is None
        assert a.shift == b.shift and a.confidence == b.confidence and np.array_equal(a.info["dx"], b.info["dx"])


@pytest.mark.parametrize("shift", [-37, 23])
def test_it_acts_on_a_motion_blurred_live_image_and_keeps_the_sign_convention(texture, shift):
    map_img, live_img = shifted_pair(shift, base=texture)
    live_img = blurred(live_img, 21.0)
    for spec in ("grief-star-brief+reblur", "grief-star-brief+reblur:min_length=0"):
        est = make_method(spec).align(map_img, live_img)
        assert est.info["reblur"]["side"] == "map" and est.info["reblur"]["length"] >= 15
        assert est.shift == pytest.approx(shift, abs=2.0)
    # the map blurred, the live image sharp: the live image is the one blurred
    est = make_method("grief-star-brief+reblur").align(blurred(map_img, 21.0), shifted_pair(shift, base=texture)[1])
    assert est.info["reblur"]["side"] == "live" and est.shift == pytest.approx(shift, abs=2.0)


def test_it_is_deterministic_and_min_length_switches_it_off(texture):
    map_img, live_img = shifted_pair(23, base=texture)
    live_img = blurred(live_img, 21.0)
    a, b = (make_method("grief-star-brief+reblur").align(map_img, live_img) for _ in range(2))
    assert a.shift == b.shift and np.array_equal(a.info["dx"], b.info["dx"]) and a.info["reblur"] == b.info["reblur"]
    off = make_method("grief-star-brief+reblur:min_length=64").align(map_img, live_img)
    plain = make_method("grief-star-brief").align(map_img, live_img)
    assert off.info["reblur"]["side"] is None and off.shift == plain.shift and np.array_equal(off.info["dx"], plain.info["dx"])


def test_the_map_is_blurred_per_pair_and_its_preparation_is_not_changed(texture):
    """One prepared map image against live images of different blur: each pair blurs the map by its own length, and
    the map's preparation (what an evaluation caches and shares between pairs) is the same before and after."""
    aligner = make_method("grief-star-brief+reblur")
    assert isinstance(aligner, ReblurAligner)
    map_img, live_img = shifted_pair(23, base=texture)
    map_prep = aligner.prepare(map_img)
    xy, desc = map_prep.inner.xy.copy(), map_prep.inner.descriptors.copy()
    lengths = []
    for length in (30.0, 12.0, 1.0, 30.0):
        live = blurred(live_img, length)
        est = aligner.compare(map_prep, aligner.prepare(live))
        fresh = aligner.align(map_img, live)
        assert est.shift == fresh.shift and est.info["reblur"] == fresh.info["reblur"]
        lengths.append(est.info["reblur"]["length"] if est.info["reblur"]["side"] == "map" else 0.0)
    assert lengths[0] == lengths[3] > lengths[1] > 7 > lengths[2]
    assert np.array_equal(map_prep.inner.xy, xy) and np.array_equal(map_prep.inner.descriptors, desc)


def test_an_evaluation_with_the_disk_cache_gives_the_uncached_answers_and_caches_no_blurred_image(tmp_path, texture):
    from tralign.evaluation.tasks import PreparedImage, TaskSettings, Workbench, compare_chunk, prepare_image
    from tralign.types import ImageRef, Pair

    map_img, live_img = shifted_pair(23, base=texture)
    paths = {}
    for name, img in (("map", map_img), ("sharp", live_img), ("b12", blurred(live_img, 12.0)), ("b30", blurred(live_img, 30.0))):
        paths[name] = tmp_path / f"{name}.png"
        cv2.imwrite(str(paths[name]), img)
    refs = {name: ImageRef(path) for name, path in paths.items()}
    pairs = [Pair(f"p-{name}", refs["map"], refs[name], 23.0) for name in ("b30", "sharp", "b12")]
    spec = "grief-star-brief+reblur"
    rows = {}
    for run in ("uncached", "computed", "from disk"):
        bench = Workbench(TaskSettings(cache_dir=None if run == "uncached" else str(tmp_path / "cache")))
        items = {ref.key: prepare_image(bench.aligner(spec), ref, bench.disk) for ref in refs.values()}
        assert all(isinstance(item, PreparedImage) for item in items.values())
        assert {item.source for item in items.values()} == {"disk" if run == "from disk" else "computed"}
        rows[run] = [(r.pair_id, r.estimate) for r in compare_chunk(bench, spec, "ds", pairs, items)]
    assert rows["uncached"] == rows["computed"] == rows["from disk"]
    expected = [
        make_method(spec).align(map_img, cv2.imread(str(paths[n]), cv2.IMREAD_GRAYSCALE)).shift for n in ("b30", "sharp", "b12")
    ]
    assert [shift for _, shift in rows["uncached"]] == expected
    # four images, each stored once under +reblur and once under the plain base method: nothing blurred was stored
    assert len([f for f in (tmp_path / "cache").rglob("*") if f.suffix in (".pkl", ".npy")]) == 2 * len(refs)


def test_inside_a_fusion_and_bad_parameters():
    fused = make_method("fuse:members=grief-star-brief&reblur|grief-star-brief")
    assert isinstance(fused.members[0], ReblurAligner)
    with pytest.raises(ConfigError, match="min_length"):
        make_method("grief-star-brief+reblur:min_length=-1")
    with pytest.raises(ConfigError, match="max_length"):
        make_method("grief-star-brief+reblur:max_length=1")
    with pytest.raises(ConfigError, match="uint8"):
        reduced_linear(np.zeros((10, 10), np.float32))
