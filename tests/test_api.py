"""The streaming API: set_map once, align per frame; input checks at the boundary; maps of places."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

import tralign
from conftest import shifted_pair
from tralign.api import Map, StreamingAligner, check_image
from tralign.datasets import sample_path
from tralign.errors import ConfigError, DataError
from tralign.methods.base import Aligner
from tralign.types import Estimate


@pytest.mark.parametrize("shift", [-70, 35])
def test_set_map_once_then_align_frames(texture: np.ndarray, shift: int) -> None:
    a = tralign.load_method("star-brief")
    map_img, live = shifted_pair(shift, base=texture)
    a.set_map(map_img)
    for frame in (live, cv2.cvtColor(live, cv2.COLOR_GRAY2BGR)):  # colour frames are converted for a grayscale method
        est = a.align(frame)
        assert est.found and est.shift == pytest.approx(shift, abs=2)
    assert a.align(live).shift == pytest.approx(tralign.align(map_img, live, "star-brief").shift)


def test_align_before_set_map_says_what_to_do(texture: np.ndarray) -> None:
    with pytest.raises(ConfigError, match="set_map"):
        tralign.load_method("star-brief").align(texture[:, :1024])


@pytest.mark.parametrize(
    "bad, message",
    [
        (lambda img: img.astype(np.float64) / 255, r"uint8, not float64 \(for a float image in \[0, 1\]"),
        (lambda img: img.astype(np.uint16) * 256, r"uint8, not uint16"),
        (lambda img: np.stack([img] * 2, axis=2), r"grayscale \(H, W\) or BGR"),
        (lambda img: img[:8, :8], r"smaller than"),
        (lambda img: img.tolist(), r"numpy array, not list"),
    ],
)
def test_bad_images_get_clear_errors(texture: np.ndarray, bad, message: str) -> None:
    map_img, live = shifted_pair(10, base=texture)
    a = tralign.load_method("star-brief")
    a.set_map(map_img)
    with pytest.raises(DataError, match=message):
        a.align(bad(live))
    with pytest.raises(DataError, match=message):
        tralign.align(map_img, bad(live), method="star-brief")


@pytest.mark.parametrize("spec", [None, 12, ["sift"]])
def test_a_spec_that_is_not_text_is_a_config_error(texture: np.ndarray, spec) -> None:
    # load_method(None) (a config's missing key) was AttributeError: 'NoneType' object has no
    # attribute 'split'; tralign.align(..., method=["sift"]) TypeError: unhashable type: 'list'
    img = texture[:64, :64]
    with pytest.raises(ConfigError, match="a method spec is text"):
        tralign.load_method(spec)
    with pytest.raises(ConfigError, match="a method spec is text"):
        tralign.align(img, img, method=spec)


@pytest.mark.parametrize("depth", [9, 5000])
def test_a_spec_nested_too_deep_is_a_config_error_not_a_recursion_error(depth: int) -> None:
    # each multi:inner= was built before its inner method was checked: RecursionError at ~300 levels
    for spec in ("multi:inner=" * depth + "ncc", "multi:inner=fuse:members=" * depth + "ncc"):
        with pytest.raises(ConfigError, match="nests methods more than 8 deep") as err:
            tralign.load_method(spec)
        assert len(str(err.value)) < 3000  # the spec is cut in the message, not repeated whole at every level
    assert tralign.load_method("multi:inner=fuse:members=ncc|orb").method.name.startswith("multi")  # nesting in use builds


def test_size_mismatch_is_an_error_not_a_wrong_shift(texture: np.ndarray) -> None:
    map_img, live = shifted_pair(10, base=texture)
    a = tralign.load_method("star-brief")
    a.set_map(map_img)
    with pytest.raises(DataError, match="live image is 900x384 px but the map image is 1024x384"):
        a.align(live[:, :900])
    with pytest.raises(DataError, match="900x384"):
        tralign.align(map_img, live[:, :900], method="star-brief")


def test_a_map_prepared_by_another_method_is_refused(texture: np.ndarray) -> None:
    # star-brief's features in a grief-star-brief aligner gave a shift from the wrong feature set
    # (28.02 px instead of 27.52 on a sample pair); other pairs an AttributeError or OpenCV assertion
    map_img, live = shifted_pair(10, base=texture)
    fast, robust = tralign.load_method("star-brief"), tralign.load_method("grief-star-brief")
    with pytest.raises(ConfigError, match="prepared by 'star-brief'; this aligner is 'grief-star-brief'"):
        robust.use_map(fast.prepare_map(map_img))
    with pytest.raises(ConfigError, match="takes a PreparedMap"):
        robust.use_map(map_img)
    other = tralign.load_method("star-brief")  # one aligner per thread may share the prepared places
    other.use_map(fast.prepare_map(map_img))
    assert other.align(live).shift == pytest.approx(10, abs=2)


def test_a_prepared_map_keeps_its_image_when_the_caller_reuses_the_buffer(texture: np.ndarray) -> None:
    # +mimic (and the default fuse's XFeat members) keep the map image to re-tone it for a glared
    # frame: a grey map buffer overwritten after prepare_map (a camera loop's reused frame) changed
    # the kept PreparedMap, and the next glared frame got no estimate (40.0 px before the overwrite)
    map_img, live = shifted_pair(40, base=texture)
    glared = np.clip(live.astype(int) * 2 + 30, 0, 255).astype(np.uint8)
    for spec in ("star-brief+mimic", "multi:inner=star-brief&mimic,k=0"):
        a = tralign.load_method(spec)
        buffer = map_img.copy()
        a.use_map(a.prepare_map(buffer) if spec.startswith("star") else a.prepare_place(Map.from_images([buffer]).at(0)))
        before = a.align(glared)
        assert before.shift == pytest.approx(40, abs=2)
        buffer[:] = 0
        assert a.align(glared).shift == before.shift


def test_single_channel_and_bgra_are_converted(texture: np.ndarray) -> None:
    img = texture[:, :200]
    assert check_image(img[:, :, None]).shape == img.shape
    bgra = cv2.cvtColor(img, cv2.COLOR_GRAY2BGRA)
    assert check_image(bgra).shape == (*img.shape, 3)


def test_concurrent_use_gives_the_sequential_answers(texture: np.ndarray) -> None:
    a = tralign.load_method("star-brief")
    map_img, _ = shifted_pair(0, base=texture)
    a.set_map(map_img)
    lives = {s: shifted_pair(s, base=texture)[1] for s in (-40, -10, 20, 50)}
    results: dict[int, float | None] = {}
    threads = [threading.Thread(target=lambda s=s: results.__setitem__(s, a.align(lives[s]).shift)) for s in lives]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(results[s] == pytest.approx(s, abs=2) for s in lives)


def test_map_at_picks_the_nearest_place() -> None:
    m = Map.from_folder(sample_path(), spacing_m=0.5)  # season_00, images 0, 10, ... 90
    assert len(m) == 10 and m.at(-3).distance == 0 and m.at(1e9).distance == 45.0
    assert m.at(7.4).distance == 5.0 and m.at(7.6).distance == 10.0
    assert m.at(7.5).distance == 5.0  # ties go to the earlier place
    assert m.at(12).path.name == "000000020.jpg"
    assert Map.from_folder(sample_path(), traversal="season_01").at(0).path.parent.name == "season_01"


def test_map_at_with_k_gives_the_neighbourhood() -> None:
    m = Map.from_folder(sample_path(), spacing_m=0.5)
    plain = m.at(12)
    assert plain is m.places[2] and plain.neighbours == ()  # current callers: the place itself
    around = m.at(12, k=2)
    assert around.index == 2 and around.distance == plain.distance and around.path == plain.path
    assert [(s, p.index) for s, p in around.neighbours] == [(-1, 1), (1, 3), (-2, 0), (2, 4)]
    assert [s for s, _ in m.at(0, k=2).neighbours] == [1, 2]  # the start has no places before it
    assert m.at(12, k=2).experiences is plain.experiences  # one list: an experience added shows in both


def test_neighbourhood_arguments_are_checked() -> None:
    m = Map.from_folder(sample_path(), spacing_m=0.5)
    # the last place came with place 0 (the start of the path) as its neighbour +1
    with pytest.raises(DataError, match=r"place index -1 is not one of this map's 0..9"):
        m.neighbourhood(-1, 1)
    for bad in (1.7, -1, "2", float("inf"), True):  # 1.7 was taken as 1, -1 as 0, "2" a TypeError
        with pytest.raises(ConfigError, match=r"k .* must be a whole number >= 0"):
            m.at(12, k=bad)
    assert [s for s, _ in m.at(12, k=np.int64(1)).neighbours] == [-1, 1] and m.at(12, k=0) is m.places[2]


@pytest.mark.timeout(60)
def test_a_huge_k_gives_every_place_at_once() -> None:
    # a multi spec's k=1e18 (the controller passes it here) looped 2e18 times
    m = Map.from_folder(sample_path(), spacing_m=0.5)
    assert m.neighbourhood(2, 10**18).neighbours == m.neighbourhood(2, len(m.places)).neighbours
    assert len(m.neighbourhood(2, 10**18).neighbours) == len(m.places) - 1


def test_a_neighbour_map_frame_chains_to_the_taught_one(texture: np.ndarray) -> None:
    """Map frames 40 px apart along a panorama: each neighbour's offset is estimated against the taught frame."""
    frames = [shifted_pair(-40 * i, base=texture)[1] for i in range(3)]  # x_frame_i - x_frame_0 = -40 i
    m = Map.from_images(frames, spacing_m=1.0)
    _, live = shifted_pair(-40 + 17, base=texture)  # 17 px right of frame 1
    aligner = tralign.load_method("multi:inner=grief-star-brief,k=1")
    aligner.use_map(aligner.prepare_place(m.at(1.0, k=1)))
    est = aligner.align(live)
    assert est.shift == pytest.approx(17, abs=1.5) and est.info["agreement"] == 1.0
    views = {v["label"]: v for v in est.info["views"]}
    assert views["-1"]["offset"] == pytest.approx(40, abs=1.5) and views["+1"]["offset"] == pytest.approx(-40, abs=1.5)
    assert views["-1"]["weight"] < views["taught"]["weight"]  # a neighbour weighs neighbour_weight ** steps


