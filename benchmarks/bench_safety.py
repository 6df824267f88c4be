"""Benchmark of the safety stop's scan check (``explore.safety_scan``): the cost of one
``Motion.safe_command`` (every control period) and one ``nearest_safe_turn`` (when a command
is refused) with the map alone and with the map and the latest scan, side by side,
alternating block by block so that a busy host slows both alike. Prints a markdown table
(docs/benchmarks.md, "The safety stop's scan check").

    .venv/bin/python benchmarks/bench_safety.py [--world bookstore] [--calls 2000]

The setting: the explorer's mapper on the simulated robot started 0.30-0.35 m from the
nearest obstacle (the free cell at that clearance nearest to the world's start), after a turn
on the spot (one node per 0.3 rad, so the grid and the last scan are those of a real run).
The commands: ``(0.2 m/s, w)`` with ``w`` uniform in ±0.8 rad/s from poses within 0.3 m of the
robot (where the robot is between two nodes), any heading; the refused ones are also timed
with ``nearest_safe_turn``. The last column puts the difference per call against the
whole-exploration budget at a real-time factor of 50: 1 ms of CPU per control period (0.05 s),
which has one ``safe_command`` and, when it is refused, one ``nearest_safe_turn``.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np
from scipy.ndimage import distance_transform_edt

from slamstop.bench.run import SimRobot
from slamstop.explore import ExploreConfig
from slamstop.explore.driver import Motion, nearest_safe_turn
from slamstop.explore.mapper import Mapper
from slamstop.sim import Simulation, World
from slamstop.sim.presets import load_world


def _near_a_wall(world: World) -> World:
    """The world, started at the free cell 0.30-0.35 m from the nearest obstacle that is
    nearest to its start."""
    clear = distance_transform_edt(~world.occupied) * world.resolution
    rows, cols = np.nonzero((clear >= 0.30) & (clear <= 0.35))
    xy = np.column_stack([world.origin[0] + (cols + 0.5) * world.resolution,
                          world.origin[1] + (rows + 0.5) * world.resolution])
    k = int(np.argmin(np.hypot(*(xy - np.asarray(world.start[:2])).T)))
    return world.with_start((xy[k, 0], xy[k, 1], 0.0))


def _setting(world_name: str, rng: np.random.Generator) -> tuple[Mapper, SimRobot]:
    world = _near_a_wall(load_world(world_name, 0))
    robot = SimRobot(Simulation(world, rng=rng))
    mapper = Mapper(robot)
    while robot.time < 2 * math.pi / 0.8:
        odom, _ = robot.step(0.0, 0.8)
        mapper.advance(odom)
    return mapper, robot


def _time_blocks(calls: list[tuple[np.ndarray, float, float]], fns: dict[str, object], rounds: int) -> dict[str, float]:
    """Median over ``rounds`` of the mean seconds per call of each function, alternating."""
    out: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for pose, v, w in calls:
                fn(pose, v, w)  # type: ignore[operator]
            out[name].append((time.perf_counter() - t0) / len(calls))
    return {k: float(np.median(v)) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--world", default="bookstore")
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    mapper, robot = _setting(args.world, rng)
    cfg = ExploreConfig()
    on, off = Motion(robot, mapper, cfg), Motion(robot, mapper, replace(cfg, safety_scan=False))
    centre = mapper.pose_estimate()
    calls = []
    for _ in range(args.calls):
        xy = centre[:2] + rng.uniform(-0.3, 0.3, 2)
        calls.append((np.array([xy[0], xy[1], rng.uniform(-math.pi, math.pi)]), 0.2, float(rng.uniform(-0.8, 0.8))))
    refused = [c for c in calls if on.unsafe(*c)] or calls[:1]
    view = mapper.view
    for m in (on, off):  # compile and warm
        m.safe_command(*calls[0])
    t = _time_blocks(calls, {"off": off.safe_command, "on": on.safe_command}, args.rounds)
    turn = _time_blocks(refused, {
        "off": lambda p, v, w: nearest_safe_turn(view, p, 0.05, off.config, prefer=w),
        "on": lambda p, v, w: nearest_safe_turn(view, p, 0.05, on.config, prefer=w, scan=on.scan()),
    }, args.rounds)
    print(f"{args.world}: {mapper.slam.n_nodes} nodes, the last scan {len(mapper.last_scan.points)} returns; "
          f"{len(calls)} commands, {len(refused)} refused")
    print("| call | map only (µs) | map and scan (µs) | ratio | added per call, of 1 ms per control period |")
    print("|---|---|---|---|---|")
    for name, r in (("safe_command", t), ("nearest_safe_turn (refused ones)", turn)):
        a, b = 1e6 * r["off"], 1e6 * r["on"]
        print(f"| {name} | {a:.1f} | {b:.1f} | {b / a:.2f}x | {100 * (b - a) / 1e3:.1f} % |")


if __name__ == "__main__":
    main()
