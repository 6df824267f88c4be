"""Benchmark of the thinned chain reference (``slam.loop_reference_max_points``): a loop match
against the reference of a place visited many times, as it is and thinned to one point per
matcher cell (``scanmatch.thin_indices``; the thinning's own cost included), side by side,
alternating call by call so that a busy host slows both alike. Prints a markdown table
(docs/benchmarks.md, "Thinned chain references").

    .venv/bin/python benchmarks/bench_thin.py [--world bookstore] [--visits 50 100 200 400] [--calls 10]

The place: ``visits`` scans of the simulator's laser (1500 beams, 5 m, 1 cm noise) taken on a
slow turn on the spot with small moves around one point of the world, each decimated at 5 cm
like the front end's node scans, in the world frame with their normals: the chain reference of
a robot that turned there for long. The query: one more scan near the middle, matched from a
guess 0.2 m and 3 degrees off, in the near window (the first try) and in the full window.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from slamstop.graph.se2 import compose
from slamstop.sim import Laser
from slamstop.sim.presets import load_world
from slamstop.slam import SlamConfig, decimate_points, scan_to_points, thin_indices
from slamstop.slam.scanmatch import point_normals, transform_points


def _place(world_name: str, visits: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                           np.ndarray]:
    world = load_world(world_name, 0)
    laser = Laser()
    centre = np.array([*world.start[:2], 0.0])
    cfg = SlamConfig()
    pts, nrm = [], []
    for k in range(visits):
        off = rng.normal(0.0, 0.15, 2)
        pose = np.array([centre[0] + off[0], centre[1] + off[1], 0.3 * k])
        if not world.is_free(pose[0], pose[1]):
            continue
        r = laser.scan(world, pose, rng)
        p = decimate_points(scan_to_points(r, laser.angles, r < laser.max_range), cfg.point_cell)
        n = point_normals(p)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pts.append(transform_points(p, pose))
        nrm.append(n @ np.array([[c, s], [-s, c]]))
    truth = np.array([centre[0] + 0.05, centre[1] - 0.05, 0.1])
    r = laser.scan(world, truth, rng)
    q = decimate_points(scan_to_points(r, laser.angles, r < laser.max_range), cfg.point_cell)
    return np.vstack(pts), np.vstack(nrm), q, truth


def _err(pose: np.ndarray, truth: np.ndarray) -> str:
    d = pose - truth
    return f"{100 * math.hypot(d[0], d[1]):.1f}, {math.degrees(abs(math.remainder(d[2], 2 * math.pi))):.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--world", default="bookstore")
    ap.add_argument("--visits", type=int, nargs="+", default=[50, 100, 200, 400])
    ap.add_argument("--calls", type=int, default=10)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    cfg = SlamConfig()
    matcher = cfg.matcher()
    print("| visits | reference points | thinned | window | as it is (ms) | thinned (ms) | speed-up | "
          "pose error as it is / thinned (cm, deg) |")
    print("|---|---|---|---|---|---|---|---|")
    for visits in args.visits:
        ref, nrm, q, truth = _place(args.world, visits, rng)
        guess = compose(truth, np.array([0.2, 0.0, math.radians(3.0)]))
        keep = thin_indices(ref, matcher.resolution)
        for name, wxy, wth in (("near", cfg.loop_near_window_xy, cfg.loop_near_window_theta),
                               ("full", cfg.loop_window_xy, cfg.loop_window_theta)):
            t_full, t_thin = [], []
            m_full = m_thin = None
            for _ in range(args.calls):
                t0 = time.perf_counter()
                m_full = matcher.match(ref, q, guess, wxy, wth, min_score=0.0, reference_normals=nrm)
                t1 = time.perf_counter()
                k = thin_indices(ref, matcher.resolution)
                m_thin = matcher.match(ref[k], q, guess, wxy, wth, min_score=0.0, reference_normals=nrm[k])
                t2 = time.perf_counter()
                t_full.append(t1 - t0)
                t_thin.append(t2 - t1)
            assert m_full is not None and m_thin is not None
            a, b = 1e3 * float(np.median(t_full)), 1e3 * float(np.median(t_thin))
            print(f"| {visits} | {len(ref)} | {len(keep)} | {name} | {a:.1f} | {b:.1f} | {a / b:.1f}x | "
                  f"{_err(m_full.pose, truth)} / {_err(m_thin.pose, truth)} |")


if __name__ == "__main__":
    main()
