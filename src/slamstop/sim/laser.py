"""A planar laser range finder, simulated by exact grid raycasting."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError
from . import _kernels
from .world import World

__all__ = ["Laser"]


class Laser:
    """A 2-D laser scanner at the robot's centre, looking along the robot's heading.

    Args:
        fov_deg: field of view in degrees (0 < fov <= 360). Beams are spread evenly from
            ``-fov/2`` to ``+fov/2`` inclusive (for 360 the last beam stops one step short of
            the first, so no direction is measured twice).
        beams: number of beams (>= 2).
        max_range: metres; a beam that hits nothing closer reads exactly ``max_range``.
        noise_std: standard deviation (m) of the Gaussian noise added to the ranges of beams
            that hit something; noisy ranges are clipped to ``[0, max_range]``.

    Beam ``i`` points at ``angles[i]`` in the robot frame: beam 0 at ``-fov/2`` (-90 deg for
    the default 180 deg), counter-clockwise from there.
    """

    def __init__(self, fov_deg: float = 180.0, beams: int = 1500, max_range: float = 5.0,
                 noise_std: float = 0.01) -> None:
        if not (isinstance(fov_deg, (int, float)) and 0 < fov_deg <= 360):
            raise ConfigError(f"laser fov_deg must be in (0, 360], got {fov_deg!r}")
        if not isinstance(beams, (int, np.integer)) or isinstance(beams, bool) or beams < 2:
            raise ConfigError(f"laser beams must be an integer >= 2, got {beams!r}")
        if not (isinstance(max_range, (int, float)) and math.isfinite(max_range)
                and max_range > 0):
            raise ConfigError(f"laser max_range must be a positive number, got {max_range!r}")
        if not (isinstance(noise_std, (int, float)) and math.isfinite(noise_std)
                and noise_std >= 0):
            raise ConfigError(f"laser noise_std must be >= 0, got {noise_std!r}")
        self.fov_deg = float(fov_deg)
        self.beams = int(beams)
        self.max_range = float(max_range)
        self.noise_std = float(noise_std)
        half = math.radians(self.fov_deg) / 2.0
        if self.fov_deg == 360.0:
            angles = np.linspace(-math.pi, math.pi, self.beams, endpoint=False)
        else:
            angles = np.linspace(-half, half, self.beams)
        angles.setflags(write=False)
        self._angles = angles
        self._cos = np.cos(angles)
        self._sin = np.sin(angles)

    @property
    def angles(self) -> np.ndarray:
        """Beam angles (rad) in the robot frame, shape ``(beams,)``, increasing (read-only)."""
        return self._angles

    @property
    def angle_min(self) -> float:
        """Angle of beam 0 (rad), ``-fov/2`` (``-pi`` for 360 deg)."""
        return float(self._angles[0])

    @property
    def angle_max(self) -> float:
        """Angle of the last beam (rad)."""
        return float(self._angles[-1])

    @property
    def angle_increment(self) -> float:
        """Angle between neighbouring beams (rad)."""
        return float(self._angles[1] - self._angles[0])

    def __repr__(self) -> str:
        return (f"Laser(fov_deg={self.fov_deg:g}, beams={self.beams}, "
                f"max_range={self.max_range:g}, noise_std={self.noise_std:g})")

    def scan(self, world: World, pose: Sequence[float] | np.ndarray,
             rng: np.random.Generator | None = None) -> np.ndarray:
        """Ranges (m) of one scan from ``pose = (x, y, theta)`` in ``world``.

        ``rng=None`` gives the exact, noiseless ranges; with a Generator, Gaussian noise of
        ``noise_std`` is added to every beam that hit something (one ``rng.standard_normal``
        draw of ``beams`` values per scan, whatever hit). A pose inside an obstacle reads 0 on every
        beam.
        """
        p = np.asarray(pose, dtype=float).reshape(-1)
        if p.shape != (3,):
            raise ConfigError(f"pose must be (x, y, theta), got shape {p.shape}")
        out = np.empty(self.beams)
        ox, oy = world.origin
        _kernels.cast_scan(world.occupied, world._skip, ox, oy, world.resolution,
                           p[0], p[1], p[2], self._cos, self._sin, self.max_range, out)
        if rng is not None and self.noise_std > 0:
            _kernels.add_range_noise(out, rng.standard_normal(self.beams), self.noise_std,
                                     self.max_range)
        return out

    def endpoints(self, pose: Sequence[float] | np.ndarray, ranges: np.ndarray,
                  hits_only: bool = True) -> np.ndarray:
        """World ``(x, y)`` of the beam end points, shape ``(k, 2)``.

        ``hits_only`` drops max-range beams.
        """
        p = np.asarray(pose, dtype=float).reshape(-1)
        r = np.asarray(ranges, dtype=float)
        a = p[2] + self._angles
        pts = np.stack([p[0] + r * np.cos(a), p[1] + r * np.sin(a)], axis=1)
        return pts[r < self.max_range] if hits_only else pts