def test_map_from_distance_named_images(tmp_path: Path, texture: np.ndarray) -> None:
    for d in ("0.0", "2.5", "5.0"):
        cv2.imwrite(str(tmp_path / f"{d}.png"), texture[:64, :64])
    (tmp_path / "notes.txt").write_text("ignored")
    m = Map.from_folder(tmp_path)
    assert [p.distance for p in m.places] == [0.0, 2.5, 5.0] and m.at(3.0).distance == 2.5
    assert m.at(3.0).load().shape == (64, 64)
    cv2.imwrite(str(tmp_path / "start.png"), texture[:64, :64])
    with pytest.raises(DataError, match=r"start.png: image name is not a distance"):
        Map.from_folder(tmp_path)


@pytest.mark.parametrize("distance", ["nan", "inf", "-1e400"])
def test_a_consolidated_map_row_of_a_non_finite_distance_names_its_line(tmp_path: Path, texture: np.ndarray, distance) -> None:
    # refused by Place, which named the image and not the file and line that hold the distance
    cv2.imwrite(str(tmp_path / "a.png"), texture[:64, :64])
    (tmp_path / "consolidated.csv").write_text(f"traversal,distance_m,image\nt,0,a.png\nt,{distance},a.png\n")
    with pytest.raises(DataError, match=rf"consolidated.csv:3: distance_m '{distance}' is not a finite number"):
        Map.from_folder(tmp_path)


