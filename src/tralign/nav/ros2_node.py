"""The repeat node's logic without ROS: odometry and camera frames in, a command per frame out.

:class:`RepeatNodeLogic` takes messages (anything with the fields of ``sensor_msgs/Image`` or
``CompressedImage`` and ``nav_msgs/Odometry``: rclpy's messages, or plain objects in tests) and
calls ``publish(forward, angular)``; the rclpy glue in :mod:`tralign.nav.ros2` only moves
messages in and out. Behaviour, as a robot needs it:

* **The newest frame.** :meth:`RepeatNodeLogic.submit` (the subscription callback) keeps one
  frame; a frame not yet taken when the next arrives is replaced and counted in ``dropped``.
  :meth:`RepeatNodeLogic.process_next` (a worker thread) aligns the newest one. So the robot
  steers by the latest image however slow the method, and the drops say how far behind it is.
* **Distance.** The path length of the odometry positions (as ``tralign import-bag`` computes
  it), interpolated at the image's stamp. A frame waits up to ``odom_wait_s`` for odometry at
  or after its stamp (which may still be queued behind it), then takes the latest distance:
  a repeat never waits long for odometry.
* **A bad frame never stops the robot.** A frame that cannot be decoded or aligned counts as
  "no estimate" (reason ``bad frame: ...``, counted in ``bad_frames``) and the taught command is
  published, as for any frame without an estimate.
* **Start, pause, stop.** ``start()``/``pause()``/``stop()`` (the node's services); pausing or
  stopping publishes a zero command at once, and no command follows while paused. The repeat
  finishes by itself ``finish_margin_m`` past the last map place.
* **Hooks.** ``frame_hooks`` are called after each published command with
  ``(image or None, FrameRecord, Command)``; ``finished_hooks`` once with the
  :class:`RepeatReport` when the repeat stops or finishes (e.g. to keep the run as a new
  experience of the map).

Sign convention: shifts are ``x_live - x_map`` px; the command is ``taught_angular -
pixel_turn_gain * shift`` (see :mod:`tralign.nav.controller`).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from tralign.errors import DataError
from tralign.images.io import DEFAULT_MAX_PIXELS, check_image_bits
from tralign.nav.controller import Command, RepeatController
from tralign.types import Estimate

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"


def stamp_ns(msg: object) -> int | None:
    """The message's ``header.stamp`` in ns, or None when it has none (or a zero stamp)."""
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    if stamp is None:
        return None
    value = int(stamp.sec) * 1_000_000_000 + int(getattr(stamp, "nanosec", getattr(stamp, "nsec", 0)))
    return value or None


class ArrayData:
    """A message whose ``data`` is a uint8 array: rclpy gives ``array('B')``, other sources
    ``bytes``, and the decoder reads it as a numpy array (no copy)."""

    def __init__(self, msg: object):
        self._msg = msg
        self.data = np.frombuffer(memoryview(msg.data).cast("B"), np.uint8)  # type: ignore[attr-defined]

    def __getattr__(self, name: str) -> object:
        return getattr(self._msg, name)


def decode(msg: object, compressed: bool, image_bits: int = 16) -> np.ndarray:
    """A camera message as uint8 (``image_bits``: significant bits of a 16-bit frame)."""
    from tralign.datasets.rosbag import decode_image

    return decode_image(ArrayData(msg), COMPRESSED_TYPE if compressed else IMAGE_TYPE, DEFAULT_MAX_PIXELS, image_bits)


