"""Item 7: one bad row, field or frame gets a clear message with its line; the rest of the
data goes on. Plus property-based tests of the manifest parser."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest
from helpers import sample_images
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tralign.datasets import open_dataset
from tralign.errors import DataError
from tralign.evaluation.runner import evaluate, load_results


@pytest.fixture
def images(tmp_path):
    return tmp_path, sample_images(tmp_path, n=2, scale=0.5)


def test_numeric_yaml_tags_are_words_and_evaluate_runs(images):
    root, ((a, b), _) = images
    (root / "m.yaml").write_text(
        f"- {{map: {a}, live: {b}, gt: 0, tags: [1, 2]}}\n- {{map: {a}, live: {b}, gt: 0, tags: [[x]]}}\n"
    )
    ds = open_dataset(root / "m.yaml")
    assert [p.tags for p in ds] == [("1", "2")]
    assert [(p.line, "tags must be text" in p.message) for p in ds.problems] == [(2, True)]
    evaluate([ds], ["ncc"], root / "run")
    assert load_results(root / "run")["tags"].tolist() == ["1;2"]


def test_non_text_fields_are_reported(images):
    root, ((a, b), _) = images
    (root / "m.yaml").write_text(
        f"- {{map: {a}, live: {b}, id: {{x: 1}}}}\n- {{map: [{a}], live: {b}}}\n- {{map: {a}, live: {b}}}\n"
    )
    ds = open_dataset(root / "m.yaml")
    assert len(ds) == 1 and [p.line for p in ds.problems] == [1, 2]


def test_a_position_too_large_to_store_rejects_only_its_row(images):
    # 10**26 loaded, then writing the run's results raised OverflowError and lost every row
    root, ((a, b), _) = images
    (root / "m.csv").write_text(f"map,live,gt,position\n{a},{b},1,{10**26}\n{a},{b},2,{2**63 - 1}\n")
    (root / "m.yaml").write_text(
        f"- {{map: {a}, live: {b}, gt: 1, position: 1.0e+20}}\n- {{map: {a}, live: {b}, gt: 2, position: 3}}\n"
    )
    for name in ("m.csv", "m.yaml"):
        ds = open_dataset(root / name)
        assert len(ds) == 1 and [(p.line, "too large" in p.message) for p in ds.problems] == [(2 if name == "m.csv" else 1, True)]
        evaluate([ds], ["ncc"], root / f"run-{name}")
        assert load_results(root / f"run-{name}")["gt"].tolist() == [2.0]


def test_names_that_are_not_utf8_are_input_errors_not_a_crash(images, tmp_path):
    # a folder named in Latin-1 (b"caf\xe9") or a YAML "\udc80" escape reached the checksum of
    # the pairs as a lone surrogate: UnicodeEncodeError, a traceback
    import os

    root, ((a, b), _) = images
    latin = os.fsdecode(bytes(tmp_path) + b"/caf\xe9")
    os.mkdir(latin)
    os.mkdir(os.path.join(latin, "winter"))
    (Path(latin) / "winter" / Path(b).name).write_bytes((root / b).read_bytes())
    (root / "linked").symlink_to(latin)  # the manifest's folder is UTF-8, the image's resolved path is not
    (root / "m.yaml").write_text(
        f'- {{map: {a}, live: {b}, gt: 1, id: "x\\udc80"}}\n- {{map: {a}, live: linked/winter/{Path(b).name}, gt: 2}}\n'
        f"- {{map: {a}, live: {b}, gt: 3}}\n"
    )
    ds = open_dataset(root / "m.yaml")
    assert [p.gt_shift for p in ds] == [3.0]
    assert [(p.line, "is not UTF-8 text" in p.message) for p in ds.problems] == [(1, True), (None, True)]
    assert "live image path" in ds.problems[1].message
    evaluate([ds], ["ncc"], root / "run")
    assert load_results(root / "run")["gt"].tolist() == [3.0]
    (root / "m.yaml").rename(os.path.join(latin, "pairs.yaml"))
    with pytest.raises(DataError, match="folder or name is not UTF-8"):
        open_dataset(latin)


def test_one_extra_field_rejects_only_its_row(images):
    root, ((a, b), _) = images
    (root / "m.csv").write_text(f"map,live,gt\n{a},{b},1\n{a},{b},2,surprise\n{a},{b},3\n")
    ds = open_dataset(root / "m.csv")
    assert [p.gt_shift for p in ds] == [1.0, 3.0] and [p.line for p in ds.problems] == [3]


def test_a_huge_field_is_a_row_problem_not_a_traceback(images):
    root, ((a, b), _) = images
    (root / "m.csv").write_text(f"map,live,gt\n{a},{b},1\n{'x' * 200_000},{b},2\n{a},{b},3\n")
    ds = open_dataset(root / "m.csv")
    assert [p.gt_shift for p in ds] == [1.0, 3.0]
    assert [(p.line, "field larger than field limit" in p.message) for p in ds.problems] == [(3, True)]


def test_byte_order_mark_keeps_the_first_column(images):
    root, ((a, b), _) = images
    (root / "m.csv").write_bytes(f"\ufeffid,map,live,gt\nmine,{a},{b},1\n".encode())
    assert [p.id for p in open_dataset(root / "m.csv")] == ["mine"]
    (root / "n.csv").write_bytes(f"\ufeffmap,live,gt\n{a},{b},1\n".encode())
    assert len(open_dataset(root / "n.csv")) == 1  # was "header lacks column map"


def test_byte_order_mark_in_consolidated_and_ground_truth(images):
    root, _ = images
    (root / "season_00" / "displacements.txt").write_bytes("\ufeff0 0\n0 0\n".encode())
    (root / "season_01" / "displacements.txt").write_bytes("\ufeff3 0\n4 0\n".encode())
    assert [p.gt_shift for p in open_dataset(root)] == [3.0, 4.0]
    cons = root / "cons"
    (cons / "images" / "A000").mkdir(parents=True)
    (cons / "images" / "A001").mkdir(parents=True)
    for t in ("A000", "A001"):
        (cons / "images" / t / "000.png").write_bytes((root / "season_00" / "000000000.png").read_bytes())
    (cons / "consolidated.csv").write_bytes("\ufefftraversal,position,displacement\nA000,0,0\nA001,0,5\n".encode())
    assert [p.gt_shift for p in open_dataset(cons)] == [5.0]


def test_an_empty_frame_in_a_bag_is_skipped_and_the_csv_written(tmp_path):
    pytest.importorskip("rosbags", reason="rosbags not installed")
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from tralign.datasets.rosbag import import_bag

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types

    def image(t: int, width: int, height: int) -> object:
        header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t, nanosec=0), frame_id="cam")
        data = (np.arange(width * height) % 251).astype(np.uint8)
        return T["sensor_msgs/msg/Image"](
            header=header, height=height, width=width, encoding="mono8", is_bigendian=0, step=width, data=data
        )

    bag = tmp_path / "run1"
    with Writer(bag, version=9) as writer:
        conn = writer.add_connection("/cam", "sensor_msgs/msg/Image", typestore=ts)
        for k, (w, h) in enumerate([(32, 16), (0, 0), (32, 16)]):
            writer.write(conn, (k + 1) * 10**9, ts.serialize_cdr(image(k + 1, w, h), "sensor_msgs/msg/Image"))
    info = import_bag(bag, "/cam", tmp_path / "out")
    assert info["kept"] == 2 and any("empty" in p for p in info["problems"])
    with (tmp_path / "out" / "consolidated.csv").open() as f:
        assert [r["position"] for r in csv.DictReader(f)] == ["0", "2"]


# --- property-based: any CSV content loads or is reported, never a traceback ---

_cell = st.one_of(
    st.text(max_size=12),
    st.sampled_from(["", "nan", "inf", "1e400", "-3.5", "12", "a.png", "../x.png", '"', "\ufeff", "uncertain"]),
)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.lists(_cell, min_size=0, max_size=6), max_size=6), st.booleans())
def test_manifest_parser_never_raises_anything_but_data_errors(tmp_path, rows, bom):
    (tmp_path / "a.png").write_bytes(b"only its existence is checked while loading")
    out = io.StringIO()
    csv.writer(out).writerows([["map", "live", "gt", "position", "tags", "id"], *rows])
    path = tmp_path / "m.csv"
    path.write_bytes(("\ufeff" if bom else "").encode() + out.getvalue().encode("utf-8", "surrogatepass"))
    try:
        ds = open_dataset(path, loader="manifest")
    except DataError as err:
        assert err.path == path
        return
    assert all(isinstance(p, DataError) and p.path == path for p in ds.problems)
    assert len(ds) + len(ds.problems) <= len(rows)
    for pair in ds:
        assert pair.gt_shift is None or np.isfinite(pair.gt_shift)
        assert all(isinstance(t, str) for t in pair.tags)


def test_symlink_loops_nul_bytes_and_overlong_paths_are_row_problems(images):
    root, ((a, b), _) = images
    (root / "loop1").symlink_to("loop2")
    (root / "loop2").symlink_to("loop1")
    long_path = "a/" * 3000 + "x.png"  # over PATH_MAX: an OSError that Path.is_file passes on
    (root / "m.yaml").write_text(
        f"- {{id: ok, map: {a}, live: {b}, gt: 0}}\n- {{id: loop, map: {a}, live: loop1, gt: 0}}\n"
        f'- {{id: nul, map: {a}, live: "x\\0.png", gt: 0}}\n- {{id: long, map: {a}, live: {long_path}, gt: 0}}\n'
    )
    ds = open_dataset(root / "m.yaml")
    assert [p.id for p in ds] == ["ok"]
    assert [(p.line, p.message.split(":")[-1].strip()) for p in ds.problems] == [
        (2, "a symlink loop"),
        (3, "embedded null byte"),
        (4, "File name too long"),
    ]
    cons = root / "cons"
    (cons / "images" / "A000").mkdir(parents=True)
    (cons / "images" / "A000" / "000.png").write_bytes((root / a).read_bytes())
    (cons / "loop1").symlink_to("loop2")
    (cons / "loop2").symlink_to("loop1")
    (cons / "consolidated.csv").write_text(
        f"traversal,position,displacement,image\nA000,0,0,\nA001,0,5,loop1\nA002,0,5,{long_path}\n"
    )
    problems = open_dataset(cons).problems
    assert [(p.line, p.message.split(":")[-1].strip()) for p in problems] == [(3, "a symlink loop"), (4, "File name too long")]


def test_a_consolidated_traversal_cannot_reach_images_outside_the_root(images, tmp_path):
    root, ((a, _), _) = images
    cons, outside = tmp_path / "cons", tmp_path / "outside"
    for folder in (cons / "images" / "A000", cons / "images" / "A001", outside):
        folder.mkdir(parents=True)
    for image in (cons / "images" / "A000" / "000.png", cons / "images" / "A001" / "000.png", outside / "000.png"):
        image.write_bytes((root / a).read_bytes())
    (cons / "images" / "A002").symlink_to(outside)  # through a link, as a manifest path may not either
    (cons / "consolidated.csv").write_text("traversal,position,displacement\nA000,0,0\nA001,0,5\n../../outside,0,5\nA002,0,5\n")
    ds = open_dataset(cons)
    assert {p.live_image.path.parent.name for p in ds} | {p.map_image.path.parent.name for p in ds} == {"A000", "A001"}
    assert [(p.line, "leaves the data-set root" in p.message) for p in ds.problems] == [(4, True), (5, True)]
