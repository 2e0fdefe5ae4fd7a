"""The repeat node's logic, driven with fake messages (no rclpy needed); tests/test_ros2.py runs it under rclpy."""

from __future__ import annotations

import importlib
from array import array
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

import tralign
from conftest import shifted_pair, twelve_bit
from tralign.api import Map
from tralign.errors import ConfigError, DataError
from tralign.nav.controller import ControllerConfig, RepeatController, TaughtProfile
from tralign.nav.ros2_node import RepeatNodeLogic


def image_msg(img: np.ndarray, pad: int = 0) -> SimpleNamespace:
    step = img.shape[1] + pad
    rows = np.zeros((img.shape[0], step), np.uint8)
    rows[:, : img.shape[1]] = img
    # rclpy hands uint8[] fields over as array('B')
    return SimpleNamespace(
        height=img.shape[0], width=img.shape[1], encoding="mono8", is_bigendian=0, step=step, data=array("B", rows.tobytes())
    )


def odom_msg(x: float, y: float = 0.0) -> SimpleNamespace:
    return SimpleNamespace(pose=SimpleNamespace(pose=SimpleNamespace(position=SimpleNamespace(x=x, y=y, z=0.0))))


@pytest.fixture
def node(texture: np.ndarray):
    near, _ = shifted_pair(0, base=texture)
    far, _ = shifted_pair(0, base=np.ascontiguousarray(texture[::-1]))
    controller = RepeatController(
        tralign.load_method("star-brief"),
        Map.from_images([near, far], spacing_m=1.0),
        TaughtProfile(np.array([[0.0, 0.4, 0.0], [0.75, 0.4, 0.2]])),
        ControllerConfig(pixel_turn_gain=0.001),
    )
    published: list[tuple[float, float]] = []
    return RepeatNodeLogic(controller, lambda f, a: published.append((f, a))), published


@pytest.mark.parametrize("shift", [-50, 30])
def test_image_then_twist_with_the_derived_sign(node, texture: np.ndarray, shift: int) -> None:
    logic, published = node
    logic.on_odometry(odom_msg(0.0))
    logic.on_odometry(odom_msg(0.3, 0.4))  # 0.5 m of travel: still nearest the first place
    _, live = shifted_pair(shift, base=texture)
    command = logic.on_image(image_msg(live, pad=5))
    assert logic.distance == pytest.approx(0.5)
    assert command.estimate.info["map_place"] == 0 and command.estimate.shift == pytest.approx(shift, abs=2)
    assert published == [(0.4, pytest.approx(-0.001 * command.estimate.shift))]


def test_taught_command_follows_odometry_and_bad_frames_are_dropped(node, texture: np.ndarray) -> None:
    logic, published = node
    for x in (0.0, 0.5, 1.0):
        logic.on_odometry(odom_msg(x))
    _, live = shifted_pair(0, base=texture)
    _ok, png = cv2.imencode(".png", live)
    command = logic.on_image(SimpleNamespace(format="png", data=png.tobytes()), compressed=True)
    assert command.estimate.info["map_place"] == 1 and published[-1][0] == 0.4
    assert published[-1][1] == pytest.approx(0.2 - 0.001 * command.estimate.shift if command.estimate.found else 0.2)
    bad = image_msg(live)
    bad.encoding = "yuv422"
    # a frame that cannot be decoded is "no estimate": counted, and the taught command keeps the robot going
    command = logic.on_image(bad)
    assert not command.estimate.found and "unsupported image encoding" in command.estimate.reason
    assert logic.bad_frames == 1 and logic.dropped == 0 and published[-1] == (0.4, 0.2) and len(published) == 2


def test_module_imports_without_rclpy() -> None:
    module = importlib.import_module("tralign.nav.ros2_node")
    assert "rclpy" not in module.__dict__


