"""Latency of ``tralign ros2 repeat`` under DDS: from a frame's stamp to its published command.

Usage: python benchmarks/ros2_latency.py [--methods star-brief,...] [--frames 40] [--fps 10] [--json out.json]

Runs itself inside ``scripts/netns-run`` (a network namespace with only loopback: DDS traffic
never leaves the machine). A driver node publishes odometry at 50 Hz (1 m/s... scaled so that
the run crosses every map place) and ``sensor_msgs/Image`` frames (bgr8, 768x480: the bundled
Stromovka sample's live images, resized like ``benchmarks/robot_latency.py``) at ``--fps``,
each stamped with the time it is published; the map is the sample's map images. For each
method a fresh ``tralign ros2 repeat`` process (default parameters, ``threads:=1``) gets
``--warmup`` frames, then ``--frames`` timed ones. Per processed frame:

* ``latency``: the node's publish time of the command minus the frame's stamp (same clock):
  DDS delivery of the frame, the queue, waiting for odometry at the stamp (``odom_wait``),
  decoding, alignment, the command;
* ``at subscriber``: when the frame's ``~/status`` (published right after ``cmd_vel``) reaches
  the driver, minus the stamp: one more DDS hop;
* ``align`` (wall clock, and its CPU time on the worker thread: the cost on a free core) and
  ``odometry wait``: the node's own split of it;
* ``processed``: timed frames whose status reached the driver; ``received`` / ``dropped`` are the
  node's own counters (``frames_received``: frames DDS delivered, warm-up included;
  ``frames_dropped``: replaced by a newer one before the worker took them, queue depth 1) and
  ``lost_in_transport``: the share of all published frames that DDS never delivered.

Each method is measured with the node's subscriptions best effort (its default, what camera
drivers' sensor-data QoS matches) and reliable (``--qos``): with best effort, Fast DDS over
loopback UDP loses many of the 1.1 MB frames (whole samples whose fragments overflowed the
socket buffer), which a reliable subscription to the driver's reliable publisher does not.

Medians and p95 over the timed frames; the ratio of the latency median to the reference
method's, measured in the same run. The machine is shared and noisy: read the ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SIZE = (768, 480)
DEFAULT_METHODS = "star-brief,grief-star-brief,snn-xfeat,bearnav,fuse"


def in_private_network() -> None:
    """Re-run this script inside scripts/netns-run unless it already is."""
    if os.environ.get("TRALIGN_IN_NETNS") != "1":
        os.execv(str(REPO / "scripts" / "netns-run"), [str(REPO / "scripts" / "netns-run"), sys.executable, *sys.argv])


def sample_map(folder: Path) -> list:
    """Write the sample's map images as ``<distance>.png`` (1 m apart); the live images, resized."""
    import cv2

    from tralign.datasets import open_dataset, sample_path

    live = []
    for k, pair in enumerate(open_dataset(sample_path())):
        map_img, live_img = (cv2.resize(img, SIZE, interpolation=cv2.INTER_AREA) for img in pair.load(color=True))
        cv2.imwrite(str(folder / f"{k}.png"), map_img)
        live.append(live_img)
    return live


def pct(values: list[float], q: float) -> float | None:
    import numpy as np

    return float(np.percentile(values, q)) if values else None


