"""Writing small ROS 1 / ROS 2 bags in tests (rosbags), shared by the import, replay, teach and ROS 2 tests."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rosbags.typesys import Stores, get_typestore

from conftest import textured_image


def open_bag(path: Path, ros1: bool) -> tuple[Any, Any, Any]:
    """``(typestore, writer, serialize)`` for a new bag at ``path``."""
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        from rosbags.rosbag1 import Writer

        return ts, Writer(path), ts.serialize_ros1
    from rosbags.rosbag2 import Writer

    return ts, Writer(path, version=9), ts.serialize_cdr


def write_events(writer: Any, ts: Any, serialize: Any, events: list[tuple[int, str, Any, str]]) -> None:
    """Write ``(time_ns, topic, message, msgtype)`` events in time order, one connection per topic."""
    with writer:
        conns = {}
        for t, topic, msg, msgtype in sorted(events, key=lambda e: e[0]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], t, serialize(msg, msgtype))


# --- a drive: frames every 0.5 m with odometry and its twist (the ROS 2 node tests) ---------------

SEC = 1_000_000_000
WORLD = textured_image(width=2400, height=200, seed=5)
TEACH_FRAMES = 12
REPEAT_SHIFTS = [30, 30, -25, -25, 0, 10, 40, -40, 15, 15, -10, 0]


def view(place: int, shift: int) -> np.ndarray:
    x0 = 300 + place * 150
    return WORLD[:, x0 - shift : x0 - shift + 400].copy()


def taught_angular(distance: float) -> float:
    """Changes at 0.25 + 0.5 k m, midway between the frames (see the module docstring)."""
    return 0.1 * (int(np.floor((distance + 0.25) / 0.5)) % 3 - 1)


def write_drive_bag(path: Path, shifts: list[int], compressed: bool) -> Path:
    """A frame every 0.5 m at 2 fps (1 m/s), odometry at 10 Hz with the taught twist."""
    ts, writer, serialize = open_bag(path, ros1=False)
    T = ts.types

    def header(t: int) -> object:
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // SEC, nanosec=t % SEC), frame_id="cam")

    def vector(x: float = 0.0, z: float = 0.0) -> object:
        return T["geometry_msgs/msg/Vector3"](x=x, y=0.0, z=z)

    events = []
    for k in range(len(shifts) * 5 + 1):  # odometry first: at equal times it is written before the frame
        t, d = 10 * SEC + k * SEC // 10, k / 10
        pose = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=d, y=0.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36),
        )
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=vector(x=1.0), angular=vector(z=taught_angular(d))), covariance=np.zeros(36)
        )
        odom = T["nav_msgs/msg/Odometry"](header=header(t), child_frame_id="base", pose=pose, twist=twist)
        events.append((t, "/odom", odom, "nav_msgs/msg/Odometry"))
    for k, shift in enumerate(shifts):
        t, img = 10 * SEC + k * SEC // 2, view(k, shift)
        if compressed:
            data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 92])[1].ravel()
            msg = T["sensor_msgs/msg/CompressedImage"](header=header(t), format="jpeg", data=data)
            events.append((t, "/cam/compressed", msg, "sensor_msgs/msg/CompressedImage"))
        else:
            msg = T["sensor_msgs/msg/Image"](
                header=header(t), height=200, width=400, encoding="mono8", is_bigendian=0, step=400, data=img.ravel()
            )
            events.append((t, "/cam", msg, "sensor_msgs/msg/Image"))
    write_events(writer, ts, serialize, events)
    return path
