"""``tralign replay``: shift over distance of a repeat bag against its teach bag."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from tralign.cli.app import app
from tralign.cli.common import console, overwrite_option, refuse_earlier_results


@app.command("replay")
def replay_command(
    teach_bag: Path = typer.Argument(..., help="Bag recorded while teaching (ROS 1 .bag or ROS 2 folder)."),
    repeat_bag: Path = typer.Argument(..., help="Bag recorded while repeating."),
    topic: str = typer.Option(..., "--topic", "-t", help="Image topic (sensor_msgs/Image or CompressedImage)."),
    method: str = typer.Option("star-brief", "--method", "-m", help="Method spec."),
    repeat_topic: str = typer.Option(None, help="Image topic of the repeat bag, if it differs."),
    odom_topic: str = typer.Option(None, help="nav_msgs/Odometry topic (default: the first in each bag)."),
    out: Path = typer.Option(Path("runs/replay"), "--out", "-o", help="Folder for replay.csv, summary.json, shift.png."),
    profile: Path = typer.Option(
        None, help="Taught profile (BearNav Path YAML, e.g. MAP/profiles/teach.yaml): adds the commands (forward, angular)."
    ),
    gain: float = typer.Option(0.001, help="pixel_turn_gain (rad/s per px) of those commands."),
    image_bits: int = typer.Option(
        16,
        "--image-bits",
        min=9,
        max=16,
        help="Significant bits of 16-bit frames, as for import-bag: 12 for a 12-bit camera whose values run 0..4095.",
    ),
    overwrite: bool = overwrite_option("replay.csv, summary.json and shift.png"),
) -> None:
    """Align every repeat frame against the taught frame nearest in odometry distance."""
    refuse_earlier_results(out, ("replay.csv", "summary.json", "shift.png"), overwrite)
    from tralign.nav.controller import ControllerConfig, TaughtProfile
    from tralign.nav.replay import replay, write_replay

    taught = None if profile is None else TaughtProfile.from_bearnav(profile)
    table, summary = replay(
        teach_bag,
        repeat_bag,
        topic,
        method,
        repeat_topic=repeat_topic,
        odom_topic=odom_topic,
        profile=taught,
        config=ControllerConfig(pixel_turn_gain=gain),
        image_bits=image_bits,
    )
    write_replay(out, table, summary)
    print(json.dumps(summary, indent=2))
    console.print(f"shift over distance: {out / 'shift.png'}", highlight=False, markup=False)
