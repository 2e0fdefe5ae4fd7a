"""The command line: list, evaluate, summary formats, demo."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from tralign.cli.main import app
from tralign.datasets import sample_path

runner = CliRunner()


def test_list_shows_methods_and_parameters():
    result = runner.invoke(app, ["list", "--json"])
    assert result.exit_code == 0, result.output
    listed = json.loads(result.output)
    for name in (
        "sift",
        "surf",
        "orb",
        "kaze",
        "akaze",
        "brisk",
        "star-brief",
        "agast-brief",
        "beblid",
        "grief-sift",
        "grief-surf",
        "grief-orb",
        "grief-brisk",
        "grief-star-brief",
        "phase-correlation",
        "ncc",
    ):
        assert name in listed["methods"], name
    assert listed["methods"]["grief-sift"]["n_features"] == 1600
    assert listed["methods"]["sift"]["n_features"] == 500
    assert set(listed["loaders"]) >= {"grief-seasons", "grief-places", "manifest"}


def test_evaluate_then_summary_json(tmp_path):
    out = tmp_path / "run"
    result = runner.invoke(
        app, ["evaluate", str(sample_path()), "--method", "ncc", "--method", "phase-correlation", "--out", str(out), "-q"]
    )
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["summary", str(out), "--format", "json"])
    rows = json.loads(result.output)
    assert {r["method"] for r in rows} == {"ncc", "phase-correlation"}
    for row in rows:
        assert set(row) >= {
            "dataset",
            "method",
            "group",
            "n",
            "n_estimated",
            "mean",
            "median",
            "rmse",
            "std",
            "fail_rate",
            "coverage",
            "ms_per_pair",
        }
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
    text = " ".join(result.output.split())
    assert f"results are in {tmp_path / 'demo'}; next: tralign report {tmp_path / 'demo'}" in text


def test_demo_prints_a_skipped_method_s_install_command_whole(tmp_path, monkeypatch):
    """The skip line went through rich markup: "pip install 'tralign[learned]'" was printed as
    "pip install 'tralign'", which installs nothing."""
    from tralign.cli import demo
    from tralign.errors import ConfigError
    from tralign.methods import METHODS

    def needs_learned(**params):
        raise ConfigError("unavailable: xfeat needs kornia — install with: pip install 'tralign[learned]'")

    METHODS.register("needs-learned", needs_learned)
    monkeypatch.setattr(demo, "DEMO_METHODS", ["ncc"])
    monkeypatch.setattr(demo, "OPTIONAL_DEMO_METHODS", ["needs-learned"])
    try:
        result = runner.invoke(app, ["demo", "--out", str(tmp_path / "demo")])
    finally:
        METHODS._items.pop("needs-learned")
        METHODS._docs.pop("needs-learned")
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "skipping needs-learned:" in text and "install with: pip install 'tralign[learned]'" in text


def test_demo_with_a_bad_method_leaves_no_temporary_folder(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    result = runner.invoke(app, ["demo", "--method", "sift:n_features=abc"])
    assert result.exit_code != 0 and "n_features" in str(result.exception)
    assert list(tmp_path.iterdir()) == []


def _stored_run(tmp_path):
    import numpy as np

    from test_stats import results_frame
    from tralign.evaluation.store import RunStore

    rows = [
        {"method": m, "pair_id": f"p{i}", "position": i, "sequence": "t0", "gt": 0.0, "abs_error": e, "estimate": e}
        for m, scale in (("a", 5.0), ("b", 30.0))
        for i, e in enumerate(np.random.default_rng(0).exponential(scale, 20))
    ]
    run = tmp_path / "stored"
    RunStore(run).append(results_frame(rows).to_dict(orient="records"))
    return run


def test_summary_ci_and_rank_in_every_format(tmp_path):
    run = _stored_run(tmp_path)
    rows = json.loads(runner.invoke(app, ["summary", str(run), "--ci", "--resamples", "199", "-f", "json"]).output)
    a = next(r for r in rows if r["method"] == "a")
    assert a["rank"] == 1 and a["fail_rate_lo"] <= a["fail_rate"] <= a["fail_rate_hi"] and a["ci_clusters"] == "20 places"
    md = runner.invoke(app, ["summary", str(run), "--ci", "--resamples", "199", "-f", "markdown"]).output
    assert "| rank |" in md and "median 95% CI" in md and "Rank: methods are ranked by failure rate" in md
    bad = runner.invoke(app, ["summary", str(run), "--ci", "--cluster", "colour"])
    assert bad.exit_code != 0


def test_summary_ci_columns_name_the_confidence_asked_for(tmp_path):
    """--confidence 0.8: the interval columns said "95% CI" while the note said 80 %."""
    md = runner.invoke(
        app, ["summary", str(_stored_run(tmp_path)), "--ci", "--confidence", "0.8", "--resamples", "49", "-f", "markdown"]
    )
    header = md.output.splitlines()[0]
    assert "mean 80% CI" in header and "fail 80% CI" in header and "95%" not in header


def test_nav_prints_through_the_table_model(tmp_path):
    run = _stored_run(tmp_path)
    table = runner.invoke(app, ["nav", str(run), "--width-px", "1024"])
    assert table.exit_code == 0 and "lost %" in table.output and "corridor" in table.output
    md = runner.invoke(app, ["nav", str(run), "-f", "markdown", "--width-px", "1024"]).output
    assert md.startswith("| dataset | method | traversals | lost % |")
    rows = json.loads(runner.invoke(app, ["nav", str(run), "-f", "json", "--width-px", "1024"]).output)
    assert {r["method"] for r in rows} == {"a", "b"} and "lost_share" in rows[0]


def test_evaluate_counts_evaluations_names_every_method_and_skips_an_empty_bar(tmp_path):
    args = ["evaluate", str(sample_path()), "-m", "ncc", "-m", "phase-correlation", "--limit", "3", "-o", str(tmp_path / "r")]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    text = " ".join(first.output.split())
    assert "stromovka: 3 pairs" in text and "done: 6 evaluations (3 pairs × 2 methods)" in text
    assert "evaluating ncc, phase-correlation" in text  # the bar names every method, not the last one
    again = runner.invoke(app, args)
    text = " ".join(again.output.split())
    assert "skipped 6 evaluations" in text and "done: 0 of 6 evaluations" in text
    assert "0/0" not in text


_IMPORTED_BY = """
import contextlib, io, json, sys
from tralign.cli.main import main
sys.argv = ["tralign", *sys.argv[1:]]
with contextlib.redirect_stdout(io.StringIO()):
    try:
        main()
    except SystemExit:
        pass
