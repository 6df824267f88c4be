"""Recoveries: what the robot does when a step cannot be planned or driven (:class:`Recovery`).

* :meth:`Recovery.backup`: after a collision, reverse slowly (5 cm/s) along the heading for
  ``recovery_backup`` metres, stopping early before a mapped obstacle behind (the safety
  stop), at a new collision or at the deadline.
* :meth:`Recovery.escape`: when the robot stands in a lethal cell (no path starts there),
  follow the cheapest way to the nearest preferred cell through free cells (lethal ones at a
  high cost) at half speed, until the robot's cell is no longer lethal, for at most 10 s;
  where the safety stop refuses the way on, drive straight on or turn towards the nearest
  heading it allows (:meth:`~slamstop.explore.driver.Motion.safe_command`).
* :meth:`Recovery.turn`: nothing to go to (or two steps in a row without motion): turn on the
  spot until the laser has seen all around (``2π − fov + 0.3`` rad).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .config import ExploreConfig
from .driver import Motion, make_follower
from .maps import Costmap, MapView
from .planning import dijkstra, extract_path

__all__ = ["Recovery"]


class Recovery:
    """The three recoveries, driven through ``motion`` (see the module docstring)."""

    def __init__(self, motion: Motion, config: ExploreConfig) -> None:
        self.motion = motion
        self.mapper = motion.mapper
        self.cfg = config

    def backup(self) -> None:
        """Reverse at 5 cm/s for ``recovery_backup`` metres unless an obstacle is mapped behind."""
        motion = self.motion
        n = int(math.ceil(self.cfg.recovery_backup / 0.05 / max(motion.dt, 1e-3)))
        for _ in range(n):
            if motion.time_up():
                break
            if motion.unsafe(self.mapper.pose_estimate(), -0.05, 0.0):
                break  # a mapped obstacle behind
            if motion.move(-0.05, 0.0):
                break

    def escape(self, view: MapView, cm: Costmap, start: tuple[int, int],
               pose: np.ndarray) -> tuple[str, tuple[float, float] | None] | None:
        """Drive out of the lethal cell ``start``: ``(status, goal)`` with status ``escaped``,
        ``timeout`` or ``collision`` (goal ``None``), or ``None`` (without moving) if no
        preferred cell is reachable even through lethal ones."""
        motion = self.motion
        cost = np.where(view.free & ~np.isfinite(cm.cost), 50.0, cm.cost)
        reach, parent = dijkstra(cost, start)
        ok = cm.preferred & np.isfinite(reach)
        if not ok.any():
            return None
        rr, cc = np.nonzero(ok)
        k = int(np.argmin(reach[rr, cc]))
        path = view.center_of(extract_path(parent, (int(rr[k]), int(cc[k]))))
        path[0] = pose[:2]
        goal = (float(path[-1, 0]), float(path[-1, 1]))
        # out once the robot's cell is no longer lethal (a path can start there), or at the
        # cell it was heading for: the follower's goal tolerance (0.2 m) would declare the
        # escape done before the robot moved, when the nearest preferred cell is that close
        follower = make_follower(path, replace(self.cfg, goal_tolerance=view.resolution))
        t_end = motion.time + 10.0
        while motion.time < min(t_end, motion.deadline - 1e-9):
            p = self.mapper.pose_estimate()
            rc = view.cell_of(p[:2])
            if (view.inside(rc)[0] and np.isfinite(cm.cost[rc[0, 0], rc[0, 1]])) or follower.reached(p):
                return "escaped", goal
            v, w = follower.command(p)
            # the way out must not lead nearer to an obstacle: turn instead, towards the
            # nearest heading from which it does not
            v, w = motion.safe_command(p, 0.5 * v, w)
            if motion.control(v, w):
                self.backup()
                return "collision", None
        return "timeout", goal

    def turn(self) -> str:
        """Turn on the spot (``max_w``) until the laser has seen all around: ``turned``,
        ``collision``, or ``time_limit`` if the deadline had already come."""
        motion = self.motion
        t0 = motion.time
        t_end = t0 + (2.0 * math.pi - self.mapper.fov + 0.3) / self.cfg.max_w
        while motion.time < min(t_end, motion.deadline - 1e-9):
            if motion.control(0.0, self.cfg.max_w):
                self.backup()
                return "collision"
        if motion.time - t0 <= 0:  # at the deadline already
            return "time_limit"
        return "turned"
