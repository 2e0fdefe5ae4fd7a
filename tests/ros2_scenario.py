"""Teach, then repeat, over DDS: run by tests/test_ros2.py inside a private network namespace.

    python tests/ros2_scenario.py --map MAP --teach-bag T --repeat-bag R --out result.json [--rate 8]

1. starts ``tralign ros2 teach`` (map MAP, camera /cam, odometry /odom), plays bag T to it,
   calls ``/tralign_teach/stop`` and waits for the node to exit;
2. starts ``tralign ros2 repeat`` on MAP (star-brief, camera /cam/compressed), records /cmd_vel
   and ``/tralign_repeat/status`` while bag R plays in lock-step (each frame waits for the
   previous one's status, so that no frame is dropped on a slow machine), then calls ``~/pause``
   and ``~/stop`` and ends the node with SIGINT.

Everything is bounded in time; every process started here is ended here (also on failure).
The result JSON holds what was received; the test compares it with import-bag and replay.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_srvs.srv import Trigger

from tralign.nav.ros2_play import BagPlayer

CHILDREN: list[subprocess.Popen] = []


def start_node(kind: str, params: dict[str, str], log: Path) -> subprocess.Popen:
    args = [sys.executable, "-m", "tralign.cli.main", "ros2", kind, "--ros-args"]
    for name, value in params.items():
        args += ["-p", f"{name}:={value}"]
    proc = subprocess.Popen(args, stdout=log.open("w"), stderr=subprocess.STDOUT)
    CHILDREN.append(proc)
    return proc


def call(node: Node, service: str, timeout: float = 10.0) -> dict[str, Any]:
    client = node.create_client(Trigger, service)
    if not client.wait_for_service(timeout_sec=timeout):
        return {"success": False, "message": f"{service} not available after {timeout} s"}
    future = client.call_async(Trigger.Request())
    deadline = time.monotonic() + timeout
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.01)
    if not future.done():
        return {"success": False, "message": f"{service}: no answer in {timeout} s"}
    return {"success": future.result().success, "message": future.result().message}


def wait_exit(proc: subprocess.Popen, timeout: float) -> int | None:
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        return None


def teach(node: Node, args: argparse.Namespace) -> dict[str, Any]:
    params = {"map": str(args.map), "image_topic": "/cam", "odom_topic": "/odom", "reliable": "true", "spacing": "0.5"}
    proc = start_node("teach", params, args.map.parent / "teach-node.log")
    player = BagPlayer(node, args.teach_bag, ["/cam", "/odom"])
    lonely = player.wait_for_subscribers(args.startup)
    if lonely:
        return {"error": f"the teach node did not subscribe to {lonely} in {args.startup} s"}
    time.sleep(0.5)  # the node's readers match the player's writers a moment after the player sees them
    counts = player.play(args.rate)
    time.sleep(0.3)  # the last messages are on their way
    stop = call(node, "/tralign_teach/stop")
    return {"published": counts, "stop": stop, "rc": wait_exit(proc, 15)}


def wrong_odometry(node: Node, args: argparse.Namespace) -> dict[str, Any]:
    """Teach listening to an odometry topic nobody publishes (``/odom`` is played, ``/odom_wrong``
    subscribed): the node's log until it warns (at most 20 s), then ``~/stop``."""
    params = {"map": str(args.map), "image_topic": "/cam", "odom_topic": "/odom_wrong", "reliable": "true", "odom_timeout": "1"}
    log = args.map.parent / "wrong-odom-node.log"
    player = BagPlayer(node, args.teach_bag, ["/cam", "/odom"])  # first: /odom is published when the node looks
    proc = start_node("teach", params, log)
    counts = _play_until_warned(player, args, ["/cam"], log, "teach")
    if isinstance(counts, str):
        return {"error": counts}
    stop = call(node, "/tralign_teach/stop")
    rc = wait_exit(proc, 15)
    return {"published": counts, "stop": stop, "rc": rc, "log": log.read_text()}


def _play_until_warned(
    player: BagPlayer, args: argparse.Namespace, topics: list[str], log: Path, node_name: str
) -> dict[str, int] | str:
    """Once the node subscribed to ``topics``, the bag played; then the node's log watched until it warns
    that no odometry arrived (at most 20 s). The messages published, or why the node never listened."""
    lonely = player.wait_for_subscribers(args.startup, topics)
    if lonely:
        return f"the {node_name} node did not subscribe to {lonely} in {args.startup} s"
    time.sleep(0.5)
    counts = player.play(args.rate)
    deadline = time.monotonic() + 20
    while "no odometry received" not in log.read_text() and time.monotonic() < deadline:
        time.sleep(0.1)
    return counts


