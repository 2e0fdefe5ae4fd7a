"""``tralign ros2 teach|repeat|play``: the ROS 2 nodes (the ``ros2`` extra), parameters after ``--ros-args``."""

from __future__ import annotations

from pathlib import Path

import typer

from tralign.cli.app import app
from tralign.nav.ros2_params import parameters_for

ros2_app = typer.Typer(
    help="ROS 2 teach and repeat nodes (pip install 'tralign\\[ros2]'). Parameters: --ros-args -p name:=value.",
    no_args_is_help=True,
)
app.add_typer(ros2_app, name="ros2")

# everything after the command (--ros-args -p ..., -r ...) goes to rclpy untouched
PASS_THROUGH = {"allow_extra_args": True, "ignore_unknown_options": True}


def _help(node: str, what: str) -> str:
    lines = [what, "Parameters (--ros-args -p name:=value; docs/robot.md has the table):"]
    lines += [f"{p.name} (default {p.default!r}): {p.doc}" for p in parameters_for(node)]
    return "\n\n".join(lines)


def _ros_args(name: str, extra: list[str]) -> list[str]:
    from tralign.errors import ConfigError

    if extra and extra[0] != "--ros-args":
        raise ConfigError(f"unexpected argument {extra[0]!r}: parameters go after --ros-args, e.g. --ros-args -p map:=DIR")
    return [name, *extra]


@ros2_app.command(
    "teach",
    context_settings=PASS_THROUGH,
    help=_help("teach", "Record a map folder while the robot is driven (~/stop, Ctrl-C or SIGTERM finish it)."),
)
def teach_command(ctx: typer.Context) -> None:
    from tralign.nav.ros2 import teach_main

    raise typer.Exit(teach_main(_ros_args("tralign-ros2-teach", ctx.args)))


@ros2_app.command(
    "repeat",
    context_settings=PASS_THROUGH,
    help=_help("repeat", "Repeat a taught map: cmd_vel from the taught profile and the image shift; diagnostics per frame."),
)
def repeat_command(ctx: typer.Context) -> None:
    from tralign.nav.ros2 import repeat_main

    raise typer.Exit(repeat_main(_ros_args("tralign-ros2-repeat", ctx.args)))


@ros2_app.command("play", context_settings=PASS_THROUGH)
def play_command(
    ctx: typer.Context,
    bag: Path = typer.Argument(..., help="ROS 2 bag folder (a ROS 1 bag: convert it with rosbags-convert first)."),
    topic: list[str] = typer.Option(None, "--topic", "-t", help="Topic to play (repeatable; default: every topic)."),
    rate: float = typer.Option(1.0, help="Playback speed factor."),
    restamp: bool = typer.Option(False, help="Set header stamps to the time of publishing (for latency measurements)."),
    wait: float = typer.Option(10.0, help="Seconds to wait for a subscriber on each topic before playing."),
) -> None:
    """Publish a bag's messages with their recorded timing (for the nodes, where `ros2 bag play` is missing)."""
    from tralign.nav.ros2_play import play_main

    raise typer.Exit(play_main(bag, topic or None, rate, restamp, wait, _ros_args("tralign-ros2-play", ctx.args)))
