"""stroll_bearnav map folders, written here with cv2.FileStorage in the mapper's structure."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import shifted_pair, textured_image
from tralign.datasets import detect_loader, open_dataset, sample_path
from tralign.datasets.bearnav import read_map, read_path_profile
from tralign.errors import DataError
from tralign.methods import make_method


def write_keypoints(fs: cv2.FileStorage, keypoints: list[cv2.KeyPoint], nested: bool) -> None:
    def values(kp: cv2.KeyPoint) -> list[float]:
        return [kp.pt[0], kp.pt[1], kp.size, kp.angle, kp.response, kp.octave, kp.class_id]

    fs.startWriteStruct("Keypoints", cv2.FileNode_SEQ | (0 if nested else cv2.FileNode_FLOW))
    for kp in keypoints:
        if nested:
            fs.startWriteStruct("", cv2.FileNode_SEQ | cv2.FileNode_FLOW)
        for v in values(kp):
            fs.write("", int(v) if isinstance(v, int) else float(v))
        if nested:
            fs.endWriteStruct()
    fs.endWriteStruct()


def write_map(path: Path, image: np.ndarray | None, keypoints: list[cv2.KeyPoint] = (), nested: bool = False) -> None:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if image is not None:
        fs.write("Image", image)
    write_keypoints(fs, list(keypoints), nested)
    fs.write(
        "Descriptors",
        np.arange(len(keypoints) * 4, dtype=np.float32).reshape(len(keypoints), 4) if keypoints else np.zeros((0, 4), np.float32),
    )
    fs.release()


KPS = [cv2.KeyPoint(10.5, 20.25, 7.0, 45.0, 0.75, 1, -1), cv2.KeyPoint(100.0, 5.0, 3.0, -1.0, 0.5, 0, 2)]


@pytest.mark.parametrize("nested", [False, True])
def test_read_map_both_keypoint_encodings(tmp_path: Path, nested: bool) -> None:
    path = tmp_path / "route_1.500.yaml"
    write_map(path, np.full((8, 12, 3), 200, np.uint8), KPS, nested=nested)
    m = read_map(path)
    assert m.prefix == "route" and m.distance == 1.5 and m.has_image
    assert [(k.pt, k.size, k.angle, k.octave, k.class_id) for k in m.keypoints] == [
        (k.pt, k.size, k.angle, k.octave, k.class_id) for k in KPS
    ]
    assert m.descriptors.shape == (2, 4) and m.descriptors.dtype == np.float32
    from tralign.types import ImageRef

    assert ImageRef(path).load().shape == (8, 12)
    assert ImageRef(path).load(color=True).shape == (8, 12, 3)


def test_path_profile(tmp_path: Path) -> None:
    fs = cv2.FileStorage(str(tmp_path / "route.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("Path", cv2.FileNode_SEQ | cv2.FileNode_FLOW)  # as C++ write(fs, "Path", vector<float>)
    for v in [0.0, 0.2, 0.0, 0.0, 2.5, 0.3, 0.1, 0.0]:
        fs.write("", v)
    fs.endWriteStruct()
    fs.release()
    np.testing.assert_allclose(read_path_profile(tmp_path / "route.yaml"), [[0, 0.2, 0, 0], [2.5, 0.3, 0.1, 0]], rtol=1e-6)


@pytest.mark.parametrize(
    ("path_node", "message"),
    [
        ("[ 0, 0.3, 0, 0, 1, nan, 0, 0 ]", "item 5 is not a number"),
        ("5", "neither a sequence nor a matrix"),
        ("{ a: 1 }", "neither"),
    ],
)
def test_path_profile_that_is_not_numbers_is_refused(tmp_path: Path, path_node: str, message: str) -> None:
    """Before: `nan` (OpenCV's NaN is `.nan`) read as a string whose real() is 1.8e308, a taught
    forward speed the repeat node would have sent; a scalar Path was an OpenCV assertion."""
    (tmp_path / "route.yaml").write_text(f"%YAML:1.0\n---\nPath: {path_node}\n")
    with pytest.raises(DataError, match=message):
        read_path_profile(tmp_path / "route.yaml")


def make_folder(root: Path, shifts: dict[str, list[int]], distances: dict[str, list[float]], gt: bool = True) -> Path:
    root.mkdir(parents=True)
    base = textured_image(width=900, height=200, seed=9)
    for prefix, values in shifts.items():
        for k, (shift, dist) in enumerate(zip(values, distances[prefix], strict=False)):
            # The reference traversal's crop is the "map"; others are shifted by `shift` px.
            _, live = shifted_pair(shift, width=640, base=np.roll(base, 150 * k, axis=1))
            write_map(root / f"{prefix}_{dist:.3f}.yaml", cv2.cvtColor(live, cv2.COLOR_GRAY2BGR), KPS)
        if gt:
            (root / f"{prefix}_gt.txt").write_text("".join(f"{s} 0\n" for s in values))
    return root


def test_folder_loads_pairs_with_ground_truth(tmp_path: Path) -> None:
    root = make_folder(
        tmp_path / "maps",
        {"a_day": [0, 5], "b_night": [30, -25]},
        {"a_day": [0.0, 2.0], "b_night": [0.1, 2.2]},
    )
    assert detect_loader(root) == "bearnav"
    ds = open_dataset(root)
    assert [p.id for p in ds] == ["a_day-b_night/0.100", "a_day-b_night/2.200"]
    assert [p.gt_shift for p in ds] == [30, -30]  # gt = offX_live - offX_map
    aligner = make_method("sift")
    for pair in ds:
        est = aligner.align(*pair.load())
        assert est.found and abs(est.shift - pair.gt_shift) <= 2


def test_nearest_distance_and_missing_gt(tmp_path: Path) -> None:
    root = make_folder(tmp_path / "maps", {"a": [0, 0, 0], "b": [3]}, {"a": [0.0, 1.0, 2.0], "b": [1.4]}, gt=False)
    ds = open_dataset(root)
    assert len(ds) == 1 and ds.pairs[0].map_image.path.name == "a_1.000.yaml" and ds.pairs[0].gt_shift is None


def test_problems_are_reported(tmp_path: Path) -> None:
    root = make_folder(tmp_path / "maps", {"a": [0, 0], "b": [1, 2]}, {"a": [0.0, 1.0], "b": [0.0, 1.0]})
    write_map(root / "b_1.000.yaml", None, KPS)  # keypoints only
    (root / "b_3.000.yaml").write_text("%YAML:1.0\n---\nImage: [unclosed\n")
    (root / "a_gt.txt").write_text("0 0\n")  # one line short
    ds = open_dataset(root)
    messages = " | ".join(str(p) for p in ds.problems)
    assert "b_3.000.yaml" in messages and "keypoints only" in messages and "1 ground-truth lines for 2 maps" in messages
    assert [p.id for p in ds] == ["a-b/0.000"]


def test_an_unreadable_map_keeps_its_ground_truth_line(tmp_path: Path) -> None:
    # the lines of <prefix>_gt.txt are the prefix's map files in distance order; an unreadable
    # file used to drop out of that count, so every later map took the line before its own
    root = make_folder(tmp_path / "maps", {"a": [0, 1, 2, 3], "b": [10, 20, 30, 40]}, {p: [0.0, 1.0, 2.0, 3.0] for p in "ab"})
    for name in ("a_0.000.yaml", "b_1.000.yaml"):
        (root / name).write_text("%YAML:1.0\n---\nImage: [unclosed\n")
    ds = open_dataset(root)
    assert [(p.id, p.map_image.path.name, p.gt_shift, p.position) for p in ds] == [
        ("a-b/0.000", "a_1.000.yaml", 10 - 1, 0),  # the nearest readable reference map
        ("a-b/2.000", "a_2.000.yaml", 30 - 2, 2),
        ("a-b/3.000", "a_3.000.yaml", 40 - 3, 3),
    ]
    assert not any("ground-truth lines" in str(p) for p in ds.problems)


def test_not_claiming_other_layouts(tmp_path: Path) -> None:
    assert detect_loader(sample_path()) == "grief-seasons"
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "config_1.0.yaml").write_text("key: value\n")  # plain YAML, not OpenCV's
    with pytest.raises(DataError):
        detect_loader(tmp_path / "x")


def write_path_profile(path: Path) -> None:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("Path", cv2.FileNode_SEQ | cv2.FileNode_FLOW)
    for v in [0.0, 0.2, 0.0, 0.0]:
        fs.write("", v)
    fs.endWriteStruct()
    fs.release()


def test_the_path_profile_of_a_prefix_ending_in_a_number_is_no_map(tmp_path: Path) -> None:
    """Before: run_1.yaml, the path profile of the maps run_1_<distance>.yaml, parsed as a map of
    prefix 'run' at 1 m: "neither 'Image' nor 'Keypoints'" on every load (validate failed), and
    with a prefix 'run' beside it the profile took a line of run's ground truth."""
    root = make_folder(
        tmp_path / "maps", {"run": [0, 5, 7], "run_1": [3, 8, 9]}, {"run": [0.0, 0.5, 1.5], "run_1": [0.0, 0.5, 1.5]}
    )
    for prefix in ("run", "run_1"):
        write_path_profile(root / f"{prefix}.yaml")
    ds = open_dataset(root)
    assert ds.problems == []
    assert [(p.id, p.gt_shift) for p in ds] == [("run-run_1/0.000", 3), ("run-run_1/0.500", 3), ("run-run_1/1.500", 2)]