class OdometryTrack:
    """Distance travelled: the path length of the odometry positions, kept with their stamps.

    Thread-safe (odometry arrives on one thread, frames are aligned on another).
    """

    def __init__(self, keep: int = 4000):
        self._stamps: deque[int] = deque(maxlen=keep)
        self._distances: deque[float] = deque(maxlen=keep)
        self._last_xyz: tuple[float, float, float] | None = None
        self._lock = threading.Condition()
        self.distance = 0.0
        self.count = 0
        self.received = 0  # messages added, also those left out (not finite)
        self.first_refusal = ""  # why the first message left out was
        self.twist: tuple[float, float] = (0.0, 0.0)  # (forward, angular) of the latest message

    def add(self, msg: object) -> float:
        """Add one ``nav_msgs/Odometry``; the distance so far. A message whose position is not
        finite is left out (a :class:`DataError`), as ``tralign import-bag`` leaves it out: one
        NaN step would make every later distance NaN."""
        with self._lock:
            self.received += 1
        p = msg.pose.pose.position  # type: ignore[attr-defined]
        xyz = (float(p.x), float(p.y), float(p.z))
        if not all(math.isfinite(v) for v in xyz):
            err = DataError(f"odometry position ({xyz[0]}, {xyz[1]}, {xyz[2]}) is not finite: message left out")
            self.first_refusal = self.first_refusal or f"odometry at {stamp_ns(msg)} ns: {err}"
            raise err
        twist = getattr(getattr(msg, "twist", None), "twist", None)
        with self._lock:
            if self._last_xyz is not None:
                dx, dy, dz = (a - b for a, b in zip(xyz, self._last_xyz, strict=True))
                self.distance += math.sqrt(dx * dx + dy * dy + dz * dz)
            self._last_xyz = xyz
            self.count += 1
            stamp = stamp_ns(msg)
            if stamp is not None:
                # out-of-order stamps are held at the latest one, so that interpolation stays defined
                self._stamps.append(max(stamp, self._stamps[-1]) if self._stamps else stamp)
                self._distances.append(self.distance)
            if twist is not None:
                self.twist = (float(twist.linear.x), float(twist.angular.z))
            self._lock.notify_all()
            return self.distance

    @property
    def latest_stamp(self) -> int | None:
        with self._lock:
            return self._stamps[-1] if self._stamps else None

    def covers(self, stamp: int | None) -> bool:
        """Whether odometry at or after ``stamp`` has arrived (so that :meth:`at` interpolates)."""
        latest = self.latest_stamp
        return stamp is None or (latest is not None and latest >= stamp)

    def wait_for(self, stamp: int | None, timeout: float) -> bool:
        """Wait up to ``timeout`` s until odometry at or after ``stamp`` has arrived; whether it has."""
        if stamp is None:
            return True
        with self._lock:
            return self._lock.wait_for(lambda: bool(self._stamps) and self._stamps[-1] >= stamp, timeout)

    def at(self, stamp: int | None) -> float:
        """The distance at ``stamp`` (interpolated; clamped to the first and latest odometry),
        or the latest distance without a stamp."""
        with self._lock:
            if stamp is None or not self._stamps:
                return self.distance
            return float(np.interp(stamp, self._stamps, self._distances))


def no_odometry_warning(
    track: OdometryTrack, topic: str, waited_s: float, frames: str, odometry_topics: list[str] | None = None
) -> str | None:
    """What a node says when no usable odometry has arrived on ``topic`` in ``waited_s`` seconds
    (None once some has): a wrong ``odom_topic`` was silent (teach: frames waited for odometry,
    then were skipped; repeat: the distance stayed 0 m). ``frames``: what the node's frames do
    meanwhile; ``odometry_topics``: the ``nav_msgs/Odometry`` topics seen now (None: not known)."""
    if track.count > 0:
        return None
    if track.received:
        got = f"{track.received} odometry messages on {topic} in {waited_s:.0f} s, none usable"
        got += f" ({track.first_refusal})" if track.first_refusal else ""
    else:
        got = f"no odometry received on {topic} in {waited_s:.0f} s"
    if odometry_topics is None:
        seen = ""
    elif odometry_topics:
        seen = f"; nav_msgs/Odometry topics now: {', '.join(odometry_topics)}"
    else:
        seen = "; no publisher of nav_msgs/Odometry discovered (yet)"
    return f"{got} ({frames}){seen}; set -p odom_topic:=TOPIC"


class LatestSlot:
    """Holds the newest item only: ``put`` replaces an item not yet taken (and says so)."""

    def __init__(self) -> None:
        self._item: Any = None
        self._full = False
        self._cond = threading.Condition()

    def put(self, item: Any) -> bool:
        """Store ``item``; True if it replaced one that was never taken (a dropped frame)."""
        with self._cond:
            replaced = self._full
            self._item, self._full = item, True
            self._cond.notify()
            return replaced

    def take(self, timeout: float | None = None) -> Any:
        """The newest item (waiting up to ``timeout`` s), or None."""
        with self._cond:
            if not self._full:
                self._cond.wait(timeout)
            if not self._full:
                return None
            item, self._item, self._full = self._item, None, False
            return item


