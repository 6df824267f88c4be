"""The differential-drive robot: exact unicycle motion, disk collisions, noisy odometry."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from . import _kernels
from .world import World

__all__ = ["unicycle", "DiffDriveRobot", "OdometryNoise"]


def unicycle(pose: Sequence[float] | np.ndarray, v: float, w: float, dt: float) -> np.ndarray:
    """Pose after driving at constant ``v`` (m/s) and ``w`` (rad/s) for ``dt`` seconds.

    Exact integration: a circular arc of radius ``v / w`` (a straight line when ``w == 0``).
    The heading is wrapped to [-pi, pi).
    """
    x, y, th = (float(c) for c in pose)
    dth = w * dt
    if abs(dth) < 1e-9:
        # straight line; second-order term keeps tiny-w arcs accurate
        mid = th + 0.5 * dth
        nx = x + v * dt * math.cos(mid)
        ny = y + v * dt * math.sin(mid)
    else:
        rad = v / w
        nx = x + rad * (math.sin(th + dth) - math.sin(th))
        ny = y - rad * (math.cos(th + dth) - math.cos(th))
    nth = (th + dth + math.pi) % (2.0 * math.pi) - math.pi
    return np.array([nx, ny, nth])


def _check_positive(name: str, value: float, allow_zero: bool = False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        need = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name} must be a number {need}, got {value!r}")
    return float(value)


class DiffDriveRobot:
    """A disk-shaped differential-drive robot moving in a :class:`World`.

    Args:
        radius: collision radius (m); the robot is a disk of this radius.
        max_v: linear speed limit (m/s); commands are clamped to ``[-max_v, max_v]``.
        max_w: angular speed limit (rad/s); commands are clamped to ``[-max_w, max_w]``.

    The paper's limits are 0.2 m/s and 0.8 rad/s (the defaults).
    """

    def __init__(self, radius: float = 0.2, max_v: float = 0.2, max_w: float = 0.8) -> None:
        self.radius = _check_positive("robot radius", radius, allow_zero=True)
        self.max_v = _check_positive("robot max_v", max_v)
        self.max_w = _check_positive("robot max_w", max_w)

    def __repr__(self) -> str:
        return f"DiffDriveRobot(radius={self.radius:g}, max_v={self.max_v:g}, max_w={self.max_w:g})"

    def clamp(self, v: float, w: float) -> tuple[float, float]:
        """The command ``(v, w)`` clamped to the speed limits."""
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ConfigError(f"velocity command must be finite, got v={v!r}, w={w!r}")
        return (min(max(float(v), -self.max_v), self.max_v),
                min(max(float(w), -self.max_w), self.max_w))

    def move(self, world: World, pose: Sequence[float] | np.ndarray, v: float, w: float,
             dt: float) -> tuple[np.ndarray, bool]:
        """Drive the clamped command for ``dt`` seconds from ``pose``; stop at obstacles.

        The arc is checked for collisions (disk against obstacle cells) at sub-steps of at
        most a quarter cell; at the first collision the contact is located by bisection on
        the arc to 1e-6 of its length and the robot stops just before it, on the arc.

        Returns:
            ``(new_pose, collided)``.
        """
        v, w = self.clamp(v, w)
        p = np.asarray(pose, dtype=float).reshape(3)
        ox, oy = world.origin
        x, y, th, hit = _kernels.move_disk(world.occupied, ox, oy, world.resolution,
                                           float(p[0]), float(p[1]), float(p[2]), v, w,
                                           float(dt), self.radius)
        return np.array([x, y, (th + math.pi) % (2.0 * math.pi) - math.pi]), bool(hit)


def _wrap(a: np.ndarray) -> np.ndarray:
    out: np.ndarray = (a + np.pi) % (2.0 * np.pi) - np.pi
    return out


@dataclass(frozen=True)
class OdometryNoise:
    """The odometry motion model (Thrun, Burgard & Fox, *Probabilistic Robotics*, 5.4).

    A true increment ``(dx, dy, dtheta)`` (in the frame of the previous pose) is split into
    a rotation ``rot1`` towards the direction of travel, a translation ``trans`` and a final
    rotation ``rot2`` (driving backwards: ``trans < 0`` and ``rot1`` measured from the
    backward direction). Each part gets zero-mean Gaussian noise of variance

    * ``rot1``: ``alpha1 rot1^2 + alpha2 trans^2``
    * ``trans``: ``alpha3 trans^2 + alpha4 (rot1^2 + rot2^2)``
    * ``rot2``: ``alpha1 rot2^2 + alpha2 trans^2``

    so the noise standard deviation of one increment grows linearly with its length and
    turn. The noise is drawn per control step, so over a path of N equal steps the variances
    add: e.g. along-track variance ``N alpha3 s^2`` for steps of length s.

    Units: alpha1 [rad^2/rad^2], alpha2 [rad^2/m^2], alpha3 [m^2/m^2], alpha4 [m^2/rad^2].
    """

    alpha1: float = 0.05
    alpha2: float = 0.01
    alpha3: float = 0.01
    alpha4: float = 0.001

    def __post_init__(self) -> None:
        for name in ("alpha1", "alpha2", "alpha3", "alpha4"):
            _check_positive(f"odometry {name}", getattr(self, name), allow_zero=True)

    @staticmethod
    def decompose(increment: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rot1, trans, rot2)`` of increments ``(..., 3)``."""
        inc = np.asarray(increment, dtype=float)
        dx, dy, dth = inc[..., 0], inc[..., 1], inc[..., 2]
        trans = np.hypot(dx, dy)
        rot1 = np.where(trans > 1e-12, np.arctan2(dy, dx), 0.0)
        back = np.abs(rot1) > np.pi / 2
        rot1 = np.where(back, _wrap(rot1 + np.pi), rot1)
        trans = np.where(back, -trans, trans)
        rot2 = _wrap(dth - rot1)
        return rot1, trans, rot2

    @staticmethod
    def compose(rot1: np.ndarray, trans: np.ndarray, rot2: np.ndarray) -> np.ndarray:
        """Increments ``(..., 3)`` from ``(rot1, trans, rot2)`` (inverse of :meth:`decompose`)."""
        rot1 = np.asarray(rot1, dtype=float)
        trans = np.asarray(trans, dtype=float)
        out = np.empty((*np.broadcast_shapes(rot1.shape, trans.shape, np.shape(rot2)), 3))
        out[..., 0] = trans * np.cos(rot1)
        out[..., 1] = trans * np.sin(rot1)
        out[..., 2] = _wrap(rot1 + np.asarray(rot2, dtype=float))
        return out

    def variances(self, increment: np.ndarray) -> np.ndarray:
        """Variances of ``(rot1, trans, rot2)`` noise, shape ``(..., 3)``."""
        rot1, trans, rot2 = self.decompose(increment)
        out = np.empty((*np.shape(rot1), 3))
        out[..., 0] = self.alpha1 * rot1**2 + self.alpha2 * trans**2
        out[..., 1] = self.alpha3 * trans**2 + self.alpha4 * (rot1**2 + rot2**2)
        out[..., 2] = self.alpha1 * rot2**2 + self.alpha2 * trans**2
        return out

    def sample(self, increment: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy odometry reading of the true ``increment`` (vectorised over ``(..., 3)``).

        Draws ``rng.standard_normal(shape + (3,))`` once.
        """
        inc = np.asarray(increment, dtype=float)
        if inc.shape == (3,):
            return self._sample_one(inc, rng)
        rot1, trans, rot2 = self.decompose(inc)
        std = np.sqrt(self.variances(inc))
        z = rng.standard_normal(std.shape)
        return self.compose(rot1 + std[..., 0] * z[..., 0], trans + std[..., 1] * z[..., 1],
                            rot2 + std[..., 2] * z[..., 2])

    def _sample_one(self, inc: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """:meth:`sample` for one increment, in scalar arithmetic (same draws, same model)."""
        dx, dy, dth = float(inc[0]), float(inc[1]), float(inc[2])
        trans = math.hypot(dx, dy)
        rot1 = math.atan2(dy, dx) if trans > 1e-12 else 0.0
        if abs(rot1) > math.pi / 2:
            rot1 = (rot1 + 2.0 * math.pi) % (2.0 * math.pi) - math.pi
            trans = -trans
        rot2 = (dth - rot1 + math.pi) % (2.0 * math.pi) - math.pi
        r1, t2, r2 = rot1 * rot1, trans * trans, rot2 * rot2
        z = rng.standard_normal(3)
        n1 = rot1 + math.sqrt(self.alpha1 * r1 + self.alpha2 * t2) * z[0]
        nt = trans + math.sqrt(self.alpha3 * t2 + self.alpha4 * (r1 + r2)) * z[1]
        n2 = rot2 + math.sqrt(self.alpha1 * r2 + self.alpha2 * t2) * z[2]
        return np.array([nt * math.cos(n1), nt * math.sin(n1),
                         (n1 + n2 + math.pi) % (2.0 * math.pi) - math.pi])

    def covariance(self, increment: np.ndarray) -> np.ndarray:
        """First-order covariance ``(..., 3, 3)`` of :meth:`sample` in ``(dx, dy, dtheta)``.

        ``J diag(variances) J^T`` with J the Jacobian of :meth:`compose`; for a SLAM front end
        (the information of an odometry edge is its inverse, once regularised).
        """
        inc = np.asarray(increment, dtype=float)
        rot1, trans, _ = self.decompose(inc)
        var = self.variances(inc)
        jac = np.zeros((*np.shape(rot1), 3, 3))
        jac[..., 0, 0] = -trans * np.sin(rot1)
        jac[..., 0, 1] = np.cos(rot1)
        jac[..., 1, 0] = trans * np.cos(rot1)
        jac[..., 1, 1] = np.sin(rot1)
        jac[..., 2, 0] = 1.0
        jac[..., 2, 2] = 1.0
        cov: np.ndarray = jac @ (var[..., :, None] * np.swapaxes(jac, -1, -2))
        return cov
