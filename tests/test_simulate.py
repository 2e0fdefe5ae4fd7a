"""Closed-loop repeat: convergence with a perfect aligner, divergence on the predicted side
with wrong or missing estimates (Krajník et al. 2010), and the image path on the real sample."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import tralign
from tralign.api import Map
from tralign.datasets import open_dataset, sample_path
from tralign.nav.controller import ControllerConfig, RepeatController
from tralign.nav.simulate import SimConfig, TaughtPath, render_live, run_closed_loop, shift_image, traversals, turning_profile
from tralign.types import Estimate

# No noise: the outcome is decided by the estimates alone. 80 places of 1 m, turning path.
QUIET = SimConfig(places_per_run=80, odom_scale_sigma=0.0, odom_noise_m=0.0, angular_noise=0.0, y0_m=0.0, phi0_deg=0.0)
RAD_PER_PX = math.radians(70.0) / 1024


def drive(error_px: float | None, y0: float = 0.0, phi0: float = 0.0, cfg: SimConfig = QUIET) -> np.ndarray:
    """Lateral offset per frame when every estimate is ``true shift + error_px`` (None: no estimate)."""
    profile = turning_profile(cfg, 100.0)
    path = TaughtPath(profile, 100.0)
    blank = np.zeros((32, 32), np.uint8)
    c = RepeatController(
        tralign.load_method("star-brief"),
        Map.from_images([blank]),
        profile,
        ControllerConfig(pixel_turn_gain=cfg.pixel_turn_gain),
    )

    def observe(true_shift: float, place: int, odom: float, rng: np.random.Generator):
        est = Estimate.none("test") if error_px is None else Estimate(shift=true_shift + error_px)
        return c.command(est, odom)

    start = {"start_place": 0, "y0": y0, "phi0": phi0, "odom_scale": 0.0}
    result = run_closed_loop(path, 81, observe, cfg, np.random.default_rng(0), RAD_PER_PX, start)
    return np.array([f["lateral_m"] for f in result.frames])


def test_the_taught_path_turns() -> None:
    path = TaughtPath(turning_profile(QUIET, 60.0), 60.0)
    assert np.ptp(path.heading) > 0.5  # radians: real turns, not a straight line


@pytest.mark.parametrize("y0, phi0", [(0.6, 0.0), (-0.6, 0.05), (0.0, -0.1)])
def test_perfect_aligner_converges_to_the_path(y0: float, phi0: float) -> None:
    lateral = drive(0.0, y0=y0, phi0=phi0)
    assert len(lateral) == 160  # never left the corridor
    assert np.max(np.abs(lateral[-40:])) < 0.05 < np.max(np.abs(lateral[:10]))


@pytest.mark.parametrize("bias_px, side", [(100.0, -1), (-100.0, +1)])
def test_biased_estimates_drift_to_the_predicted_side(bias_px: float, side: int) -> None:
    # An estimate too large says "turned left" -> the robot turns right until
    # phi + y / depth = -bias * rad_per_px: it settles right of the path (y < 0), and the reverse.
    lateral = drive(bias_px)
    expected = -bias_px * RAD_PER_PX * QUIET.depth_m
    assert abs(expected) > QUIET.corridor_m
    assert np.sign(lateral[-1]) == side and abs(lateral[-1]) > QUIET.corridor_m  # left the corridor on that side
    small = drive(bias_px / 4)  # inside the corridor: settles at the predicted offset
    assert small[-1] == pytest.approx(expected / 4, rel=0.15)


@pytest.mark.parametrize("phi0, side", [(0.08, +1), (-0.08, -1)])
def test_without_estimates_the_initial_heading_error_persists(phi0: float, side: int) -> None:
    lateral = drive(None, phi0=phi0)
    assert np.sign(lateral[-1]) == side and abs(lateral[-1]) > QUIET.corridor_m
    assert len(drive(0.0, phi0=phi0)) == 160  # the same start with estimates stays in


@pytest.mark.parametrize("shift", [-37.5, 52.0])
def test_shift_image_keeps_size_and_moves_content(shift: float) -> None:
    from conftest import textured_image

    img = textured_image(400, 120)
    moved = shift_image(img, shift)
    assert moved.shape == img.shape
    est = tralign.align(img, moved, method="phase-correlation")
    assert est.shift == pytest.approx(shift, abs=1.0)
    fill = moved[:, :30] if shift > 0 else moved[:, -30:]
    assert np.all(fill == np.median(img))  # uncovered columns: flat median grey


def test_rendered_view_removes_the_annotated_offset() -> None:
    trav = traversals(open_dataset(sample_path()))[0]
    for index in (0, 4, 6):  # places where grief-star-brief finds the annotated shift of the raw pair
        map_img, raw = trav.map_(1.0).places[index].load(), trav.live(index, color=False)
        assert tralign.align(map_img, raw, method="grief-star-brief").shift == pytest.approx(trav.gt[index], abs=10)
        for wanted in (-40.0, 40.0):
            view = render_live(trav, index, wanted, SimConfig(), color=False, rng=np.random.default_rng(0))
            assert tralign.align(map_img, view, method="grief-star-brief").shift == pytest.approx(wanted, abs=10)


@pytest.mark.slow
def test_cli_on_the_sample(tmp_path: Path) -> None:
    from tralign.cli.main import app

    out = tmp_path / "sim"
    result = CliRunner().invoke(
        app,
        [
            "simulate",
            str(sample_path()),
            "-m",
            "star-brief",
            "-k",
            "2",
            "--places-per-run",
            "4",
            "--place-spacing-m",
            "2",
            "-c",
            "real",
            "-c",
            "night",
            "-o",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    import json

    summary = json.loads((out / "summary.json").read_text())["summary"]
    assert [(r["condition"], r["runs"]) for r in summary] == [("real", 2), ("night", 2)]
    assert all(0 <= r["in_corridor_share"] <= 1 and r["median_latency_ms"] > 0 for r in summary)
    assert (out / "trajectories.png").stat().st_size > 1000 and (out / "frames.parquet").is_file()
    from tralign.nav.simulate_results import simulate_section

    assert "| stromovka | star-brief | night |" in simulate_section(out)


def test_cli_rejects_an_unknown_condition_before_running(tmp_path: Path) -> None:
    from tralign.cli.main import app

    result = CliRunner().invoke(app, ["simulate", str(sample_path()), "-c", "moonlight", "-o", str(tmp_path / "sim")])
    assert result.exit_code != 0 and "moonlight" in str(result.exception or result.output)
    assert not (tmp_path / "sim").exists()


def test_a_method_that_never_answers_writes_strict_json(tmp_path: Path) -> None:
    # its median error over no estimates is NaN: summary.json said "median_abs_error_px": NaN
    import json

    from tralign.cli.main import app

    out = tmp_path / "sim"
    args = ["simulate", str(sample_path()), "-m", "ncc:min_confidence=1", "-k", "1", "--places-per-run", "1", "-o", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output

    def refuse(constant: str) -> None:
        raise ValueError(constant)

    row = json.loads((out / "summary.json").read_text(), parse_constant=refuse)["summary"][0]
    assert row["no_estimate_share"] == 1.0 and row["median_abs_error_px"] is None


def test_an_earlier_simulation_in_out_is_kept_unless_overwrite(tmp_path: Path) -> None:
    # simulate is not resumable and writes at its end: a second run into the same -o replaced the
    # first one's results silently, after all its work
    from tralign.cli.main import app

    out = tmp_path / "sim"
    out.mkdir()
    (out / "summary.json").write_text('{"earlier": true}')
    args = ["simulate", str(sample_path()), "-m", "ncc:min_confidence=1", "-k", "1", "--places-per-run", "1", "-o", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code != 0 and "--overwrite" in str(result.exception) and "summary.json" in str(result.exception)
    assert (out / "summary.json").read_text() == '{"earlier": true}' and not (out / "runs.csv").exists()
    result = CliRunner().invoke(app, [*args, "--overwrite"])
    assert result.exit_code == 0, result.output
    assert "earlier" not in (out / "summary.json").read_text()


def test_frames_below_min_confidence_are_held_and_counted_so() -> None:
    # An answer below min_confidence keeps the taught command like "no estimate", but the run's rows
    # counted it as steered: 'no estimate 0 %' was all the summary said of a robot that never corrected.
    from tralign.nav.simulate_results import summarize, summary_table

    profile = turning_profile(QUIET, 100.0)
    c = RepeatController(
        tralign.load_method("star-brief"),
        Map.from_images([np.zeros((32, 32), np.uint8)]),
        profile,
        ControllerConfig(pixel_turn_gain=QUIET.pixel_turn_gain, min_confidence=0.5),
    )

    def observe(true_shift: float, place: int, odom: float, rng: np.random.Generator):
        confidence = 0.2 if place % 2 else 0.9  # every other place too unsure to steer by
        return c.command(Estimate(shift=true_shift, confidence=confidence), odom)

    start = {"start_place": 0, "y0": 0.0, "phi0": 0.0, "odom_scale": 0.0}
    result = run_closed_loop(TaughtPath(profile, 100.0), 81, observe, QUIET, np.random.default_rng(0), RAD_PER_PX, start)
    held = [not f["steered"] for f in result.frames]
    assert held == [f["place"] % 2 == 1 for f in result.frames] and any(held)
    labels = {"dataset": "d", "method": "m", "condition": "real", "min_confidence": 0.5, "run": 0}
    (row,) = summarize([{**labels, **result.summary()}], [{**labels, **f} for f in result.frames])
    assert row["no_estimate_share"] == 0.0 and row["held_share"] == pytest.approx(np.mean(held))
    assert result.summary()["held_share"] == pytest.approx(np.mean(held))
    assert f"| {row['held_share']:.0%} |" in summary_table([row])


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ([], "it holds a list, not an object with a 'summary' list"),  # was TypeError: list indices must be integers
        ({"meta": {}}, "it holds an object, not an object with a 'summary' list"),  # was KeyError: 'summary'
        ({"summary": [5]}, "summary row 1 is a number, not an object"),
        ({"summary": [{"dataset": "d"}]}, "summary row 1 has no 'method'"),  # was KeyError: 'method'
        (
            {
                "summary": [
                    {
                        **dict.fromkeys(("dataset", "method", "condition", "min_confidence", "runs"), "x"),
                        "in_corridor_share": "all",
                    }
                ]
            },
            "summary row 1: 'in_corridor_share' is a string, not a number",  # was ValueError: Unknown format code '%'
        ),
    ],
)
def test_simulate_section_names_a_summary_of_another_shape(tmp_path: Path, content: object, message: str) -> None:
    from tralign.errors import DataError
    from tralign.nav.simulate_results import simulate_section

    (tmp_path / "summary.json").write_text(json.dumps(content))
    with pytest.raises(DataError) as info:
        simulate_section(tmp_path)
    assert str(info.value) == f"{tmp_path / 'summary.json'}: not a tralign simulate summary: {message}"


def test_simulate_section_reads_a_summary_without_the_later_columns(tmp_path: Path) -> None:
    from tralign.nav.simulate_results import simulate_section

    row = {"dataset": "d", "method": "m", "condition": "real", "min_confidence": 0.0, "runs": 2}
    row |= {"in_corridor_share": 0.5, "rms_lateral_m": 0.25, "no_estimate_share": 0.0}
    row |= {"median_abs_error_px": None, "median_latency_ms": 12.0}
    (tmp_path / "summary.json").write_text(json.dumps({"summary": [row]}))
    assert "| d | m | real | 0.0 | 2 | 50% | 0.25 | 0% | – | – | 12 | – |" in simulate_section(tmp_path)