@dataclass
class FrameRecord:
    """One processed frame: what the node saw and what it published."""

    stamp_ns: int | None  # the image's header stamp
    received_ns: int  # when the frame arrived (wall clock, ns)
    published_ns: int  # when its command was published
    distance_m: float
    place: int  # map place used
    place_distance_m: float
    shift_px: float | None
    confidence: float | None
    used: bool  # whether the estimate steered (found, and confident enough)
    reason: str  # why there is no usable estimate ("" when used)
    forward: float
    angular: float
    align_ms: float  # decoding and aligning the frame (wall clock)
    wait_ms: float = 0.0  # waiting for odometry at the frame's stamp
    cpu_ms: float | None = None  # the alignment's own CPU time on its thread (what a free core would take)

    @property
    def stamp_age_ms(self) -> float | None:
        """Latency from the image's stamp to the published command (same clock assumed)."""
        return None if self.stamp_ns is None else (self.published_ns - self.stamp_ns) / 1e6


@dataclass
class RepeatReport:
    """What ``finished_hooks`` receive: why the repeat ended, its frames and final status."""

    reason: str
    frames: list[FrameRecord]
    status: dict[str, Any] = field(default_factory=dict)


class RepeatNodeLogic:
    """Callbacks of the repeat node without ROS (see the module docstring)."""

    def __init__(
        self,
        controller: RepeatController,
        publish: Callable[[float, float], None],
        autostart: bool = True,
        finish_margin_m: float | None = None,
        odom_wait_s: float = 0.0,
        clock: Callable[[], int] = time.time_ns,
        image_bits: int = 16,
    ):
        self.image_bits = check_image_bits(image_bits)
        self.controller = controller
        self.odom_wait_s = odom_wait_s
        self.publish = publish
        self.clock = clock
        self.odometry = OdometryTrack()
        self.state = "running" if autostart else "waiting"
        self.finish_at = None if finish_margin_m is None else controller.map.places[-1].distance + finish_margin_m
        self.received = self.dropped = self.ignored = self.bad_frames = self.no_estimate = 0
        self.last: Command | None = None
        self.last_record: FrameRecord | None = None
        self.last_no_estimate_reason = ""
        self.records: list[FrameRecord] = []
        self.frame_hooks: list[Callable[[np.ndarray | None, FrameRecord, Command], None]] = []
        self.finished_hooks: list[Callable[[RepeatReport], None]] = []
        self._slot = LatestSlot()
        self._watchdog_fired_after: int | None = None  # the last frame before the camera went quiet
        self._lock = threading.RLock()  # state changes and publishing: no command after a pause

    @property
    def distance(self) -> float:
        return self.odometry.distance

    def on_odometry(self, msg: object) -> None:
        self.odometry.add(msg)

    def missing_odometry(self, topic: str, waited_s: float, odometry_topics: list[str] | None = None) -> str | None:
        """The warning when no usable odometry has arrived on ``topic`` (:func:`no_odometry_warning`)."""
        frames = (
            f"{self.received} camera frames received, each placed at 0 m: aligned with the first map place, "
            "the repeat does not advance along the map"
        )
        return no_odometry_warning(self.odometry, topic, waited_s, frames, odometry_topics)

    # --- frames -----------------------------------------------------------------------------

    def submit(self, msg: object, compressed: bool = False) -> None:
        """The image callback: keep the newest frame for :meth:`process_next`."""
        self.received += 1
        if self._slot.put((msg, compressed, self.clock())):
            self.dropped += 1

    def process_next(self, timeout: float = 0.1) -> Command | None:
        """Align the newest submitted frame (waiting up to ``timeout`` s for one)."""
        item = self._slot.take(timeout)
        if item is None:
            return None
        msg, compressed, received_ns = item
        return self.on_image(msg, compressed, received_ns=received_ns)

    def on_image(self, msg: object, compressed: bool = False, received_ns: int | None = None) -> Command | None:
        """Align one frame and publish its command; None when the repeat is not running."""
        received_ns = self.clock() if received_ns is None else received_ns
        if self.state != "running":
            self.ignored += 1
            return None
        stamp = stamp_ns(msg)
        waited = time.perf_counter()
        if self.odom_wait_s > 0:
            self.odometry.wait_for(stamp, self.odom_wait_s)
        wait_ms = (time.perf_counter() - waited) * 1000
        distance = self.odometry.at(stamp)
        if self.finish_at is not None and distance > self.finish_at:
            self._end("finished", f"passed the map's end ({self.finish_at:.2f} m)")
            return None
        image: np.ndarray | None = None
        start = time.perf_counter()
        try:
            image = decode(msg, compressed, self.image_bits)
            command = self.controller.step(image, distance)
        except Exception as err:  # one frame must not stop the robot: it counts as "no estimate"
            self.bad_frames += 1
            command = self.controller.command(Estimate.none(f"bad frame: {type(err).__name__}: {err}"), distance)
        align_ms = (time.perf_counter() - start) * 1000
        with self._lock:
            if self.state != "running":  # paused or stopped while aligning: the zero command stands
                self.ignored += 1
                return None
            self.publish(command.forward, command.angular)
            record = self._record(command, stamp, received_ns, distance, align_ms, wait_ms)
        for hook in self.frame_hooks:
            hook(image, record, command)
        return command

    def _record(
        self, command: Command, stamp: int | None, received_ns: int, distance: float, align_ms: float, wait_ms: float
    ) -> FrameRecord:
        est = command.estimate
        place = self.controller.map.at(distance)
        used = self.controller.usable(est)
        reason = "" if used else (est.reason or f"confidence {est.confidence} below {self.controller.config.min_confidence}")
        if not used:
            self.no_estimate += 1
            self.last_no_estimate_reason = reason
        record = FrameRecord(
            stamp_ns=stamp,
            received_ns=received_ns,
            published_ns=self.clock(),
            distance_m=distance,
            place=place.index,
            place_distance_m=place.distance,
            shift_px=est.shift,
            confidence=est.confidence,
            used=used,
            reason=reason,
            forward=command.forward,
            angular=command.angular,
            align_ms=align_ms,
            wait_ms=wait_ms,
            cpu_ms=est.info.get("cpu_ms"),
        )
        self.last, self.last_record = command, record
        self.records.append(record)
        return record

    # --- start, pause, stop -----------------------------------------------------------------

    def start(self) -> tuple[bool, str]:
        with self._lock:
            if self.state in ("stopped", "finished"):
                return False, f"the repeat is {self.state}; start a new node to repeat again"
            was, self.state = self.state, "running"
            return True, "running" if was != "running" else "already running"

    def pause(self) -> tuple[bool, str]:
        with self._lock:
            if self.state != "running":
                return False, f"not running ({self.state})"
            self.state = "paused"
            self.publish(0.0, 0.0)
            return True, "paused: zero command published"

    def stop(self) -> tuple[bool, str]:
        if not self._end("stopped", "stop requested"):
            return False, f"already {self.state}"
        return True, "stopped: zero command published"

    def _end(self, state: str, reason: str) -> bool:
        """Stop the robot and end the repeat (once); the hooks run outside the lock."""
        with self._lock:
            if self.state in ("stopped", "finished"):
                return False
            self.state = state
            self.publish(0.0, 0.0)
        report = RepeatReport(reason, list(self.records), self.status())
        for hook in self.finished_hooks:
            hook(report)
        return True

    def watchdog(self, timeout_s: float) -> bool:
        """Publish a zero command when running and no frame has arrived for ``timeout_s`` (the
        camera is gone), again at every call until frames come back; True at the first one."""
        last = self.last_record.received_ns if self.last_record else None
        if self.state != "running" or last is None or (self.clock() - last) / 1e9 < timeout_s:
            return False
        with self._lock:
            self.publish(0.0, 0.0)
        first = last != self._watchdog_fired_after
        self._watchdog_fired_after = last
        self.last_no_estimate_reason = f"no image for {timeout_s:g} s: zero command"
        return first

    def status(self) -> dict[str, Any]:
        """The node's state for the diagnostics (values are numbers, strings or None)."""
        record = self.last_record
        status: dict[str, Any] = {
            "state": self.state,
            "method": getattr(self.controller.aligner, "spec", ""),
            "distance_m": self.distance,
            "odometry_messages": self.odometry.count,
            "map_places": len(self.controller.map),
            "frames_received": self.received,
            "frames_processed": len(self.records),
            "frames_dropped": self.dropped,
            "frames_ignored": self.ignored,
            "frames_bad": self.bad_frames,
            "frames_no_estimate": self.no_estimate,
            "last_no_estimate_reason": self.last_no_estimate_reason,
        }
        if record is not None:
            status.update({k: v for k, v in asdict(record).items() if k not in ("received_ns", "published_ns")})
            status["stamp_age_ms"] = record.stamp_age_ms
        return status
