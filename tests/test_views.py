"""The report's views re-open a run's data sets as meta.json describes them: a manifest run by its manifest file."""

from __future__ import annotations

from pathlib import Path

import pytest

from test_validate import _mydata
from tralign.datasets import open_dataset
from tralign.evaluation.meta import dataset_record
from tralign.evaluation.runner import evaluate
from tralign.evaluation.store import RunStore
from tralign.reporting.report import build_report
from tralign.reporting.views import dataset_source


@pytest.fixture(scope="module")
def manifest_run(tmp_path_factory):
    """The README's own workflow: `tralign evaluate mydata/pairs.csv -m orb -m ncc -o runs/mine`."""
    tmp = tmp_path_factory.mktemp("mine")
    folder = _mydata(tmp)
    run = tmp / "run"
    evaluate([open_dataset(folder / "pairs.csv")], ["orb", "ncc"], run, command="test")
    return folder, run


@pytest.mark.slow
def test_a_manifest_runs_report_draws_its_match_views_and_curves(manifest_run, tmp_path):
    folder, run = manifest_run
    info = RunStore(run).read_meta()["datasets"]["pairs"]
    assert info["source"] == str(folder / "pairs.csv") and info["root"] == str(folder)  # the file, not its folder
    index = build_report(run, tmp_path / "report", n_resamples=99, by=())
    page = index.read_text()
    figures = {p.name for p in (tmp_path / "report" / "figures").glob("*.png")}
    assert "not drawn" not in page and "Is a directory" not in page
    assert {"pairs-match-0.png", "pairs-m1-curve.png"} <= figures  # orb's matches, ncc's similarity curve


def test_a_run_recorded_before_the_source_finds_its_manifest_by_name(tmp_path):
    folder = _mydata(tmp_path)
    old = {"root": str(folder), "loader": "manifest", "options": {}}  # what meta.json kept before
    assert dataset_source("pairs", old) == str(folder / "pairs.csv")
    assert dataset_source("other", old) == str(folder)  # no such manifest: the folder (read as pairs.csv)
    assert dataset_source("x", {"root": "/r", "source": "/r/x.yaml", "loader": "manifest"}) == "/r/x.yaml"
    assert dataset_source("s", {"root": str(folder / "images"), "loader": "grief-seasons"}) == str(folder / "images")


def test_a_data_set_given_by_a_relative_path_is_found_from_another_folder(tmp_path, monkeypatch):
    """`tralign evaluate mydata -o runs/mine`, then `cd runs; tralign report mine`: the recorded
    source was "mydata", relative to the folder evaluate ran in, so every match view and
    similarity curve was "not drawn: mydata: data set not found"."""
    folder = _mydata(tmp_path)
    monkeypatch.chdir(tmp_path)
    record = dataset_record(open_dataset(Path(folder.name)))
    monkeypatch.chdir(folder / "images")
    source = dataset_source("mydata", record)
    assert Path(source) == folder / "pairs.csv"
    pairs = open_dataset(source, loader=record["loader"]).pairs
    assert len(pairs) == 3 and pairs[0].load()[0].size
