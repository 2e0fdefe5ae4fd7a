"""Items 4 and 5: a hostile OpenCV FileStorage file (deep nesting segfaults OpenCV's parser)
or a YAML alias bomb must be refused as an input error, not crash or hang the process.

The CLI runs in a subprocess so that a regression kills that process, not the test run.
"""

from __future__ import annotations

import os
import subprocess
import sys

import cv2
import pytest
from helpers import alias_bomb, sample_images

from conftest import textured_image
from tralign.datasets import open_dataset
from tralign.datasets.base import load_yaml
from tralign.errors import DataError
from tralign.images import check_filestorage, load_image

DEPTH = 50_000  # far past the depth at which OpenCV 4.x overflows its stack


def _tralign(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "COLUMNS": "1000"}  # no wrapped path: see helpers.run_bounded
    return subprocess.run(
        [sys.executable, "-m", "tralign.cli.main", *args], capture_output=True, text=True, timeout=timeout, env=env
    )


HOSTILE = {
    "flow.yaml": "%YAML:1.0\n---\nImage: " + "[" * DEPTH + "]" * DEPTH + "\n",
    "unclosed.yaml": "%YAML:1.0\n---\nImage: " + "{a: " * DEPTH + "\n",
    "compact.yaml": "%YAML:1.0\n---\nImage:\n  " + "- " * DEPTH + "1\n",
    "deep.xml": '<?xml version="1.0"?>\n<opencv_storage>\n' + "<a>" * DEPTH,
}


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_deep_filestorage_is_refused_unparsed(tmp_path, name):
    path = tmp_path / name
    path.write_text(HOSTILE[name])
    with pytest.raises(DataError, match="nests"):
        check_filestorage(path)
    with pytest.raises(DataError, match="nests"):
        load_image(path)  # the check guards the loader itself


def test_real_filestorage_files_pass_the_check(tmp_path):
    img = cv2.cvtColor(textured_image(width=64, height=32), cv2.COLOR_GRAY2BGR)
    for suffix in (".yaml", ".xml"):
        fs = cv2.FileStorage(str(tmp_path / f"m{suffix}"), cv2.FILE_STORAGE_WRITE)
        fs.write("Image", img)
        fs.write("Descriptors", textured_image(width=32, height=500).astype("float32"))
        fs.release()
        assert (load_image(tmp_path / f"m{suffix}", color=True) == img).all()


def test_filestorage_images_come_back_gray_or_bgr(tmp_path):
    """A 4-channel Image came back (H, W, 4) from load_image(color=True), where BGR is promised;
    a 2-channel one was an OpenCV channel error instead of a DataError naming the file."""
    bgr = cv2.cvtColor(textured_image(width=64, height=32), cv2.COLOR_GRAY2BGR)
    fs = cv2.FileStorage(str(tmp_path / "bgra.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.write("Image", cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA))
    fs.release()
    assert (load_image(tmp_path / "bgra.yaml", color=True) == bgr).all()
    assert load_image(tmp_path / "bgra.yaml").shape == (32, 64)
    fs = cv2.FileStorage(str(tmp_path / "two.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.write("Image", bgr[:, :, :2].copy())
    fs.release()
    for color in (False, True):
        with pytest.raises(DataError, match="2 channels") as err:
            load_image(tmp_path / "two.yaml", color=color)
        assert "two.yaml" in str(err.value)


@pytest.mark.slow
def test_validate_and_evaluate_survive_a_hostile_bearnav_map(tmp_path):
    img = cv2.cvtColor(textured_image(width=96, height=48), cv2.COLOR_GRAY2BGR)
    for name in ("a_0.000.yaml", "b_0.000.yaml", "b_1.000.yaml"):
        fs = cv2.FileStorage(str(tmp_path / name), cv2.FILE_STORAGE_WRITE)
        fs.write("Image", img)
        fs.release()
    (tmp_path / "b_2.000.yaml").write_text(HOSTILE["flow.yaml"])
    checked = _tralign("validate", str(tmp_path))
    assert checked.returncode == 1, checked.stderr  # 139 was the segfault
    assert "b_2.000.yaml" in checked.stderr and "nests" in checked.stderr
    run = _tralign("evaluate", str(tmp_path), "-m", "ncc", "-o", str(tmp_path / "run"), "-q")
    assert run.returncode == 3, run.stderr
    assert "done: 2 evaluations (2 pairs × 1 method)" in " ".join(run.stderr.split())


@pytest.mark.slow
def test_evaluate_survives_a_hostile_image_in_a_manifest(tmp_path):
    (a, b), _ = sample_images(tmp_path, n=2, scale=0.25)
    (tmp_path / "bomb.yaml").write_text(HOSTILE["compact.yaml"])
    (tmp_path / "m.csv").write_text(f"map,live,gt\n{a},{b},0\n{a},bomb.yaml,0\n")
    run = _tralign("evaluate", str(tmp_path / "m.csv"), "-m", "ncc", "-o", str(tmp_path / "run"), "-q")
    assert run.returncode == 3, run.stderr
    assert "input error" in run.stderr and "bomb.yaml" in run.stderr


LAUGHS = alias_bomb("pairs: *i\n")


def test_billion_laughs_manifest_is_refused_quickly(tmp_path):
    (tmp_path / "m.yaml").write_text(LAUGHS)
    with pytest.raises(DataError, match="aliases expand"):
        load_yaml(tmp_path / "m.yaml")
    checked = _tralign("validate", str(tmp_path / "m.yaml"), timeout=60)
    assert checked.returncode == 1 and "aliases expand" in checked.stderr


def test_recursive_alias_is_refused(tmp_path):
    (tmp_path / "m.yaml").write_text("pairs: &p [*p]\n")
    with pytest.raises(DataError, match="aliases expand"):
        load_yaml(tmp_path / "m.yaml")


def test_ordinary_anchors_still_work(tmp_path):
    (a, b), _ = sample_images(tmp_path, n=2)
    (tmp_path / "m.yaml").write_text(
        f"defaults: &night {{condition: night, tags: [blur]}}\npairs:\n"
        f"  - {{<<: *night, map: {a}, live: {b}, gt: 1}}\n  - {{<<: *night, map: {b}, live: {a}, gt: -1}}\n"
    )
    ds = open_dataset(tmp_path / "m.yaml")
    assert [(p.condition, p.tags, p.gt_shift) for p in ds] == [("night", ("blur",), 1.0), ("night", ("blur",), -1.0)]


def test_deeply_nested_yaml_manifest_is_an_input_error(tmp_path):
    (tmp_path / "m.yaml").write_text("pairs: " + "[" * 20_000 + "]" * 20_000 + "\n")
    with pytest.raises(DataError, match=r"m\.yaml"):
        open_dataset(tmp_path / "m.yaml")
