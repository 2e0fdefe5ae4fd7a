"""Fuzzing ``import-bag``: odometry with NaN, infinite or huge positions, image messages of any
size and encoding, and any ``--every``.

Property: a DataError/ConfigError naming the bag or the option, or a data set whose every
distance is finite and never decreasing along the traversal, one row per written frame; never
a crash, hang or unbounded memory.
"""

from __future__ import annotations

import csv
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzz.fuzzing import fuzz_settings

pytest.importorskip("rosbags", reason="rosbags not installed (pip install 'tralign[bags]')")

from bag_helpers import open_bag, write_events

SEC = 1_000_000_000
T0 = 1_700_000_000 * SEC

positions = st.one_of(
    st.floats(-100, 100, allow_nan=False),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0]),
)


@st.composite
def bags(draw):
    frames = []
    for k in range(draw(st.integers(0, 6))):
        width, height = draw(st.sampled_from([(32, 24), (0, 0), (1, 1), (64, 40)]))
        frames.append(
            (k, width, height, draw(st.sampled_from(["mono8", "bgr8", "rgb8", "mono16", "weird", "bgra8"])), draw(st.booleans()))
        )
    odometry = draw(st.lists(positions, max_size=12))
    every = draw(st.sampled_from([None, "0.5m", "1s", "0m", "-1m", "abc", "0.1 m", "1e400m", "nanm"]))
    return frames, odometry, every


def _image_msg(T, t, width, height, encoding, short):
    channels = {"mono8": 1, "bgr8": 3, "rgb8": 3, "mono16": 2, "bgra8": 4}.get(encoding, 1)
    step = width * channels
    data = np.arange(step * height, dtype=np.uint8) if not short else np.zeros(max(0, step * height - 5), np.uint8)
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // SEC, nanosec=t % SEC), frame_id="cam")
    return T["sensor_msgs/msg/Image"](
        header=header, height=height, width=width, encoding=encoding, is_bigendian=0, step=step, data=data
    )


def _odom_msg(T, t, x):
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // SEC, nanosec=t % SEC), frame_id="odom")
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        covariance=np.zeros(36),
    )
    zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=np.zeros(36)
    )
    return T["nav_msgs/msg/Odometry"](header=header, child_frame_id="base", pose=pose, twist=twist)


@fuzz_settings(6)
@given(bags())
def test_import_bag(sandbox, bag):
    frames, odometry, every = bag
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bag"
        ts, writer, serialize = open_bag(path, ros1=False)
        T = ts.types
        events = [
            (T0 + k * SEC // 2, "/camera/image", _image_msg(T, T0 + k * SEC // 2, w, h, enc, short), "sensor_msgs/msg/Image")
            for k, w, h, enc, short in frames
        ]
        events += [
            (T0 + k * SEC // 4, "/odom", _odom_msg(T, T0 + k * SEC // 4, x), "nav_msgs/msg/Odometry")
            for k, x in enumerate(odometry)
        ]
        if not events:
            events = [(T0, "/other", _odom_msg(T, T0, 0.0), "nav_msgs/msg/Odometry")]
        write_events(writer, ts, serialize, events)
        outcome = sandbox.run("import_bag", str(path), str(Path(tmp) / "out"), every)
        assert outcome.clean(), str(outcome)
        if outcome.kind == "tralign":
            assert str(path) in outcome.message or "--every" in outcome.message, outcome.message
            return
        rows = outcome.value["rows"]
        assert rows and all((Path(tmp) / "out" / r["image"]).is_file() for r in rows)
        distances = [float(r["distance_m"]) for r in rows if r["distance_m"] != ""]
        assert all(math.isfinite(d) for d in distances), rows
        assert distances == sorted(distances)
        assert len({r["position"] for r in rows}) == len(rows)
        with (Path(tmp) / "out" / "consolidated.csv").open(newline="") as f:
            assert len(list(csv.DictReader(f))) == len(rows)
