"""The robustness grid: its cells, its pairs, deterministic renditions, the cell table on known
results, and a tiny run on the bundled sample that resumes with identical results."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from robustness_helpers import FAILURES, N_PAIRS, expected_median, toy_results
from tralign.cli.main import app
from tralign.datasets import open_dataset, sample_path
from tralign.datasets.conditions import CONDITIONS, with_condition
from tralign.errors import ConfigError
from tralign.evaluation.experiment import DatasetSpec, Experiment
from tralign.evaluation.robustness import (
    CLEAN,
    Grid,
    cell_label,
    cell_of,
    cell_table,
    grid_dataset,
    is_robustness_run,
    with_cells,
)
from tralign.evaluation.runner import evaluate, load_results

runner = CliRunner()


def test_grid_defaults_aliases_and_errors():
    grid = Grid.of()
    assert grid.conditions == tuple(CONDITIONS) and grid.severities == (0.3, 0.6, 0.9) and grid.clean
    assert len(grid.cells()) == 1 + 6 * 3 and grid.cells()[0] == (CLEAN, 0.0)
    named = Grid.of(["dusk", "blur"], [0.9, 0.3])
    assert named.conditions == ("transition", "motion-blur") and named.severities == (0.3, 0.9) and not named.clean
    assert Grid.of(["clean", "fog"]).clean
    for bad, message in (([0.0], "in \\(0, 1\\]"), ([1.5], "in \\(0, 1\\]"), ([0.3, 0.3], "twice")):
        with pytest.raises(ConfigError, match=message):
            Grid.of([], bad)
    with pytest.raises(ConfigError, match="unknown condition"):
        Grid.of(["snow"])
    # the repeated ones, not the whole list (a file's 100,000 severities were all printed)
    with pytest.raises(ConfigError, match=r"given twice: 0.5$") as err:
        Grid.of([], [0.5] * 100_000 + [0.3])
    assert len(str(err.value)) < 100


def test_grid_dataset_pairs_ids_labels_and_ground_truth():
    ds = open_dataset(sample_path())
    grid = Grid.of(["clean", "night", "jpeg"], [0.3, 0.6, 0.9])
    out = grid_dataset(ds, grid)
    assert len(out) == len(ds) * (1 + 2 * 3) and not out.duplicate_ids()
    by_id = {p.id: p for p in out.pairs}
    base = ds.pairs[0]
    # the ids of a plain --condition run: the two kinds of run share store keys
    assert f"{base.id}@night-s0.9" in by_id and f"{base.id}@night" in by_id
    assert {p.id for p in with_condition(ds, "jpeg", severity=0.3).pairs} <= set(by_id)
    night = by_id[f"{base.id}@night-s0.9"]
    assert night.condition == cell_label("night", 0.9) == "night(synthetic, s=0.9)"
    assert "severity:0.9" in night.tags and "synthetic" in night.tags
    assert night.gt_shift == base.gt_shift and night.map_image == base.map_image
    assert by_id[base.id].condition == base.condition  # clean pairs untouched
    assert out.options["conditions"] == ["clean", "jpeg", "night"] and out.options["condition_seed"] == 0


def test_renditions_are_deterministic_per_pair_and_seed():
    ds = open_dataset(sample_path())
    ds = replace(ds, pairs=ds.pairs[:2])
    grid = Grid.of(["night", "glare"], [0.9])
    first, again = grid_dataset(ds, grid), grid_dataset(ds, grid)
    other_seed = grid_dataset(ds, Grid.of(["night", "glare"], [0.9], seed=1))
    for a, b, c in zip(first.pairs, again.pairs, other_seed.pairs, strict=True):
        live_a, live_b, live_c = a.load()[1], b.load()[1], c.load()[1]
        assert np.array_equal(live_a, live_b)
        assert not np.array_equal(live_a, live_c)
    # two pairs under one cell get different noise, so a cell is not one rendition copied
    assert first.pairs[0].live_image.seed != first.pairs[1].live_image.seed
    # a pair's rendition does not depend on which other pairs, or in which order, the grid holds
    alone = {p.id: p for p in grid_dataset(replace(ds, pairs=ds.pairs[1:]), grid).pairs}
    assert alone and all(np.array_equal(alone[a.id].load()[1], a.load()[1]) for a in first.pairs if a.id in alone)
    flipped = {p.id: p for p in grid_dataset(replace(ds, pairs=ds.pairs[::-1]), grid).pairs}
    assert all(np.array_equal(flipped[a.id].load()[1], a.load()[1]) for a in first.pairs)


@pytest.mark.parametrize(
    ("condition", "pair_id", "tags", "cell"),
    [
        ("night(synthetic, s=0.3)", "p@night-s0.3", "", ("night", 0.3)),
        ("night(synthetic)", "p@night", "synthetic;severity:0.9", ("night", 0.9)),
        ("motion-blur(synthetic)", "p@motion-blur-s0.3", "synthetic", ("motion-blur", 0.3)),
        ("fog(synthetic)", "p@fog", "synthetic", ("fog", 0.6)),
        ("day", "p", "", (CLEAN, 0.0)),
        ("night", "p", "", (CLEAN, 0.0)),  # a real night is a clean pair
        # below 1e-4 a severity is written 1e-05: the grid's cell was counted as clean, a plain run's as 0.6
        ("night(synthetic, s=1e-05)", "p@night-s1e-05", "severity:1e-05", ("night", 1e-05)),
        ("motion-blur(synthetic)", "p@motion-blur-s1e-05", "synthetic", ("motion-blur", 1e-05)),
    ],
)
def test_cell_of_reads_grid_and_plain_condition_runs(condition, pair_id, tags, cell):
    assert cell_of(condition, pair_id, tags) == cell


def test_a_grid_cell_below_1e_4_is_its_own_cell_not_the_clean_one():
    ds = open_dataset(sample_path())
    ds = replace(ds, pairs=ds.pairs[:2])
    out = grid_dataset(ds, Grid.of(["clean", "night"], [0.00001, 0.5]))
    cells = [cell_of(p.condition, p.id, ";".join(p.tags)) for p in out.pairs]
    assert cells == [(CLEAN, 0.0)] * 2 + [("night", 1e-05)] * 2 + [("night", 0.5)] * 2


def test_cell_table_is_exact_on_known_results():
    results = toy_results()
    assert is_robustness_run(results) and not is_robustness_run(results[results["condition"] == "day"])
    cells = with_cells(results)
    assert set(zip(cells["cell_condition"], cells["cell_severity"], strict=True)) == set(FAILURES["A"])
    table = cell_table(results, n_resamples=99)
    assert len(table) == 2 * 5
    assert list(table["condition"][:5]) == ["clean", "night", "night", "fog", "fog"]  # grid order, clean first
    for row in table.itertuples():
        f = FAILURES[row.method][(row.condition, row.severity)]
        assert row.n == N_PAIRS and row.failures == f
        assert row.fail_rate == pytest.approx(f / N_PAIRS)
        assert row.median == pytest.approx(expected_median(f))
        assert row.aurc == pytest.approx(f**2 / N_PAIRS**2)
        assert row.fail_rate_lo <= row.fail_rate <= row.fail_rate_hi
        assert row.ci_clusters == "5 places"


def test_experiment_file_with_severities_is_a_grid(tmp_path):
    config = tmp_path / "r.yaml"
    config.write_text(f"out: {tmp_path / 'r'}\ndatasets: [{sample_path()}]\nmethods: [ncc]\nseverities: [0.3, 0.9]\nlimit: 1\n")
    experiment = Experiment.from_file(config)
    (ds,) = experiment.load()
    assert len(ds) == 1 + 6 * 2
    with pytest.raises(ConfigError, match="not both"):
        Experiment(
            datasets=[DatasetSpec(sample_path())], methods=["ncc"], out=tmp_path, severity=0.5, severities=[0.3]
        ).validate()


ARGS = ["--condition", "clean", "--condition", "night", "--condition", "jpeg", "--severity", "0.3", "--severity", "0.9"]


def test_a_tiny_robustness_run_resumes_with_identical_results(tmp_path):
    def run(out):
        result = runner.invoke(app, ["robustness", "run", str(sample_path()), "-m", "ncc", "--limit", "2", "-o", str(out), *ARGS])
        assert result.exit_code == 0, result.output
        return result

    whole = run(tmp_path / "whole")
    assert (tmp_path / "whole" / "stromovka" / "robustness.json").is_file(), whole.output
    # the same grid, interrupted after four pairs
    experiment = Experiment(
        datasets=[DatasetSpec(sample_path())],
        methods=["ncc"],
        out=tmp_path / "cut" / "stromovka",
        conditions=["clean", "night", "jpeg"],
        severities=[0.3, 0.9],
        limit=2,
    )
    (ds,) = experiment.load()

    def stop_after_four(done, total, what):
        if done == 4:
            raise KeyboardInterrupt

    report = evaluate([ds], ["ncc"], tmp_path / "cut" / "stromovka", progress=stop_after_four)
    assert report.interrupted and len(load_results(tmp_path / "cut" / "stromovka")) == 4
    resumed = run(tmp_path / "cut")
    assert "skipped 4 evaluations" in " ".join(resumed.output.split())
    a, b = (load_results(tmp_path / r / "stromovka").sort_values("pair_id").reset_index(drop=True) for r in ("whole", "cut"))
    assert len(a) == 2 * (1 + 2 * 2) and list(a["pair_id"]) == list(b["pair_id"])
    assert np.allclose(a["estimate"].astype(float), b["estimate"].astype(float), equal_nan=True)


def test_tralign_run_of_a_grid_file_makes_one_folder_per_data_set(tmp_path):
    config = tmp_path / "grid.yaml"
    config.write_text(
        f"out: {tmp_path / 'bench'}\ndatasets: [{sample_path()}]\nmethods: [ncc]\n"
        "conditions: [clean, jpeg]\nseverities: [0.9]\nlimit: 1\n"
    )
    result = runner.invoke(app, ["run", str(config), "-q"])
    assert result.exit_code == 0, result.output
    folder = tmp_path / "bench" / "stromovka"
    assert len(load_results(folder)) == 2 and (folder / "robustness.json").is_file()


def test_a_sample_is_the_same_pairs_in_every_cell_and_paired_summaries_keep_the_common_ones(tmp_path):
    grid = ["--condition", "clean", "--condition", "jpeg", "--severity", "0.9", "-o", str(tmp_path), "-q", "--no-summary"]
    full = runner.invoke(app, ["robustness", "run", str(sample_path()), "-m", "ncc", *grid])
    assert full.exit_code == 0, full.output
    sampled = runner.invoke(
        app, ["robustness", "run", str(sample_path()), "-m", "phase-correlation", "--sample", "3", "--seed", "5", *grid]
    )
    assert sampled.exit_code == 0, sampled.output
    results = load_results(tmp_path / "stromovka")
    ncc, phase = (set(results.loc[results["method"] == m, "pair_id"]) for m in ("ncc", "phase-correlation"))
    assert len(ncc) == 2 * 10 and len(phase) == 2 * 3 and phase < ncc
    clean = {p for p in phase if "@" not in p}
    assert phase == clean | {f"{p}@jpeg-s0.9" for p in clean}  # the same three pairs in each cell
    out = tmp_path / "paired.json"
    result = runner.invoke(
        app, ["robustness", "summary", str(tmp_path / "stromovka"), "--paired", "--json", str(out), "--resamples", "50"]
    )
    assert result.exit_code == 0, result.output
    record = json.loads(out.read_text())
    assert record["paired"] and record["pairs_per_method"] == {"ncc": 6, "phase-correlation": 6}
    assert record["datasets"]["stromovka"]["pairs"] == 6
    assert {(c["method"], c["condition"], c["n"]) for c in record["cells"]} == {
        (m, c, 3) for m in ("ncc", "phase-correlation") for c in ("clean", "jpeg")
    }
    unpaired = runner.invoke(app, ["robustness", "summary", str(tmp_path / "stromovka"), "--json", str(out), "--resamples", "50"])
    assert unpaired.exit_code == 0
    record = json.loads(out.read_text())
    assert record["pairs_per_method"]["ncc"] == 20 and record["datasets"]["stromovka"]["pairs"] == 20


def test_a_grid_file_with_one_bare_severity_runs_and_summarises(tmp_path):
    # `severities: 0.9` ran, then the summary (and every later one of the folder) was a TypeError
    # traceback: the bare number went to meta.json, which the summary iterated
    config = tmp_path / "r.yaml"
    base = f"out: {tmp_path / 'r'}\ndatasets: [{sample_path()}]\nmethods: [ncc]\nconditions: [clean, jpeg]\nlimit: 1\n"
    config.write_text(base + "severities: 0.9\n")
    assert Experiment.from_file(config).severities == [0.9]
    result = runner.invoke(app, ["robustness", "run", "--config", str(config), "-q", "--resamples", "20"])
    assert result.exit_code == 0, result.output
    record = json.loads((tmp_path / "r" / "stromovka" / "robustness.json").read_text())
    assert record["severities"] == [0.9]
    for bad in ("[true]", "[.nan]", "abc", "{a: 1}"):
        config.write_text(base + f"severities: {bad}\n")
        with pytest.raises(ConfigError, match=r"r.yaml: severities must be a list of numbers"):
            Experiment.from_file(config)
    # a folder written before: its meta.json holds the bare number
    from tralign.evaluation.robustness_summary import robustness_summary, summary_record

    meta = {"invocations": [{"command": "c", "experiment": {"severities": 0.9}}]}
    assert summary_record(robustness_summary(toy_results(), ci=False), meta)["severities"] == [0.9]


def test_another_condition_seed_in_a_grid_folder_is_refused_as_another_experiment(tmp_path):
    # it was refused as "ground truth or labels of 1 pair(s) changed ... Re-run with --rerun-changed",
    # and --rerun-changed then met the refusal below: the message now names the seeds at once
    grid = [str(sample_path()), "-m", "ncc", "--limit", "1", "-o", str(tmp_path), "--condition", "jpeg", "--severity", "0.9"]
    assert runner.invoke(app, ["robustness", "run", *grid, "-q", "--no-summary"]).exit_code == 0
    before = load_results(tmp_path / "stromovka")
    result = runner.invoke(app, ["robustness", "run", *grid, "--condition-seed", "1", "-q", "--no-summary"])
    message = str(result.exception)
    assert result.exit_code != 0 and "condition_seed=0" in message and "condition_seed=1" in message, message
    assert "rerun-changed" not in message
    assert load_results(tmp_path / "stromovka").equals(before)


@pytest.mark.parametrize("command", ["robustness", "run"])
def test_a_grid_whose_data_changed_can_be_rerun_as_the_refusal_says(tmp_path, command):
    # the refusal says "Re-run with --rerun-changed", which neither `robustness run` nor `run` had
    import shutil

    data = tmp_path / "stromovka"
    shutil.copytree(sample_path(), data)
    config = tmp_path / "grid.yaml"
    config.write_text(
        f"out: {tmp_path / 'out'}\ndatasets: [{data}]\nmethods: [ncc]\nconditions: [clean, jpeg]\nseverities: [0.9]\nlimit: 1\n"
    )
    args = ["robustness", "run", "--config", str(config), "--no-summary"] if command == "robustness" else ["run", str(config)]
    assert runner.invoke(app, [*args, "-q"]).exit_code == 0
    live = sorted((data / "season_01").glob("*.jpg"))
    shutil.copyfile(live[-1], live[0])
    refused = runner.invoke(app, [*args, "-q"])
    assert refused.exit_code != 0 and "--rerun-changed" in str(refused.exception) + refused.output
    rerun = runner.invoke(app, [*args, "-q", "--rerun-changed"])
    assert rerun.exit_code == 0, rerun.output
    results = load_results(tmp_path / "out" / "stromovka")
    assert len(results) == 2 and (results["status"] != "error").all()


def test_run_checks_a_grid_files_run_folders_before_the_first_run(tmp_path):
    # two data sets named alike in a grid file passed `tralign run --check`, and `tralign run good.yaml
    # clash.yaml` ran good.yaml to the end before clash.yaml failed
    import shutil

    shutil.copytree(sample_path(), tmp_path / "copy" / "stromovka")
    grid = "methods: [ncc]\nconditions: [clean, jpeg]\nseverities: [0.9]\nlimit: 1\n"
    clash = tmp_path / "clash.yaml"
    clash.write_text(f"out: {tmp_path / 'c'}\ndatasets: [{sample_path()}, {tmp_path / 'copy' / 'stromovka'}]\n{grid}")
    good = tmp_path / "good.yaml"
    good.write_text(f"out: {tmp_path / 'g'}\ndatasets: [{sample_path()}]\n{grid}")
    for args in (["--check"], ["-q"]):
        result = runner.invoke(app, ["run", str(good), str(clash), *args])
        assert result.exit_code != 0 and "clash.yaml: two data sets would share a run folder" in str(result.exception)
    assert not (tmp_path / "g").exists() and not (tmp_path / "c").exists()


def test_a_grid_folders_own_experiment_file_resumes_it_in_place(tmp_path):
    # `tralign robustness run --config OUT/stromovka/experiment.yaml` (or `tralign run` of it) made
    # OUT/stromovka/stromovka, a run folder inside the run folder, and computed everything again there
    grid = ["-m", "ncc", "--limit", "1", "-o", str(tmp_path), "--condition", "clean", "--condition", "jpeg", "--severity", "0.9"]
    assert runner.invoke(app, ["robustness", "run", str(sample_path()), *grid, "-q", "--no-summary"]).exit_code == 0
    folder = tmp_path / "stromovka"
    for args in (["robustness", "run", "--config"], ["run"]):
        result = runner.invoke(app, [*args, str(folder / "experiment.yaml")])
        assert result.exit_code == 0, result.output
        assert "skipped 2 evaluations" in " ".join(result.output.split()) and not (folder / "stromovka").exists()
    assert len(load_results(folder)) == 2 and (folder / "robustness.json").is_file()
    config = tmp_path / "other.yaml"  # another data set into that folder: OUT/stromovka/other, refused
    config.write_text(
        f"out: {folder}\ndatasets: [{{path: {sample_path()}, name: other}}]\nmethods: [ncc]\nseverities: [0.9]\nlimit: 1\n"
    )
    other = runner.invoke(app, ["robustness", "run", "--config", str(config), "-q"])
    assert other.exit_code != 0 and "is a run folder itself" in str(other.exception)
    assert not (folder / "other").exists()


def test_an_interrupted_robustness_run_says_what_it_saved_and_resumes(tmp_path, monkeypatch):
    import signal

    from tralign.evaluation.store import RunWriter

    seen = []
    original = RunWriter.add

    def add(self, row):  # Ctrl-C while the third row is written
        seen.append(row)
        if len(seen) == 3:
            signal.raise_signal(signal.SIGINT)
        original(self, row)

    grid = ["robustness", "run", str(sample_path()), "-m", "ncc", "--limit", "2", "-o", str(tmp_path), *ARGS]
    monkeypatch.setattr(RunWriter, "add", add)
    result = runner.invoke(app, grid)
    monkeypatch.undo()
    text = " ".join(result.output.split())
    assert result.exit_code == 130 and "interrupted: 3 evaluations of this run saved in" in text, text
    assert len(load_results(tmp_path / "stromovka")) == 3
    again = runner.invoke(app, grid)
    assert again.exit_code == 0 and "skipped 3 evaluations" in " ".join(again.output.split()), again.output
    assert len(load_results(tmp_path / "stromovka")) == 2 * (1 + 2 * 2)


def test_a_robustness_run_refused_before_it_began_leaves_nothing_behind(tmp_path, monkeypatch):
    # a missing second data set was found only after the first's whole grid had run; a bad start method
    # was refused after OUT/<data set> and its files were written
    out = tmp_path / "bench"
    missing = runner.invoke(
        app, ["robustness", "run", str(sample_path()), str(tmp_path / "nowhere"), "-m", "ncc", "-o", str(out)]
    )
    assert missing.exit_code != 0 and "data set not found" in str(missing.exception)
    monkeypatch.setenv("TRALIGN_START_METHOD", "bogus")
    bad = runner.invoke(app, ["robustness", "run", str(sample_path()), "-m", "ncc", "-o", str(out), "-j", "2", *ARGS])
    assert bad.exit_code != 0 and "TRALIGN_START_METHOD" in str(bad.exception)
    assert not out.exists()


@pytest.mark.parametrize("threshold", ["nan", "-1", "inf"])
def test_a_bad_summary_threshold_is_refused_before_the_grid_runs(tmp_path, threshold):
    # it was found after the whole grid had run: "no robustness summary" and exit status 0
    out = tmp_path / "bench"
    result = runner.invoke(
        app,
        ["robustness", "run", str(sample_path()), "-m", "ncc", "--limit", "1", "-o", str(out), "--threshold", threshold, *ARGS],
    )
    assert result.exit_code != 0 and "failure threshold must be a finite number" in str(result.exception)
    assert not out.exists()
