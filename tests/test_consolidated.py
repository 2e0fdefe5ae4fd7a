"""The thesis "Consolidated" layout preset."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest

from conftest import textured_image
from tralign.datasets import detect_loader, open_dataset, sample_path
from tralign.errors import ConfigError, DataError

HEADER = "traversal,position,displacement,condition,uncertain\n"


def make_layout(root: Path, rows: list[str], header: str = HEADER) -> Path:
    for line in rows:
        traversal, position = line.split(",")[:2]
        folder = root / "images" / traversal
        folder.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(folder / f"{int(position):03d}.jpg"), textured_image(width=96, height=60, seed=int(position)))
    (root / "consolidated.csv").write_text(header + "\n".join(rows) + "\n")
    return root


ROWS = [
    "A000,0,0,day,0",
    "A000,1,10,day,0",
    "A001,0,25,night,0",
    "A001,1,-5,night,1",
    "A002,0,3,transition,false",
    "A002,1,12,transition,",
]


def test_detected_and_pairs_follow_the_reference(tmp_path: Path) -> None:
    root = make_layout(tmp_path / "cons", ROWS)
    assert detect_loader(root) == "consolidated"
    assert detect_loader(root / "consolidated.csv") == "consolidated"
    ds = open_dataset(root)
    by_id = {p.id: p for p in ds}
    assert set(by_id) == {"A000-A001/000", "A000-A002/000", "A000-A002/001"}  # A001/1 uncertain: left out
    assert by_id["A000-A001/000"].gt_shift == 25 and by_id["A000-A001/000"].condition == "night"
    assert by_id["A000-A002/001"].gt_shift == 2  # 12 - 10: gt = d_live - d_map
    assert by_id["A000-A002/001"].map_image.path.name == "001.jpg"
    assert by_id["A000-A002/001"].map_image.path.parent.name == "A000"
    assert not ds.problems


def test_uncertain_on_request_and_other_reference(tmp_path: Path) -> None:
    root = make_layout(tmp_path / "cons", ROWS)
    ds = open_dataset(root, include_uncertain=True)
    tagged = [p for p in ds if "uncertain" in p.tags]
    assert [p.id for p in tagged] == ["A000-A001/001"] and tagged[0].gt_shift == -15
    ds2 = open_dataset(root, reference="A002")
    assert {p.id for p in ds2} == {"A002-A000/000", "A002-A000/001", "A002-A001/000"}
    with pytest.raises(ConfigError, match="A009"):
        open_dataset(root, reference="A009")


def test_bad_rows_are_reported_with_lines(tmp_path: Path) -> None:
    root = make_layout(tmp_path / "cons", ROWS)
    text = (root / "consolidated.csv").read_text()
    text += "A003,0,abc,day,0\nA003,x,1,day,0\nA004,0,1,day,maybe\nA005,0,1,day,0\nA000,0,1,day,0\n"
    (root / "consolidated.csv").write_text(text)
    ds = open_dataset(root)
    lines = sorted(p.line for p in ds.problems)
    assert lines == [8, 9, 10, 11, 12]
    messages = " | ".join(str(p) for p in ds.problems)
    assert "not a number" in messages and "not an integer" in messages and "no image" in messages and "already given" in messages
    assert len(ds) == 3  # the good pairs still load


def test_a_position_too_large_to_store_is_a_bad_row(tmp_path: Path) -> None:
    # it loaded, then writing the run's results failed with OverflowError
    root = make_layout(tmp_path / "cons", ROWS)
    with (root / "consolidated.csv").open("a") as f:
        f.write(f"A001,{10**26},1,day,0\n")
    ds = open_dataset(root)
    assert [(p.line, "too large" in p.message) for p in ds.problems] == [(8, True)] and len(ds) == 3


def test_missing_columns_is_an_error(tmp_path: Path) -> None:
    root = tmp_path / "cons"
    root.mkdir()
    (root / "consolidated.csv").write_text("traversal,displacement\nA000,1\n")
    with pytest.raises(DataError, match="cannot tell"):
        detect_loader(root)
    with pytest.raises(DataError, match="position"):
        open_dataset(root, loader="consolidated")


def test_does_not_claim_grief_folders_or_manifests(tmp_path: Path) -> None:
    assert detect_loader(sample_path()) == "grief-seasons"
    manifest = tmp_path / "m.csv"
    manifest.write_text("map,live,gt\n")
    assert detect_loader(manifest) == "manifest"


def test_real_grief_folders_not_claimed(data_root: Path) -> None:
    assert detect_loader(data_root / "michigan") == "grief-places"
    assert detect_loader(data_root / "stromovka") == "grief-seasons"


def test_a_row_with_more_values_than_the_header_is_a_bad_row(tmp_path: Path) -> None:
    """Before: an unquoted decimal comma (A001,1,12,5) loaded as a displacement of 12, the 5
    dropped without a word, and the pair's ground truth was off by half a pixel."""
    root = make_layout(
        tmp_path / "cons", ["A000,0,0", "A000,1,10", "A001,0,25", "A001,1,12,5"], header="traversal,position,displacement\n"
    )
    ds = open_dataset(root)
    assert [(p.id, p.gt_shift) for p in ds] == [("A000-A001/000", 25)]
    assert [(p.line, "4 values, the header has 3 columns" in p.message) for p in ds.problems] == [(5, True)]
