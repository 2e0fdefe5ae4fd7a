"""``python -m tralign.nav.ros2_node``, the repeat node's old entry point, is ``tralign ros2 repeat``.

It lives in this package's ``__main__`` rather than in the logic's module, because starting the
node needs the rclpy glue (:mod:`tralign.nav.ros2`), which itself imports the logic.
"""

from tralign.nav.ros2 import repeat_main

repeat_main()  # pragma: no cover - the rclpy node, tested in tests/test_ros2.py
