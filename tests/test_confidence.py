"""Risk-coverage, AURC, calibration (ECE, isotonic) and confidence stored per pair."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from tralign.datasets import open_dataset, sample_path
from tralign.errors import DataError
from tralign.evaluation.confidence import (
    Calibration,
    add_confidence_columns,
    expected_calibration_error,
    fit_calibration,
    isotonic_fit,
    risk_coverage,
)
from tralign.evaluation.metrics import summarize
from tralign.evaluation.runner import evaluate, load_results


def test_risk_coverage_of_a_toy_example_is_exact():
    # sorted: 0.9 ok | 0.8 fail, 0.8 ok (one tie block) | 0.3 ok | no estimate (fail)
    conf = np.array([0.8, 0.3, 0.9, np.nan, 0.8])
    failed = np.array([True, False, False, True, False])
    rc = risk_coverage(conf, failed)
    assert rc.coverage.tolist() == pytest.approx([0.2, 0.6, 0.8, 1.0])
    assert rc.risk.tolist() == pytest.approx([0.0, 1 / 3, 1 / 4, 2 / 5])
    # mean risk over the 5 coverages 1/5..5/5, a tie block taking its end's risk
    assert rc.aurc == pytest.approx((0 + 2 * (1 / 3) + 1 / 4 + 2 / 5) / 5)
    assert rc.fail_at_90 == pytest.approx(2 / 5)


def test_a_perfect_ranking_beats_a_reversed_one():
    failed = np.array([False] * 8 + [True] * 2)
    good = risk_coverage(np.linspace(1, 0.1, 10), failed)
    bad = risk_coverage(np.linspace(0.1, 1, 10), failed)
    assert good.fail_at_90 == pytest.approx(1 / 9) and bad.fail_at_90 == pytest.approx(2 / 9)
    assert good.aurc < bad.aurc


def test_ece_of_a_perfectly_calibrated_toy_is_zero_and_of_an_overconfident_one_is_not():
    conf = np.repeat([0.25, 0.75], 400)
    correct = np.concatenate([np.arange(400) < 100, np.arange(400) < 300])
    assert expected_calibration_error(conf, correct) == pytest.approx(0.0, abs=1e-12)
    assert expected_calibration_error(np.full(800, 0.95), correct) == pytest.approx(0.95 - 0.5)


def test_isotonic_fit_is_monotone_and_pools_violators():
    x, y = isotonic_fit(np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.0, 1.0, 0.0, 1.0]))
    assert x.tolist() == [0.1, 0.2, 0.3, 0.4]
    assert y.tolist() == pytest.approx([0.0, 0.5, 0.5, 1.0])


def test_calibration_round_trips_and_bad_files_name_their_path(tmp_path):
    frame = pd.DataFrame(
        {
            "method": "m",
            "status": ["ok"] * 6 + ["no-estimate"],
            "gt": 0.0,
            "abs_error": [1, 2, 50, 3, 60, 4, None],
            "confidence": [0.9, 0.8, 0.2, 0.7, 0.3, 0.85, None],
        }
    )
    cal = fit_calibration(frame, "m", 35.0, fitted_on="toy")
    cal.save(tmp_path / "cal.json")
    again = Calibration.load(tmp_path / "cal.json")
    assert again.apply(np.array([0.2, 0.9])).tolist() == pytest.approx(cal.apply(np.array([0.2, 0.9])).tolist())
    assert again.apply(np.array([0.9]))[0] == pytest.approx(1.0) and again.apply(np.array([0.0]))[0] == pytest.approx(0.0)
    (tmp_path / "bad.json").write_text("{nope")
    with pytest.raises(DataError, match=r"bad.json"):
        Calibration.load(tmp_path / "bad.json")


def test_confidence_is_stored_and_summarised(tmp_path):
    ds = open_dataset(sample_path())
    evaluate([ds], ["ncc", "fuse:members=ncc|phase-correlation"], tmp_path / "run", flush_seconds=0)
    frame = load_results(tmp_path / "run")
    ok = frame[frame["status"] == "ok"]
    assert len(ok) > 0 and ok["confidence"].notna().all()
    assert ((ok["confidence"] >= 0) & (ok["confidence"] <= 1)).all()
    table = add_confidence_columns(summarize(frame), frame, None, 35.0)
    assert table["aurc"].notna().all() and table["fail_at_90"].notna().all()

    from tralign.cli.main import app

    runner = CliRunner()
    out = runner.invoke(app, ["summary", str(tmp_path / "run"), "--format", "json"])
    assert out.exit_code == 0, out.output
    rows = json.loads(out.output)
    assert {"aurc", "fail_at_90", "ece"} <= set(rows[0])
    cal = tmp_path / "cal.json"
    fig = tmp_path / "rel"
    out = runner.invoke(
        app,
        [
            "calibrate",
            str(tmp_path / "run"),
            "-m",
            "ncc",
            "--out",
            str(cal),
            "--check",
            str(tmp_path / "run"),
            "--figure",
            str(fig),
        ],
    )
    assert out.exit_code == 0, out.output
    runs = json.loads(out.output)["runs"]
    assert [r["role"] for r in runs] == ["fit", "check"] and all(0 <= r["ece_calibrated"] <= 1 for r in runs)
    assert (tmp_path / "rel.png").is_file()
    out = runner.invoke(app, ["summary", str(tmp_path / "run"), "--calibration", str(cal), "--format", "json"])
    assert out.exit_code == 0, out.output


def _ncc_run(tmp_path):
    ds = open_dataset(sample_path())
    evaluate([ds], ["ncc", "phase-correlation"], tmp_path / "run", flush_seconds=0)
    return tmp_path / "run"


def test_summary_refuses_a_calibration_it_would_misapply(tmp_path):
    import typer

    from tralign.cli.main import app
    from tralign.cli.summary import checked_calibrations

    run = _ncc_run(tmp_path)
    cal = tmp_path / "cal.json"
    fitted = CliRunner().invoke(app, ["calibrate", str(run), "-m", "ncc", "--out", str(cal)])
    assert fitted.exit_code == 0, fitted.output
    results = load_results(run)
    assert list(checked_calibrations([cal], results, 35.0)) == ["ncc"]
    with pytest.raises(typer.BadParameter, match=r"fitted for success at \|error\| <= 35 px, this summary's threshold is 20"):
        checked_calibrations([cal], results, 20.0)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({**json.loads(cal.read_text()), "method": "sift"}))
    with pytest.raises(typer.BadParameter, match="a calibration of 'sift', which this run does not hold"):
        checked_calibrations([other], results, 35.0)
    with pytest.raises(typer.BadParameter, match="a second calibration of 'ncc'"):
        checked_calibrations([cal, cal], results, 35.0)
    out = CliRunner().invoke(app, ["summary", str(run), "--calibration", str(cal), "--threshold", "20"])
    assert out.exit_code == 2  # a usage error, not a traceback and not a silently misapplied map


def test_calibrating_on_a_run_with_one_outcome_is_refused(tmp_path):
    from tralign.cli.main import app

    run = _ncc_run(tmp_path)
    # within 1e-9 px no pair succeeds: the fit would map every confidence to 0
    out = CliRunner().invoke(app, ["calibrate", str(run), "-m", "ncc", "--out", str(tmp_path / "c.json"),
                                   "--threshold", "1e-9"])  # fmt: skip
    assert out.exit_code == 2 and not (tmp_path / "c.json").exists()
    import typer

    from tralign.cli.calibrate import calibrate_command

    with pytest.raises(typer.BadParameter, match=r"pairs of 'ncc' .* failed at 1e-09 px"):
        calibrate_command(run, "ncc", tmp_path / "c.json", [], None, None, 1e-9, 10)


def test_a_bad_check_run_leaves_an_existing_calibration_file_alone(tmp_path):
    from tralign.cli.main import app

    run = _ncc_run(tmp_path)
    cal = tmp_path / "cal.json"
    cal.write_text("mine\n")
    empty = tmp_path / "other"
    evaluate([open_dataset(sample_path())], ["phase-correlation"], empty, flush_seconds=0)
    out = CliRunner().invoke(app, ["calibrate", str(run), "-m", "ncc", "--out", str(cal), "--check", str(empty)])
    assert out.exit_code == 2 and cal.read_text() == "mine\n"


@pytest.mark.parametrize(
    ("points", "message"),
    [
        ({"x": [[0.1, 0.2]], "y": [[0.5, 0.6]]}, "lists of numbers"),  # was a ValueError traceback when applied
        ({"x": [0.1, float("nan")], "y": [0.5, 0.6]}, "finite"),  # passed the ascending check
        ({"x": [0.1, 0.2], "y": [5, -3]}, "probability"),  # a silently wrong ECE
        ({"x": [0.1], "y": [0.5], "n": 1e400}, "'n' is inf, not a count of pairs"),  # was a traceback
        ({"x": [0.1], "y": [0.5], "threshold": float("nan")}, "threshold"),
    ],
)
def test_a_calibration_file_with_impossible_points_names_the_file(tmp_path, points, message):
    path = tmp_path / "cal.json"
    path.write_text(json.dumps({"method": "m", "threshold": 35.0, **points}).replace("Infinity", "1e400"))
    with pytest.raises(DataError, match=message) as info:
        Calibration.load(path)
    assert "cal.json" in str(info.value)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ([], "it holds a list, not an object"),
        ("cal", "it holds a string, not an object"),
        (None, "it holds null, not an object"),
        (35, "it holds a number, not an object"),
        ({"method": "m", "x": [0.1], "y": [0.5]}, "no 'threshold'"),
        ({"method": 5, "threshold": 35, "x": [0.1], "y": [0.5]}, "'method' is a number"),
        ({"method": "m", "threshold": "35", "x": [0.1], "y": [0.5]}, "'threshold' is a string"),  # was read as 35
        ({"method": "m", "threshold": True, "x": [0.1], "y": [0.5]}, "'threshold' is true/false"),  # was 1 px
        ({"method": "m", "threshold": 35, "x": {"0.1": 0.5}, "y": [0.5]}, "'x' is an object"),
        ({"method": "m", "threshold": 35, "x": ["0.1"], "y": [0.5]}, "'x' holds a string"),  # was read as 0.1
        ({"method": "m", "threshold": 35, "x": [0.1], "y": [None]}, "'y' holds null"),
        ({"method": "m", "threshold": 35, "x": [0.1], "y": [0.5], "n": 2.5}, "'n' is 2.5"),  # was cut to 2
        ({"method": "m", "threshold": 35, "x": [0.1], "y": [0.5], "fitted_on": ["a"]}, "'fitted_on' is a list"),
    ],
)
def test_a_file_of_another_shape_is_told_what_a_calibration_file_holds(tmp_path, content, message):
    """A list gave "not a calibration file (TypeError: list indices must be integers or slices,
    not str)": Python's words, not what the file should hold."""
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(content))
    with pytest.raises(DataError) as info:
        Calibration.load(path)
    assert str(info.value).startswith(f"{path}: not a calibration file: {message}")
    assert "Error" not in str(info.value) and "method, threshold, x and y" in str(info.value)


