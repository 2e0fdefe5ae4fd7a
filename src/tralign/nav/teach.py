"""Teaching a map while the robot is driven: the teach node's logic, without ROS.

:class:`TeachRecorder` takes camera frames (``sensor_msgs/Image`` or ``CompressedImage``),
``nav_msgs/Odometry`` and, optionally, the operator's ``geometry_msgs/Twist`` commands, and
writes the map folder that ``tralign import-bag`` writes and ``tralign.Map.from_folder`` reads::

    MAP/images/<traversal>/<position:06d>.png     a frame every ``spacing_m`` of travel
    MAP/consolidated.csv                          one row per kept frame (import-bag's columns)
    MAP/profiles/<traversal>.yaml                 the taught velocity profile, BearNav's format
                                                  (OpenCV YAML, ``Path``: distance, forward,
                                                  angular, flipper per change of command)
    MAP/profiles/<traversal>.json                 what was recorded (counts, problems, source)

The frames kept are those ``import-bag --every <spacing>m`` keeps from the same stream (the
same :class:`~tralign.datasets.rosbag.EverySelector`, the same distance: the path length of the
odometry positions interpolated at the frame's stamp). To interpolate rather than guess, a
frame waits until odometry at or after its stamp has arrived (at most ``max_pending`` frames
wait; at :meth:`TeachRecorder.finish` the rest use the latest odometry, as import-bag clamps).

Writes are atomic (a temporary file renamed over the target): each image, then the CSV and the
profile after every kept frame, so the folder on disk is a complete map of the path so far
whenever the node is stopped, by Ctrl-C, a service call or a crash.

The profile comes from ``velocity_source``: ``cmd_vel`` (the commands the robot was driven
with, as BearNav records them), ``odometry`` (the measured twist) or ``auto`` (the commands if
any arrived, else the odometry).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import deque
from pathlib import Path
from typing import Any

import cv2

from tralign.datasets.rosbag import (
    EverySelector,
    Frame,
    check_frames_folder,
    check_traversal_name,
    csv_row,
    other_traversals,
    write_csv,
)
from tralign.errors import ConfigError, DataError
from tralign.images.io import check_image_bits
from tralign.nav.ros2_node import OdometryTrack, decode, no_odometry_warning, stamp_ns

VELOCITY_SOURCES = ("auto", "cmd_vel", "odometry")
NO_ODOMETRY_YET = "no odometry yet, frame skipped"


def write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


def profile_yaml(rows: list[tuple[float, float, float]]) -> str:
    """BearNav's path profile (``<prefix>.yaml``): ``Path`` = distance, forward, angular, flipper per row."""
    values = ", ".join(f"{d:.9g}, {f:.9g}, {a:.9g}, 0." for d, f, a in rows)
    return f"%YAML:1.0\n---\nPath: [ {values} ]\n"


def profile_path(map_folder: str | Path, traversal: str | None = None) -> Path:
    """Where the teach node put the profile of ``traversal`` (default: the map's first traversal)."""
    folder = Path(map_folder)
    if traversal is None:
        import csv

        with (folder / "consolidated.csv").open(newline="") as f:
            first = next(csv.DictReader(f), None)
        traversal = first["traversal"] if first else ""
    return folder / "profiles" / f"{traversal}.yaml"


