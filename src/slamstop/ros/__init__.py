"""Thin middleware adapters around :mod:`slamstop.online` (docs/ros.md).

* :mod:`slamstop.ros.common`: the middleware-free node logic both nodes wrap (options, message
  queue, bad-input handling, status JSON, the stop event); importable anywhere.
* :mod:`slamstop.ros.ros2`: the rclpy node (``slamstop ros2 monitor``); needs ROS 2's rclpy.
* :mod:`slamstop.ros.ros1`: the rospy node (``slamstop ros1 monitor``); needs ROS 1's rospy.

Nothing in the project imports this package (the CLI loads the nodes lazily); this module
imports nothing.
"""

__all__: list[str] = []
