"""The command line: list, evaluate, summary formats, demo."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from tralign.cli.main import app
from tralign.datasets import sample_path

runner = CliRunner()


def test_list_shows_methods_and_parameters():
    result = runner.invoke(app, ["list", "--json"])
    assert result.exit_code == 0, result.output
    listed = json.loads(result.output)
    for name in ("sift", "surf", "orb", "kaze", "akaze", "brisk", "star-brief", "agast-brief", "beblid", "grief-sift",
                 "grief-surf", "grief-orb", "grief-brisk", "grief-star-brief", "phase-correlation", "ncc"):
        assert name in listed["methods"], name
    assert listed["methods"]["grief-sift"]["n_features"] == 1600
    assert listed["methods"]["sift"]["n_features"] == 500
    assert set(listed["loaders"]) >= {"grief-seasons", "grief-places", "manifest"}


def test_evaluate_then_summary_json(tmp_path):
    out = tmp_path / "run"
    result = runner.invoke(app, ["evaluate", str(sample_path()), "--method", "ncc", "--method", "phase-correlation", "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["summary", str(out), "--format", "json"])
    rows = json.loads(result.output)
    assert {r["method"] for r in rows} == {"ncc", "phase-correlation"}
    for row in rows:
        assert set(row) >= {"dataset", "method", "group", "n", "n_estimated", "mean", "median", "rmse", "std", "fail_rate",
                            "coverage", "ms_per_pair"}
        assert row["group"] == "all" and row["n"] == 10 and 0 <= row["fail_rate"] <= 1 and 0 <= row["coverage"] <= 1
    for fmt in ("table", "csv", "markdown"):
        shown = runner.invoke(app, ["summary", str(out), "--format", fmt, "--by", "position"])
        assert shown.exit_code == 0 and "ncc" in shown.output


def test_bad_names_are_clear_errors(tmp_path):
    result = runner.invoke(app, ["evaluate", str(sample_path()), "--method", "nope", "--out", str(tmp_path / "r"), "-q"])
    assert result.exit_code != 0 and "unknown method 'nope'" in str(result.exception)
    result = runner.invoke(app, ["summary", str(tmp_path / "missing")])
    assert result.exit_code != 0


def test_demo_runs_on_the_bundled_sample(tmp_path):
    result = runner.invoke(app, ["demo", "--out", str(tmp_path / "demo"), "--method", "star-brief", "--method", "ncc"])
    assert result.exit_code == 0, result.output
    assert "star-brief" in result.output and "stromovka" in result.output