class TeachRecorder:
    """The teach node's callbacks (see the module docstring); :meth:`finish` once at the end."""

    def __init__(
        self,
        out: str | Path,
        traversal: str = "teach",
        spacing_m: float = 0.5,
        topic: str = "",
        condition: str = "",
        overwrite: bool = False,
        velocity_source: str = "auto",
        source: str = "ros2 teach",
        max_pending: int = 30,
        image_bits: int = 16,
    ):
        check_traversal_name(traversal)
        self.image_bits = check_image_bits(image_bits)
        number = isinstance(spacing_m, (int, float)) and not isinstance(spacing_m, bool)
        if not (number and math.isfinite(spacing_m) and spacing_m >= 0):  # -0.5 or NaN kept every frame
            raise ConfigError(f"spacing must be a finite number of metres >= 0 (0: every frame), not {spacing_m!r}")
        if velocity_source not in VELOCITY_SOURCES:
            raise ConfigError(f"velocity_source must be one of {', '.join(VELOCITY_SOURCES)}, not {velocity_source!r}")
        self.out, self.traversal, self.topic, self.condition, self.source = Path(out), traversal, topic, condition, source
        self.spacing_m, self.velocity_source, self.max_pending = spacing_m, velocity_source, max_pending
        self.out.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.out / "consolidated.csv"
        self.kept_rows = other_traversals(
            self.csv_path, traversal, overwrite, hint="set -p overwrite:=true or another -p traversal:=NAME"
        )
        self.folder = self.out / "images" / traversal
        check_frames_folder(self.folder, self.out, self.kept_rows, overwrite, ("-p overwrite:=true", "-p traversal:=NAME"))
        profiles = self.out / "profiles"
        if overwrite:
            # The CSV first: a node killed before its first kept frame left rows of the old
            # traversal naming the images deleted here (a map that fails at its first place)
            if self.csv_path.is_file():
                write_csv(self.csv_path, self.kept_rows)
            for old in [*self.folder.glob("*.png"), profiles / f"{traversal}.yaml", profiles / f"{traversal}.json"]:
                old.unlink(missing_ok=True)  # the old profile too: a run without one would have kept it
        self.folder.mkdir(parents=True, exist_ok=True)
        profiles.mkdir(exist_ok=True)
        self.selector = EverySelector((spacing_m, "m") if spacing_m > 0 else None)
        self.odometry = OdometryTrack()
        self.pending: deque[tuple[object, bool, int]] = deque()
        self.rows: list[dict[str, str]] = []
        self.first_time_ns: int | None = None
        self.problems = ProblemLog()
        self.command_rows: list[tuple[float, float, float]] = []
        self.odometry_rows: list[tuple[float, float, float]] = []
        self.finished = False
        self.started = time.time()
        self.frames_received = 0  # camera messages, also those still waiting for odometry
        # skipped frames, counted: "N of M kept" did not say that frames before any odometry were skipped
        self.frames_without_odometry = 0
        self.frames_unreadable = 0

    # --- callbacks --------------------------------------------------------------------------

    def on_odometry(self, msg: object) -> None:
        if self.finished:  # the map is closed: what still arrives is not part of it
            return
        try:
            distance = self.odometry.add(msg)
        except DataError as err:  # as import-bag: the message is left out and listed
            self.problems.add("odometry messages left out", f"odometry at {stamp_ns(msg)} ns: {err}")
            return
        if getattr(msg, "twist", None) is not None:
            self._add_velocity(self.odometry_rows, distance, self.odometry.twist, "odometry twist", f" at {stamp_ns(msg)} ns")
        self._drain()

    def on_cmd_vel(self, msg: object) -> None:
        if self.finished:
            return
        command = (float(msg.linear.x), float(msg.angular.z))  # type: ignore[attr-defined]
        self._add_velocity(self.command_rows, self.odometry.distance, command, "cmd_vel")

    def _add_velocity(
        self, rows: list[tuple[float, float, float]], distance: float, velocity: tuple[float, float], what: str, when: str = ""
    ) -> None:
        # A NaN went into the YAML as `nan`, which OpenCV reads back as a string and real() as
        # 1.8e308: the repeat would have sent that forward speed. Left out and listed instead.
        if not all(math.isfinite(v) for v in velocity):
            self.problems.add(
                f"{what} values not finite, left out of the profile",
                f"{what}{when} ({velocity[0]}, {velocity[1]}) is not finite: left out of the profile",
            )
            return
        _append_change(rows, (distance, *velocity))

    def on_image(self, msg: object, compressed: bool = False, received_ns: int | None = None) -> None:
        if self.finished:
            return
        self.frames_received += 1
        self.pending.append((msg, compressed, time.time_ns() if received_ns is None else received_ns))
        while len(self.pending) > self.max_pending:  # odometry lags far behind: place the oldest by the latest
            self._keep(*self.pending.popleft())
        self._drain()

    def _drain(self, force: bool = False) -> None:
        while self.pending and (force or self._ready(self.pending[0][0])):
            self._keep(*self.pending.popleft())

    def _ready(self, msg: object) -> bool:
        stamp = stamp_ns(msg)
        return self.odometry.count > 0 and (stamp is None or self.odometry.covers(stamp))

    def _keep(self, msg: object, compressed: bool, received_ns: int) -> None:
        stamp = stamp_ns(msg)
        t = received_ns if stamp is None else stamp
        if self.odometry.count == 0 and self.spacing_m > 0:
            self.frames_without_odometry += 1
            self.problems.add(f"frames: {NO_ODOMETRY_YET}", f"frame at {t} ns: {NO_ODOMETRY_YET}")
            return
        distance = self.odometry.at(stamp) if self.odometry.count else None
        position = self.selector.position(t, distance)
        if position is None:
            return
        try:
            image = decode(msg, compressed, self.image_bits)
            ok, png = cv2.imencode(".png", image)
            if not ok:
                raise DataError("PNG encoding failed")
        except Exception as err:  # a bad frame is skipped (and listed), the recording goes on
            self.frames_unreadable += 1
            self.problems.add("frames that could not be read", f"message {self.selector.seen} at {t} ns: {err}")
            return
        name = f"{position:06d}.png"
        write_atomic(self.folder / name, png.tobytes())
        self.first_time_ns = t if self.first_time_ns is None else self.first_time_ns
        frame = Frame(position, t, t, distance, image)
        image_path = f"images/{self.traversal}/{name}"
        self.rows.append(csv_row(frame, self.traversal, image_path, self.first_time_ns, self.condition, self.topic, self.source))
        self.save()

    def missing_odometry(self, topic: str, waited_s: float, odometry_topics: list[str] | None = None) -> str | None:
        """The warning when no usable odometry has arrived on ``topic`` in ``waited_s`` seconds
        (:func:`~tralign.nav.ros2_node.no_odometry_warning`; None once some has)."""
        frames = f"{self.frames_received} camera frames received"
        frames += ", each waits for odometry or is skipped: no map image is kept" if self.spacing_m > 0 else ""
        return no_odometry_warning(self.odometry, topic, waited_s, frames, odometry_topics)

    # --- files ------------------------------------------------------------------------------

    def profile_rows(self) -> tuple[str, list[tuple[float, float, float]]]:
        """``(source used, rows)`` of the taught profile."""
        if self.velocity_source == "cmd_vel" or (self.velocity_source == "auto" and self.command_rows):
            return "cmd_vel", self.command_rows
        return "odometry", self.odometry_rows

    def save(self) -> None:
        """Write the CSV and the profile as they are now (atomically)."""
        write_csv(self.csv_path, [*self.kept_rows, *self.rows])
        _, rows = self.profile_rows()
        if rows:
            write_atomic(self.out / "profiles" / f"{self.traversal}.yaml", profile_yaml(rows).encode())

    def finish(self) -> dict[str, Any]:
        """Place the frames still waiting, write everything, and say what was recorded."""
        if not self.finished:
            self._drain(force=True)
            self.finished = True
            self.save()
            write_atomic(self.out / "profiles" / f"{self.traversal}.json", json.dumps(self.summary(), indent=2).encode())
        return self.summary()

    def summary(self) -> dict[str, Any]:
        source, rows = self.profile_rows()
        return {
            "traversal": self.traversal,
            "spacing_m": self.spacing_m,
            "frames_seen": self.selector.seen,
            "frames_kept": len(self.rows),
            "frames_waiting": len(self.pending),
            "distance_m": self.odometry.distance,
            "odometry_messages": self.odometry.count,
            "frames_received": self.frames_received,
            "frames_without_odometry": self.frames_without_odometry,
            "frames_unreadable": self.frames_unreadable,
            "velocity_source": source,
            "profile_rows": len(rows),
            "image_bits": self.image_bits,
            "problems": self.problems.lines(),
            "csv": os.fspath(self.csv_path),
            "seconds": time.time() - self.started,
        }


