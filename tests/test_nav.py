"""The steering model: right estimates converge, error bursts push the robot off its path."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tralign.errors import ConfigError
from tralign.nav.steering import SteeringModel, simulate, simulate_run


def test_correct_estimates_bring_a_displaced_robot_back():
    traj = simulate(np.zeros(60), y0=0.8, phi0=0.1)
    assert traj.lost_at is None
    assert abs(traj.lateral_m[-1]) < 0.05 < 0.8


def test_a_burst_of_large_errors_gets_the_robot_lost_and_its_sign_matters():
    errors = np.zeros(40)
    errors[10:22] = 250.0  # the aligner keeps saying the scene moved right: the robot turns right
    traj = simulate(errors)
    assert traj.lost_at is not None and traj.lost_at >= 10
    assert traj.lateral_m[traj.lost_at] < 0  # turned right, i.e. negative offset
    mirrored = simulate(-errors)
    assert np.allclose(mirrored.lateral_m, -traj.lateral_m)


def test_no_estimate_keeps_the_heading():
    traj = simulate(np.full(5, np.nan), phi0=0.02, model=SteeringModel(step_m=1.0))
    assert np.allclose(np.diff(traj.lateral_m), np.sin(0.02))


def test_small_errors_stay_within_the_corridor():
    rng = np.random.default_rng(0)
    assert simulate(rng.normal(0, 10, 200)).lost_at is None


def test_simulate_run_groups_traversals():
    frame = pd.DataFrame(
        {
            "dataset": "d",
            "method": "m",
            "sequence": ["a"] * 3 + ["b"] * 3,
            "position": [2, 1, 3] * 2,
            "status": "ok",
            "gt": 0.0,
            "estimate": [0.0, 0.0, 0.0, 300.0, 300.0, 300.0],
        }
    )
    out = simulate_run(frame, SteeringModel(corridor_m=0.05)).set_index("sequence")
    assert not out.loc["a", "lost"] and out.loc["b", "lost"] and out.loc["a", "steps"] == 3


def _stored(tmp_path, rows):
    from test_stats import results_frame
    from tralign.evaluation.store import RunStore

    run = tmp_path / "run"
    RunStore(run).append(results_frame(rows).to_dict(orient="records"))
    return run


def test_a_synthetic_rendition_is_its_own_traversal(tmp_path):
    # `evaluate --condition clean --condition night` stores a clean and a night pair of every
    # place under one sequence: they used to be replayed as one traversal visiting each place
    # twice, alternating the two renditions (6 steps here instead of 3 and 3).
    import json

    from typer.testing import CliRunner

    from tralign.cli.main import app

    clean = [{"pair_id": f"p{i}", "position": i, "condition": "season_01", "estimate": 0.0} for i in range(3)]
    night = [
        {"pair_id": f"p{i}@night", "position": i, "condition": "night(synthetic)", "tags": "synthetic", "estimate": 400.0}
        for i in range(3)
    ]
    rows = [{"method": "m", "sequence": "season_01", "gt": 0.0, **r} for r in clean + night]
    run = _stored(tmp_path, rows)
    from tralign.evaluation.store import load_results

    out = simulate_run(load_results(run), SteeringModel(corridor_m=0.05)).set_index("condition")
    assert list(out["steps"]) == [3, 3]
    assert not out.loc["clean", "lost"] and out.loc["night(synthetic, s=0.6)", "lost"]
    shown = json.loads(
        CliRunner().invoke(app, ["nav", str(run), "--corridor-m", "0.05", "-f", "json", "--width-px", "1024"]).output
    )
    assert [(r["condition"], r["traversals"], r["lost_share"]) for r in shown] == [
        ("clean", 1, 0.0),
        ("night(synthetic, s=0.6)", 1, 1.0),
    ]
    plain = _stored(tmp_path / "plain", rows[:3])
    assert (
        "condition" not in json.loads(CliRunner().invoke(app, ["nav", str(plain), "-f", "json", "--width-px", "1024"]).output)[0]
    )


def test_a_run_without_ground_truth_is_a_clear_error(tmp_path):
    # used to end in pandas' KeyError: 'dataset' (simulate_run returned a frame without columns)
    from typer.testing import CliRunner

    from tralign.cli.main import app

    run = _stored(tmp_path, [{"method": "m", "pair_id": f"p{i}", "position": i, "gt": None, "estimate": 3.0} for i in range(3)])
    result = CliRunner().invoke(app, ["nav", str(run)])
    assert result.exit_code != 0 and "no pair with ground truth" in str(result.exception)


def test_a_gain_of_two_or_less_brings_a_robot_back_and_above_it_even_right_estimates_diverge():
    for gain in (0.5, 1.0, 1.9):
        assert abs(simulate(np.zeros(400), SteeringModel(gain=gain), y0=0.5).lateral_m[-1]) < 1e-3
    with pytest.raises(ConfigError, match="gain"):
        SteeringModel(gain=2.5)


def test_steps_without_an_estimate_are_counted(tmp_path):
    # "no estimate" keeps the heading: it was not counted anywhere in nav's output, so a method
    # that stays on the path by rarely answering looked like one that answers right
    import json

    from typer.testing import CliRunner

    from tralign.cli.main import app

    estimates = [0.0, None, None, 0.0]
    rows = [
        {"method": "m", "pair_id": f"p{i}", "position": i, "estimate": e, "status": "ok" if e is not None else "no-estimate"}
        for i, e in enumerate(estimates)
    ]
    run = _stored(tmp_path, rows)
    from tralign.evaluation.store import load_results

    assert simulate_run(load_results(run))["held_steps"].tolist() == [2]
    shown = json.loads(CliRunner().invoke(app, ["nav", str(run), "-f", "json", "--width-px", "1024"]).output)
    assert shown[0]["no_estimate_share"] == 0.5
    markdown = CliRunner().invoke(app, ["nav", str(run), "-f", "markdown", "--width-px", "1024"]).output
    assert "| no estimate % |" in markdown


def test_the_image_width_comes_from_the_runs_map_images(tmp_path):
    # a fixed 1024 px made a 640-px camera's pixel errors 1.6x too small an angle, silently
    import json

    import cv2
    from typer.testing import CliRunner

    from tralign.cli.main import app

    image = tmp_path / "map.png"
    cv2.imwrite(str(image), np.zeros((48, 640), np.uint8))
    rows = [
        {"method": "m", "pair_id": f"p{i}", "position": i, "gt": 0.0, "estimate": e, "map_path": str(image)}
        for i, e in enumerate([60.0, 60.0, 60.0, -10.0, 0.0, 30.0])
    ]
    run = _stored(tmp_path / "run", rows)

    def offsets(*extra):
        result = CliRunner().invoke(app, ["nav", str(run), "-f", "json", "--corridor-m", "50", *extra])
        assert result.exit_code == 0, result.output
        return json.loads(result.output)[0]["worst_offset_m"]

    assert offsets() == offsets("--width-px", "640") != offsets("--width-px", "1024")
    blind = _stored(tmp_path / "blind", [{**r, "map_path": str(tmp_path / "gone.png")} for r in rows])
    result = CliRunner().invoke(app, ["nav", str(blind)])
    assert result.exit_code != 0 and "--width-px" in str(result.exception) and "gone.png" in str(result.exception)
