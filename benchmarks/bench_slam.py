"""Benchmark of the graph SLAM; writes the "## SLAM" section of docs/benchmarks.md.

    .venv/bin/python benchmarks/bench_slam.py --write docs/benchmarks.md

* The Intel Research Lab log (../shared/data/logs/intel.clf.bz2), clipped to 5 m (the
  paper's setting) and unclipped (the sensor's 80 m): wall-clock time of reading, SLAM and
  writing the outputs, one process on one core; graph size, loop closures, optimisations,
  mapped area; the 5 m map is copied to docs/slam_intel.png.
* The simulator: the bookstore and house presets, 3 seeds each, a 600 s drive of a
  wandering controller (0.2 m/s, turns away from obstacles ahead) with the paper's laser
  (180 deg, 1500 beams, 5 m, 1 cm noise) and the simulator's default odometry noise; ATE
  RMSE of every scan's corrected pose against the truth, and of the raw odometry.
Targets (issue 4): Intel in <= 60 s, hundreds of loop closures, single walls; simulator ATE
RMSE <= 0.10 m after 600 s.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from slamstop.graph import read_graph
from slamstop.graph.se2 import between, compose, inverse
from slamstop.io.carmen import read_carmen
from slamstop.io.relations import Relations, relation_error
from slamstop.sim import Simulation, make_world
from slamstop.slam import GraphSlam, SlamConfig, interpolate_trajectory, run_slam, write_outputs

from _docs import cpu_name, publish  # benchmarks/ is on sys.path when run as a script

SECTION = "## SLAM"
COMMAND = ".venv/bin/python benchmarks/bench_slam.py --write docs/benchmarks.md"
ROOT = Path(__file__).resolve().parents[1]
INTEL = ROOT.parent / "shared" / "data" / "logs" / "intel.clf.bz2"
INTEL_G2O = ROOT.parent / "shared" / "data" / "posegraphs" / "intel.g2o"


def reference_intel(start: np.ndarray) -> np.ndarray | None:
    """The standard intel.g2o pose graph, optimised (GTSAM LM), in our start frame."""
    if not INTEL_G2O.is_file():
        return None
    import gtsam

    g = read_graph(INTEL_G2O)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for k, p in enumerate(g.poses):
        values.insert(k, gtsam.Pose2(*p))
    graph.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(*g.poses[0]), gtsam.noiseModel.Diagonal.Sigmas(np.full(3, 1e-3))))
    for i, j, z, info in zip(g.edge_i, g.edge_j, g.measurements, g.information, strict=True):
        noise = gtsam.noiseModel.Gaussian.Information(info)
        graph.add(gtsam.BetweenFactorPose2(int(i), int(j), gtsam.Pose2(*z), noise))
    P = gtsam.utilities.extractPose2(gtsam.LevenbergMarquardtOptimizer(graph, values).optimize())
    return compose(compose(start, inverse(P[0])), P)


def corridor_sag(P: np.ndarray, x_lo: float, x_hi: float, y_lo: float = -15.0, y_hi: float = -2.0) -> float:
    """Sag (m) over the 13 m between y_lo and y_hi of a parabola x(y) fitted to the poses in a
    north-south corridor: 0 for a straight corridor."""
    m = (P[:, 0] > x_lo) & (P[:, 0] < x_hi) & (P[:, 1] > y_lo) & (P[:, 1] < y_hi)
    q = P[m]
    A = np.column_stack([np.ones(len(q)), q[:, 1], q[:, 1] ** 2])
    c = np.linalg.lstsq(A, q[:, 0], rcond=None)[0]
    return float(c[2] * (y_hi - y_lo) ** 2 / 4.0)


def bench_intel(max_range: float | None, out: Path) -> dict:
    t0 = time.perf_counter()
    log = read_carmen(INTEL, max_range=max_range)
    t1 = time.perf_counter()
    c1 = time.process_time()
    run = run_slam(log)
    t2 = time.perf_counter()
    c2 = time.process_time()
    write_outputs(run, out)
    t3 = time.perf_counter()
    s = run.summary().to_dict()
    _, traj = run.trajectory()
    s.update(sag_left=corridor_sag(traj, -9.0, -4.0), sag_right=corridor_sag(traj, 10.5, 15.0),
             start=traj[0].copy())
    s.update(read_s=t1 - t0, slam_s=t2 - t1, slam_cpu_s=c2 - c1, write_s=t3 - t2, total_s=t3 - t0,
             max_range=log.max_range,
             duration_s=log.duration, rebuild_note="")
    return s


def wander_drive(world_name: str, seed: int, seconds: float):
    """Drive a wandering controller; returns truth, odometry, ranges, hits and the angles."""
    world = make_world(world_name)
    sim = Simulation(world, rng=np.random.default_rng(seed))
    rng = np.random.default_rng(1000 + seed)
    ang = sim.laser.angles
    front = np.abs(ang) < math.radians(35)
    left, right = ang > math.radians(20), ang < -math.radians(20)
    T, odo, scans = [], [], []
    v, w, turn = 0.2, 0.0, 0
    steps = int(round(seconds / sim.dt))
    ranges = sim.scan()
    T.append(sim.pose)
    odo.append(sim.odom_pose)
    scans.append(ranges)
    for k in range(steps):
        if turn > 0:
            turn -= 1
            v = 0.0
        elif np.min(ranges[front]) < 0.6:
            # obstacle ahead: turn towards the more open side for a while
            w = 0.8 if np.mean(ranges[left]) > np.mean(ranges[right]) else -0.8
            v, turn = 0.0, int(rng.integers(8, 30))
        else:
            v = 0.2
            if k % 40 == 0:
                w = float(rng.uniform(-0.3, 0.3))
        _, hit = sim.step(v, w if (turn > 0 or v > 0) else 0.0)
        if hit:
            turn = int(rng.integers(10, 30))
            w = 0.8 if rng.random() < 0.5 else -0.8
        if sim.scan_due:
            ranges = sim.scan()
            T.append(sim.pose)
            odo.append(sim.odom_pose)
            scans.append(ranges)
    scans = np.array(scans)
    return np.array(T), np.array(odo), scans, scans < sim.laser.max_range, ang, sim.distance


def ate(est: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((est[:, :2] - truth[:, :2]) ** 2, axis=1))))


def truth_relations(T: np.ndarray, t: np.ndarray, seed: int, n: int = 2000) -> Relations:
    """Relations in the style of Kümmerle et al. 2009 from the simulator's truth: pairs of scans
    whose true poses are less than 3 m apart (near in time or a revisit), drawn at random."""
    rng = np.random.default_rng(seed)
    i = rng.integers(0, len(T), 20 * n)
    j = rng.integers(0, len(T), 20 * n)
    ok = (i < j) & (np.hypot(T[i, 0] - T[j, 0], T[i, 1] - T[j, 1]) < 3.0)
    i, j = i[ok][:n], j[ok][:n]
    return Relations(t[i], t[j], between(T[i], T[j]))


def bench_sim(world_name: str, seed: int, seconds: float) -> dict:
    T, odo, R, H, ang, dist = wander_drive(world_name, seed, seconds)
    t0 = time.perf_counter()
    c0 = time.process_time()
    s = GraphSlam(ang, SlamConfig())
    scan_node = np.zeros(len(T), dtype=np.int64)
    for k in range(len(T)):
        s.add_scan(odo[k], R[k], H[k], 0.2 * k)
        scan_node[k] = s.n_nodes - 1
    s.finish()
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    est = interpolate_trajectory(s.graph.poses, s.node_odometry, scan_node, odo)
    t = 0.2 * np.arange(len(T))
    rel = relation_error(t, est, truth_relations(T, t, seed))
    return {"rel_t": rel.trans_mean, "rel_t_std": rel.trans_std, "rel_r": rel.rot_mean_deg,
            "rel_r_std": rel.rot_std_deg, "n_rel": rel.n_relations, "world": world_name, "seed": seed,
            "scans": len(T), "distance": dist, "nodes": s.n_nodes,
            "loops": s.graph.n_loop_closures, "opt": s.n_optimizations, "ate": ate(est, T),
            "ate_odo": ate(odo, T), "final": float(np.hypot(*(est[-1, :2] - T[-1, :2]))), "wall": wall,
            "cpu": cpu}


def small_png(src: Path, dst: Path, limit: int = 300_000) -> int:
    from PIL import Image

    with Image.open(src) as im:
        im = im.convert("RGB")
        for scale in (1.0, 0.85, 0.7, 0.55, 0.4):
            size = (int(im.width * scale), int(im.height * scale))
            im2 = im.resize(size, Image.LANCZOS).quantize(colors=64)
            im2.save(dst, optimize=True)
            if dst.stat().st_size < limit:
                return dst.stat().st_size
    return dst.stat().st_size


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, help="update this markdown file's SLAM section")
    ap.add_argument("--seconds", type=float, default=600.0, help="simulated drive length (s)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--skip-intel", action="store_true")
    args = ap.parse_args()

    import os

    load = os.getloadavg()[0]
    lines = [f"Command: `{COMMAND}` ({cpu_name()}, Python {platform.python_version()}, one process; "
             f"{time.strftime('%Y-%m-%d')}). Wall-clock times of one run, numba caches warm, and the "
             f"process's CPU time (user + system) of the SLAM. The SLAM is "
             f"single-threaded; the machine's 2 cores were shared with other jobs (load average "
             f"{load:.1f} at the start), so wall times vary by about ±20 % between runs (CPU times less).", ""]
    with tempfile.TemporaryDirectory() as tmp:
        warm = read_carmen(INTEL, max_range=5.0).head(600) if INTEL.is_file() else None
        if warm is not None:
            run_slam(warm)  # JIT warm-up (cached kernels load once)
        if INTEL.is_file() and not args.skip_intel:
            rows = []
            for mr in (5.0, None):
                out = Path(tmp) / f"intel_{mr}"
                rows.append(bench_intel(mr, out))
                print(rows[-1], file=sys.stderr)
            size = small_png(Path(tmp) / "intel_5.0" / "map.png", ROOT / "docs" / "slam_intel.png")
            lines += [
                "### Intel Research Lab (CARMEN log, 13 631 scans, 2 691 s)", "",
                "`slamstop slam ../shared/data/logs/intel.clf.bz2 --out DIR [--max-range 5]` does the same "
                "(plus tqdm on a terminal).", "",
                "| range limit | nodes | edges | loop closures | rejected | optimisations | distance (m) "
                "| known area (m2) | read (s) | SLAM (s) | SLAM CPU (s) | write (s) | total (s) |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
            ]
            for r in rows:
                lines.append(
                    f"| {r['max_range']:g} m | {r['nodes']} | {r['edges']} | {r['loop_closures']} | "
                    f"{r['rejected_loop_closures']} | {r['optimizations']} | {r['distance_m']:.1f} | "
                    f"{r['known_area_m2']:.1f} | {r['read_s']:.1f} | {r['slam_s']:.1f} | {r['slam_cpu_s']:.1f} | "
                    f"{r['write_s']:.1f} | "
                    f"{r['total_s']:.1f} |")
            ref = reference_intel(rows[0]["start"])
            if ref is not None:
                lines += ["", "Shape check against the standard `intel.g2o` (../shared/data/posegraphs, optimised "
                          "with GTSAM Levenberg-Marquardt, moved to our start pose): sag of a parabola fitted to the "
                          "poses in the west and east corridors over 13 m (0 = straight).", "",
                          "| trajectory | west corridor sag (m) | east corridor sag (m) |", "|---|---|---|",
                          f"| intel.g2o optimised | {corridor_sag(ref, -9.0, -4.0):+.2f} | "
                          f"{corridor_sag(ref, 10.5, 15.0):+.2f} |"]
                for r in rows:
                    lines.append(f"| ours, {r['max_range']:g} m | {r['sag_left']:+.2f} | {r['sag_right']:+.2f} |")
            lines += ["", f"Map of the 5 m run (odometry edges red, loop closures blue): "
                      f"[docs/slam_intel.png](slam_intel.png) ({size / 1000:.0f} kB).", ""]
        sims = []
        for world in ("bookstore", "house"):
            for seed in range(args.seeds):
                sims.append(bench_sim(world, seed, args.seconds))
                print(sims[-1], file=sys.stderr)
    lines += [
        f"### Simulator, {args.seconds:.0f} s drives", "",
        "Wandering controller (0.2 m/s, turns away from obstacles), the paper's laser, the "
        "simulator's default odometry noise. ATE: RMSE of the positions of every scan, "
        "estimate vs truth (same start frame, no alignment). Relation error (Kümmerle et al. 2009, "
        "`slamstop.io.relation_error`): 2000 random pairs of scans less than 3 m apart (near in "
        "time or revisits), true relative motion from the simulator; mean ± std.", "",
        "| world | seed | scans | distance (m) | nodes | loop closures | optimisations | ATE odometry (m) "
        "| ATE SLAM (m) | final error (m) | relation error (m) | relation error (deg) | SLAM wall (s) | SLAM CPU (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sims:
        lines.append(f"| {r['world']} | {r['seed']} | {r['scans']} | {r['distance']:.0f} | {r['nodes']} | "
                     f"{r['loops']} | {r['opt']} | {r['ate_odo']:.2f} | {r['ate']:.3f} | {r['final']:.3f} | "
                     f"{r['rel_t']:.3f} ± {r['rel_t_std']:.3f} | {r['rel_r']:.2f} ± {r['rel_r_std']:.2f} | "
                     f"{r['wall']:.1f} | {r['cpu']:.1f} |")
    body = "\n".join(lines)
    publish(body, args.write, SECTION)
    return 0


if __name__ == "__main__":
    sys.exit(main())
