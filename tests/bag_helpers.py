"""Writing small ROS 1 / ROS 2 bags in tests (rosbags), shared by the import and replay tests."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_typestore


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
