"""The example ROS 2 node's logic, driven with fake messages (no rclpy needed)."""

from __future__ import annotations

import importlib
from array import array
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

import tralign
from conftest import shifted_pair
from tralign.api import Map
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
    ok, png = cv2.imencode(".png", live)
    command = logic.on_image(SimpleNamespace(format="png", data=png.tobytes()), compressed=True)
    assert command.estimate.info["map_place"] == 1 and published[-1][0] == 0.4
    assert published[-1][1] == pytest.approx(0.2 - 0.001 * command.estimate.shift if command.estimate.found else 0.2)
    bad = image_msg(live)
    bad.encoding = "yuv422"
    assert logic.on_image(bad) is None and logic.dropped == 1 and len(published) == 1


def test_module_imports_without_rclpy() -> None:
    module = importlib.import_module("tralign.nav.ros2_node")
    assert hasattr(module, "main") and "rclpy" not in module.__dict__
