"""Offline pipeline: run graph SLAM over a laser log and write its results.

:func:`run_slam` feeds every scan of a :class:`~slamstop.io.carmen.CarmenLog` to
:class:`~slamstop.slam.GraphSlam`, records a step every ``step_distance`` metres travelled
(the keys of the explorer's step records, so the stopping criteria replay on real logs), and
builds the occupancy grid from the optimised node poses (rebuilt whenever an optimisation
moved the nodes). :func:`write_outputs` writes ``map.yaml``/``map.pgm``, ``graph.g2o``,
``trajectory.tum``, ``steps.jsonl`` and ``map.png``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SlamstopError
from ..graph import PoseGraph
from ..graph.se2 import between, compose, wrap_angle
from ..io.atomic import output_dir, write_text_atomic
from ..io.carmen import CarmenLog
from .frontend import GraphSlam, SlamConfig
from .grid import OccupancyGrid
from .plot import plot_graph_map, save_graph_map

__all__ = [
    "SlamRun", "run_slam", "write_outputs", "slam_to_dir", "plot_graph_map", "interpolate_trajectory", "STEP_KEYS",
]

#: keys of every record in steps.jsonl (the explorer's StepRecord keys)
STEP_KEYS = ("step", "time_s", "distance_m", "nodes", "edges", "loop_closures", "optimizations",
             "log_spanning_trees", "d_opt", "known_area_m2", "entropy")


def _graph_optimality(graph: PoseGraph) -> tuple[float, float]:
    """log t(G) and the graph D-optimality U (slamstop.graph)."""
    from ..graph import graph_d_optimality, log_spanning_trees

    return float(log_spanning_trees(graph)), float(graph_d_optimality(graph))


class _MapKeeper:
    """The occupancy grid of the node scans, rebuilt after optimisations.

    Rebuilds are lazy (when a step record or the output needs the grid) and skipped when no
    integrated node moved by more than half a cell (rotations count by the distance they move
    the farthest beam end), so the grid is always within half a cell of a rebuild from the
    current estimate; ``update(force=True)`` rebuilds exactly.
    """

    def __init__(self, slam: GraphSlam, grid: OccupancyGrid, no_return_range: float) -> None:
        self.slam = slam
        self.grid = grid
        self.no_return_range = float(no_return_range)
        self.n_integrated = 0
        self.version = -1
        self.n_rebuilds = 0
        self.built = np.zeros((0, 3))        # the poses the integrated scans were drawn at
        self.reach = 0.0                     # the longest beam integrated (m)

    def _ranges(self, k0: int, k1: int) -> np.ndarray:
        """Node ranges with no-return beams shortened to ``no_return_range``."""
        r = np.array(self.slam.node_ranges[k0:k1], dtype=float).reshape(k1 - k0, -1)
        h = np.array(self.slam.node_hits[k0:k1], dtype=bool).reshape(r.shape)
        return np.where(h, r, np.minimum(r, self.no_return_range))

    def _moved(self, poses: np.ndarray) -> bool:
        k = len(self.built)
        if k == 0:
            return False
        d = poses[:k] - self.built
        shift = np.hypot(d[:, 0], d[:, 1]) + np.abs(wrap_angle(d[:, 2])) * self.reach
        return bool(np.max(shift) > 0.5 * self.grid.resolution)

    def update(self, force: bool = False) -> OccupancyGrid:
        s = self.slam
        n = s.n_nodes
        poses = s.graph.poses
        if force or (s.poses_version != self.version and self._moved(poses)):
            r = self._ranges(0, n)
            self.grid.rebuild(poses, r, s.angles, s.node_hits)
            self.built = poses[:n].copy()
            self.reach = float(r.max()) if r.size else 0.0
            self.n_rebuilds += 1
        elif n > self.n_integrated:
            k0 = self.n_integrated
            r = self._ranges(k0, n)
            self.grid.integrate_many(poses[k0:n], r, s.angles, s.node_hits[k0:n])
            self.built = np.vstack([self.built, poses[k0:n]])
            self.reach = max(self.reach, float(r.max()) if r.size else 0.0)
        self.version = s.poses_version
        self.n_integrated = n
        return self.grid


@dataclass
class SlamRun:
    """The result of :func:`run_slam`."""

    slam: GraphSlam
    grid: OccupancyGrid
    timestamps: np.ndarray          # (n_scans,) ipc timestamps
    scan_odometry: np.ndarray       # (n_scans, 3) odometry at each scan
    scan_node: np.ndarray           # (n_scans,) last node at or before each scan
    steps: list[dict[str, Any]] = field(default_factory=list)
    elapsed_s: float = 0.0
    max_range: float = math.inf
    params: dict[str, Any] = field(default_factory=dict)   # run_slam's arguments

    def config_dict(self) -> dict[str, Any]:
        """The run's settings as plain data (what ``config.yaml`` holds)."""
        slam = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self.slam.config).items()}
        return {"slam": slam, "pipeline": dict(self.params), "laser": {"max_range": self.max_range,
                                                                        "beams": int(len(self.slam.angles))}}

    @property
    def graph(self) -> PoseGraph:
        return self.slam.graph

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """(n_scans,) timestamps and (n_scans, 3) corrected poses of every scan."""
        return self.timestamps, interpolate_trajectory(
            self.graph.poses, self.slam.node_odometry, self.scan_node, self.scan_odometry)

    def summary(self) -> dict[str, Any]:
        g = self.graph
        return {
            "scans": int(len(self.timestamps)), "nodes": g.n_nodes, "edges": g.n_edges,
            "loop_closures": g.n_loop_closures, "rejected_loop_closures": self.slam.n_rejected_loops,
            "optimizations": self.slam.n_optimizations, "distance_m": round(self.slam.distance, 3),
            "known_area_m2": round(self.grid.known_area, 3), "elapsed_s": round(self.elapsed_s, 3),
        }


