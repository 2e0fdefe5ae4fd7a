"""Issue 25, item 9: resuming after the data changed never mixes old and new results. The run
is refused naming the changed files, or, with ``--rerun-changed``, the pairs that use them
are computed again (and every other method's stored result of them becomes an input error)."""

from __future__ import annotations

import shutil
import sys
from dataclasses import replace

import cv2
import pytest

from tralign.cli.main import main
from tralign.datasets import open_dataset, sample_path
from tralign.errors import ConfigError
from tralign.evaluation.runner import evaluate, load_results

COMPARED = ["pair_id", "status", "estimate", "matches", "inliers", "score"]


@pytest.fixture
def data(tmp_path):
    root = tmp_path / "stromovka"
    shutil.copytree(sample_path(), root)
    return root


def _first(root, limit):
    ds = open_dataset(root)
    return replace(ds, pairs=ds.pairs[:limit])


def _flip(path):
    cv2.imwrite(str(path), cv2.flip(cv2.imread(str(path)), 1))


def test_a_changed_image_is_named_and_the_run_refused(data, tmp_path):
    evaluate([_first(data, 3)], ["ncc"], tmp_path / "run")
    changed = _first(data, 3).pairs[1].live_image.path
    _flip(changed)  # between two `evaluate --limit` runs
    with pytest.raises(ConfigError, match="data changed") as refused:
        evaluate([_first(data, 6)], ["ncc"], tmp_path / "run")
    assert str(changed) in str(refused.value) and "--rerun-changed" in str(refused.value)
    assert len(load_results(tmp_path / "run")) == 3  # nothing was added


def test_the_cli_says_which_files_changed(data, tmp_path, monkeypatch, capsys):
    evaluate([_first(data, 2)], ["ncc"], tmp_path / "run")
    changed = _first(data, 2).pairs[0].map_image.path
    _flip(changed)
    monkeypatch.setattr(sys, "argv", ["tralign", "evaluate", str(data), "-m", "ncc", "-o", str(tmp_path / "run"), "-q"])
    with pytest.raises(SystemExit) as exit_info:
        main()
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "error: " in err and changed.name in err and "Traceback" not in err


def test_rerun_changed_computes_those_pairs_again_for_every_method(data, tmp_path):
    evaluate([_first(data, 3)], ["ncc", "phase-correlation"], tmp_path / "run")
    changed_pair = _first(data, 3).pairs[1]
    _flip(changed_pair.live_image.path)
    report = evaluate([_first(data, 3)], ["ncc"], tmp_path / "run", rerun_changed=True)
    assert report.rerun_changed == 2 and report.attempted == 1 and report.skipped == 2
    rows = load_results(tmp_path / "run").set_index(["method", "pair_id"])
    stale = rows.loc[("phase-correlation", changed_pair.id)]
    assert stale["status"] == "error" and "input changed" in stale["reason"]
    # the recomputed pair is what a fresh run on the changed data gives
    evaluate([_first(data, 3)], ["ncc", "phase-correlation"], tmp_path / "fresh")
    fresh = load_results(tmp_path / "fresh").set_index(["method", "pair_id"])
    key = ("ncc", changed_pair.id)
    assert rows.loc[key, "estimate"] == fresh.loc[key, "estimate"] and rows.loc[key, "status"] == fresh.loc[key, "status"]
    # a later run of the other method computes its stale result again, and then nothing is changed
    again = evaluate([_first(data, 3)], ["phase-correlation"], tmp_path / "run")
    assert again.attempted == 1 and again.rerun_changed == 0
    assert (
        load_results(tmp_path / "run").set_index(["method", "pair_id"]).loc[("phase-correlation", changed_pair.id), "status"]
        == "ok"
    )


def test_changed_ground_truth_is_a_change(data, tmp_path):
    evaluate([_first(data, 3)], ["ncc"], tmp_path / "run")
    gt = data / "season_01" / "displacements.txt"
    lines = gt.read_text().splitlines()
    lines[0] = f"{float(lines[0].split()[0]) + 7} {' '.join(lines[0].split()[1:])}".strip()
    gt.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError, match="ground truth or labels of 1 pair"):
        evaluate([_first(data, 3)], ["ncc"], tmp_path / "run")


def test_moving_the_data_or_a_larger_limit_is_not_a_change(data, tmp_path):
    evaluate([_first(data, 3)], ["ncc"], tmp_path / "run")
    moved = tmp_path / "elsewhere" / "stromovka"
    shutil.move(str(data), str(moved))
    report = evaluate([_first(moved, 5)], ["ncc"], tmp_path / "run")
    assert report.skipped == 3 and report.attempted == 2 and report.rerun_changed == 0
