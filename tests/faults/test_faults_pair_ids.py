"""Item 3: pair ids are unique by construction, and ``evaluate`` refuses a data set whose
ids repeat (one result would silently replace the other)."""

from __future__ import annotations

import cv2
import pytest
from helpers import sample_images, write_csv

from conftest import textured_image
from tralign.datasets import Dataset, open_dataset
from tralign.errors import DataError
from tralign.evaluation.runner import evaluate, load_results
from tralign.types import ImageRef, Pair


def _map(path, img):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("Image", img)
    fs.release()


def test_bearnav_maps_a_fraction_of_a_millimetre_apart_are_two_pairs(tmp_path):
    img = cv2.cvtColor(textured_image(width=96, height=48), cv2.COLOR_GRAY2BGR)
    for name in ("a_1.0001.yaml", "b_1.0001.yaml", "b_1.0004.yaml"):
        _map(tmp_path / name, img)
    ds = open_dataset(tmp_path)
    assert ds.loader == "bearnav" and sorted(p.id for p in ds) == ["a-b/1.0001", "a-b/1.0004"]
    report = evaluate([ds], ["ncc"], tmp_path / "run")
    assert report.attempted == 2 and len(load_results(tmp_path / "run")) == 2


def test_evaluate_refuses_repeated_ids(tmp_path):
    (a, b), _ = sample_images(tmp_path, n=2)
    pair = Pair("same", ImageRef(tmp_path / a), ImageRef(tmp_path / b), gt_shift=0.0)
    ds = Dataset("handmade", tmp_path, [pair, pair])
    with pytest.raises(DataError, match="'same'"):
        evaluate([ds], ["ncc"], tmp_path / "run")
    assert not (tmp_path / "run").exists()  # refused before anything was written


def test_manifest_duplicates_name_their_lines(tmp_path):
    (a, b), _ = sample_images(tmp_path, n=2)
    manifest = write_csv(tmp_path / "m.csv", [{"id": i, "map": a, "live": b} for i in ("x", "y", "x")])
    with pytest.raises(DataError, match="'x' on lines 2, 4"):
        open_dataset(manifest)
