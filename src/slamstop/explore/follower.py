"""Pure-pursuit path following for a differential-drive robot within speed limits.

At each control step the follower finds the path point nearest the robot (never going back
along the path), walks ``lookahead`` metres further along the path to the *carrot*, and steers
on the arc through it: curvature ``κ = 2 sin(α) / ℓ`` (α the carrot's bearing, ℓ its distance).
When |α| exceeds ``turn_in_place`` the robot turns on the spot. Speeds stay within
``max_v`` / ``max_w``: v is scaled down so that ``|v κ| <= max_w``, and v slows near the end
of the path (``v <= max(0.05, 1.5 · remaining)``). The goal is reached when the robot's
centre is within ``goal_tolerance`` of the last path point.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..errors import ConfigError

__all__ = ["PurePursuit"]


class PurePursuit:
    """Follows one path (``(k, 2)`` world points); call :meth:`command` every control step."""

    def __init__(self, path_xy: np.ndarray, *, lookahead: float = 0.35, max_v: float = 0.2,
                 max_w: float = 0.8, goal_tolerance: float = 0.2, turn_in_place: float = 0.7) -> None:
        p = np.asarray(path_xy, dtype=float).reshape(-1, 2)
        if len(p) == 0:
            raise ConfigError("cannot follow an empty path")
        for name, v in (("lookahead", lookahead), ("max_v", max_v), ("max_w", max_w),
                        ("goal_tolerance", goal_tolerance), ("turn_in_place", turn_in_place)):
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"follower {name} must be > 0, got {v!r}")
        self.path = p
        self.lookahead = float(lookahead)
        self.max_v = float(max_v)
        self.max_w = float(max_w)
        self.goal_tolerance = float(goal_tolerance)
        self.turn_in_place = float(turn_in_place)
        seg = np.hypot(*np.diff(p, axis=0).T) if len(p) > 1 else np.zeros(0)
        self._cum = np.concatenate([[0.0], np.cumsum(seg)])
        self._index = 0

    @property
    def goal(self) -> np.ndarray:
        """The path's last point."""
        return np.asarray(self.path[-1])

    @property
    def path_ahead(self) -> np.ndarray:
        """The rest of the path: from the point nearest the robot at the last
        :meth:`command` / :meth:`remaining` (the whole path before the first) to the end."""
        return np.asarray(self.path[self._index:])

    def remaining(self, pose: np.ndarray) -> float:
        """Path length (m) from the robot's nearest path point to the end, plus its offset."""
        i = self._nearest(pose)
        off = math.hypot(self.path[i, 0] - pose[0], self.path[i, 1] - pose[1])
        return float(self._cum[-1] - self._cum[i] + off)

    def reached(self, pose: np.ndarray) -> bool:
        g = self.path[-1]
        return math.hypot(g[0] - pose[0], g[1] - pose[1]) <= self.goal_tolerance

    def _nearest(self, pose: np.ndarray) -> int:
        # search forward from the last index within a window of 2 look-aheads of path length
        self._index = int(_nearest_ahead(self.path, self._cum, self._index, 2.0 * self.lookahead + 0.5,
                                         float(pose[0]), float(pose[1])))
        return self._index

    def command(self, pose: np.ndarray) -> tuple[float, float]:
        """``(v, w)`` for the robot at ``pose = (x, y, theta)``; ``(0, 0)`` once reached."""
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        if self.reached(pose):
            return 0.0, 0.0
        i = self._nearest(pose)
        target_s = self._cum[i] + self.lookahead
        j = int(np.searchsorted(self._cum, target_s, side="left"))
        carrot = self.path[min(j, len(self.path) - 1)]
        dx, dy = carrot[0] - x, carrot[1] - y
        dist = math.hypot(dx, dy)
        if dist < 1e-9:
            return 0.0, 0.0
        alpha = math.atan2(dy, dx) - th
        alpha = (alpha + math.pi) % (2.0 * math.pi) - math.pi
        if abs(alpha) > self.turn_in_place:
            w = math.copysign(self.max_w, alpha) if abs(alpha) > 0.3 else 2.0 * alpha
            return 0.0, max(-self.max_w, min(self.max_w, w))
        kappa = 2.0 * math.sin(alpha) / max(dist, 1e-3)
        goal = self.path[-1]
        to_goal = math.hypot(goal[0] - x, goal[1] - y)
        v = min(self.max_v, max(0.05, 1.5 * to_goal))
        v *= max(0.3, math.cos(alpha))
        if abs(v * kappa) > self.max_w:
            v = self.max_w / abs(kappa)
        w = v * kappa
        return float(min(v, self.max_v)), float(max(-self.max_w, min(self.max_w, w)))


@nb.njit(cache=True)
def _nearest_ahead(path: np.ndarray, cum: np.ndarray, i0: int, reach: float, x: float, y: float) -> int:
    """Index of the path point nearest ``(x, y)`` among those from ``i0`` up to path length
    ``cum[i0] + reach`` (at least ``i0`` itself); the first of equals, as ``np.argmin``."""
    hi = np.searchsorted(cum, cum[i0] + reach, side="right")
    if hi < i0 + 1:
        hi = i0 + 1
    best = np.inf
    k = i0
    for i in range(i0, hi):
        d = np.hypot(path[i, 0] - x, path[i, 1] - y)
        if d < best:
            best = d
            k = i
    return k