def interpolate_trajectory(node_poses: np.ndarray, node_odom: np.ndarray, scan_node: np.ndarray,
                           scan_odom: np.ndarray) -> np.ndarray:
    """Pose of every scan from the optimised nodes and the odometry between them.

    A scan after node k is placed at ``x_k ⊕ (o_k⁻¹ ⊕ o_scan)``; the mismatch of that odometry
    prediction at node k+1 is spread linearly (by travelled fraction) over the scans between
    k and k+1, so the trajectory passes through every optimised node.
    """
    P = np.asarray(node_poses, float)
    O = np.asarray(node_odom, float)
    k = np.asarray(scan_node, np.int64)
    so = np.asarray(scan_odom, float)
    pred = compose(P[k], between(O[k], so))
    nxt = np.minimum(k + 1, len(P) - 1)
    has_next = nxt > k
    pred_next = compose(P[k], between(O[k], O[nxt]))
    err = between(pred_next, P[nxt])               # correction at the next node (its frame)
    d_tot = np.hypot(*(O[nxt, :2] - O[k, :2]).T) + np.abs(wrap_angle(O[nxt, 2] - O[k, 2]))
    d_cur = np.hypot(*(so[:, :2] - O[k, :2]).T) + np.abs(wrap_angle(so[:, 2] - O[k, 2]))
    f = np.where(has_next & (d_tot > 1e-9), np.clip(d_cur / np.maximum(d_tot, 1e-9), 0.0, 1.0), 0.0)
    return compose(pred, err * f[:, None])


