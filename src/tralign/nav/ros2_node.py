"""Example ROS 2 repeat node: camera + odometry in, ``geometry_msgs/Twist`` out (BearNav's loop).

This is an example to adapt, not a tested robot driver: rclpy is not on PyPI, so nothing here
imports it unless :func:`main` runs on a machine with ROS 2. The logic lives in
:class:`RepeatNodeLogic`, a plain class that takes messages (anything with the fields of
``sensor_msgs/Image`` or ``CompressedImage`` and ``nav_msgs/Odometry``) and returns the command,
so it can be tested without ROS.

Run (with a ROS 2 install and a map folder written by ``tralign import-bag`` or stroll_bearnav)::

    python -m tralign.nav.ros2_node --ros-args -p map:=/path/to/map -p method:=star-brief \\
        -p image_topic:=/camera/image_raw -p odom_topic:=/odom -p cmd_topic:=/cmd_vel

The taught profile is BearNav's ``<prefix>.yaml`` (parameter ``profile``) or, without one, a
constant ``forward`` speed with zero taught angular velocity.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from tralign.nav.controller import Command, RepeatController


class RepeatNodeLogic:
    """Callbacks of the repeat node without ROS: distance from odometry, a command per image.

    ``publish(forward, angular)`` is called for every image that could be decoded. The
    distance is the path length of the odometry positions (as ``tralign import-bag`` computes
    it), so it matches maps recorded with the same odometry. Frames that cannot be decoded are
    counted in ``dropped`` and keep the last command (the robot is not stopped by one bad frame).
    """

    def __init__(self, controller: RepeatController, publish: Callable[[float, float], None]):
        self.controller = controller
        self.publish = publish
        self.distance = 0.0
        self.dropped = 0
        self.last: Command | None = None
        self._last_xyz: tuple[float, float, float] | None = None

    def on_odometry(self, msg: object) -> None:
        p = msg.pose.pose.position  # type: ignore[attr-defined]
        xyz = (float(p.x), float(p.y), float(p.z))
        if self._last_xyz is not None:
            self.distance += math.dist(xyz, self._last_xyz)
        self._last_xyz = xyz

    def on_image(self, msg: object, compressed: bool = False) -> Command | None:
        from tralign.datasets.rosbag import decode_image
        from tralign.errors import TralignError

        try:
            img = decode_image(_ArrayData(msg), "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image")
            command = self.controller.step(img, self.distance)
        except TralignError:
            self.dropped += 1
            return None
        self.last = command
        self.publish(command.forward, command.angular)
        return command


class _ArrayData:
    """A message whose ``data`` is a uint8 array: rclpy gives ``array('B')``, other sources
    ``bytes``, and the decoder reads it as a numpy array."""

    def __init__(self, msg: object):
        self._msg = msg
        self.data = np.frombuffer(memoryview(msg.data).cast("B"), np.uint8)  # type: ignore[attr-defined]

    def __getattr__(self, name: str) -> object:
        return getattr(self._msg, name)


def main(argv: list[str] | None = None) -> None:  # pragma: no cover - needs a ROS 2 install
    import rclpy
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    import tralign
    from tralign.nav.controller import ControllerConfig, TaughtProfile

    rclpy.init(args=argv)
    node = Node("tralign_repeat")
    params = {
        "map": "",
        "method": "star-brief",
        "profile": "",
        "forward": 0.3,
        "gain": 0.001,
        "image_topic": "/camera/image_raw",
        "odom_topic": "/odom",
        "cmd_topic": "/cmd_vel",
    }
    for name, default in params.items():
        node.declare_parameter(name, default)
    value = {name: node.get_parameter(name).value for name in params}
    profile = TaughtProfile.from_bearnav(value["profile"]) if value["profile"] else TaughtProfile.constant(value["forward"])
    controller = RepeatController(
        tralign.load_method(value["method"]),
        tralign.Map.from_folder(value["map"]),
        profile,
        ControllerConfig(pixel_turn_gain=value["gain"]),
    )
    cmd = node.create_publisher(Twist, value["cmd_topic"], 1)

    def publish(forward: float, angular: float) -> None:
        twist = Twist()
        twist.linear.x, twist.angular.z = forward, angular
        cmd.publish(twist)

    logic = RepeatNodeLogic(controller, publish)
    node.create_subscription(Odometry, value["odom_topic"], logic.on_odometry, 10)
    node.create_subscription(Image, value["image_topic"], logic.on_image, 1)  # depth 1: always the newest frame
    try:
        rclpy.spin(node)
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":  # pragma: no cover
    main()
