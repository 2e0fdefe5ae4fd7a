"""Item 2: NaN, inf and overflowing ground truth is refused with the file and line, in
every layout, and what is left stays valid (statistics finite, JSON strict)."""

from __future__ import annotations

import json
import math

import pytest
from helpers import sample_images, write_csv
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from tralign.cli.main import app
from tralign.datasets import open_dataset
from tralign.datasets.base import read_number_rows
from tralign.errors import DataError

BAD_VALUES = ["nan", "NaN", "inf", "-inf", "Infinity", "1e400", "-1e999"]


@pytest.mark.parametrize("bad", BAD_VALUES)
def test_season_displacements(tmp_path, bad):
    sample_images(tmp_path, n=2)
    (tmp_path / "season_00" / "displacements.txt").write_text("0 0\n0 0\n")
    (tmp_path / "season_01" / "displacements.txt").write_text(f"5 0\n{bad} 0\n")
    ds = open_dataset(tmp_path)
    assert len(ds) == 1
    assert [(p.path.name, p.line) for p in ds.problems] == [("displacements.txt", 2)]
    assert "non-finite" in ds.problems[0].message


def test_places_angles(tmp_path):
    (tmp_path / "images").mkdir()
    (tmp_path / "ground_truth").mkdir()
    sample = sample_images(tmp_path / "src", n=1)[0]
    for session in (1, 2):
        for place in (1, 2):
            (tmp_path / "images" / f"{session:02d}{place:02d}.png").write_bytes((tmp_path / "src" / sample[0]).read_bytes())
    (tmp_path / "ground_truth" / "angles.txt").write_text("0 3\n0 1e400\n")
    ds = open_dataset(tmp_path)
    assert [p.position for p in ds] == [1]
    assert [(p.line, "non-finite" in p.message) for p in ds.problems] == [(2, True)]


@pytest.mark.parametrize("bad", ["nan", "inf", "1e400"])
def test_manifest_csv_gt(tmp_path, bad):
    (a, b), _ = sample_images(tmp_path, n=2)
    manifest = write_csv(tmp_path / "m.csv", [{"map": a, "live": b, "gt": 1}, {"map": a, "live": b, "gt": bad}])
    ds = open_dataset(manifest)
    assert len(ds) == 1 and [(p.line, "not a finite number" in p.message) for p in ds.problems] == [(3, True)]


def test_manifest_yaml_gt(tmp_path):
    (a, b), _ = sample_images(tmp_path, n=2)
    (tmp_path / "m.yaml").write_text(
        f"- {{map: {a}, live: {b}, gt: .nan}}\n- {{map: {a}, live: {b}, gt: .inf}}\n- {{map: {a}, live: {b}, gt: 2}}\n"
    )
    ds = open_dataset(tmp_path / "m.yaml")
    assert [p.gt_shift for p in ds] == [2.0] and [p.line for p in ds.problems] == [1, 2]


def test_consolidated_displacement(tmp_path):
    (tmp_path / "images" / "A000").mkdir(parents=True)
    (tmp_path / "images" / "A001").mkdir(parents=True)
    (a, _), _ = sample_images(tmp_path / "src", n=2)
    for t in ("A000", "A001"):
        for pos in (0, 1):
            (tmp_path / "images" / t / f"{pos:03d}.png").write_bytes((tmp_path / "src" / a).read_bytes())
    (tmp_path / "consolidated.csv").write_text("traversal,position,displacement\nA000,0,0\nA000,1,0\nA001,0,4\nA001,1,inf\n")
    ds = open_dataset(tmp_path)
    assert [p.gt_shift for p in ds] == [4.0] and [p.line for p in ds.problems] == [5]


def test_validate_fails_and_summary_json_stays_strict(tmp_path):
    (a, b), _ = sample_images(tmp_path, n=2, scale=0.5)
    manifest = write_csv(tmp_path / "m.csv", [{"map": a, "live": b, "gt": 1}, {"map": a, "live": b, "gt": "inf"}])
    runner = CliRunner()
    checked = runner.invoke(app, ["validate", str(manifest)])
    assert checked.exit_code == 1 and "m.csv:3" in checked.output and "finite" in checked.output
    # finished with a loader problem (the inf row left out): exit status 3
    assert runner.invoke(app, ["evaluate", str(manifest), "-m", "ncc", "-o", str(tmp_path / "run"), "-q"]).exit_code == 3
    out = runner.invoke(app, ["summary", str(tmp_path / "run"), "--format", "json"])

    def refuse(constant: str) -> None:
        raise AssertionError(f"summary JSON holds {constant}")

    rows = json.loads(out.stdout, parse_constant=refuse)
    assert rows[0]["n"] == 1


# --- property-based: the numeric-rows parser never lets a non-finite value through ---

_number_text = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**500), 10**500).map(str),
    st.sampled_from(["nan", "inf", "-Infinity", "1e400", "abc", "0x10", "1,5", "", "١٢"]),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.lists(_number_text, min_size=0, max_size=4), max_size=8))
def test_number_rows_are_finite_or_reported(tmp_path_factory, table):
    path = tmp_path_factory.mktemp("rows") / "gt.txt"
    path.write_text("\n".join(" ".join(row) for row in table), encoding="utf-8")
    rows, problems = read_number_rows(path, min_columns=2, max_columns=2)
    assert all(isinstance(p, DataError) and p.line is not None for p in problems)
    for row in rows:
        assert row == [] or (len(row) == 2 and all(math.isfinite(v) for v in row))
    # one entry per non-blank line, so row numbers stay aligned with the file
    assert len(rows) == sum(1 for line in path.read_text().splitlines() if line.replace(",", " ").split())


def test_a_million_bad_lines_are_not_all_printed_nor_all_kept_in_meta(tmp_path, monkeypatch, capsys):
    from helpers import tralign

    MAX_PRINTED_PROBLEMS, MAX_RECORDED_PROBLEMS = 20, 1000  # tralign.cli.common's and evaluation.meta's
    root = tmp_path / "data"
    sample_images(root, n=2, scale=0.25)
    (root / "season_00" / "displacements.txt").write_text("0 0\n0 0\n")
    bad = MAX_RECORDED_PROBLEMS + 500  # a million printed for minutes and made a 100 MB meta.json
    (root / "season_01" / "displacements.txt").write_text("5 0\n4 0\n" + "x y\n" * bad)
    code, _, err = tralign(monkeypatch, capsys, "evaluate", root, "-m", "ncc", "-o", tmp_path / "run", "-q")
    assert code == 3 and "done: 2 evaluations" in err  # finished; the bad lines were left out
    printed = [line for line in err.splitlines() if line.startswith("data problem:")]
    assert len(printed) == MAX_PRINTED_PROBLEMS + 1 and f"and {bad - MAX_PRINTED_PROBLEMS} more" in printed[-1]
    stored = json.loads((tmp_path / "run" / "meta.json").read_text())["datasets"]["data"]["problems"]
    assert len(stored) == MAX_RECORDED_PROBLEMS + 1 and f"and {bad - MAX_RECORDED_PROBLEMS} more" in stored[-1]
    assert stored[0].endswith("displacements.txt:3: non-numeric value 'x'")
