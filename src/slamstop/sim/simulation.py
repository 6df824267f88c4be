"""Driving a simulated robot: the one object later code (SLAM, explorer, benchmarks) uses."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ..errors import ConfigError
from ..graph.se2 import between_one, compose_one
from .laser import Laser
from .robot import DiffDriveRobot, OdometryNoise
from .world import World

__all__ = ["Simulation", "Step"]


class Step(NamedTuple):
    """What one control step returns: the odometry reading and whether the robot collided."""

    odometry: np.ndarray
    """Noisy pose increment ``(dx, dy, dtheta)`` in the frame of the previous odometry pose."""
    collided: bool
    """True if an obstacle stopped the motion during this step."""


class Simulation:
    """A robot with a laser in a world, stepped at a fixed control period.

    Args:
        world: the ground truth.
        robot: the robot (default :class:`DiffDriveRobot` with the paper's limits).
        laser: the laser (default :class:`Laser`, the paper's 180 deg / 1500 beams / 5 m).
        odometry_noise: the motion-noise model (default :class:`OdometryNoise`).
        dt: control period (s).
        scan_period: time between scans (s) for :attr:`scan_due`.
        rng: the only source of randomness (odometry and range noise). ``None`` gives a
            noiseless simulation: exact odometry and exact ranges.
        start: start pose (default: ``world.start``).

    Typical loop::

        sim = Simulation(make_world("bookstore"), rng=np.random.default_rng(1))
        while ...:
            odom, collided = sim.step(v, w)
            if sim.scan_due:
                ranges = sim.scan()

    Raises:
        ConfigError: bad periods, or the robot does not fit at the start pose.
    """

    def __init__(
        self,
        world: World,
        *,
        robot: DiffDriveRobot | None = None,
        laser: Laser | None = None,
        odometry_noise: OdometryNoise | None = None,
        dt: float = 0.05,
        scan_period: float = 0.2,
        rng: np.random.Generator | None = None,
        start: Sequence[float] | None = None,
    ) -> None:
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ConfigError(f"control period dt must be > 0, got {dt!r}")
        if not (isinstance(scan_period, (int, float)) and math.isfinite(scan_period)
                and scan_period > 0):
            raise ConfigError(f"scan_period must be > 0, got {scan_period!r}")
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise ConfigError(f"rng must be a numpy.random.Generator or None, got {type(rng)}")
        self.world = world
        self.robot = robot if robot is not None else DiffDriveRobot()
        self.laser = laser if laser is not None else Laser()
        self.odometry_noise = odometry_noise if odometry_noise is not None else OdometryNoise()
        self.dt = float(dt)
        self.scan_period = float(scan_period)
        self.rng = rng
        pose: np.ndarray = np.array(world.start if start is None else start, dtype=float).reshape(-1)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ConfigError(f"start pose must be (x, y, theta), got {start!r}")
        if world.disk_collides(pose[0], pose[1], self.robot.radius):
            raise ConfigError(f"a robot of radius {self.robot.radius} m does not fit at the "
                              f"start pose ({pose[0]:.3f}, {pose[1]:.3f}) of world "
                              f"'{world.name}'")
        self._pose = pose
        self._odom = pose.copy()  # odometry starts at the true start pose
        self.steps = 0
        self.collisions = 0
        self.distance = 0.0
        self._last_scan_step: int | None = None

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Simulated time (s): ``steps * dt``."""
        return self.steps * self.dt

    @property
    def pose(self) -> np.ndarray:
        """True pose ``(x, y, theta)`` (a copy)."""
        pose: np.ndarray = self._pose.copy()
        return pose

    @property
    def odom_pose(self) -> np.ndarray:
        """Integrated odometry pose (starts at the true start pose; a copy)."""
        odom: np.ndarray = self._odom.copy()
        return odom

    @property
    def scan_due(self) -> bool:
        """True if no scan was taken yet or ``scan_period`` has passed since the last one."""
        if self._last_scan_step is None:
            return True
        return (self.steps - self._last_scan_step) * self.dt >= self.scan_period - 1e-9

    # ------------------------------------------------------------------ actions
    def step(self, v: float, w: float) -> Step:
        """Drive the command ``(v, w)`` (clamped to the robot's limits) for one period ``dt``.

        Returns the odometry reading of the motion actually done (an obstacle may cut it
        short) and whether a collision stopped it.
        """
        new, collided = self.robot.move(self.world, self._pose, v, w, self.dt)
        true_inc = between_one(self._pose, new)
        odom = true_inc if self.rng is None else self.odometry_noise.sample(true_inc, self.rng)
        self.distance += math.hypot(true_inc[0], true_inc[1])
        self._pose = new
        self._odom = compose_one(self._odom, odom)
        self.steps += 1
        self.collisions += int(collided)
        return Step(odom, bool(collided))

    def scan(self) -> np.ndarray:
        """A laser scan at the current true pose (noisy if the simulation has an rng)."""
        self._last_scan_step = self.steps
        return self.laser.scan(self.world, self._pose, self.rng)