def test_map_from_bearnav_folder(tmp_path: Path, texture: np.ndarray) -> None:
    for d in (0.0, 1.5):
        fs = cv2.FileStorage(str(tmp_path / f"route_{d:.3f}.yaml"), cv2.FILE_STORAGE_WRITE)
        fs.write("Image", cv2.cvtColor(texture[:48, :64], cv2.COLOR_GRAY2BGR))
        fs.release()
    m = Map.from_folder(tmp_path)
    assert [p.distance for p in m.places] == [0.0, 1.5] and m.at(1.0).load().shape == (48, 64)


def test_map_options_a_layout_does_not_use_are_refused(tmp_path: Path, texture: np.ndarray) -> None:
    # a season folder given itself is read as images named by metres: spacing_m=0.5 was ignored and
    # image 000000010 put at 10 m (5 m through its parent); traversal= was ignored too
    with pytest.raises(ConfigError, match="spacing_m applies to a GRIEF season folder"):
        Map.from_folder(sample_path() / "season_00", spacing_m=0.5)
    for d in ("0.0", "2.5"):
        cv2.imwrite(str(tmp_path / f"{d}.png"), texture[:64, :64])
    with pytest.raises(ConfigError, match="traversal='winter' does not apply"):
        Map.from_folder(tmp_path, traversal="winter")
    assert [p.distance for p in Map.from_folder(tmp_path).places] == [0.0, 2.5]
    assert Map.from_folder(sample_path(), spacing_m=0.5).at(12).path.name == "000000020.jpg"
    # from_images: spacing 0 put every place at 0 m (at() always gave the first one)
    for bad in (0, -1.0, float("nan"), True):
        with pytest.raises(ConfigError, match="spacing_m must be"):
            Map.from_images([texture[:64, :64]] * 2, spacing_m=bad)