def test_a_condition_without_any_estimate_has_the_worst_aurc_not_none():
    # night: every pair "no estimate" (so no confidence either); the method reports confidences by
    # day. The night row had AURC and fail@90 "-" (as for a method without confidence), the robustness
    # cell table too, where a grid cell it fails whole is the one to show.
    rows = []
    for i in range(4):
        rows.append(("day", "ok", 2.0 + 20 * i, 0.9 - 0.2 * i))
        rows.append(("night", "no-estimate", np.nan, np.nan))
    frame = pd.DataFrame(
        {
            "dataset": "d",
            "method": "m",
            "pair_id": [f"p{i}" for i in range(len(rows))],
            "condition": [r[0] for r in rows],
            "status": [r[1] for r in rows],
            "gt": 0.0,
            "abs_error": [r[2] for r in rows],
            "confidence": [r[3] for r in rows],
            "runtime_ms": 1.0,
        }
    )
    both = pd.concat([frame, frame.assign(method="no-confidence", confidence=np.nan)], ignore_index=True)
    table = add_confidence_columns(summarize(both, by="condition"), both, "condition", 35.0).set_index(["method", "group"])
    assert table.loc[("m", "night"), "aurc"] == pytest.approx(1.0)
    assert table.loc[("m", "night"), "fail_at_90"] == pytest.approx(1.0)
    assert table.loc[("m", "day"), "aurc"] < 1
    # a method that reports no confidence anywhere still has none to rank by
    assert table.loc["no-confidence", "aurc"].isna().all()
    # its ECE was 0 ("perfectly calibrated"): every pair at confidence 0 and wrong, no gap; there is
    # no confidence to calibrate there, as for the method without any
    assert pd.isna(table.loc[("m", "night"), "ece"]) and table.loc["no-confidence", "ece"].isna().all()
    assert table.loc[("m", "day"), "ece"] > 0 and table.loc[("m", "all"), "ece"] > 0


def test_ece_without_any_estimate_is_undefined_and_with_one_it_counts_the_others_at_confidence_0():
    none = np.full(5, -np.inf)
    assert np.isnan(expected_calibration_error(none, np.zeros(5, bool)))
    assert np.isnan(expected_calibration_error(np.full(5, np.nan), np.zeros(5, bool)))
    assert np.isnan(expected_calibration_error(np.zeros(0), np.zeros(0, bool)))
    # one estimate at 0.8, right: its bin's gap 0.2 over 5 pairs; the four without add none
    one = np.array([0.8, -np.inf, -np.inf, -np.inf, -np.inf])
    assert expected_calibration_error(one, np.array([True, False, False, False, False])) == pytest.approx(0.2 / 5)
    # an estimate at confidence exactly 0 is a claim (of failure), calibrated when it failed
    assert expected_calibration_error(np.zeros(3), np.zeros(3, bool)) == 0.0
