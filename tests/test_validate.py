"""``tralign validate`` on good and broken data sets."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import pytest
from typer.testing import CliRunner

from conftest import textured_image
from tralign.cli.main import app
from tralign.cli.validate import validate_dataset
from tralign.datasets import open_dataset, sample_path

runner = CliRunner()


@pytest.fixture
def broken_seasons(tmp_path: Path) -> Path:
    root = tmp_path / "broken"
    shutil.copytree(sample_path(), root)
    (root / "season_01" / "000000020.jpg").write_bytes(b"\xff\xd8 not really a jpeg")
    (root / "season_01" / "000000050.jpg").unlink()
    lines = (root / "season_01" / "displacements.txt").read_text().splitlines()
    lines[3] = "12 abc"
    (root / "season_01" / "displacements.txt").write_text("\n".join(lines) + "\n")
    return root


def test_sample_is_valid() -> None:
    result = runner.invoke(app, ["validate", str(sample_path())])
    assert result.exit_code == 0, result.output
    report = validate_dataset(open_dataset(sample_path()))
    assert report.ok and report.images == 20 and report.sizes == {(1024, 384): 20} and report.missing_gt == 0


def test_broken_seasons_are_reported(broken_seasons: Path) -> None:
    report = validate_dataset(open_dataset(broken_seasons))
    text = "\n".join(report.errors)
    assert not report.ok
    assert "000000020.jpg" in text and "cannot decode" in text
    assert "000000050 missing" in text
    assert "displacements.txt:4" in text and "non-numeric" in text
    result = runner.invoke(app, ["validate", str(broken_seasons)])
    assert result.exit_code == 1
    flat = result.output.replace("\n", "")  # rich wraps long paths
    assert "000000020.jpg: cannot decode" in flat and "3 error(s)" in flat


def test_sizes_and_ground_truth(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "a.png"), textured_image(width=80, height=40))
    cv2.imwrite(str(tmp_path / "b.png"), textured_image(width=90, height=40))
    manifest = tmp_path / "pairs.csv"
    manifest.write_text("map,live,gt\na.png,a.png,1\na.png,b.png,\n")
    report = validate_dataset(open_dataset(manifest))
    text = "\n".join(report.errors)
    assert "map and live sizes differ" in text and "80x40" in text and "90x40" in text
    assert "ground truth incomplete: 1 of 2" in text
    assert any("2 different image sizes" in w for w in report.warnings)


def test_unloadable_is_an_error(tmp_path: Path) -> None:
    manifest = tmp_path / "pairs.csv"
    manifest.write_text("left,right\n")
    result = runner.invoke(app, ["validate", str(manifest)])
    assert result.exit_code == 1 and "lacks column" in result.output


def _mydata(tmp_path: Path, name: str = "pairs.csv") -> Path:
    """The README's "your own images" folder: images and a pairs.csv beside them."""
    folder = tmp_path / "mydata"
    shutil.copytree(sample_path(), folder / "images")
    rows = [f"images/season_00/{i:09d}.jpg,images/season_01/{i:09d}.jpg,0,winter" for i in (0, 10, 20)]
    (folder / name).write_text("map,live,gt,condition\n" + "\n".join(rows) + "\n")
    return folder


def test_a_folder_holding_pairs_csv_validates_as_its_manifest(tmp_path: Path) -> None:
    folder = _mydata(tmp_path)
    result = runner.invoke(app, ["validate", str(folder)])
    assert result.exit_code == 0, result.output
    ds = open_dataset(folder)
    assert ds.loader == "manifest" and ds.name == "mydata" and len(ds) == 3 and ds.source == folder / "pairs.csv"
    (folder / "pairs.yaml").write_text("[]\n")  # two manifests: which one is meant?
    result = runner.invoke(app, ["validate", str(folder)])
    assert result.exit_code == 1 and "exactly one of pairs.csv" in result.output


def test_a_pairs_csv_beside_another_layout_is_the_data_set(tmp_path: Path) -> None:
    """Before: a Consolidated (or BearNav, GRIEF) folder in which the user wrote pairs.csv to
    choose the pairs was read by that layout: every traversal against the reference, the
    user's pairs and ground truth ignored, although a folder holding pairs.csv is read as it."""
    folder = tmp_path / "cons"
    for traversal in ("A000", "A001"):
        (folder / "images" / traversal).mkdir(parents=True)
        for position in (0, 1):
            cv2.imwrite(str(folder / "images" / traversal / f"{position:03d}.png"), textured_image(width=64, height=40))
    (folder / "consolidated.csv").write_text("traversal,position,displacement\nA000,0,0\nA000,1,0\nA001,0,3\nA001,1,4\n")
    (folder / "pairs.csv").write_text("map,live,gt\nimages/A000/000.png,images/A001/001.png,7\n")
    ds = open_dataset(folder)
    assert ds.loader == "manifest" and [(p.id, p.gt_shift) for p in ds] == [("row2", 7)]
    assert open_dataset(folder / "consolidated.csv").loader == "consolidated"  # the file named: that layout


def test_a_small_pixel_limit_and_small_images_are_told_in_meaningful_units() -> None:
    # one decimal printed the limit of --max-pixels 5000 as "0.0 MP"
    from tralign.images.io import megapixels

    result = runner.invoke(app, ["validate", str(sample_path()), "--max-pixels", "5000"])
    flat = " ".join(result.output.split())
    assert result.exit_code == 1 and "0.0 MP" not in flat
    assert "image is 1024x384 (0.393 MP, from its header), above the limit of 5000 pixels" in flat
    assert [megapixels(n) for n in (24_000_000, 1_234_567, 150_000, 12_000, 9_999, 1)] == [
        "24.0 MP",
        "1.2 MP",
        "0.15 MP",
        "0.012 MP",
        "9999 pixels",
        "1 pixel",
    ]


def test_an_image_that_is_a_link_loop_or_a_dangling_link_is_told_as_such(tmp_path: Path) -> None:
    # both were "image file not found", for a file that `ls` lists
    root = tmp_path / "links"
    shutil.copytree(sample_path(), root)
    loop = root / "season_01" / "000000020.jpg"
    loop.unlink()
    loop.symlink_to(loop.name)
    dangling = root / "season_01" / "000000050.jpg"
    dangling.unlink()
    dangling.symlink_to(tmp_path / "moved" / "000000050.jpg")
    report = validate_dataset(open_dataset(root))
    messages = "\n".join(str(e) for e in report.errors)
    assert f"{loop}: image file not found: a symbolic link that loops" in messages
    assert f"{dangling}: image file not found: a symbolic link to {tmp_path / 'moved' / '000000050.jpg'}, which is not there" in (
        messages
    )