def test_reprs_of_the_public_objects_are_short_and_say_what_they_hold(texture: np.ndarray) -> None:
    # print(est) was 13,000 characters for star-brief (every match index, inlier flag and vote
    # offset), print(dataset) listed every pair (30 MB at 100,000 pairs), a PreparedMap all its
    # features, and a Map was "<tralign.api.Map object at 0x...>"
    from tralign.datasets import open_dataset

    map_img, live = shifted_pair(40, base=texture)
    for spec in ("star-brief", "ncc"):
        est = tralign.align(map_img, live, method=spec)
        text = repr(est)
        assert len(text) < 600 and text.startswith(f"Estimate(shift={est.shift!r}, confidence={est.confidence!r}")
        assert str(est) == text and "<array (" in text
    assert len(est.curve[0]) > 100  # the fields still hold the full arrays
    ds = open_dataset(sample_path())
    assert repr(ds).startswith("Dataset(name='stromovka', loader='grief-seasons', pairs=10,") and len(repr(ds)) < 400
    a = tralign.load_method("star-brief")
    assert repr(a.prepare_map(map_img)) == "PreparedMap(shape=(384, 1024), method='star-brief')"
    assert repr(Map.from_images([map_img, map_img], spacing_m=0.5)) == "<tralign.Map 2 places at 0..0.5 m, 0 experiences>"


class _Answering(Aligner):
    """A method that answers ``shift`` on every pair (a method's numeric accident, when not finite)."""

    name, color = "answering", False

    def __init__(self, shift: float):
        self.shift = shift

    def config(self) -> dict[str, float]:
        return {"shift": self.shift}

    def prepare(self, img: np.ndarray) -> np.ndarray:
        return img

    def compare(self, map_prep: np.ndarray, live_prep: np.ndarray) -> Estimate:
        return Estimate(shift=self.shift, confidence=0.9)


@pytest.mark.parametrize("shift", [math.nan, math.inf, -math.inf])
def test_a_non_finite_shift_is_no_estimate(texture: np.ndarray, shift: float, monkeypatch: pytest.MonkeyPatch) -> None:
    # align() handed the robot the NaN: found was True and RepeatController turned by a NaN command
    a = StreamingAligner(_Answering(shift))
    a.set_map(texture[:64, :64])
    est = a.align(texture[:64, :64])
    assert est.shift is None and not est.found and "non-finite shift" in est.reason
    monkeypatch.setattr(tralign, "get_method", lambda spec: _Answering(shift))
    assert tralign.align(texture[:64, :64], texture[:64, :64], "ncc").shift is None
    zero = StreamingAligner(_Answering(0.0))
    zero.set_map(texture[:64, :64])
    assert zero.align(texture[:64, :64]).found  # an exact 0 px is an answer, not "no estimate"


def test_a_16_bit_image_is_refused_with_the_shift_for_its_sensors_bits(texture: np.ndarray, tmp_path: Path) -> None:
    """Before: the hint said ``img >> 8`` for every 16-bit image, which leaves a 12-bit camera's
    0..4095 as 0..15 grey levels; it now names the shift for a sensor of ``bits`` bits. A 16-bit
    image file is read as its top byte (``>> 8``, OpenCV's conversion), as docs/datasets.md says."""
    from conftest import twelve_bit
    from tralign.images.io import load_image

    map_img, live = shifted_pair(25, base=texture)
    sixteen = twelve_bit(live)
    with pytest.raises(DataError, match=r"uint8, not uint16 \(.*img >> \(bits - 8\).*>> 4 for 12-bit data in a 16-bit container"):
        tralign.align(map_img, sixteen, method="star-brief")
    bits = 12
    est = tralign.align(map_img, np.minimum(sixteen >> (bits - 8), 255).astype(np.uint8), method="star-brief")
    assert est.found and est.shift == pytest.approx(25, abs=2)
    cv2.imwrite(str(tmp_path / "twelve.png"), sixteen)
    cv2.imwrite(str(tmp_path / "twelve.tif"), sixteen)
    for name in ("twelve.png", "twelve.tif"):
        np.testing.assert_array_equal(load_image(tmp_path / name), sixteen >> 8)
        np.testing.assert_array_equal(load_image(tmp_path / name, color=True)[..., 1], sixteen >> 8)
