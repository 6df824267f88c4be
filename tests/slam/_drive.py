"""Simulated drives for the SLAM tests: a ring-corridor world built as a slamstop.sim.World,
a rectangular loop path, noisy odometry (sim.OdometryNoise) and the paper's laser (sim.Laser)."""

from __future__ import annotations

import math

import numpy as np

from slamstop.graph.se2 import between, compose
from slamstop.sim import Laser, OdometryNoise, World


def ring_world(resolution: float = 0.05) -> World:
    """A 3 m wide ring corridor around a 8 x 6 m block, with clutter so it is not self-similar."""
    x0, y0, x1, y1 = -7.5, -6.5, 7.5, 6.5
    nx, ny = int(round((x1 - x0) / resolution)), int(round((y1 - y0) / resolution))
    occ = np.zeros((ny, nx), dtype=bool)

    def block(a, b, c, d):
        occ[int((b - y0) / resolution) : int(math.ceil((d - y0) / resolution)),
            int((a - x0) / resolution) : int(math.ceil((c - x0) / resolution))] = True

    block(x0, y0, x1, -6.0)
    block(x0, 6.0, x1, y1)
    block(x0, y0, -7.0, y1)
    block(7.0, y0, x1, y1)
    block(-4.0, -3.0, 4.0, 3.0)
    for b in [(-6.8, 4.0, -6.2, 4.6), (5.5, -6.0, 6.2, -5.2), (1.0, 5.3, 1.6, 6.0), (-2.0, -6.0, -1.4, -5.4),
              (6.2, 1.0, 7.0, 2.2), (-4.5, -1.0, -4.0, 0.2), (3.0, 3.0, 3.3, 3.6), (-6.0, -2.6, -5.7, -2.3),
              (4.0, -3.6, 4.6, -3.0), (-1.0, 3.0, 0.4, 3.4), (-7.0, -5.0, -6.5, -4.2)]:
        block(*b)
    return World(occ, resolution, (x0, y0), start=(-5.5, -4.5, 0.0), name="ring")


def dark_hall_world(resolution: float = 0.05) -> World:
    """A 3 m wide ring corridor around the rectangle x = +-6, y = +-4 (path length 40 m), with
    clutter on the walls, whose bottom-right corner opens into a 12 x 12 m hall: while the
    robot crosses it and turns there, nothing is within the 5 m laser's reach (matching fails,
    the edges are odometry only, and the odometry's heading error there is never observed)."""
    x0, y0, x1, y1 = -9.0, -12.0, 14.0, 7.0
    nx, ny = int(round((x1 - x0) / resolution)), int(round((y1 - y0) / resolution))
    occ = np.zeros((ny, nx), dtype=bool)

    def block(a: float, b: float, c: float, d: float, value: bool = True) -> None:
        occ[int((b - y0) / resolution) : int(math.ceil((d - y0) / resolution)),
            int((a - x0) / resolution) : int(math.ceil((c - x0) / resolution))] = value

    block(x0, y0, x1, y1)                       # solid, then carve the free space
    block(-7.5, -5.5, 7.5, 5.5, False)          # the ring's outer walls
    block(-4.5, -2.5, 4.5, 2.5)                 # the inner block
    block(0.5, -11.0, 12.5, 1.5, False)         # the dark hall (cuts the block's corner)
    for b in [(-7.5, 2.0, -6.9, 2.8), (-7.5, -1.0, -7.0, 0.2), (-5.1, -2.0, -4.5, -1.4), (-7.5, -4.6, -6.8, -4.0),
              (-3.0, -5.5, -2.2, -4.9), (-1.5, -3.1, -0.9, -2.5), (-3.0, 4.9, -2.2, 5.5), (-0.5, 2.5, 0.1, 3.2),
              (2.5, 4.8, 3.3, 5.5), (6.9, 3.0, 7.5, 3.8), (4.5, 2.0, 5.0, 1.5 + 1.0), (-5.5, 2.5, -5.0, 3.0)]:
        block(*b)
    return World(occ, resolution, (x0, y0), start=(-6.0, -4.0, 0.0), name="dark_hall")


