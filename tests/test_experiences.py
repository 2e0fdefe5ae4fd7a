"""Experiences of a map on disk: round trip, what is refused, old maps unchanged, the robot API uses them."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

import tralign
from conftest import shifted_pair
from tralign.api import Map
from tralign.datasets.experiences import COLUMNS, INDEX
from tralign.errors import DataError


def _season_map(tmp_path: Path, texture: np.ndarray, n: int = 3) -> Path:
    root = tmp_path / "map"
    (root / "season_00").mkdir(parents=True)
    for i in range(n):
        img, _ = shifted_pair(0, base=np.roll(texture, 200 * i, axis=1))
        cv2.imwrite(str(root / "season_00" / f"{i:09d}.png"), img)
    return root


def test_a_map_with_experiences_round_trips_to_disk(tmp_path: Path, texture: np.ndarray) -> None:
    folder = _season_map(tmp_path, texture)
    map_ = Map.from_folder(folder)
    assert map_.traversal == "season_00" and all(not p.experiences for p in map_.places)  # an old map: none
    _, winter = shifted_pair(-31, base=texture)
    map_.add_experience(0, winter, -30.6, "winter", confidence=0.8, method="grief-star-brief")
    map_.add_experience(2, winter, 12.25, "winter")
    map_.add_experience(0, winter, 5.0, "dusk")
    index = map_.save_experiences()
    assert index == folder / "experiences" / INDEX
    text = index.read_text().splitlines()
    assert text[0] == ",".join(COLUMNS) and len(text) == 4  # a header a human can read, one row each

    again = Map.from_folder(folder)
    got = {(p.index, e.label): e for p in again.places for e in p.experiences}
    assert sorted(got) == [(0, "dusk"), (0, "winter"), (2, "winter")]
    assert got[(0, "winter")].offset == -30.6 and got[(0, "winter")].confidence == 0.8
    assert got[(0, "winter")].method == "grief-star-brief" and got[(2, "winter")].confidence is None
    assert np.array_equal(got[(0, "winter")].load(), winter)  # PNG: lossless
    assert (folder / "experiences" / "winter" / "000002.png").is_file()
    # saving again (nothing new) rewrites the same index; another traversal's map sees none
    again.save_experiences()
    assert index.read_text().splitlines() == text
    (folder / "season_01").mkdir()
    cv2.imwrite(str(folder / "season_01" / "000000000.png"), winter)
    assert not Map.from_folder(folder, traversal="season_01").places[0].experiences


@pytest.mark.parametrize("offset", [None, float("nan"), float("inf")])
def test_an_experience_needs_a_finite_estimate(tmp_path: Path, texture: np.ndarray, offset) -> None:
    map_ = Map.from_folder(_season_map(tmp_path, texture))
    with pytest.raises(DataError, match="offset"):
        map_.add_experience(0, texture[:, :1024].copy(), offset, "x")


@pytest.mark.parametrize("offset", [1e308, -1e308, 1024.0, -1024.0, 5000.0])
def test_an_offset_of_no_overlap_is_refused(tmp_path: Path, texture: np.ndarray, offset: float) -> None:
    """|offset| >= the image width: the experience and the taught image share no column, so no
    method aligned one against the other (1e308 was accepted, and its view's evidence fell off the
    fused axis silently while its weight still halved every estimate's confidence)."""
    map_ = Map.from_folder(_season_map(tmp_path, texture))
    with pytest.raises(DataError, match=r"offset .* no column in common with the 1024 px wide"):
        map_.add_experience(0, texture[:, :1024].copy(), offset, "x")
    assert not map_.places[0].experiences
    map_.add_experience(0, texture[:, :1024].copy(), -1023.5, "x")  # still one column in common


def test_bad_labels_places_and_duplicates_are_refused(tmp_path: Path, texture: np.ndarray) -> None:
    map_ = Map.from_folder(_season_map(tmp_path, texture))
    img = texture[:, :1024].copy()
    with pytest.raises(DataError, match="label"):
        map_.add_experience(0, img, 1.0, "../escape")
    with pytest.raises(DataError, match="not in the map"):
        map_.add_experience(7, img, 1.0, "x")
    map_.add_experience(1, img, 1.0, "x")
    with pytest.raises(DataError, match="already has"):
        map_.add_experience(1, img, 2.0, "x")
    with pytest.raises(tralign.errors.ConfigError, match="name the folder"):
        Map.from_images([img]).save_experiences()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda row: row.replace(",12.25,", ",twelve,"), "offset_px 'twelve' is not a number"),
        (lambda row: row.replace(",12.25,", ",,"), "offset_px is empty"),
        # finite but beyond the image: was accepted (a view whose evidence never reached the fused axis)
        (lambda row: row.replace(",12.25,", ",1e308,"), "offset_px 1e308 .* no column in common with the 1024 px wide"),
        (lambda row: row.replace(",12.25,", ",-1024,"), "offset_px -1024 .* no column in common"),
        (lambda row: row.replace("season_00,2,2.0", "season_00,9,2.0"), "place 9 is not in the map"),
        (lambda row: row.replace("season_00,2,2.0", "season_00,2,2.5"), "does not match place 2"),
        (lambda row: row.replace("000002.png", "missing.png"), "not found"),
        # a cut or a longer row (the cut one was a TypeError traceback: int(None))
        (lambda row: row.split(",")[0], "1 values where the header has 9"),
        (lambda row: row + ",x", "10 values where the header has 9"),
        # an index pointing at a file anywhere else: the map read it, and a save re-encoded it
        (lambda row: row.replace("experiences/winter/000002.png", "/etc/hostname"), "outside the map folder"),
        (lambda row: row.replace("experiences/winter/000002.png", "../../map/experiences/winter/000002.png"), "outside"),
        # int() took these as places 2, 20 and 2
        (lambda row: row.replace("season_00,2,2.0", "season_00, 2,2.0"), "place ' 2' is not a whole number"),
        (lambda row: row.replace("season_00,2,2.0", "season_00,2_0,2.0"), "place '2_0' is not a whole number"),
        (lambda row: row.replace("season_00,2,2.0", "season_00,\u0662,2.0"), "is not a whole number"),
        # over csv's field limit: a _csv.Error traceback before
        (lambda row: row.replace(",winter,", f",winter-{'x' * 200_000},"), "not a CSV index: field larger"),
    ],
)
def test_a_bad_index_row_names_the_file_and_line(tmp_path: Path, texture: np.ndarray, change, message: str) -> None:
    folder = _season_map(tmp_path, texture)
    map_ = Map.from_folder(folder)
    map_.add_experience(2, texture[:, :1024].copy(), 12.25, "winter")
    index = map_.save_experiences()
    header, row = index.read_text().splitlines()
    index.write_text(f"{header}\n{change(row)}\n")
    with pytest.raises(DataError, match=message) as err:
        Map.from_folder(folder)
    assert f"{index}:2" in str(err.value)