class ProblemLog:
    """The problems of a recording, bounded: the first :attr:`keep` of each kind word for word, the
    others counted. A teach node lives for hours; odometry with a bad field at 50 Hz made one line
    per message, a list that grew without end and a closing summary of thousands of alike lines."""

    def __init__(self, keep: int = 10):
        self.keep = keep
        self.counts: dict[str, int] = {}
        self.kept: list[str] = []

    def add(self, kind: str, text: str) -> None:
        seen = self.counts.get(kind, 0)
        self.counts[kind] = seen + 1
        if seen < self.keep:
            self.kept.append(text)

    def __len__(self) -> int:
        return sum(self.counts.values())

    def lines(self) -> list[str]:
        """The problems kept, then one line per kind with more than :attr:`keep` (its count
        beyond them; the line ends with the kind, so that a filter on the kind sees it too)."""
        more = [f"{n - self.keep} more {kind}" for kind, n in self.counts.items() if n > self.keep]
        return [*self.kept, *more]


def image_bits_warning(map_folder: str | Path, traversal: str | None, image_bits: int) -> str | None:
    """Why a repeat with ``image_bits`` may not see what was taught (None when it will, or when the map does not say):
    the teach node recorded the bits it kept of 16-bit frames in ``profiles/<traversal>.json``, and the taught images
    are 8-bit already, so only the live frames are converted by the repeat's own ``image_bits``."""
    try:
        record = json.loads(profile_path(map_folder, traversal).with_suffix(".json").read_text())
    except (OSError, ValueError, TypeError, KeyError, StopIteration):
        return None  # not a map the teach node made (BearNav, a folder of images): nothing recorded
    taught = record.get("image_bits") if isinstance(record, dict) else None
    if not isinstance(taught, int) or isinstance(taught, bool) or taught == image_bits:
        return None
    return (
        f"the map was taught with image_bits={taught} and this repeat has image_bits={image_bits}: 16-bit live frames "
        f"are converted otherwise than the taught ones were (-p image_bits:={taught} to match)"
    )