heavy = ("torch", "cv2", "pandas", "scipy", "kornia", "numpy", "pydantic", "yaml")
print(json.dumps(sorted(m for m in heavy if m in sys.modules)))
"""


def _heavy_imports(*args: str) -> list[str]:
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", _IMPORTED_BY, *args], capture_output=True, text=True, timeout=120, check=True)
    return json.loads(done.stdout.splitlines()[-1])


def test_list_and_help_import_no_heavy_package():
    # names and parameters come from the presets' metadata: listing them imports no torch, OpenCV or pandas;
    # the modules they load import numpy and yaml where they use them, and main() keeps typer off pydantic
    # (benchmarks/cli_startup.py times the start)
    assert _heavy_imports("list") == []
    assert _heavy_imports("--help") == []


def _sample_copy(tmp_path):
    import shutil

    data = tmp_path / "stromovka"
    shutil.copytree(sample_path(), data)
    return data


def test_a_run_with_input_errors_exits_3_and_keeps_the_other_results(tmp_path):
    data = _sample_copy(tmp_path)
    (data / "season_01" / "000000030.jpg").write_bytes(b"not a jpeg")
    out = tmp_path / "run"
    result = runner.invoke(app, ["evaluate", str(data), "-m", "ncc", "-o", str(out), "-q"])
    assert result.exit_code == 3, result.output
    text = " ".join(result.output.split())
    assert "000000030.jpg" in text and "incomplete: 1 input error; the other results are saved (exit status 3)" in text
    rows = json.loads(runner.invoke(app, ["summary", str(out), "--format", "json"]).output)
    assert rows[0]["n"] == 9 and rows[0]["n_input_errors"] == 1
    (data / "season_01" / "000000030.jpg").write_bytes((sample_path() / "season_01" / "000000030.jpg").read_bytes())
    again = runner.invoke(app, ["evaluate", str(data), "-m", "ncc", "-o", str(out), "-q"])
    assert again.exit_code == 0, again.output  # the retried pair is read now: the run is complete


def test_a_loader_problem_exits_3_after_the_run(tmp_path):
    data = _sample_copy(tmp_path)
    gt = data / "season_01" / "displacements.txt"
    lines = gt.read_text().splitlines()
    gt.write_text("\n".join(["oops", *lines[1:]]) + "\n")
    out = tmp_path / "run"
    result = runner.invoke(app, ["evaluate", str(data), "-m", "ncc", "-o", str(out), "-q"])
    assert result.exit_code == 3, result.output
    text = " ".join(result.output.split())
    assert "displacements.txt:1" in text and "1 data problem (rows left out)" in text
    assert "done: 9 evaluations" in text


def test_a_loader_warning_alone_keeps_exit_status_0(tmp_path):
    data = _sample_copy(tmp_path)
    gt = data / "season_01" / "displacements.txt"
    lines = gt.read_text().splitlines()
    gt.write_text("\n".join([lines[0] + " 7", *lines[1:]]) + "\n")  # an extra value: used, nothing left out
    result = runner.invoke(app, ["evaluate", str(data), "-m", "ncc", "-o", str(tmp_path / "run"), "-q"])
    assert result.exit_code == 0, result.output
    assert "warning" in result.output and "incomplete" not in result.output


def test_summary_shows_a_condition_called_all_as_the_report_does(tmp_path):
    # `summary --by condition` printed it as "all", told from the overall row only by its empty rank
    from test_stats import results_frame
    from tralign.evaluation.store import RunStore

    rows = [
        {"method": m, "pair_id": f"p{i}", "position": i, "condition": "all" if i < 3 else "x", "abs_error": float(i)}
        | {"estimate": float(i), "status": "ok"}
        for m in ("a", "b")
        for i in range(6)
    ]
    run = tmp_path / "run"
    RunStore(run).append(results_frame(rows).to_dict(orient="records"))
    for fmt in ("table", "markdown"):
        out = runner.invoke(app, ["summary", str(run), "--by", "condition", "-f", fmt, "--threshold", "3.5"]).output
        groups = (
            [line.split("|")[3].strip() for line in out.splitlines() if line.startswith("| d |")] if fmt == "markdown" else []
        )
        if fmt == "markdown":
            assert groups == ["all", "all (condition)", "x"] * 2, out
        else:
            assert out.count("all (condition)") == 2 and " x " in out, out
    raw = json.loads(runner.invoke(app, ["summary", str(run), "--by", "condition", "-f", "json"]).output)
    assert [r["group"] for r in raw] == ["all", "all", "x"] * 2  # JSON keeps the raw values (and the rank tells them apart)


def test_a_condition_called_all_keeps_the_overall_rank_aurc_and_holm_family(tmp_path):
    # a condition named "all" with --by condition: its values replaced the overall row's AURC,
    # every overall row came out twice with ranks 1-4 of 2 methods, and compare put its test
    # into the overall Holm family
    from test_stats import results_frame
    from tralign.evaluation.store import RunStore

    errors = {"a": [1, 50, None, 2, 3, 4, 1, 2], "b": [2, 3, 4, 5, 60, 70, 3, 2.5]}
    confidences = {"a": [0.9, 0.1, None, 0.8, 0.7, 0.6, 0.95, 0.85], "b": [0.5] * 8}
    rows = [
        {
            "method": m,
            "pair_id": f"p{i}",
            "position": i,
            "condition": "all" if i < 3 else "x",
            "abs_error": e,
            "estimate": e,
            "confidence": confidences[m][i],
            "status": "ok" if e is not None else "no-estimate",
        }
        for m, errs in errors.items()
        for i, e in enumerate(errs)
    ]
    run = tmp_path / "run"
    RunStore(run).append(results_frame(rows).to_dict(orient="records"))
    plain = json.loads(runner.invoke(app, ["summary", str(run), "-f", "json"]).output)
    by = json.loads(runner.invoke(app, ["summary", str(run), "--by", "condition", "-f", "json"]).output)
    assert [(r["method"], r["group"], r["rank"]) for r in by] == [
        ("a", "all", 1),
        ("a", "all", None),
        ("a", "x", None),
        ("b", "all", 2),
        ("b", "all", None),
        ("b", "x", None),
    ]
    for overall, row in zip(plain, [by[0], by[3]], strict=True):
        for column in ("n", "fail_rate", "median", "aurc", "fail_at_90", "ece"):
            assert row[column] == overall[column], column
    # by hand: a's pairs by confidence 0.95 .. 0.6 succeed, then 0.1 (50 px) and no estimate fail
    assert by[0]["aurc"] == pytest.approx((1 / 7 + 2 / 8) / 8)
    compared = json.loads(
        runner.invoke(app, ["compare", str(run), "-a", "a", "-b", "b", "--by", "condition", "-f", "json"]).output
    )
    assert [r["family"] for r in compared] == ["d: all pairs", "d: by condition", "d: by condition"]
    assert [r["group"] for r in compared] == ["all", "all", "x"]  # JSON keeps the raw values (the family tells them apart)
    for fmt in ("table", "markdown"):
        # compare printed the condition's test as "all" too, read as the overall one
        out = runner.invoke(app, ["compare", str(run), "-a", "a", "-b", "b", "--by", "condition", "-f", fmt]).output
        assert out.count("all (condition)") == 1, out
        if fmt == "markdown":
            assert [line.split("|")[3].strip() for line in out.splitlines() if line.startswith("| d |")] == [
                "all",
                "all (condition)",
                "x",
            ]


def test_paths_that_look_like_rich_markup_are_printed_as_they_are(tmp_path):
    # rich read "[/b]" in a data set's folder as a closing tag: MarkupError traceback; "[night]" vanished
    import shutil

    data = tmp_path / "set[/b][night]"
    shutil.copytree(sample_path(), data)
    out = tmp_path / "runs[/i]"
    result = runner.invoke(app, ["validate", str(data)])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert "[/b][night]" in result.output.replace("\n", "")
    result = runner.invoke(app, ["evaluate", str(data), "-m", "ncc", "--limit", "2", "-o", str(out), "-q"])
    assert result.exit_code == 0, (result.output, result.exception)
    again = runner.invoke(app, ["evaluate", str(data), "-m", "ncc", "--limit", "2", "-o", str(out)])
    assert again.exit_code == 0 and "runs[/i]" in again.output.replace("\n", "")


def test_version_is_the_installed_packages():
    from importlib import metadata

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0, result.output
    try:
        expected = metadata.version("tralign")
    except metadata.PackageNotFoundError:  # a source tree on PYTHONPATH only: the version its code declares
        import tralign

        expected = tralign.__version__
    assert result.output.split()[:2] == ["tralign", expected]


def _interrupt_at_the_third_row(monkeypatch):
    """Ctrl-C while the third row is being written (held back until it is counted)."""
    import signal

    from tralign.evaluation.store import RunWriter

    seen = []
    original = RunWriter.add

    def add(self, row):
        seen.append(row)
        if len(seen) == 3:
            signal.raise_signal(signal.SIGINT)
        original(self, row)

    monkeypatch.setattr(RunWriter, "add", add)


@pytest.mark.parametrize("command", ["evaluate", "run"])
def test_an_interrupted_run_says_how_many_evaluations_it_saved_and_resumes(tmp_path, monkeypatch, command):
    from tralign.evaluation.runner import load_results

    out = tmp_path / "run"
    if command == "evaluate":
        args = ["evaluate", str(sample_path()), "-m", "ncc", "-o", str(out), "-q"]
    else:
        config = tmp_path / "exp.yaml"
        config.write_text(f"out: {out}\ndatasets: [{sample_path()}]\nmethods: [ncc]\n")
        args = ["run", str(config), "-q"]
    _interrupt_at_the_third_row(monkeypatch)
    result = runner.invoke(app, args)
    monkeypatch.undo()
    text = " ".join(result.output.split())
    assert result.exit_code == 130, text
    assert "interrupted: 3 evaluations of this run saved in" in text and "run the same command again to resume" in text
    assert len(load_results(out)) == 3
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    assert "skipped 3 evaluations" in " ".join(again.output.split()) and len(load_results(out)) == 10


def test_the_interrupted_message_counts_this_runs_rows_and_a_second_ctrl_c():
    from pathlib import Path

    from tralign.cli.evaluate import interrupted_line
    from tralign.evaluation.runner import RunReport

    line = interrupted_line(RunReport(attempted=1, skipped=4, interrupted=True, while_stopping=2), Path("out"))
    assert line.startswith("1 evaluation of this run saved in out (besides the 4 finished before)")
    assert "Ctrl-C again while stopping: the results were saved first" in line and line.endswith("again to resume")
    assert "Ctrl-C" not in interrupted_line(RunReport(attempted=5, interrupted=True), Path("out"))


@pytest.mark.parametrize("command", ["evaluate", "run"])
def test_a_refused_option_leaves_the_file_system_as_it_was(tmp_path, monkeypatch, command):
    out = tmp_path / "new" / "run"
    monkeypatch.setenv("TRALIGN_START_METHOD", "bogus")
    if command == "evaluate":
        args = ["evaluate", str(sample_path()), "-m", "ncc", "-o", str(out), "-q", "-j", "2"]
    else:
        config = tmp_path / "exp.yaml"
        config.write_text(f"out: {out}\ndatasets: [{sample_path()}]\nmethods: [ncc]\njobs: 2\n")
        args = ["run", str(config), "-q"]
    result = runner.invoke(app, args)
    assert result.exit_code != 0 and "TRALIGN_START_METHOD" in " ".join((result.output + str(result.exception)).split())
    assert not (tmp_path / "new").exists()
    if command == "evaluate":
        dask = runner.invoke(app, ["evaluate", str(sample_path()), "-m", "ncc", "-o", str(out), "-q", "--dask", "nonsense"])
        assert dask.exit_code != 0 and not (tmp_path / "new").exists()


@pytest.mark.parametrize("command", ["evaluate", "run", "robustness"])
def test_ctrl_c_again_while_a_run_stops_is_said_and_loses_no_row(tmp_path, monkeypatch, command):
    import signal

    from tralign.evaluation import interrupts
    from tralign.evaluation.runner import load_results
    from tralign.evaluation.store import RunWriter

    out = tmp_path / "run"
    if command == "evaluate":
        args, folder = ["evaluate", str(sample_path()), "-m", "ncc", "-o", str(out), "-q", "--flush-seconds", "60"], out
    elif command == "run":
        config = tmp_path / "exp.yaml"
        config.write_text(f"out: {out}\ndatasets: [{sample_path()}]\nmethods: [ncc]\nflush_seconds: 60\n")
        args, folder = ["run", str(config), "-q"], out
    else:
        grid = ["--condition", "clean", "--condition", "jpeg", "--severity", "0.9", "--no-summary", "-q"]
        args, folder = ["robustness", "run", str(sample_path()), "-m", "ncc", "-o", str(out), *grid], out / "stromovka"
    seen = []
    original_add, original_flush = RunWriter.add, RunWriter.flush

    def add(self, row):  # the first Ctrl-C while the third row is written
        seen.append(row)
        if len(seen) == 3:
            signal.raise_signal(signal.SIGINT)
        original_add(self, row)

    def flush(self):  # the second one in the last flush, which holds the rows not written yet
        guard = interrupts._current
        if guard is not None and guard.stopping and not guard.while_stopping:
            signal.raise_signal(signal.SIGINT)
        original_flush(self)

    monkeypatch.setattr(RunWriter, "add", add)
    monkeypatch.setattr(RunWriter, "flush", flush)
    result = runner.invoke(app, args)
    monkeypatch.undo()
    text = " ".join(result.output.split())
    assert result.exit_code == 130, (text, result.exception)
    assert "interrupted: 3 evaluations of this run saved in" in text and "Ctrl-C again while stopping" in text
    assert len(load_results(folder)) == 3
