"""Loaders on small fixtures: pairs, ground-truth sign, and errors that name file and line."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tralign.datasets import detect_loader, open_dataset, sample_path
from tralign.errors import ConfigError, DataError


def _img(path: Path, value: int = 100) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((8, 16), value, np.uint8))


def _places(root: Path, angles: str, sessions: int = 3, places: int = 2) -> Path:
    for s in range(1, sessions + 1):
        for p in range(1, places + 1):
            _img(root / "images" / f"{s:02d}{p:02d}.png")
    (root / "ground_truth").mkdir(parents=True)
    (root / "ground_truth" / "angles.txt").write_text(angles)
    return root


def _seasons(root: Path, displacements: dict[str, str], places: int = 3) -> Path:
    for season, text in displacements.items():
        for i in range(places):
            _img(root / season / f"{i:09d}.jpg")
        (root / season / "displacements.txt").write_text(text)
    return root


def test_grief_places_all_pairs_and_sign(tmp_path):
    root = _places(tmp_path / "m", "0 10 -5\n0 -20 7 99\n")  # stray 4th value on row 2
    ds = open_dataset(root, protocol="all-pairs")
    assert ds.loader == "grief-places" and len(ds) == 2 * 3
    by_id = {p.id: p for p in ds}
    assert by_id["p01/s01-s02"].gt_shift == 10  # angle[live] - angle[map]
    assert by_id["p01/s02-s03"].gt_shift == -15
    assert by_id["p02/s01-s03"].gt_shift == 7
    assert any("using the first 3" in str(p) and ":2:" in str(p) for p in ds.problems)


def test_grief_places_first_session(tmp_path):
    ds = open_dataset(_places(tmp_path / "m", "0 10 -5\n0 -20 7\n"), protocol="first-session")
    assert sorted(p.id for p in ds) == ["p01/s01-s02", "p01/s01-s03", "p02/s01-s02", "p02/s01-s03"]


def test_grief_places_malformed_row_is_reported_with_line(tmp_path):
    ds = open_dataset(_places(tmp_path / "m", "0 10 -5\n0 x 7\n"))
    assert len(ds) == 3  # place 2 left out, place 1 kept
    problem = next(p for p in ds.problems if "non-numeric" in str(p))
    assert problem.line == 2 and problem.path.name == "angles.txt"


def test_grief_places_short_row_is_an_error(tmp_path):
    ds = open_dataset(_places(tmp_path / "m", "0 10\n0 -20 7\n"))
    assert any(p.line == 1 and "expected 3 values" in p.message for p in ds.problems)


def test_grief_places_column_is_the_session_number_when_a_session_is_missing(tmp_path):
    root = _places(tmp_path / "m", "0 10 20 30\n0 -1 -2 -3\n", sessions=4)
    for place in (1, 2):
        (root / "images" / f"03{place:02d}.png").unlink()  # session 03 gone: its column stays in angles.txt
    ds = open_dataset(root, protocol="all-pairs")
    by_id = {p.id: p.gt_shift for p in ds}
    assert by_id["p01/s01-s04"] == 30 and by_id["p01/s02-s04"] == 20 and by_id["p02/s01-s04"] == -3
    assert not ds.problems


def test_grief_seasons_reference_and_all_pairs(tmp_path):
    root = _seasons(
        tmp_path / "s", {"season_00": "0 0\n0 0\n0 0\n", "season_01": "5 1\n-7 0\n3 2\n", "season_02": "1 0\n2 0\n3 0\n"}
    )
    ref = open_dataset(root)
    assert ref.loader == "grief-seasons" and len(ref) == 6
    assert {p.id: p.gt_shift for p in ref}["season_00-season_01/000000001"] == -7
    allp = open_dataset(root, protocol="all-pairs")
    assert len(allp) == 9
    assert {p.id: p.gt_shift for p in allp}["season_01-season_02/000000000"] == 1 - 5
    assert open_dataset(root, reference="season_01").pairs[0].id.startswith("season_01-")


def test_grief_seasons_missing_image_and_bad_line(tmp_path):
    root = _seasons(tmp_path / "s", {"season_00": "0 0\n0 0\n0 0\n", "season_01": "5 1\n-7\n3 2\n"})
    (root / "season_01" / "000000002.jpg").unlink()
    ds = open_dataset(root)
    assert [p.id for p in ds] == ["season_00-season_01/000000000"]
    messages = [str(p) for p in ds.problems]
    assert any("displacements.txt:2" in m and "expected 2 values" in m for m in messages)
    assert any("000000002 missing in season_01" in m for m in messages)


def test_manifest_csv(tmp_path):
    _img(tmp_path / "a.png")
    _img(tmp_path / "b.png")
    (tmp_path / "pairs.csv").write_text(
        "map,live,gt,condition,sequence,position,tags\n"
        "a.png,b.png,12.5,night,t01,3,\n"
        "a.png,b.png,-4,day,t02,4,uncertain\n"
        "a.png,b.png,,day,t03,5,\n"
    )
    ds = open_dataset(tmp_path / "pairs.csv")
    assert ds.loader == "manifest" and len(ds) == 2  # 'uncertain' left out by default
    assert ds.pairs[0].gt_shift == 12.5 and ds.pairs[0].condition == "night" and ds.pairs[0].position == 3
    assert ds.pairs[1].gt_shift is None
    assert len(open_dataset(tmp_path / "pairs.csv", include_uncertain=True)) == 3


def test_manifest_yaml(tmp_path):
    _img(tmp_path / "x" / "a.png")
    (tmp_path / "m.yaml").write_text("pairs:\n  - {map: x/a.png, live: x/a.png, gt: 3, tags: [uncertain, blur]}\n")
    ds = open_dataset(tmp_path / "m.yaml", include_uncertain=True)
    assert ds.pairs[0].tags == ("uncertain", "blur")


def test_manifest_errors_name_the_line(tmp_path):
    _img(tmp_path / "root" / "a.png")
    _img(tmp_path / "outside.png")
    (tmp_path / "root" / "m.csv").write_text(
        "map,live,gt\na.png,a.png,1\na.png,missing.png,1\na.png,a.png,abc\n../outside.png,a.png,1\n"
    )
    ds = open_dataset(tmp_path / "root" / "m.csv")
    assert len(ds) == 1
    lines = {p.line: p.message for p in ds.problems}
    assert "not found" in lines[3] and "not a number" in lines[4] and "leaves the data-set root" in lines[5]


def test_manifest_wrong_column_count_is_reported_and_the_rest_load(tmp_path):
    _img(tmp_path / "a.png")
    (tmp_path / "m.csv").write_text("map,live,gt\na.png,a.png,1,extra\na.png,a.png,2\n")
    ds = open_dataset(tmp_path / "m.csv")
    assert len(ds) == 1 and [(p.line, p.message) for p in ds.problems] == [(2, "4 columns, header has 3")]


def test_unknown_layout_and_missing_path(tmp_path):
    with pytest.raises(DataError, match="cannot tell"):
        detect_loader(tmp_path)
    with pytest.raises(DataError, match="not found"):
        open_dataset(tmp_path / "nope")


def test_corrupt_image_error_names_the_file(tmp_path):
    from tralign.types import ImageRef

    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"not a jpeg")
    with pytest.raises(DataError, match=r"bad.jpg: cannot decode"):
        ImageRef(bad).load()


@pytest.mark.parametrize("crop", [(0, 0, -5, 10), (0, 0, 0, 10), (4, 4, 8, -2)])
def test_a_crop_of_no_or_negative_size_is_refused(tmp_path, crop):
    """(0, 0, -5, 10) gave a 10x(W-5) image (numpy's negative slice), (0, 0, 0, 10) an empty one."""
    from tralign.types import ImageRef

    path = tmp_path / "img.png"
    cv2.imwrite(str(path), np.full((20, 30), 9, np.uint8))
    with pytest.raises(DataError, match="outside image") as err:
        ImageRef(path, crop=crop).load()
    assert "img.png" in str(err.value)
    assert ImageRef(path, crop=(2, 3, 10, 5)).load().shape == (5, 10)


def test_bundled_sample_is_small_and_real():
    ds = open_dataset(sample_path())
    assert len(ds) == 10 and not ds.problems
    total = sum(p.stat().st_size for p in sample_path().rglob("*") if p.is_file())
    assert total < 5 * 2**20
    map_img, live_img = ds.pairs[0].load()
    assert map_img.shape == live_img.shape == (384, 1024)


def _twelve_bit_pairs(tmp_path: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    """A manifest of two 16-bit PNGs holding a 12-bit camera's frames of two textures (one colour)."""
    from conftest import textured_image, twelve_bit

    grey = textured_image(320, 96, seed=1)
    colour = np.dstack([textured_image(320, 96, seed=s) for s in (2, 3, 4)])
    assert cv2.imwrite(str(tmp_path / "a.png"), twelve_bit(grey))
    assert cv2.imwrite(str(tmp_path / "b.png"), twelve_bit(colour, seed=1))
    (tmp_path / "pairs.csv").write_text("map,live,gt\na.png,b.png,0\n")
    return tmp_path / "pairs.csv", grey, colour


def test_image_bits_read_a_twelve_bit_camera_from_sixteen_bit_files(tmp_path):
    from tralign.images.io import load_image

    manifest, grey, colour = _twelve_bit_pairs(tmp_path)
    assert np.array_equal(load_image(tmp_path / "a.png", bits=12), grey)  # value >> 4: the camera's top 8 bits
    assert np.array_equal(load_image(tmp_path / "b.png", color=True, bits=12), colour)
    # the default keeps the top byte of 16: 0..15, an image that is black
    assert load_image(tmp_path / "a.png").max() <= 15
    ds = open_dataset(manifest, image_bits=12)
    pair = ds.pairs[0]
    assert np.array_equal(pair.map_image.load(), grey) and ds.options["image_bits"] == 12
    assert pair.map_image.key != open_dataset(manifest).pairs[0].map_image.key  # other pixels, another cache key
    assert open_dataset(manifest, image_bits=16).pairs[0].map_image.key == str(tmp_path / "a.png")  # keys as before


def test_image_bits_leave_eight_bit_files_alone(tmp_path):
    from conftest import textured_image
    from tralign.images.io import load_image

    colour = np.dstack([textured_image(64, 32, seed=s) for s in (2, 3, 4)])
    assert cv2.imwrite(str(tmp_path / "a.png"), colour)
    for color in (False, True):
        assert np.array_equal(load_image(tmp_path / "a.png", color=color, bits=12), load_image(tmp_path / "a.png", color=color))
    with pytest.raises(ConfigError, match="bits must be a whole number of significant bits from 9 to 16"):
        load_image(tmp_path / "a.png", bits=8)


def test_image_bits_survive_synthetic_conditions_and_tracks(tmp_path):
    from tralign.datasets.conditions import with_condition
    from tralign.datasets.tracks import with_track

    manifest, grey, _ = _twelve_bit_pairs(tmp_path)
    ds = open_dataset(manifest, image_bits=12)
    night = with_condition(ds, "night", severity=0.9)
    assert night.pairs[0].live_image.bits == 12 and night.pairs[0].map_image.bits == 12
    (tmp_path / "pairs.csv").write_text("map,live,gt,position,sequence\na.png,a.png,0,0,t1\na.png,a.png,0,1,t1\n")
    track = with_track(open_dataset(tmp_path / "pairs.csv", image_bits=12), "sequence").track
    refs = [ref for group in track.groups.values() for ref in group.images]
    assert refs and all(ref.bits == 12 for ref in refs)
    assert np.array_equal(refs[0].load(), grey)
