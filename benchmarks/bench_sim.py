"""Benchmark of the simulator; writes the "## Simulator" section of docs/benchmarks.md.

    .venv/bin/python benchmarks/bench_sim.py --write docs/benchmarks.md

Measures, on one core after the numba JIT warm-up (the kernels are serial):
* laser scans per second (1500 beams, 180 deg, 5 m, 0.01 m noise) from random reachable poses
  in the bookstore preset, with the accelerated walk and, side by side, the plain
  cell-by-cell walk it must equal;
* 1000 s of simulated motion at 0.05 s control steps with a scan every 0.2 s (a wandering
  controller that turns away after collisions), and the same run without scans;
* the truth queries of the bookstore (reachable and observable area).
Targets (issue 3): >= 2000 scans/s; 1000 s of motion with scans in <= 5 s.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np

from slamstop.sim import Laser, Simulation, _kernels, make_world

from _docs import cpu_name, publish  # benchmarks/ is on sys.path when run as a script

SECTION = "## Simulator"
COMMAND = ".venv/bin/python benchmarks/bench_sim.py --write docs/benchmarks.md"


def random_poses(world, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cells = np.argwhere(world.reachable_mask(0.2))
    pick = cells[rng.choice(len(cells), n)]
    x, y = world.cell_center(pick[:, 0], pick[:, 1])
    jitter = rng.uniform(-0.5, 0.5, (n, 2)) * world.resolution
    return np.column_stack([x + jitter[:, 0], y + jitter[:, 1], rng.uniform(-np.pi, np.pi, n)])


def bench_scans(world, laser: Laser, poses: np.ndarray, repeats: int) -> dict[str, float]:
    rng = np.random.default_rng(1)
    ox, oy = world.origin
    no_skip = np.zeros_like(world._skip)
    out = np.empty(laser.beams)

    def accelerated_noisy():
        for p in poses:
            laser.scan(world, p, rng)

    def accelerated_exact():
        for p in poses:
            laser.scan(world, p)

    def plain_exact():
        for p in poses:
            _kernels.cast_scan(world.occupied, no_skip, ox, oy, world.resolution, p[0], p[1],
                               p[2], laser._cos, laser._sin, laser.max_range, out)

    # the two walks agree on every beam of every pose
    worst = 0.0
    for p in poses[:200]:
        _kernels.cast_scan(world.occupied, no_skip, ox, oy, world.resolution, p[0], p[1], p[2],
                           laser._cos, laser._sin, laser.max_range, out)
        worst = max(worst, float(np.max(np.abs(out - laser.scan(world, p)))))
    times = {}
    for name, fn in (("noisy", accelerated_noisy), ("exact", accelerated_exact),
                     ("plain", plain_exact)):
        fn()  # warm-up (JIT, caches)
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t0)
        times[name] = len(poses) / best
    hits = np.mean([np.mean(laser.scan(world, p) < laser.max_range) for p in poses[:500]])
    return {**times, "worst_diff": worst, "hit_fraction": float(hits)}


def wander(sim: Simulation, steps: int, scans: bool, seed: int) -> tuple[float, int]:
    rng = np.random.default_rng(seed)
    v, w, turning, n_scans = 0.2, 0.0, 0, 0
    t0 = time.perf_counter()
    for k in range(steps):
        _, hit = sim.step(v, w)
        if hit:
            v, w, turning = 0.0, 0.8, int(rng.integers(10, 60))
        elif turning > 0:
            turning -= 1
            if turning == 0:
                v, w = 0.2, 0.0
        elif k % 40 == 0:
            w = float(rng.uniform(-0.5, 0.5))
        if scans and sim.scan_due:
            sim.scan()
            n_scans += 1
    return time.perf_counter() - t0, n_scans


def bench_motion(world, sim_seconds: float, dt: float, scan_period: float) -> list[dict]:
    steps = int(round(sim_seconds / dt))
    rows = []
    warm = Simulation(world, rng=np.random.default_rng(0), dt=dt, scan_period=scan_period)
    wander(warm, 50, True, 0)
    for scans in (True, False):
        sim = Simulation(world, rng=np.random.default_rng(0), dt=dt, scan_period=scan_period)
        wall, n = wander(sim, steps, scans, 0)
        rows.append({"scans": scans, "wall": wall, "n_scans": n, "steps": steps,
                     "distance": sim.distance, "collisions": sim.collisions,
                     "rtf": sim_seconds / wall})
    return rows


def bench_truth(world) -> list[tuple[str, float, float]]:
    out = []
    for name, fn in (("reachable free area, r = 0.2 m", lambda w: w.reachable_free_area(0.2)),
                     ("observable area, 5 m laser, 0.2 m lattice",
                      lambda w: w.observable_area(5.0, 0.2, 0.2))):
        fresh = make_world(world.name, 0)
        t0 = time.perf_counter()
        value = fn(fresh)
        out.append((name, value, time.perf_counter() - t0))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, help="markdown file whose simulator section to (re)write")
    ap.add_argument("--poses", type=int, default=2000, help="scan poses per timing run")
    ap.add_argument("--repeats", type=int, default=5, help="timing runs (best is kept)")
    args = ap.parse_args()

    world = make_world("bookstore", 0)
    laser = Laser()
    poses = random_poses(world, args.poses, seed=0)
    s = bench_scans(world, laser, poses, args.repeats)
    motion = bench_motion(world, 1000.0, 0.05, 0.2)
    truth = bench_truth(world)

    rows = [
        f"Command: `{COMMAND}` ({cpu_name()}, one thread, Python {platform.python_version()}, "
        f"numpy {np.__version__}, numba {numba.__version__}; {time.strftime('%Y-%m-%d')}). "
        "Numba kernels compiled and warmed up first; rates are the best of "
        f"{args.repeats} runs. World: `bookstore` preset, seed 0 "
        f"({world.shape[1]} x {world.shape[0]} cells at {world.resolution} m).\n",
        "### Laser scans\n",
        f"{args.poses} random poses in reachable space (robot radius 0.2 m), random headings; "
        f"`Laser()` = 180°, 1500 beams, 5 m, σ = 0.01 m; {100 * s['hit_fraction']:.0f} % of "
        "the beams hit something within 5 m.\n",
        "| walk | scans/s | µs/scan | beams/s (M) | vs plain |",
        "|---|---|---|---|---|",
    ]
    for key, label in (("noisy", "accelerated (EDT jumps), with noise: `laser.scan(world, pose, rng)`"),
                       ("exact", "accelerated (EDT jumps), noiseless: `laser.scan(world, pose)`"),
                       ("plain", "plain cell-by-cell DDA (reference)")):
        rate = s[key]
        rows.append(f"| {label} | {rate:,.0f} | {1e6 / rate:.0f} | {rate * 1500 / 1e6:.2f} | "
                    f"{rate / s['plain']:.2f}x |")
    rows.append(f"\nlargest difference accelerated vs plain over 200 scans: {s['worst_diff']:.1e} m. "
                f"Target >= 2000 scans/s: {'met' if s['noisy'] >= 2000 else 'NOT met'}.\n")
    rows += [
        "### Motion\n",
        "1000 s simulated at 0.05 s control steps (20 000 steps), `Simulation(world, "
        "rng=default_rng(0))`: disk robot r = 0.2 m, collision checks, odometry noise; a "
        "wandering controller (0.2 m/s, random turns, turns away after a collision).\n",
        "| run | wall time (s) | scans | distance (m) | collisions | x real time |",
        "|---|---|---|---|---|---|",
    ]
    for m in motion:
        label = "with a scan every 0.2 s" if m["scans"] else "motion only"
        rows.append(f"| {label} | {m['wall']:.2f} | {m['n_scans']} | {m['distance']:.1f} | "
                    f"{m['collisions']} | {m['rtf']:.0f}x |")
    met = motion[0]["wall"] <= 5.0
    rows.append(f"\nTarget <= 5 s with scans: {'met' if met else 'NOT met'}.\n")
    rows += ["### Truth queries (first call; results are cached per world)\n",
             "| query | value (m²) | time (s) |", "|---|---|---|"]
    for name, value, t in truth:
        rows.append(f"| {name} | {value:.1f} | {t:.2f} |")
    body = "\n".join(rows)
    publish(body, args.write, SECTION)
    return 0


if __name__ == "__main__":
    sys.exit(main())