def test_an_index_row_of_a_label_the_place_already_has_is_refused(tmp_path: Path, texture: np.ndarray) -> None:
    folder = _season_map(tmp_path, texture)
    map_ = Map.from_folder(folder)
    map_.add_experience(2, texture[:, :1024].copy(), 12.25, "winter")
    index = map_.save_experiences()
    header, row = index.read_text().splitlines()
    index.write_text(f"{header}\n{row}\n{row.replace(',12.25,', ',13.0,')}\n")  # loaded as two views before
    with pytest.raises(DataError, match="place 2 already has an experience 'winter'") as err:
        Map.from_folder(folder)
    assert f"{index}:3:" in str(err.value)


@pytest.mark.parametrize("kind", ["folder", "fifo", "dangling link", "link to /dev/zero"])
def test_an_index_that_is_not_a_file_is_refused_not_replaced(tmp_path: Path, texture: np.ndarray, kind: str) -> None:
    """It read as "no experiences", and the next save replaced the user's entry with a new index."""
    folder = _season_map(tmp_path, texture)
    index = folder / "experiences" / INDEX
    index.parent.mkdir()
    {
        "folder": lambda: index.mkdir(),
        "fifo": lambda: os.mkfifo(index),
        "dangling link": lambda: index.symlink_to(tmp_path / "nowhere.csv"),
        "link to /dev/zero": lambda: index.symlink_to("/dev/zero"),
    }[kind]()
    with pytest.raises(DataError, match="not a regular file") as err:
        Map.from_folder(folder)
    assert str(index) in str(err.value)
    map_ = Map.from_folder(folder / "season_00")  # the same images read as a map of their own: save into folder
    map_.traversal = "season_00"
    map_.add_experience(0, texture[:, :1024].copy(), 1.0, "x")
    with pytest.raises(DataError, match="not a regular file"):
        map_.save_experiences(folder)
    assert os.path.lexists(index) and not index.is_file()  # still the user's entry


