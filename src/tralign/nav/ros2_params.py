"""The parameters of ``tralign ros2 teach`` and ``tralign ros2 repeat``: one table, read by the
nodes (``--ros-args -p name:=value``), by ``--help`` and checked against docs/robot.md.

No rclpy here, so the table can be shown and tested where ROS 2 is not installed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from tralign.errors import ConfigError


@dataclass(frozen=True)
class Param:
    name: str
    default: Any  # its type is the parameter's type
    doc: str
    nodes: str = "teach, repeat"
    minimum: float | None = None  # a number below it is refused (it would otherwise read as "off")
    maximum: float | None = None  # a number above it is refused


PARAMETERS = [
    Param("map", "", "map folder: written by teach, read by repeat (required)"),
    Param("traversal", "", "traversal name in the map (teach: default `teach`; repeat: default the map's first)"),
    Param("image_topic", "/camera/image_raw", "camera topic"),
    Param("compressed", False, "the camera topic carries `sensor_msgs/CompressedImage` (else `sensor_msgs/Image`)"),
    Param("odom_topic", "/odom", "`nav_msgs/Odometry` topic: distance = path length of its positions"),
    Param(
        "odom_timeout",
        5.0,
        "s without odometry after which the node warns (naming the odometry topics it sees; 0: never)",
        "teach, repeat",
        minimum=0,
    ),
    Param("cmd_vel_topic", "/cmd_vel", "`geometry_msgs/Twist` commands: recorded by teach, published by repeat"),
    Param(
        "image_bits",
        16,
        "significant bits of 16-bit frames (mono16, 16UC1, 16-bit PNG), 9 to 16: 12 for a 12-bit camera whose values run "
        "0..4095 (the default 16 keeps the top byte, which leaves such a camera black)",
        minimum=9,
        maximum=16,
    ),
    Param("reliable", False, "subscribe RELIABLE (lossless from a reliable publisher); default BEST_EFFORT matches any"),
    Param("spacing", 0.5, "metres of odometry between map images (0: every frame)", "teach", minimum=0),
    Param("velocity_source", "auto", "taught profile from `cmd_vel`, `odometry` (its twist) or `auto` (cmd_vel if any)", "teach"),
    Param("condition", "", "label of the traversal in consolidated.csv (day, night...)", "teach"),
    Param(
        "overwrite",
        False,
        "replace a traversal of the same name already in the map (or PNGs in its folder the map does not list)",
        "teach",
    ),
    Param("method", "grief-star-brief", "method spec (`tralign list`)", "repeat"),
    Param("profile", "", "taught profile (BearNav `Path` YAML); default the map's `profiles/<traversal>.yaml`", "repeat"),
    Param("forward", 0.3, "m/s when the map has no profile (taught angular 0)", "repeat"),
    Param("pixel_turn_gain", 0.001, "rad/s per px of shift (BearNav's pixelTurnGain; from -1 to 1)", "repeat"),
    Param("max_correction", 0.0, "rad/s clamp of the correction (0: none)", "repeat"),
    Param("min_confidence", 0.0, "estimates below it steer like no estimate (0: off)", "repeat"),
    Param("autostart", True, "start repeating at once (else wait for `~/start`)", "repeat"),
    Param("finish_margin", 0.5, "m past the last map place where the repeat finishes (negative: never)", "repeat"),
    Param("odom_wait", 0.1, "s a frame waits for odometry at its stamp before using the latest (0: never)", "repeat", minimum=0),
    Param("image_timeout", 1.0, "s without a frame before a zero command (0: off)", "repeat", minimum=0),
    Param("debug_image", False, "publish `~/debug_image` (matches drawn) while someone subscribes", "repeat"),
    Param(
        "threads",
        1,
        "threads for the method: `fuse` (also as `multi`'s inner method) runs its stages in them, one OpenCV/torch "
        "thread each; any other method gets them as OpenCV/torch threads (0: the libraries' default)",
        "repeat",
        minimum=0,
    ),
    Param("record_experience", False, "keep the finished repeat in the map as a new experience (`experiences/`)", "repeat"),
    Param("experience_label", "", "its label (default `repeat-<UTC time>`)", "repeat"),
]


def parameters_for(node: str) -> list[Param]:
    return [p for p in PARAMETERS if node in p.nodes]


def _render(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return f'"{value}"' if isinstance(value, str) else repr(value)


def parameter_table() -> str:
    """The Markdown table in docs/robot.md (``tests/test_ros2.py`` checks that they agree)."""
    lines = ["| parameter | node | default | meaning |", "|---|---|---|---|"]
    for p in PARAMETERS:
        lines.append(f"| `{p.name}` | {p.nodes} | `{_render(p.default)}` | {p.doc} |")
    return "\n".join(lines)


def coerce(param: Param, value: Any) -> Any:
    """A ``-p name:=value`` override as the parameter's type (ROS parses ``1`` as an integer,
    ``true`` as a bool); a ConfigError that names the parameter otherwise."""
    value = _typed(param, value)
    # -p spacing:=-0.5 kept every frame, -p image_timeout:=-1 turned the camera watchdog off:
    # a negative number read as the parameter's "0: off"
    if param.minimum is not None and value < param.minimum:
        raise ConfigError(f"parameter {param.name} must be at least {param.minimum:g} ({param.doc}), not {value!r}")
    if param.maximum is not None and value > param.maximum:
        raise ConfigError(f"parameter {param.name} must be at most {param.maximum:g} ({param.doc}), not {value!r}")
    return value


def _typed(param: Param, value: Any) -> Any:
    kind = type(param.default)
    try:
        if kind is bool:
            if isinstance(value, str) and value.lower() in ("true", "false"):
                return value.lower() == "true"
            if isinstance(value, bool):
                return value
            raise ValueError
        if kind is float and not isinstance(value, bool):
            number = float(value)
            if not math.isfinite(number):  # no parameter means anything by NaN or inf (0 is "off")
                raise ValueError
            return number
        if kind is int and not isinstance(value, bool) and float(value) == int(value):
            return int(value)
        if kind is str:
            return str(value)
    except (TypeError, ValueError):
        pass
    wanted = "finite float" if kind is float else kind.__name__
    raise ConfigError(f"parameter {param.name} must be a {wanted}, not {value!r}")
