"""``tralign import-bag``: frames of a ROS 1/ROS 2 bag into a data set tralign can load."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape

from tralign.cli.app import app
from tralign.cli.common import MAX_PRINTED_PROBLEMS, console, number_range


@app.command("import-bag")
def import_bag_command(
    bag: Path = typer.Argument(..., help="ROS 1 .bag file or ROS 2 bag folder."),
    topic: str = typer.Option(..., "--topic", "-t", help="Image topic (sensor_msgs/Image or CompressedImage)."),
    out: Path = typer.Option(..., "--out", "-o", help="Data-set folder (Consolidated layout; created, other traversals kept)."),
    every: str = typer.Option(None, help="Keep a frame every 0.5m of odometry distance or every 2s (default: every frame)."),
    name: str = typer.Option(None, help="Traversal name (default: the bag's name)."),
    condition: str = typer.Option("", help="Label of this traversal, e.g. day, transition, night."),
    odom_topic: str = typer.Option(None, help="nav_msgs/Odometry topic (default: the first one in the bag)."),
    overwrite: bool = typer.Option(
        False, help="Replace a traversal of the same name already in OUT (or PNGs in its folder OUT's CSV does not list)."
    ),
    max_pixels: float = typer.Option(
        24e6,
        "--max-pixels",
        min=0,
        callback=number_range(0),
        help="Skip compressed frames larger than this (width x height, from their header), as evaluate would; 0: no limit.",
    ),
    image_bits: int = typer.Option(
        16,
        "--image-bits",
        min=9,
        max=16,
        help="Significant bits of 16-bit frames (mono16, 16UC1, 16-bit PNG), 9 to 16: 12 for a 12-bit camera whose values "
        "run 0..4095 (kept as value >> 4); the default 16 keeps the top byte (>> 8), which leaves such a camera black.",
    ),
) -> None:
    """Extract frames of TOPIC from BAG with timestamps and travelled distance; ground truth stays empty."""
    from tralign.datasets.rosbag import import_bag

    info = import_bag(
        bag,
        topic,
        out,
        every=every,
        traversal=name,
        condition=condition,
        odom_topic=odom_topic,
        overwrite=overwrite,
        max_pixels=int(max_pixels) or None,
        image_bits=image_bits,
    )
    # at most MAX_PRINTED_PROBLEMS, as for a data set's problems: a bag of 100,000 unreadable frames printed them all
    for problem in info["problems"][:MAX_PRINTED_PROBLEMS]:
        console.print(f"[yellow]skipped frame:[/] {escape(str(problem))}", highlight=False)
    if len(info["problems"]) > MAX_PRINTED_PROBLEMS:
        more = len(info["problems"]) - MAX_PRINTED_PROBLEMS
        console.print(f"[yellow]skipped frame:[/] ... and {more} more", highlight=False)
    odometry = f"distance from {info['odometry']}" if info["odometry"] else "no odometry in the bag"
    console.print(
        f"{info['traversal']}: kept {info['kept']} of {info['messages']} frames from {topic} ({odometry}) -> {info['csv']}",
        highlight=False,
        markup=False,
    )
