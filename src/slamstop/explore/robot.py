"""What the explorer needs of a robot: :class:`RobotInterface` (bench/ implements it on the
simulator; a ROS adapter would implement it on a real robot)."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["RobotInterface"]


@runtime_checkable
class RobotInterface(Protocol):
    """A robot with odometry and a 2D laser, driven by ``(v, w)`` commands one control period
    at a time. The explorer talks to it through this protocol only: it never sees the truth."""

    @property
    def time(self) -> float:
        """Seconds since the start."""

    @property
    def dt(self) -> float:
        """The control period (s): how long one :meth:`step` drives."""

    @property
    def angles(self) -> np.ndarray:
        """Beam angles (rad) of the laser, robot frame."""

    @property
    def max_range(self) -> float:
        """Laser range (m); a beam at ``max_range`` hit nothing."""

    @property
    def scan_due(self) -> bool:
        """True when the laser can deliver a new scan."""

    def step(self, v: float, w: float) -> tuple[np.ndarray, bool]:
        """Drive ``(v, w)`` for one control period; the odometry increment and a collision flag."""

    def scan(self) -> np.ndarray:
        """The ranges of one scan at the current pose."""
