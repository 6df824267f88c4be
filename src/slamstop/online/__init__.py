"""The ROS-agnostic streaming core (what a ROS node wraps): stamped scans and odometry in,
graph SLAM, step cutting, :class:`~slamstop.stopping.StepRecord` s and monitor verdicts out.
See docs/online.md."""

from .core import STEP_RULES, OnlineSlam, StepRule

__all__ = ["OnlineSlam", "StepRule", "STEP_RULES"]