def run_slam(
    log: CarmenLog,
    config: SlamConfig | None = None,
    *,
    step_distance: float = 5.0,
    grid_resolution: float = 0.05,
    no_return_range: float = 5.0,
    final_batch: bool = True,
    progress: Callable[[int], None] | None = None,
) -> SlamRun:
    """Run graph SLAM over every scan of ``log``.

    Args:
        step_distance: a step record every this many metres of odometry travel.
        grid_resolution: occupancy grid cell size (m).
        no_return_range: beams without a return (max-range readings) clear free space up to
            this range only (m); with the paper's 5 m limit this is the whole beam, without a
            limit it keeps 80 m no-return readings from erasing the map through glass.
        final_batch: run one Levenberg-Marquardt optimisation at the end.
        progress: called with the number of scans processed since the last call.
    """
    if not step_distance > 0:
        raise SlamstopError(f"step_distance must be > 0, got {step_distance!r}")
    if not no_return_range > 0:
        raise SlamstopError(f"no_return_range must be > 0, got {no_return_range!r}")
    t0 = time.perf_counter()
    slam = GraphSlam(log.angles, config)
    grid = OccupancyGrid(resolution=grid_resolution)
    keeper = _MapKeeper(slam, grid, no_return_range)
    n = log.n_scans
    scan_node = np.zeros(n, dtype=np.int64)
    steps: list[dict[str, Any]] = []
    next_step = step_distance
    t_first = float(log.timestamps[0]) if n else 0.0
    chunk = 0
    for s in range(n):
        slam.add_scan(log.odometry[s], log.ranges[s], log.hits[s], float(log.timestamps[s]))
        scan_node[s] = slam.n_nodes - 1
        if slam.distance >= next_step:
            steps.append(_step_record(len(steps), float(log.timestamps[s]) - t_first, slam, keeper.update()))
            while next_step <= slam.distance:
                next_step += step_distance
        chunk += 1
        if progress is not None and chunk >= 200:
            progress(chunk)
            chunk = 0
    slam.finish(batch=final_batch)
    keeper.update(force=True)
    if progress is not None and chunk:
        progress(chunk)
    params = {"log": log.path, "step_distance": float(step_distance), "grid_resolution": float(grid_resolution),
              "no_return_range": float(no_return_range), "final_batch": bool(final_batch)}
    return SlamRun(slam=slam, grid=grid, timestamps=log.timestamps.copy(), scan_odometry=log.odometry.copy(),
                   scan_node=scan_node, steps=steps, elapsed_s=time.perf_counter() - t0, max_range=log.max_range,
                   params=params)


def _step_record(step: int, t: float, slam: GraphSlam, grid: OccupancyGrid) -> dict[str, Any]:
    g = slam.graph
    if g.n_nodes >= 2:
        log_t, d_opt = _graph_optimality(g)
    else:
        log_t, d_opt = 0.0, 0.0
    return {
        "step": step, "time_s": round(t, 6), "distance_m": round(slam.distance, 6),
        "nodes": g.n_nodes, "edges": g.n_edges, "loop_closures": g.n_loop_closures,
        "optimizations": slam.n_optimizations, "log_spanning_trees": log_t, "d_opt": d_opt,
        "known_area_m2": grid.known_area, "entropy": grid.entropy(),
    }


def write_outputs(run: SlamRun, out_dir: str | Path, *, png_dpi: int = 110) -> dict[str, Path]:
    """Write map.yaml/map.pgm, graph.g2o, trajectory.tum, steps.jsonl, map.png and config.yaml
    (the run's settings, plain data) into out_dir."""
    import yaml

    from ..graph import write_graph
    from ..io.steplog import write_steps
    from ..io.tum import write_tum

    out = output_dir(out_dir)
    paths = {k: out / v for k, v in (("map", "map.yaml"), ("graph", "graph.g2o"), ("trajectory", "trajectory.tum"),
                                      ("steps", "steps.jsonl"), ("png", "map.png"), ("config", "config.yaml"))}
    write_text_atomic(paths["config"], yaml.safe_dump(run.config_dict(), sort_keys=False))
    run.grid.save(paths["map"])
    write_graph(run.graph, paths["graph"])
    t, poses = run.trajectory()
    write_tum(paths["trajectory"], t, poses)
    write_steps(paths["steps"], run.steps)
    save_graph_map(paths["png"], run.grid, run.graph, dpi=png_dpi)
    paths["image"] = out / "map.pgm"
    return paths


def slam_to_dir(log: CarmenLog, out_dir: str | Path, config: SlamConfig | None = None, *,
                progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """:func:`run_slam` then :func:`write_outputs`; returns the run's summary (with file paths)."""
    run = run_slam(log, config, progress=progress)
    paths = write_outputs(run, out_dir)
    summary = run.summary()
    summary["max_range_m"] = log.max_range
    summary["outputs"] = {k: str(v) for k, v in paths.items()}
    return summary
