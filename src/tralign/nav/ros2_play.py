"""Publish a recorded ROS 2 bag with its timing: ``tralign ros2 play BAG`` (``ros2 bag play`` for
those who have only the pip wheels), and the player of the integration test and the benchmark.

Messages go out as recorded (their CDR bytes, header stamps unchanged, as ``ros2 bag play``
does), at bag time divided by ``rate``. With ``restamp`` each message that has a header gets the
time of publishing as its stamp (so that a node's latency from stamp to command can be measured).
ROS 1 bags: convert them first (``rosbags-convert --src run.bag --dst run``, from ``rosbags``).
"""

from __future__ import annotations

import importlib
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tralign.errors import ConfigError, DataError


def check_rate(rate: float) -> None:
    # NaN passed `rate <= 0` and made every delay NaN: the bag went out as fast as it could
    if not (math.isfinite(rate) and rate > 0):
        raise ConfigError(f"rate must be a positive number, not {rate}")


def check_bag(bag: Path) -> None:
    """A ConfigError for a file where a ROS 2 bag folder is expected, saying what to give instead."""
    if not bag.is_file():
        return
    if bag.suffix in (".db3", ".mcap"):
        # every file used to be 'a ROS 1 bag: convert it with rosbags-convert', this one too
        raise ConfigError(f"{bag} is the data file of a ROS 2 bag: give its folder ({bag.parent}, with metadata.yaml)")
    if bag.suffix == ".bag":
        raise ConfigError(f"{bag} looks like a ROS 1 bag: convert it with rosbags-convert --src {bag} --dst DIR")
    raise ConfigError(f"{bag} is a file, not a ROS 2 bag folder (one with metadata.yaml)")


def message_class(msgtype: str) -> Any:
    """``"sensor_msgs/msg/Image"`` -> ``sensor_msgs.msg.Image`` (the installed ROS 2 message)."""
    package, kind, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ImportError, AttributeError):
        raise ConfigError(f"message type {msgtype} is not installed (pip install ros-{package.replace('_', '-')})") from None


class BagPlayer:
    """Publishers for the chosen topics of a ROS 2 bag on ``node``; :meth:`play` sends them."""

    def __init__(self, node: Any, bag: str | Path, topics: list[str] | None = None, depth: int = 100):
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosbags.rosbag2 import Reader

        self.bag = Path(bag)
        check_bag(self.bag)
        try:
            self._reader = Reader(self.bag)
            self._reader.open()
        except Exception as err:  # rosbags' own errors for a missing or corrupt bag
            raise DataError(f"cannot read ROS 2 bag: {type(err).__name__}: {err}", path=self.bag) from None
        available = {c.topic: c.msgtype for c in self._reader.connections}
        missing = sorted(set(topics or []) - set(available))
        if missing:
            raise DataError(f"no topic {', '.join(missing)} in the bag; topics: {', '.join(sorted(available))}", path=self.bag)
        self.topics = {t: m for t, m in available.items() if topics is None or t in topics}
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.classes = {t: message_class(m) for t, m in self.topics.items()}
        self.publishers = {t: node.create_publisher(self.classes[t], t, qos) for t in self.topics}
        self.node = node

    def wait_for_subscribers(self, timeout: float, topics: list[str] | None = None) -> list[str]:
        """Wait until each topic has a subscriber (up to ``timeout`` s); the topics still without one."""
        deadline = time.monotonic() + timeout
        waiting = list(topics or self.topics)
        while waiting and time.monotonic() < deadline:
            waiting = [t for t in waiting if self.publishers[t].get_subscription_count() == 0]
            time.sleep(0.02)
        return waiting

    def play(
        self,
        rate: float = 1.0,
        restamp: bool = False,
        stop: threading.Event | None = None,
        after: Callable[[str], None] | None = None,
    ) -> dict[str, int]:
        """Publish every message at its bag time / ``rate``; counts per topic. ``after(topic)`` is
        called after each message (a test waits there for the node's answer: lock-step playing)."""
        from rclpy.serialization import deserialize_message

        check_rate(rate)
        counts = dict.fromkeys(self.topics, 0)
        connections = [c for c in self._reader.connections if c.topic in self.topics]
        start_wall, start_bag = time.monotonic(), None
        for connection, t, raw in self._reader.messages(connections=connections):
            start_bag = t if start_bag is None else start_bag
            delay = start_wall + (t - start_bag) / 1e9 / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if stop is not None and stop.is_set():
                break
            topic = connection.topic
            if restamp and hasattr(self.classes[topic], "header"):
                msg = deserialize_message(bytes(raw), self.classes[topic])
                now = time.time_ns()
                msg.header.stamp.sec, msg.header.stamp.nanosec = now // 1_000_000_000, now % 1_000_000_000
                self.publishers[topic].publish(msg)
            else:
                self.publishers[topic].publish(bytes(raw))
            counts[topic] += 1
            if after is not None:
                after(topic)
                start_wall = time.monotonic() - (t - start_bag) / 1e9 / rate  # the wait does not count as bag time
        return counts

    def close(self) -> None:
        self._reader.close()


def play_main(bag: Path, topics: list[str] | None, rate: float, restamp: bool, wait: float, argv: list[str]) -> int:
    from tralign.nav.ros2 import _import_rclpy, _init

    check_rate(rate)  # before the node starts and waits `wait` s for subscribers
    check_bag(bag)
    rclpy = _import_rclpy()
    from rclpy.node import Node

    stop = _init(rclpy, argv)
    node = Node("tralign_play")
    try:
        player = BagPlayer(node, bag, topics)
        lonely = player.wait_for_subscribers(wait)
        if lonely:
            node.get_logger().warning(f"no subscriber after {wait:g} s on {', '.join(lonely)}: playing anyway")
        counts = player.play(rate, restamp, stop)
        player.close()
        print("tralign play: " + ", ".join(f"{n} on {t}" for t, n in counts.items()), flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
