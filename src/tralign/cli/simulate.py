"""``tralign simulate``: closed-loop teach-and-repeat on real images (see tralign.nav.simulate)."""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path

import typer

from tralign.cli.app import app
from tralign.cli.common import (
    SEED_MAX,
    command_line,
    console,
    load_datasets,
    number_range,
    overwrite_option,
    refuse_earlier_results,
)

#: what a simulation writes into its --out (tralign.nav.simulate_results.write_results)
SIMULATE_OUTPUTS = ("frames.parquet", "frames.csv", "runs.csv", "summary.json", "trajectories.png", "lateral.png")
_CONFIDENCES = number_range(0, 1)  # module level: ruff's B008 reads a call inside a list option's default as one


@app.command("simulate")
def simulate_command(
    dataset: Path = typer.Argument(..., help="Data set folder (e.g. stromovka, michigan)."),
    methods: list[str] = typer.Option(["star-brief"], "--method", "-m", help="Method spec; repeat for several."),
    runs: int = typer.Option(5, "--runs", "-k", min=1, help="Monte-Carlo runs per method and condition."),
    # bounded: numpy refuses a negative seed and the frames table stores it as int64, both after every run was driven
    seed: int = typer.Option(0, min=0, max=SEED_MAX, help="Seed of the initial poses and noise (shared by all methods)."),
    conditions: list[str] = typer.Option(
        ["real"], "--condition", "-c", help="real, or a synthetic condition (night...); repeatable."
    ),
    severity: float = typer.Option(0.6, callback=number_range(0, 1), help="Severity of the synthetic condition."),
    min_confidence: list[float] = typer.Option(
        [],
        "--min-confidence",
        callback=_CONFIDENCES,
        help="Also run with estimates below this confidence ignored; repeatable.",
    ),
    places_per_run: int = typer.Option(40, help="Places driven per run (from a random start place)."),
    place_spacing_m: float = typer.Option(1.0, help="Distance between the data set's places along the path (m)."),
    frame_step_m: float = typer.Option(0.5, help="Travel between camera frames (m)."),
    depth_m: float = typer.Option(10.0, help="Typical distance of the scenery (m), for the lateral-offset shift."),
    hfov_deg: float = typer.Option(70.0, help="Camera horizontal field of view (deg)."),
    gain: float = typer.Option(0.001, help="pixelTurnGain: rad/s of correction per px of shift (at most 1)."),
    odom_scale_sigma: float = typer.Option(0.02, help="Std of the per-run odometry scale error (0.02 = 2 %)."),
    odom_noise_m: float = typer.Option(0.02, help="Odometry random walk, m per sqrt(m) travelled."),
    angular_noise: float = typer.Option(0.01, help="Std of the actuation noise on the angular velocity (rad/s)."),
    out: Path = typer.Option(None, "--out", "-o", help="Run folder (default runs/simulate-<data set>)."),
    overwrite: bool = overwrite_option("frames, runs, summary and figures"),
) -> None:
    """Repeat a taught path from perturbed starts, seeing real images shifted by the robot's pose.

    Writes frames.parquet, runs.csv, summary.json, trajectories.png and lateral.png to the run folder.
    """
    from tralign.images.conditions import TRANSFORMS
    from tralign.nav.simulate import SimConfig, simulate_method
    from tralign.nav.simulate_results import write_results

    for condition in conditions:
        if condition != "real":
            TRANSFORMS.get(condition)  # an unknown name fails here, naming the known ones, before any run
    ds = load_datasets([dataset], protocol="first-session")[0]
    out = out or Path("runs") / f"simulate-{ds.name}"
    refuse_earlier_results(out, SIMULATE_OUTPUTS, overwrite)
    frame_rows, run_rows = [], []
    base = SimConfig(
        places_per_run=places_per_run,
        place_spacing_m=place_spacing_m,
        frame_step_m=frame_step_m,
        depth_m=depth_m,
        hfov_deg=hfov_deg,
        pixel_turn_gain=gain,
        odom_scale_sigma=odom_scale_sigma,
        odom_noise_m=odom_noise_m,
        angular_noise=angular_noise,
        severity=severity,
    )
    for condition in conditions:
        for threshold in [None, *min_confidence]:
            cfg = replace(base, condition=condition, min_confidence=threshold)
            for method in methods:
                console.print(
                    f"{ds.name}: {method}, {condition}, min confidence {threshold}: {runs} runs", highlight=False, markup=False
                )
                frames, per_run = simulate_method(ds, method, cfg, runs, seed)
                frame_rows += frames
                run_rows += per_run
    meta = {
        "command": command_line(),
        "dataset": str(dataset),
        "runs": runs,
        "seed": seed,
        "config": {k: v for k, v in asdict(base).items() if k not in ("condition", "min_confidence")},
    }
    summary = write_results(out, frame_rows, run_rows, meta)
    print(json.dumps(summary["summary"], indent=2, default=str, allow_nan=False))
    console.print(f"results in {out}", highlight=False, markup=False)