def test_a_save_that_cannot_write_is_an_error_naming_the_path(tmp_path: Path, texture: np.ndarray) -> None:
    folder = _season_map(tmp_path, texture)
    map_ = Map.from_folder(folder)
    map_.add_experience(0, texture[:, :1024].copy(), 1.0, "winter")
    (folder / "experiences").write_text("a file of the user's")  # FileExistsError traceback before
    with pytest.raises(DataError, match="cannot save the experiences") as err:
        map_.save_experiences()
    assert str(folder / "experiences") in str(err.value)
    assert (folder / "experiences").read_text() == "a file of the user's"


def test_a_bad_index_row_after_blank_lines_names_its_own_line(tmp_path: Path, texture: np.ndarray) -> None:
    folder = _season_map(tmp_path, texture)
    map_ = Map.from_folder(folder)
    map_.add_experience(2, texture[:, :1024].copy(), 12.25, "winter")
    index = map_.save_experiences()
    header, row = index.read_text().splitlines()
    index.write_text(f"{header}\n\n{row}\n\n{row.replace(',12.25,', ',twelve,')}\n")
    with pytest.raises(DataError, match="twelve") as err:
        Map.from_folder(folder)
    assert f"{index}:5:" in str(err.value)  # was :3: (rows counted, blank lines not)


@pytest.mark.parametrize("live_shift", [-24, 37])
def test_the_robot_api_aligns_with_the_experiences(tmp_path: Path, texture: np.ndarray, live_shift: int) -> None:
    """A place whose experience is known to be 50 px right: the experience chains to the taught frame."""
    folder = _season_map(tmp_path, texture, n=1)
    map_ = Map.from_folder(folder)
    _, exp = shifted_pair(50, base=texture)
    map_.add_experience(0, exp, 50.0, "later")
    _, live = shifted_pair(live_shift, base=texture)
    aligner = tralign.load_method("multi:inner=grief-star-brief")
    aligner.use_map(aligner.prepare_place(map_.at(0.0)))
    est = aligner.align(live)
    assert est.shift == pytest.approx(live_shift, abs=1.5)
    assert [v["kind"] for v in est.info["views"]] == ["taught", "experience"]
    # a plain method ignores experiences: its prepared place is the taught image alone
    plain = tralign.load_method("grief-star-brief")
    plain.use_map(plain.prepare_place(map_.at(0.0)))
    assert plain.align(live).shift == pytest.approx(est.info["views"][0]["shift"], abs=1e-9)


def test_an_experience_of_another_size_is_refused(tmp_path: Path, texture: np.ndarray) -> None:
    map_ = Map.from_folder(_season_map(tmp_path, texture, n=1))
    map_.add_experience(0, texture[:200, :600].copy(), 3.0, "small")
    aligner = tralign.load_method("multi")
    with pytest.raises(DataError, match="the map image is"):
        aligner.prepare_place(map_.places[0])