def stamped(msg: SimpleNamespace, t_ns: int) -> SimpleNamespace:
    msg.header = SimpleNamespace(stamp=SimpleNamespace(sec=t_ns // 10**9, nanosec=t_ns % 10**9))
    return msg


def test_the_newest_frame_is_aligned_and_the_others_counted_as_dropped(node, texture: np.ndarray) -> None:
    logic, published = node
    frames = [shifted_pair(s, base=texture)[1] for s in (-40, 10, 25)]
    for k, img in enumerate(frames):
        logic.submit(stamped(image_msg(img), (k + 1) * 10**9))
    command = logic.process_next(timeout=0.01)
    assert command.estimate.shift == pytest.approx(25, abs=2) and logic.last_record.stamp_ns == 3 * 10**9
    assert logic.received == 3 and logic.dropped == 2 and len(published) == 1
    assert logic.process_next(timeout=0.01) is None


def test_the_distance_is_interpolated_at_the_frame_stamp() -> None:
    from tralign.nav.ros2_node import OdometryTrack

    track = OdometryTrack()
    track.add(stamped(odom_msg(0.0), 10**9))
    track.add(stamped(odom_msg(1.0), 2 * 10**9))
    assert track.at(1_500_000_000) == pytest.approx(0.5) and track.at(3 * 10**9) == 1.0 and track.at(None) == 1.0
    assert not track.covers(3 * 10**9) and not track.wait_for(3 * 10**9, timeout=0.01)
    import threading

    threading.Timer(0.05, lambda: track.add(stamped(odom_msg(2.0), 3 * 10**9))).start()
    assert track.wait_for(3 * 10**9, timeout=5) and track.at(2_500_000_000) == pytest.approx(1.5)


def test_pause_start_stop_and_the_finished_hook(node, texture: np.ndarray) -> None:
    logic, published = node
    reports = []
    logic.finished_hooks.append(reports.append)
    _, live = shifted_pair(10, base=texture)
    logic.on_image(image_msg(live))
    assert logic.pause() == (True, "paused: zero command published") and published[-1] == (0.0, 0.0)
    assert logic.on_image(image_msg(live)) is None and logic.ignored == 1 and len(published) == 2
    assert logic.pause()[0] is False and logic.start()[0] and logic.state == "running"
    logic.on_image(image_msg(live))
    assert len(published) == 3 and published[-1] != (0.0, 0.0)
    assert logic.stop()[0] and published[-1] == (0.0, 0.0) and logic.state == "stopped"
    assert logic.stop()[0] is False and logic.start()[0] is False and logic.on_image(image_msg(live)) is None
    assert len(reports) == 1 and reports[0].reason == "stop requested" and len(reports[0].frames) == 2


def test_the_repeat_finishes_past_the_last_place(texture: np.ndarray) -> None:
    near, live = shifted_pair(5, base=texture)
    controller = RepeatController(tralign.load_method("star-brief"), Map.from_images([near, near]), TaughtProfile.constant(0.5))
    published: list[tuple[float, float]] = []
    logic = RepeatNodeLogic(controller, lambda f, a: published.append((f, a)), finish_margin_m=0.5)
    reports = []
    logic.finished_hooks.append(reports.append)
    for x in (0.0, 1.2):
        logic.on_odometry(odom_msg(x))
    assert logic.on_image(image_msg(live)) is not None
    logic.on_odometry(odom_msg(1.6))
    assert logic.on_image(image_msg(live)) is None and logic.state == "finished" and published[-1] == (0.0, 0.0)
    assert reports[0].reason.startswith("passed the map's end (1.50 m)")


def test_an_aligner_failure_is_a_bad_frame_not_a_stopped_robot(node, texture: np.ndarray, monkeypatch) -> None:
    logic, published = node
    seen = []
    logic.frame_hooks.append(lambda image, record, command: seen.append(record))

    def broken(live):
        raise RuntimeError("out of memory")

    monkeypatch.setattr(logic.controller.aligner, "align", broken)
    _, live = shifted_pair(0, base=texture)
    command = logic.on_image(image_msg(live))
    assert published == [(0.4, 0.0)] and command.estimate.reason == "bad frame: RuntimeError: out of memory"
    assert logic.bad_frames == 1 and seen[0].reason == command.estimate.reason and not seen[0].used
    status = logic.status()
    assert status["frames_bad"] == 1 and status["last_no_estimate_reason"] == command.estimate.reason


def test_the_watchdog_stops_the_robot_when_frames_stop(node, texture: np.ndarray) -> None:
    logic, published = node
    now = [10**12]
    logic.clock = lambda: now[0]
    assert not logic.watchdog(1.0)  # no frame yet: nothing to stop
    _, live = shifted_pair(0, base=texture)
    logic.on_image(image_msg(live))
    now[0] += 500_000_000
    assert not logic.watchdog(1.0)
    now[0] += 600_000_000
    assert logic.watchdog(1.0) and published[-1] == (0.0, 0.0) and "no image for 1 s" in logic.status()["last_no_estimate_reason"]
    now[0] += 10**9
    assert not logic.watchdog(1.0) and published[-2:] == [(0.0, 0.0)] * 2, "still zero, reported once"


def test_odometry_with_a_nan_position_is_refused_and_the_repeat_goes_on(node, texture: np.ndarray) -> None:
    """Before: one NaN position made the distance NaN for good: every frame then used the first
    map place and the profile's last row, and the repeat never finished."""
    logic, _ = node
    logic.on_odometry(odom_msg(0.0))
    logic.on_odometry(odom_msg(1.0))
    with pytest.raises(DataError, match="not finite"):  # the rclpy callback logs it and goes on
        logic.on_odometry(odom_msg(float("nan")))
    assert logic.distance == 1.0 and logic.odometry.count == 2
    command = logic.on_image(image_msg(shifted_pair(0, base=texture)[1]))
    assert command.estimate.info["map_place"] == 1 and logic.last_record.place == 1
    with pytest.raises(DataError, match="not a finite number"):
        logic.controller.map.at(float("nan"))


def test_no_odometry_on_the_topic_is_said_with_what_the_frames_do(node, texture: np.ndarray) -> None:
    # a wrong odom_topic was silent: the distance stayed 0 m, every frame used the first map place
    logic, _ = node
    for _ in range(3):
        logic.submit(image_msg(shifted_pair(0, base=texture)[1]))
        logic.process_next(timeout=1)
    said = logic.missing_odometry("/odom_wrong", 5.2, ["/odom"])
    assert said is not None and said.startswith("no odometry received on /odom_wrong in 5 s (3 camera frames received")
    assert "first map place" in said and "nav_msgs/Odometry topics now: /odom;" in said and "odom_topic:=" in said
    assert logic.last_record.place == 0 and logic.status()["odometry_messages"] == 0
    with pytest.raises(DataError):
        logic.on_odometry(odom_msg(float("nan")))
    assert "1 odometry messages on /odom_wrong in 5 s, none usable (odometry at" in logic.missing_odometry("/odom_wrong", 5)
    logic.on_odometry(odom_msg(0.0))
    assert logic.missing_odometry("/odom_wrong", 5) is None and logic.status()["odometry_messages"] == 1


def mono16_msg(img: np.ndarray) -> SimpleNamespace:
    data = array("B", img.astype("<u2").tobytes())
    return SimpleNamespace(
        height=img.shape[0], width=img.shape[1], encoding="mono16", is_bigendian=0, step=2 * img.shape[1], data=data
    )


@pytest.mark.parametrize("shift", [-50, 30])
def test_a_12_bit_camera_is_aligned_on_its_grey_levels_with_image_bits_12(texture: np.ndarray, shift: int) -> None:
    """Before: mono16 frames of a 12-bit camera (0..4095) were aligned as ``>> 8``, 0..15 grey
    levels (night turned black); the default still does, ``image_bits=12`` sees the full frame.
    The shift keeps the sign of the mono8 test above."""
    near, _ = shifted_pair(0, base=texture)
    _, live = shifted_pair(shift, base=texture)
    msg = mono16_msg(twelve_bit(live, seed=shift & 0xFF))
    seen: dict[int, np.ndarray] = {}
    published: list[tuple[float, float]] = []
    for bits in (16, 12):
        controller = RepeatController(
            tralign.load_method("star-brief"), Map.from_images([near], spacing_m=1.0), TaughtProfile.constant(0.4)
        )
        logic = RepeatNodeLogic(controller, lambda f, a: published.append((f, a)), image_bits=bits)
        logic.frame_hooks.append(lambda image, record, command, bits=bits: seen.setdefault(bits, image))
        logic.on_odometry(odom_msg(0.0))
        command = logic.on_image(msg)
    np.testing.assert_array_equal(seen[16], live >> 4)
    np.testing.assert_array_equal(seen[12], live)
    assert command.estimate.found and command.estimate.shift == pytest.approx(shift, abs=2)
    assert published[-1] == (0.4, pytest.approx(-0.001 * command.estimate.shift)) and logic.bad_frames == 0
    with pytest.raises(ConfigError, match="image_bits must be a whole number of significant bits from 9 to 16"):
        RepeatNodeLogic(controller, lambda f, a: None, image_bits=17)
