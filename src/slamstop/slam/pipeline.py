"""Offline pipeline: run graph SLAM over a laser log and write its results.

:func:`run_slam` feeds every scan of a :class:`~slamstop.io.carmen.CarmenLog` to the online core
(:class:`slamstop.online.OnlineSlam`, the one implementation of the loop, so a log fed message
by message gives the same records) running :class:`~slamstop.slam.GraphSlam`, and records a
:class:`~slamstop.stopping.StepRecord` every ``step_distance`` metres travelled
(:func:`slamstop.slam.records.step_record`, the explorer's records without its optional
fields, so the stopping criteria replay on real logs). The occupancy grid of the optimised
node poses is kept by a lazy :class:`~slamstop.slam.mapkeeper.MapKeeper` (rebuilt when an
optimisation moved a node by more than half a cell). :func:`write_outputs` writes
``map.yaml``/``map.pgm``, ``graph.g2o``, ``trajectory.tum``, ``steps.jsonl`` and ``map.png``.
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
from ..stopping import StepRecord
from .frontend import GraphSlam, SlamConfig
from .grid import OccupancyGrid
from .plot import plot_graph_map, save_graph_map

__all__ = [
    "SlamRun", "SlamSummary", "run_slam", "write_outputs", "slam_to_dir", "plot_graph_map", "interpolate_trajectory",
]


@dataclass
class SlamRun:
    """The result of :func:`run_slam`."""

    slam: GraphSlam
    grid: OccupancyGrid
    timestamps: np.ndarray          # (n_scans,) ipc timestamps
    scan_odometry: np.ndarray       # (n_scans, 3) odometry at each scan
    scan_node: np.ndarray           # (n_scans,) last node at or before each scan
    steps: list[StepRecord] = field(default_factory=list)   # one per step_distance travelled
    elapsed_s: float = 0.0
    max_range: float = math.inf
    step_distance: float = 5.0     # a step record every this many metres
    log_path: str | None = None
    #: (n_scans,) the rotation (rad) of each scan's frame against the physical laser
    #: (``CarmenLog.angle_offsets``: interlaced ROBOTLASER1 scans; None or 0 otherwise)
    angle_offsets: np.ndarray | None = None

    def config_dict(self) -> dict[str, Any]:
        """The run's settings as the ``slam`` and ``stopping`` sections of a run configuration
        (plain data; ``slamstop.config.RunConfig.from_dict`` reads it, other sections default)."""
        return {"slam": self.slam.config.to_dict(), "stopping": {"step_distance": self.step_distance}}

    @property
    def graph(self) -> PoseGraph:
        return self.slam.graph

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """(n_scans,) timestamps and (n_scans, 3) corrected poses of every scan, in the physical
        laser frame: the SLAM estimates the frame each scan's beams were put in, which an
        interlaced scan's ``angle_offsets`` rotate against the laser (same origin), so the
        offset is taken off the heading."""
        poses = interpolate_trajectory(self.graph.poses, self.slam.node_odometry, self.scan_node, self.scan_odometry)
        if self.angle_offsets is not None:
            poses[:, 2] = wrap_angle(poses[:, 2] - np.asarray(self.angle_offsets, float))
        return self.timestamps, poses

    def summary(self) -> SlamSummary:
        g = self.graph
        return SlamSummary(
            scans=int(len(self.timestamps)), nodes=g.n_nodes, edges=g.n_edges, loop_closures=g.n_loop_closures,
            rejected_loop_closures=self.slam.n_rejected_loops, optimizations=self.slam.n_optimizations,
            distance_m=round(self.slam.distance, 3), known_area_m2=round(self.grid.known_area, 3),
            elapsed_s=round(self.elapsed_s, 3), max_range_m=self.max_range, beams=int(len(self.slam.angles)),
            loop_rejections=dict(self.slam.loop_rejections), wide_loop_searches=self.slam.n_wide_searches,
            confirmation_waits=self.slam.n_confirmation_waits,
            odometry_rotation_fusions=self.slam.n_odometry_rotation_fusions,
            informative_tries=self.slam.n_informative_tries,
            thinned_references=self.slam.n_thinned_references,
        )


@dataclass(frozen=True)
class SlamSummary:
    """What a log run came to (``run.json``'s ``summary``; ``slamstop slam --json``)."""

    scans: int
    nodes: int
    edges: int
    loop_closures: int
    rejected_loop_closures: int
    optimizations: int
    distance_m: float
    known_area_m2: float
    elapsed_s: float
    #: the laser: range limit used (m) and beams per scan
    max_range_m: float
    beams: int
    #: loop-closure matches not kept, by reason (``slamstop.slam.frontend.REJECTION_REASONS``;
    #: ``rejected_loop_closures`` is their sum)
    loop_rejections: dict[str, int] = field(default_factory=dict)
    #: adaptive loop search: matches tried in a window larger than the near one
    wide_loop_searches: int = 0
    #: fixed loop search (``loop_confirm``): matches that would have corrected the estimate and
    #: so waited for confirmation (the unconfirmed ones are counted ``inconsistent``)
    confirmation_waits: int = 0
    #: ``odom_rotation_auto``: sequential edges that fused the odometry's rotation (it was
    #: found the more precise)
    odometry_rotation_fusions: int = 0
    #: ``loop_informative_ratio``: matches tried against the least certain old pass near a node
    informative_tries: int = 0
    #: ``loop_reference_max_points``: loop chains matched against a thinned reference
    thinned_references: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def interpolate_trajectory(node_poses: np.ndarray, node_odom: np.ndarray, scan_node: np.ndarray,
                           scan_odom: np.ndarray) -> np.ndarray:
    """Pose of every scan from the optimised nodes and the odometry between them.

    A scan after node k is placed at ``x_k ⊕ (o_k⁻¹ ⊕ o_scan)``; the mismatch of that odometry
    prediction at node k+1 is spread linearly (by travelled fraction) over the scans between
    k and k+1, so the trajectory passes through every optimised node.
    """
    P = np.asarray(node_poses, float)
    odo = np.asarray(node_odom, float)
    k = np.asarray(scan_node, np.int64)
    so = np.asarray(scan_odom, float)
    pred = compose(P[k], between(odo[k], so))
    nxt = np.minimum(k + 1, len(P) - 1)
    has_next = nxt > k
    pred_next = compose(P[k], between(odo[k], odo[nxt]))
    err = between(pred_next, P[nxt])               # correction at the next node (its frame)
    d_tot = np.hypot(*(odo[nxt, :2] - odo[k, :2]).T) + np.abs(wrap_angle(odo[nxt, 2] - odo[k, 2]))
    d_cur = np.hypot(*(so[:, :2] - odo[k, :2]).T) + np.abs(wrap_angle(so[:, 2] - odo[k, 2]))
    f = np.where(has_next & (d_tot > 1e-9), np.clip(d_cur / np.maximum(d_tot, 1e-9), 0.0, 1.0), 0.0)
    return compose(pred, err * f[:, None])


def run_slam(
    log: CarmenLog,
    config: SlamConfig | None = None,
    *,
    step_distance: float = 5.0,
    progress: Callable[[int], None] | None = None,
) -> SlamRun:
    """Run graph SLAM over every scan of ``log``.

    Args:
        config: the SLAM settings; besides the front end's, the log run reads
            ``grid_resolution`` (cell size, m), ``no_return_range`` (beams without a return
            clear free space up to this range only, m: with the paper's 5 m limit this is the
            whole beam, without a limit it keeps 80 m no-return readings from erasing the map
            through glass) and ``final_batch`` (one Levenberg-Marquardt optimisation at the end).
            ``max_range`` is applied when the log is read (``read_carmen(max_range=...)``).
        step_distance: a step record every this many metres of odometry travel
            (``stopping.step_distance``).
        progress: called with the number of scans processed since the last call.
    """
    from ..online.core import OnlineSlam, StepRule  # online/ builds on slam/: imported when run

    cfg = config or SlamConfig()
    if not (isinstance(step_distance, (int, float)) and math.isfinite(step_distance) and step_distance > 0):
        raise SlamstopError(f"step_distance must be a finite number > 0, got {step_distance!r}")
    t0 = time.perf_counter()
    # the loop is the online core's: a log fed message by message gives these records exactly
    core = OnlineSlam(log.angles, cfg, rule=StepRule.distance(step_distance))
    slam, grid = core.slam, core.grid
    n = log.n_scans
    scan_node = np.zeros(n, dtype=np.int64)
    chunk = 0
    for s in range(n):
        core.add_scan(float(log.timestamps[s]), log.ranges[s], log.hits[s], log.odometry[s])
        scan_node[s] = slam.n_nodes - 1
        chunk += 1
        if progress is not None and chunk >= 200:
            progress(chunk)
            chunk = 0
    core.finish()
    steps = core.records
    if progress is not None and chunk:
        progress(chunk)
    return SlamRun(slam=slam, grid=grid, timestamps=log.timestamps.copy(), scan_odometry=log.odometry.copy(),
                   scan_node=scan_node, steps=steps, elapsed_s=time.perf_counter() - t0, max_range=log.max_range,
                   step_distance=float(step_distance), log_path=None if log.path is None else str(log.path),
                   angle_offsets=None if log.angle_offsets is None else log.angle_offsets.copy())


def write_outputs(run: SlamRun, out_dir: str | Path, *, config_yaml: str | None = None,
                  png_dpi: int = 110) -> dict[str, Path]:
    """Write map.yaml/map.pgm, graph.g2o, trajectory.tum, steps.jsonl, map.png, run.json (the
    log, the summary) and config.yaml into out_dir. ``config_yaml`` is the text of the run's
    complete configuration (``slamstop slam`` passes ``slamstop.config.dump_config(cfg)``, so
    ``--config DIR/config.yaml`` repeats the run); without it the file holds the ``slam`` and
    ``stopping`` sections only (:meth:`SlamRun.config_dict`, loadable too)."""
    import json

    import yaml

    from ..graph import write_graph
    from ..io.steplog import write_steps
    from ..io.tum import write_tum

    out = output_dir(out_dir)
    paths = {k: out / v for k, v in (("map", "map.yaml"), ("graph", "graph.g2o"), ("trajectory", "trajectory.tum"),
                                      ("steps", "steps.jsonl"), ("png", "map.png"), ("config", "config.yaml"),
                                      ("run", "run.json"))}
    text = config_yaml if config_yaml is not None else yaml.safe_dump(run.config_dict(), sort_keys=False)
    write_text_atomic(paths["config"], text)
    run.grid.save(paths["map"])
    write_graph(run.graph, paths["graph"])
    t, poses = run.trajectory()
    write_tum(paths["trajectory"], t, poses)
    write_steps(paths["steps"], run.steps)
    save_graph_map(paths["png"], run.grid, run.graph, dpi=png_dpi)
    doc = {"log": run.log_path, "summary": run.summary().to_dict()}
    write_text_atomic(paths["run"], json.dumps(doc, indent=2, default=float) + "\n")
    paths["image"] = out / "map.pgm"
    return paths


def slam_to_dir(log: CarmenLog, out_dir: str | Path, config: SlamConfig | None = None, *,
                step_distance: float = 5.0, config_yaml: str | None = None,
                progress: Callable[[int], None] | None = None) -> tuple[SlamSummary, dict[str, Path]]:
    """:func:`run_slam` then :func:`write_outputs` (the folder is created first, so a bad
    ``out_dir`` fails before the log is processed); returns the summary and the files."""
    output_dir(out_dir)
    run = run_slam(log, config, step_distance=step_distance, progress=progress)
    return run.summary(), write_outputs(run, out_dir, config_yaml=config_yaml)