def wrong_odometry_repeat(node: Node, args: argparse.Namespace) -> dict[str, Any]:
    """Repeat MAP (made beforehand) listening to an odometry topic nobody publishes: the node's log
    and its /diagnostics until it warns (at most 20 s), then SIGINT."""
    params = {
        "map": str(args.map),
        "method": "star-brief",
        "image_topic": "/cam/compressed",
        "compressed": "true",
        "odom_topic": "/odom_wrong",
        "reliable": "true",
        "odom_timeout": "1",
        "image_timeout": "60",
    }
    log = args.map.parent / "wrong-odom-repeat-node.log"
    diagnostics: list[list[Any]] = []
    node.create_subscription(
        DiagnosticArray,
        "/diagnostics",
        lambda m: diagnostics.extend(
            [s.name, ord(s.level) if isinstance(s.level, bytes) else int(s.level), s.message] for s in m.status
        ),
        100,
    )
    player = BagPlayer(node, args.repeat_bag, ["/cam/compressed", "/odom"])
    proc = start_node("repeat", params, log)
    counts = _play_until_warned(player, args, ["/cam/compressed"], log, "repeat")
    if isinstance(counts, str):
        return {"error": counts}
    time.sleep(1.2)  # one more /diagnostics
    proc.send_signal(signal.SIGINT)
    rc = wait_exit(proc, 15)
    return {"published": counts, "rc": rc, "log": log.read_text(), "diagnostics": diagnostics}


def repeat(node: Node, args: argparse.Namespace) -> dict[str, Any]:
    params = {
        "map": str(args.map),
        "method": "star-brief",
        "image_topic": "/cam/compressed",
        "compressed": "true",
        "odom_topic": "/odom",
        "reliable": "true",
        "finish_margin": "-1",
        "odom_wait": "1.0",  # interpolate at every frame's stamp even when this machine is slow
        "image_timeout": "60",  # no zero command from the camera watchdog between the frames and the pause
    }
    proc = start_node("repeat", params, args.map.parent / "repeat-node.log")
    commands: list[list[float]] = []
    statuses: list[dict[str, str]] = []
    recorders = [
        node.create_subscription(Twist, "/cmd_vel", lambda m: commands.append([m.linear.x, m.angular.z]), 100),
        node.create_subscription(
            DiagnosticArray,
            "/tralign_repeat/status",
            lambda m: statuses.append({kv.key: kv.value for kv in m.status[0].values}),
            100,
        ),
    ]
    player = BagPlayer(node, args.repeat_bag, ["/cam/compressed", "/odom"])
    lonely = player.wait_for_subscribers(args.startup)
    if lonely:
        return {"error": f"the repeat node did not subscribe to {lonely} in {args.startup} s"}
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not all(s.get_publisher_count() for s in recorders):
        time.sleep(0.02)
    time.sleep(0.5)  # the node's readers match the player's writers a moment after the player sees them
    sent = [0]

    def lock_step(topic: str) -> None:
        """After each frame, wait for its status: every frame is aligned however slow this machine."""
        if topic != "/cam/compressed":
            return
        sent[0] += 1
        deadline = time.monotonic() + 20
        while len(statuses) < sent[0] and time.monotonic() < deadline:
            time.sleep(0.01)

    counts = player.play(args.rate, after=lock_step)
    time.sleep(0.2)
    frames = len(commands)
    pause = call(node, "/tralign_repeat/pause")
    time.sleep(0.3)
    after_pause = commands[frames:]
    stop = call(node, "/tralign_repeat/stop")
    proc.send_signal(signal.SIGINT)
    rc = wait_exit(proc, 15)
    return {
        "published": counts,
        "commands": commands[:frames],
        "statuses": statuses,
        "after_pause": after_pause,
        "pause": pause,
        "stop": stop,
        "rc": rc,
    }


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--map", type=Path, required=True)
    parser.add_argument("--teach-bag", type=Path, required=True)
    parser.add_argument("--repeat-bag", type=Path)
    parser.add_argument("--wrong-odometry", action="store_true", help="only teach, on a topic without odometry")
    parser.add_argument(
        "--wrong-odometry-repeat", action="store_true", help="only repeat the map there, on a topic without odometry"
    )
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--rate", type=float, default=8.0)
    parser.add_argument("--startup", type=float, default=30.0, help="seconds a node may take to start")
    args = parser.parse_args()
    rclpy.init()
    node = Node("scenario")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinning = threading.Event()

    def spin() -> None:
        while not spinning.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin)
    spinner.start()
    result: dict[str, Any] = {}
    started = time.monotonic()
    try:
        if args.wrong_odometry:
            result["wrong_odometry"] = wrong_odometry(node, args)
            return 0
        if args.wrong_odometry_repeat:
            result["wrong_odometry_repeat"] = wrong_odometry_repeat(node, args)
            return 0
        result["teach"] = teach(node, args)
        result["teach"]["seconds"] = time.monotonic() - started
        if "error" not in result["teach"]:
            result["repeat"] = repeat(node, args)
            result["repeat"]["seconds"] = time.monotonic() - started - result["teach"]["seconds"]
    finally:
        for proc in CHILDREN:
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
        spinning.set()
        spinner.join(5)
        args.out.write_text(json.dumps(result, indent=1))
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
