"""The rclpy messages both nodes build: time stamps and the diagnostics status.

Both the rclpy glue (:mod:`tralign.nav.ros2`) and the repeat node's per-frame outputs
(:mod:`tralign.nav.ros2_outputs`, which the glue starts) publish these, so they live below both
rather than in the glue. The message packages are imported when a message is built, so this
module imports without ROS.
"""

from __future__ import annotations

from typing import Any


def time_msg(ns: int) -> Any:
    """``builtin_interfaces/Time`` of ``ns`` nanoseconds since the epoch."""
    from builtin_interfaces.msg import Time

    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def diagnostics(name: str, status: dict[str, Any], stamp_ns: int, level: str, message: str) -> Any:
    """A ``diagnostic_msgs/DiagnosticArray`` of one status named ``name``: ``status`` as key-value
    pairs, ``level`` one of ok, warn, error (anything else: stale), stamped ``stamp_ns``."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    entry = DiagnosticStatus(name=name, hardware_id="tralign", message=message)
    entry.level = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}.get(
        level, DiagnosticStatus.STALE
    )
    entry.values = [KeyValue(key=k, value=_text(v)) for k, v in status.items()]
    array = DiagnosticArray(status=[entry])
    array.header.stamp = time_msg(stamp_ns)
    return array