def test_a_save_that_fails_halfway_leaves_the_previous_index(tmp_path: Path, texture: np.ndarray, monkeypatch) -> None:
    folder = _season_map(tmp_path, texture)
    map_ = Map.from_folder(folder)
    _, winter = shifted_pair(-31, base=texture)
    map_.add_experience(0, winter, -30.6, "winter")
    index = map_.save_experiences()
    before = index.read_bytes()
    map_.add_experience(1, winter, 4.0, "dusk")
    real_replace = os.replace  # the atomic writes rename with it

    def crash_on_the_index(src, dst):
        if Path(dst).name == INDEX:
            raise OSError("disk full")  # the images are written, the index is not
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", crash_on_the_index)
    with pytest.raises(DataError, match="cannot save the experiences: disk full"):  # an error, not a traceback
        map_.save_experiences()
    assert index.read_bytes() == before  # never half a file: the old index, whole
    assert (folder / "experiences" / "dusk" / "000001.png").is_file()  # an image no index names yet is harmless
    again = Map.from_folder(folder)
    assert [(p.index, e.label) for p in again.places for e in p.experiences] == [(0, "winter")]


def test_two_traversals_keep_their_own_image_of_one_label_and_place(tmp_path: Path) -> None:
    """Before: both traversals' experience ``winter`` at place 1 was written to
    experiences/winter/000001.png, so saving b's overwrote a's image (a's row then named b's)."""
    folder = tmp_path / "map"
    lines = ["traversal,position,image,distance_m"]
    for traversal in ("a", "b"):
        (folder / "images" / traversal).mkdir(parents=True)
        for i in range(2):
            cv2.imwrite(str(folder / "images" / traversal / f"{i}.png"), np.full((32, 48), 100, np.uint8))
            lines.append(f"{traversal},{i},images/{traversal}/{i}.png,{i * 0.5}")
    (folder / "consolidated.csv").write_text("\n".join(lines) + "\n")
    for traversal, grey, offset in (("a", 10, 3.0), ("b", 200, -7.0)):
        map_ = Map.from_folder(folder, traversal=traversal)
        map_.add_experience(1, np.full((32, 48), grey, np.uint8), offset, "winter")
        map_.save_experiences()
    for _ in range(2):  # and again after saving each traversal once more (nothing moves)
        for traversal, grey, offset in (("a", 10, 3.0), ("b", 200, -7.0)):
            (exp,) = Map.from_folder(folder, traversal=traversal).places[1].experiences
            assert exp.offset == offset and int(exp.load().mean()) == grey
            Map.from_folder(folder, traversal=traversal).save_experiences()
    assert (folder / "experiences" / "winter" / "000001.png").is_file()  # the first keeps the plain name


def test_an_experience_place_must_be_an_index_or_a_place(tmp_path: Path, texture: np.ndarray) -> None:
    """Before: add_experience(1.7, ...) went to place 1 and add_experience(True, ...) to place 1, silently."""
    map_ = Map.from_folder(_season_map(tmp_path, texture))
    img = texture[:384, :1024].copy()
    for place in (1.7, 2.0, True, "1"):
        with pytest.raises(DataError, match="place index"):
            map_.add_experience(place, img, 1.0, "x")
    map_.add_experience(np.int64(1), img, 1.0, "x")
    map_.add_experience(map_.at(2.2), img, 1.0, "x")
    assert [len(p.experiences) for p in map_.places] == [0, 1, 1]


def test_an_experience_keeps_the_frame_as_it_was_added(tmp_path: Path, texture: np.ndarray) -> None:
    # the image was kept by reference: a camera loop writing its next frame into the same buffer
    # before save_experiences() saved that frame (here: all zeros) under the first frame's offset
    map_ = Map.from_folder(_season_map(tmp_path, texture))
    _, frame = shifted_pair(-31, base=texture)
    added = frame.copy()
    map_.add_experience(1, frame, -30.6, "winter")
    frame[:] = 0
    map_.save_experiences()
    (exp,) = Map.from_folder(tmp_path / "map").places[1].experiences
    assert np.array_equal(exp.load(), added)