def loop_path(laps: float, step: float = 0.05,
              corners: tuple[tuple[float, float], ...] = ((-5.5, -4.5), (5.5, -4.5), (5.5, 4.5), (-5.5, 4.5)),
              ) -> np.ndarray:
    """True poses every ``step`` m around a rectangle (default x = +-5.5, y = +-4.5;
    counter-clockwise from the first corner), with rounded corners."""
    corners = np.array(corners)
    pts = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        n = int(np.hypot(*(b - a)) / step)
        pts.extend(a + (b - a) * t for t in np.arange(n) / n)
    lap = np.array(pts)
    # corners: cut with a circular-ish arc (positions smoothed over 1.5 m of path, periodic)
    k = int(round(1.5 / step))
    ker = np.ones(k) / k
    pad = np.vstack([lap[-k:], lap, lap[:k]])
    lap = np.column_stack([np.convolve(pad[:, 0], ker, mode="same")[k:-k],
                           np.convolve(pad[:, 1], ker, mode="same")[k:-k]])
    d = np.roll(lap, -1, axis=0) - np.roll(lap, 1, axis=0)
    lap = np.column_stack([lap, np.arctan2(d[:, 1], d[:, 0])])
    total = int(len(lap) * laps)
    return lap[np.arange(total) % len(lap)]


def drive(world: World, truth: np.ndarray, rng: np.random.Generator, scan_every: int = 2,
          noise: OdometryNoise | None = None, laser: Laser | None = None, turn_scale: float = 1.0):
    """Noisy odometry along ``truth`` and a scan every ``scan_every`` poses (``turn_scale``:
    the odometry's rotations are the true ones times this, a wheel-base calibration error).

    Returns (truth at scans, odometry at scans, ranges, hits, laser angles)."""
    noise = noise or OdometryNoise(alpha1=0.05, alpha2=0.02, alpha3=0.01, alpha4=0.001)
    laser = laser or Laser()
    odom = [truth[0].copy()]
    for k in range(1, len(truth)):
        inc = between(truth[k - 1], truth[k])
        if turn_scale != 1.0:
            inc[2] *= turn_scale
        odom.append(compose(odom[-1], noise.sample(inc, rng)))
    odom = np.array(odom)
    idx = np.arange(0, len(truth), scan_every)
    ranges = np.array([laser.scan(world, truth[i], rng) for i in idx])
    return truth[idx], odom[idx], ranges, ranges < laser.max_range, laser.angles


def ate_rmse(est: np.ndarray, truth: np.ndarray) -> float:
    """Absolute trajectory error (RMSE of positions, same frame: both start at the true pose)."""
    return float(np.sqrt(np.mean(np.sum((est[:, :2] - truth[:, :2]) ** 2, axis=1))))


def write_flaser_log(path, odometry: np.ndarray, ranges: np.ndarray, t0: float = 1000.0, beams: int = 180) -> None:
    """A CARMEN log of a drive: per scan an ``ODOM`` line and a ``FLASER`` line (the first
    ``beams`` beams, laser at the robot's odometry pose), 0.1 s apart from ``t0``."""
    with open(path, "w") as fh:
        fh.write("# simulated\nPARAM robot_frontlaser_offset 0.0 nohost 0\n")
        for k in range(len(odometry)):
            scan = ranges[k, :beams]
            r = " ".join(f"{v:.3f}" for v in scan)
            o = odometry[k]
            pose = f"{o[0]:.6f} {o[1]:.6f} {o[2]:.6f}"
            fh.write(f"ODOM {pose} 0 0 0 {t0 + 0.1 * k - 0.01:.6f} nohost 0\n")
            fh.write(f"FLASER {len(scan)} {r} {pose} {pose} {t0 + 0.1 * k:.6f} nohost {0.1 * k:.6f}\n")