def measure(node, method: str, reliable: bool, map_dir: Path, live: list, args, log_dir: Path) -> dict:
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Image

    cmd = [sys.executable, "-m", "tralign.cli.main", "ros2", "repeat", "--ros-args"]
    for name, value in {
        "map": map_dir,
        "method": method,
        "image_topic": "/cam",
        "threads": 1,
        "finish_margin": -1.0,
        "image_timeout": 0.0,
        "reliable": reliable,
    }.items():
        cmd += ["-p", f"{name}:={value}"]
    log = (log_dir / f"{method}-{reliable}.log").open("w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    image_pub = node.create_publisher(Image, "/cam", 10)
    odom_pub = node.create_publisher(Odometry, "/odom", 10)
    statuses: list[tuple[int, dict[str, str]]] = []
    status_sub = node.create_subscription(
        DiagnosticArray,
        "/tralign_repeat/status",
        lambda m: statuses.append((time.time_ns(), {kv.key: kv.value for kv in m.status[0].values})),
        100,
    )
    total = args.warmup + args.frames
    speed = (len(live) - 1) / (total / args.fps)  # m/s: the run crosses every place once
    start = [time.monotonic()]
    stop = threading.Event()

    def odometry() -> None:
        while not stop.is_set():
            msg = Odometry()
            now = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = now // 1_000_000_000, now % 1_000_000_000
            msg.pose.pose.position.x = speed * (time.monotonic() - start[0])
            odom_pub.publish(msg)
            time.sleep(0.02)

    try:
        deadline = time.monotonic() + 120  # model loading (fuse, snn-xfeat) on a loaded machine
        while time.monotonic() < deadline and (image_pub.get_subscription_count() == 0 or status_sub.get_publisher_count() == 0):
            if proc.poll() is not None:
                raise RuntimeError(f"the node exited ({proc.returncode}); see {log.name}")
            time.sleep(0.05)
        if image_pub.get_subscription_count() == 0:
            raise RuntimeError(f"the node did not subscribe within 120 s; see {log.name}")
        time.sleep(0.5)
        start[0] = time.monotonic()
        ticker = threading.Thread(target=odometry, daemon=True)
        ticker.start()
        stamps = []
        for k in range(total):
            due = start[0] + k / args.fps
            time.sleep(max(0.0, due - time.monotonic()))
            place = min(round(speed * (time.monotonic() - start[0])), len(live) - 1)
            img = live[place]
            msg = Image(height=img.shape[0], width=img.shape[1], encoding="bgr8", is_bigendian=0, step=img.shape[1] * 3)
            msg.data = img.tobytes()
            now = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = now // 1_000_000_000, now % 1_000_000_000
            image_pub.publish(msg)
            stamps.append(now)
        time.sleep(1.5)  # the last frames' statuses
    finally:
        stop.set()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        node.destroy_publisher(image_pub)
        node.destroy_publisher(odom_pub)
        node.destroy_subscription(status_sub)
        log.close()
    timed = set(stamps[args.warmup :])
    # the node's own counters in its last status tell frames DDS never delivered from frames the node replaced
    counters = statuses[-1][1] if statuses else None
    rows = [(arrived, s) for arrived, s in statuses if s.get("stamp_ns") and int(s["stamp_ns"]) in timed]
    latency = [float(s["stamp_age_ms"]) for _, s in rows]
    return {
        "method": method,
        "qos": "reliable" if reliable else "best effort",
        "frames": len(timed),
        "processed": len(rows),
        "received": int(counters["frames_received"]) if counters else None,
        "dropped": int(counters["frames_dropped"]) if counters else None,
        "lost_in_transport": 1 - int(counters["frames_received"]) / total if counters else None,
        "median_ms": pct(latency, 50),
        "p95_ms": pct(latency, 95),
        "subscriber_median_ms": pct([(arrived - int(s["stamp_ns"])) / 1e6 for arrived, s in rows], 50),
        "align_median_ms": pct([float(s["align_ms"]) for _, s in rows], 50),
        "align_cpu_median_ms": pct([float(s["cpu_ms"]) for _, s in rows if s.get("cpu_ms")], 50),
        "odom_wait_median_ms": pct([float(s["wait_ms"]) for _, s in rows], 50),
        "no_estimate_share": sum(s["used"] != "true" for _, s in rows) / len(rows) if rows else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default=DEFAULT_METHODS)
    parser.add_argument("--reference", default="star-brief")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--fps", type=float, default=10.0)
    parser.add_argument(
        "--qos",
        default="best-effort,reliable",
        help="the node's subscriptions, each measured per method in turn: best-effort (the node's default) and/or reliable",
    )
    parser.add_argument("--json")
    args = parser.parse_args()
    in_private_network()
    os.environ["OMP_NUM_THREADS"] = "1"
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import rclpy
    from common import machine
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    described = machine()
    rclpy.init()
    node = Node("latency_driver")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinning = threading.Event()

    def spin() -> None:
        while not spinning.is_set():
            executor.spin_once(timeout_sec=0.02)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        map_dir = Path(tmp) / "map"
        map_dir.mkdir()
        live = sample_map(map_dir)
        for method in args.methods.split(","):
            for qos in args.qos.split(","):
                try:
                    rows.append(measure(node, method, qos == "reliable", map_dir, live, args, Path(tmp)))
                except Exception as err:  # a method whose optional dependency is missing is reported, not fatal
                    rows.append({"method": method, "qos": qos, "error": f"{type(err).__name__}: {err}"})
                print(json.dumps(rows[-1]), flush=True)
    spinning.set()
    spinner.join(2)
    node.destroy_node()
    rclpy.try_shutdown()
    for r in rows:
        ref = next((x.get("median_ms") for x in rows if x["method"] == args.reference and x.get("qos") == r.get("qos")), None)
        r["ratio_to_reference"] = r["median_ms"] / ref if ref and r.get("median_ms") else None
    described["load_average_after"] = list(os.getloadavg())
    if args.json:
        meta = {
            "command": "python benchmarks/ros2_latency.py "
            + " ".join(f"--{k} {v}" for k, v in vars(args).items() if v is not None and k != "json"),
            "size": f"{SIZE[0]}x{SIZE[1]} bgr8",
            "transport": "Fast DDS (rmw_fastrtps_cpp), default transports, loopback-only network namespace",
            "threads": 1,
        }
        Path(args.json).write_text(
            json.dumps({"benchmark": "ros2-latency", "meta": meta, "rows": rows, "machine": described}, indent=2)
        )


if __name__ == "__main__":
    main()
