"""Small robots and worlds for the tests of the explorer's parts."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from slamstop.bench.run import SimRobot
from slamstop.sim import Simulation, World


def box_world(width: float = 3.0, height: float = 3.0, res: float = 0.05,
              start: tuple[float, float, float] = (1.0, 1.5, 0.0), door: tuple[float, float] | None = None) -> World:
    """A closed box (walls two cells thick); ``door = (y0, y1)`` opens the right wall there."""
    nx, ny = int(round(width / res)), int(round(height / res))
    occ = np.zeros((ny, nx), dtype=bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    if door is not None:
        occ[int(round(door[0] / res)):int(round(door[1] / res)), -2:] = False
    return World(occ, res, (0.0, 0.0), start=start, name="box")


class SimLike(SimRobot):
    """bench's SimRobot (a Simulation behind the RobotInterface) that counts its scans."""

    def __init__(self, world: World, seed: int = 0, **kwargs: object) -> None:
        super().__init__(Simulation(world, rng=np.random.default_rng(seed), **kwargs))  # type: ignore[arg-type]
        self.scans = 0

    def scan(self) -> np.ndarray:
        self.scans += 1
        return super().scan()


class ScriptedRobot:
    """Does not move (odometry ``odometry`` per step, default zero); sees a fixed scan; reports
    a collision at the steps listed in ``collide_at`` (0-based); records every command."""

    def __init__(self, ranges: np.ndarray | None = None, *, dt: float = 0.05, scan_due: bool = True,
                 collide_at: Sequence[int] = (), odometry: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        self._ranges = np.full(181, 2.0) if ranges is None else np.asarray(ranges, dtype=float)
        self._angles = np.linspace(-math.pi / 2, math.pi / 2, len(self._ranges))   # 180°, one beam per range
        self._dt = float(dt)
        self.due = scan_due
        self.collide_at = set(collide_at)
        self.odometry = np.asarray(odometry, dtype=float)
        self.t = 0.0
        self.commands: list[tuple[float, float]] = []
        self.scans = 0

    @property
    def time(self) -> float:
        return self.t

    @property
    def dt(self) -> float:
        return self._dt

    @property
    def angles(self) -> np.ndarray:
        return self._angles

    @property
    def max_range(self) -> float:
        return 5.0

    @property
    def scan_due(self) -> bool:
        return self.due

    def step(self, v: float, w: float) -> tuple[np.ndarray, bool]:
        k = len(self.commands)
        self.commands.append((v, w))
        self.t += self._dt
        return self.odometry.copy(), k in self.collide_at

    def scan(self) -> np.ndarray:
        self.scans += 1
        return self._ranges.copy()