def summary_lines(summary: dict[str, Any]) -> list[str]:
    """What the teach node prints at its end (a :meth:`TeachRecorder.summary`): the frames kept of
    those received, why the others were not, then each problem (the frames skipped for want of
    odometry only as their count: one line each said the same thing)."""
    left_out = summary["frames_seen"] - summary["frames_kept"] - summary["frames_unreadable"]
    why = [
        (summary["frames_without_odometry"], "skipped: no odometry had arrived yet"),
        (summary["frames_unreadable"], "skipped: could not be read"),
        (summary["frames_waiting"], "still waiting for odometry"),
        (left_out, f"left out by the {summary['spacing_m']:g} m spacing"),
    ]
    reasons = "; ".join(f"{n} {what}" for n, what in why if n > 0)
    first = (
        f"tralign teach: {summary['frames_kept']} of {summary['frames_received']} frames kept over {summary['distance_m']:.2f} m"
        f"{f' ({reasons})' if reasons else ''}, profile from {summary['velocity_source']} ({summary['profile_rows']} rows)"
        f" -> {summary['csv']}"
    )
    problems = [p for p in summary["problems"] if not p.endswith(NO_ODOMETRY_YET)]
    return [first, *(f"tralign teach: skipped: {problem}" for problem in problems)]


def _append_change(rows: list[tuple[float, float, float]], row: tuple[float, float, float]) -> None:
    """Append a profile row when the command differs from the last one (as BearNav records)."""
    if not rows or rows[-1][1:] != row[1:]:
        rows.append(row)
