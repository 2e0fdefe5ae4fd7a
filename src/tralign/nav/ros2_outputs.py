"""What the repeat node publishes about each frame, after its command (see :mod:`tralign.nav.ros2`).

Run as a frame hook of :class:`~tralign.nav.ros2_node.RepeatNodeLogic`, on the worker thread,
after ``cmd_vel`` has gone out, so none of this delays the command. It also prepares the next
map place, so that entering it does not cost a frame its preparation.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tralign.nav.debug_view import debug_image, match_points, vote_curve
from tralign.nav.ros2_messages import diagnostics, time_msg


class FramePublisher:
    """``~/status``, ``~/shift``, ``~/confidence``, ``~/histogram`` and ``~/debug_image`` of a repeat node."""

    def __init__(self, node: Any, logic: Any, debug: bool = False):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import Image
        from std_msgs.msg import Float32, Float32MultiArray

        self.node, self.logic = node, logic
        self.status = node.create_publisher(DiagnosticArray, "~/status", 10)
        self.shift = node.create_publisher(Float32, "~/shift", 10)
        self.confidence = node.create_publisher(Float32, "~/confidence", 10)
        self.histogram = node.create_publisher(Float32MultiArray, "~/histogram", 10)
        self.debug = node.create_publisher(Image, "~/debug_image", 1) if debug else None
        self._map_image: tuple[int, np.ndarray] | None = None

    def level(self) -> tuple[str, str]:
        """Diagnostic level and message of the latest frame."""
        record = self.logic.last_record
        if self.logic.state != "running":
            return "stale", self.logic.state
        if record is None:
            return "warn", "waiting for frames"
        if record.used:
            return "ok", f"shift {record.shift_px:+.1f} px at place {record.place}"
        return ("error" if record.reason.startswith("bad frame") else "warn"), record.reason

    def on_frame(self, image: np.ndarray | None, record: Any, command: Any) -> None:
        from std_msgs.msg import Float32

        stamp = record.stamp_ns or record.received_ns
        self.status.publish(diagnostics("tralign repeat", self.logic.status(), stamp, *self.level()))
        self.shift.publish(Float32(data=math.nan if record.shift_px is None else float(record.shift_px)))
        self.confidence.publish(Float32(data=math.nan if record.confidence is None else float(record.confidence)))
        curve = vote_curve(command.estimate)
        if curve is not None:
            self.histogram.publish(self._curve_msg(*curve))
        if self.debug is not None and image is not None and self.debug.get_subscription_count() > 0:
            self.debug.publish(self._debug_msg(image, record, command, stamp))
        controller = self.logic.controller
        controller.prepared_place(min(record.place + 1, len(controller.map) - 1))

    @staticmethod
    def _curve_msg(shifts: np.ndarray, values: np.ndarray) -> Any:
        from std_msgs.msg import Float32MultiArray, MultiArrayDimension

        msg = Float32MultiArray()
        n = len(shifts)
        msg.layout.dim = [
            MultiArrayDimension(label="row: 0 shift_px (x_live - x_map), 1 votes or similarity", size=2, stride=2 * n),
            MultiArrayDimension(label="bin", size=n, stride=n),
        ]
        msg.data = np.concatenate([shifts, values]).astype(np.float32).tolist()
        return msg

    def _debug_msg(self, image: np.ndarray, record: Any, command: Any, stamp: int) -> Any:
        from sensor_msgs.msg import Image

        controller = self.logic.controller
        if self._map_image is None or self._map_image[0] != record.place:
            self._map_image = (record.place, controller.map.places[record.place].load(color=True))
        matches = None
        if "match_idx" in command.estimate.info:
            # the live frame's features again (only while someone watches): the aligner keeps none
            live = controller.aligner.prepare_map(image).prepared
            matches = match_points(command.estimate, controller.prepared_place(record.place).prepared, live)
        caption = (
            f"place {record.place} ({record.place_distance_m:.2f} m) at {record.distance_m:.2f} m, angular {record.angular:+.3f}"
        )
        picture = debug_image(self._map_image[1], image, command.estimate, matches, caption)
        msg = Image(height=picture.shape[0], width=picture.shape[1], encoding="bgr8", is_bigendian=0, step=picture.shape[1] * 3)
        msg.header.stamp = time_msg(stamp)
        msg.data = picture.tobytes()
        return msg
