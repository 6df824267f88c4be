"""A run folder as a Foxglove-ready ROS 2 MCAP file (``slamstop export RUN_DIR --out run.mcap``).

Topics, all in frame ``map`` (the estimate's frame: the first node's pose) and on the run's clock
(simulated seconds from 0 for ``slamstop explore``, seconds since the first scan for
``slamstop slam``):

* ``/map`` (``nav_msgs/msg/OccupancyGrid``): the occupancy grid, ``int8`` -1 unknown, else the
  occupancy probability in percent (0..100); at every step (a criterion's trigger is a step, so
  the map at each trigger is among them).
* ``/slamstop/graph`` (``visualization_msgs/msg/MarkerArray``): namespace ``nodes`` (a sphere
  list), ``odometry`` edges and ``loop_closures`` (line lists), in :data:`NODE_COLOUR`,
  :data:`ODOMETRY_COLOUR` and :data:`LOOP_CLOSURE_COLOUR`; the marker ids are fixed, so each
  message replaces the last.
* ``/slamstop/trajectory`` (``nav_msgs/msg/Path``): the node estimates, each stamped with its
  scan's time.
* ``/scan`` (``sensor_msgs/msg/LaserScan``, frame ``laser``) and ``/tf`` (``map -> base_link``
  at the node's estimate) for each node's scan; ``/tf_static`` ``base_link -> laser``
  (identity). No-return beams are ``+inf`` (REP 117).
* ``/slamstop/status`` (``std_msgs/msg/String``): one JSON object per step (:func:`status`).
* ``/slamstop/trigger`` (``std_msgs/msg/String``): one JSON object when a criterion fires.

A run folder keeps only its final map and graph, so the per-step messages need the run again:
for a folder of ``slamstop explore``, :func:`export_run` re-runs the exploration from its
``config.yaml`` (deterministic: the same step records bit for bit) with an on-step hook, and
checks every step record of the re-run against the folder's ``steps.jsonl``; a difference is an
:class:`ExportError` (the folder was made by other code, or edited) and no file is left. With
``rerun=False``, and always for a folder of ``slamstop slam`` (re-running a log would need the
log), only the folder's own files are exported: the status and triggers of every step, and the
final map, graph and trajectory once, at the last step's time.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import RunConfig, load_config
from ..errors import SlamstopError
from ..graph import PoseGraph
from ..io.mcap_writer import McapBagWriter, stamp_ns
from ..stopping import StepRecord, Trigger, percent_change

__all__ = ["ExportError", "ExportSummary", "export_run", "status", "grid_message_fields", "RunFolder",
           "read_run_folder", "NODE_COLOUR", "ODOMETRY_COLOUR", "LOOP_CLOSURE_COLOUR", "MAP_FRAME", "TOPICS"]

#: RGBA of the graph markers (matplotlib's tab:blue, grey, tab:red)
NODE_COLOUR = (0.12, 0.47, 0.71, 1.0)
ODOMETRY_COLOUR = (0.55, 0.55, 0.55, 1.0)
LOOP_CLOSURE_COLOUR = (0.84, 0.15, 0.16, 1.0)
MAP_FRAME = "map"

#: every topic an export may write, and its message type
TOPICS = {
    "/map": "nav_msgs/msg/OccupancyGrid",
    "/slamstop/graph": "visualization_msgs/msg/MarkerArray",
    "/slamstop/trajectory": "nav_msgs/msg/Path",
    "/scan": "sensor_msgs/msg/LaserScan",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/slamstop/status": "std_msgs/msg/String",
    "/slamstop/trigger": "std_msgs/msg/String",
}

_MARKER_ADD, _LINE_LIST, _SPHERE_LIST = 0, 5, 7


class ExportError(SlamstopError):
    """A run folder cannot be exported: files are missing or unreadable, or its re-run differs."""


@dataclass(frozen=True)
class ExportSummary:
    """What :func:`export_run` wrote."""

    path: Path
    #: ``explore`` or ``slam``: the command that made the folder
    kind: str
    #: True if the exploration was re-run (per-step maps, graphs and scans)
    rerun: bool
    steps: int
    #: messages per topic
    messages: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"path": str(self.path), "kind": self.kind, "rerun": self.rerun, "steps": self.steps,
                "messages": dict(self.messages)}


# ---------------------------------------------------------------------------- the run folder
@dataclass(frozen=True)
class RunFolder:
    """A run folder's identity: its path, the command that made it, its configuration and steps."""

    path: Path
    kind: str
    config: RunConfig
    #: the step records of ``steps.jsonl``, as the JSON objects they are in the file
    steps: list[dict[str, Any]]


def read_run_folder(path: str | os.PathLike[str]) -> RunFolder:
    """Check and read a folder of ``slamstop explore`` or ``slamstop slam``.

    Raises:
        ExportError: not a folder, a file is missing or unreadable, or no step records.
    """
    from ..io.steplog import read_steps

    p = Path(path)
    if not p.is_dir():
        raise ExportError(f"{p}: not a run folder ({'no such folder' if not p.exists() else 'not a folder'})")
    missing = [name for name in ("run.json", "config.yaml", "steps.jsonl") if not (p / name).is_file()]
    if missing:
        raise ExportError(f"{p}: not a run folder of slamstop explore or slam (no {', '.join(missing)})")
    try:
        run = json.loads((p / "run.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ExportError(f"{p / 'run.json'}: cannot read it ({' '.join(str(exc).split())})") from None
    if not isinstance(run, dict) or not ({"world", "seed"} <= set(run) or "log" in run):
        raise ExportError(f"{p / 'run.json'}: not the run.json of slamstop explore or slam "
                          "(no 'world' and 'seed', no 'log')")
    kind = "explore" if {"world", "seed"} <= set(run) else "slam"
    config = load_config(p / "config.yaml")
    steps: list[dict[str, Any]] = read_steps(p / "steps.jsonl")
    if not steps:
        raise ExportError(f"{p / 'steps.jsonl'}: no step records")
    return RunFolder(p, kind, config, steps)


# ---------------------------------------------------------------------------- message contents
def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def status(record: StepRecord, previous: StepRecord | None, fired: Sequence[str]) -> dict[str, Any]:
    """The ``/slamstop/status`` object of one step (strict JSON: undefined or infinite values are null).

    Keys: ``step``, ``stamp`` (s), ``U`` (graph D-optimality), ``dU_pct``, ``dA_pct`` (percent
    changes of U and of the known area from the previous step), ``gamma_pct`` (Γ = ΔU + |ΔA|;
    these three are null at the first step), ``area_m2``, ``nodes``, ``edges``,
    ``loop_closures``, ``distance_m``, ``fired`` (the criteria that have fired at or before this
    step, in the monitor's order), ``fired_now`` (those that fired at this step), and ``coverage``
    when the record has the truth.
    """
    du = da = gamma = None
    if previous is not None:
        du = _finite(percent_change(previous.d_opt, record.d_opt, "d_opt", record.step))
        da = _finite(percent_change(previous.known_area_m2, record.known_area_m2, "known_area_m2", record.step))
        gamma = None if du is None or da is None else du + abs(da)
    out: dict[str, Any] = {
        "step": record.step, "stamp": record.time_s, "U": _finite(record.d_opt), "dU_pct": du, "dA_pct": da,
        "gamma_pct": gamma, "area_m2": record.known_area_m2, "nodes": record.nodes, "edges": record.edges,
        "loop_closures": record.loop_closures, "distance_m": record.distance_m, "fired": list(fired),
    }
    if record.truth is not None and "coverage" in record.truth:
        out["coverage"] = record.truth["coverage"]
    return out


def grid_message_fields(occupancy: np.ndarray, resolution: float,
                        origin: Sequence[float] | np.ndarray) -> dict[str, Any]:
    """Width, height, origin and the row-major ``data`` of a ``nav_msgs/OccupancyGrid`` from an
    ``int8`` grid indexed ``[row, col]`` with row 0 at the smallest y (the convention of
    :meth:`slamstop.slam.OccupancyGrid.to_occupancy` and map_server maps): cell ``(row, col)`` is
    ``data[row * width + col]``."""
    occ = np.ascontiguousarray(occupancy, dtype=np.int8)
    height, width = occ.shape
    return {"width": int(width), "height": int(height), "resolution": float(resolution),
            "origin": (float(origin[0]), float(origin[1])), "data": occ.reshape(-1)}


class _ExportWriter(McapBagWriter):
    """:class:`McapBagWriter` with the visualisation messages of an export, counting per topic."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(path)
        self.counts: dict[str, int] = {}

    def _write(self, topic: str, msgtype: str, stamp: int, msg: object, *, latched: bool = False) -> None:
        super()._write(topic, msgtype, stamp, msg, latched=latched)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _colour(self, rgba: Sequence[float]) -> Any:
        r, g, b, a = (float(v) for v in rgba)
        return self._types["std_msgs/msg/ColorRGBA"](r=r, g=g, b=b, a=a)

    def _point(self, x: float, y: float) -> Any:
        return self._types["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0)

    def occupancy_grid(self, topic: str, stamp: int, frame_id: str, occupancy: np.ndarray, resolution: float,
                       origin: Sequence[float] | np.ndarray) -> None:
        """A ``nav_msgs/msg/OccupancyGrid`` (see :func:`grid_message_fields`)."""
        t = self._types
        f = grid_message_fields(occupancy, resolution, origin)
        point, quat = self._pose3((*f["origin"], 0.0))
        info = t["nav_msgs/msg/MapMetaData"](
            map_load_time=self._header(stamp, "").stamp, resolution=f["resolution"], width=f["width"],
            height=f["height"], origin=t["geometry_msgs/msg/Pose"](position=point, orientation=quat))
        msg = t["nav_msgs/msg/OccupancyGrid"](header=self._header(stamp, frame_id), info=info, data=f["data"])
        self._write(topic, TOPICS["/map"], stamp, msg)

    def _marker(self, stamp: int, frame_id: str, ns: str, mid: int, kind: int, scale: float,
                colour: Sequence[float], points: list[Any]) -> Any:
        t = self._types
        point, quat = self._pose3((0.0, 0.0, 0.0))
        return t["visualization_msgs/msg/Marker"](
            header=self._header(stamp, frame_id), ns=ns, id=mid, type=kind, action=_MARKER_ADD,
            pose=t["geometry_msgs/msg/Pose"](position=point, orientation=quat),
            scale=t["geometry_msgs/msg/Vector3"](x=scale, y=scale, z=scale), color=self._colour(colour),
            lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False, points=points,
            colors=[], texture_resource="",
            texture=t["sensor_msgs/msg/CompressedImage"](header=self._header(stamp, ""), format="",
                                                         data=np.zeros(0, np.uint8)),
            uv_coordinates=[], text="", mesh_resource="",
            mesh_file=t["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
            mesh_use_embedded_materials=False)

    def graph_markers(self, topic: str, stamp: int, frame_id: str, graph: PoseGraph) -> None:
        """A ``visualization_msgs/msg/MarkerArray`` of ``graph``: nodes, odometry edges, loop closures."""
        poses = graph.poses
        pts = [self._point(x, y) for x, y in poses[:, :2]]
        loop = graph.is_loop_closure
        odo_pts: list[Any] = []
        loop_pts: list[Any] = []
        for i, j, is_loop in zip(graph.edge_i, graph.edge_j, loop, strict=True):
            (loop_pts if is_loop else odo_pts).extend((pts[int(i)], pts[int(j)]))
        markers = [
            self._marker(stamp, frame_id, "nodes", 0, _SPHERE_LIST, 0.08, NODE_COLOUR, pts),
            self._marker(stamp, frame_id, "odometry", 1, _LINE_LIST, 0.02, ODOMETRY_COLOUR, odo_pts),
            self._marker(stamp, frame_id, "loop_closures", 2, _LINE_LIST, 0.03, LOOP_CLOSURE_COLOUR, loop_pts),
        ]
        self._write(topic, TOPICS["/slamstop/graph"], stamp,
                    self._types["visualization_msgs/msg/MarkerArray"](markers=markers))

    def nav_path(self, topic: str, stamp: int, frame_id: str, stamps: Sequence[int], poses: np.ndarray) -> None:
        """A ``nav_msgs/msg/Path`` of planar ``poses`` (n, 3), each stamped."""
        t = self._types
        items = []
        for s, pose in zip(stamps, np.asarray(poses, float).reshape(-1, 3), strict=True):
            point, quat = self._pose3(pose)
            items.append(t["geometry_msgs/msg/PoseStamped"](
                header=self._header(int(s), frame_id), pose=t["geometry_msgs/msg/Pose"](position=point,
                                                                                         orientation=quat)))
        self._write(topic, TOPICS["/slamstop/trajectory"], stamp,
                    t["nav_msgs/msg/Path"](header=self._header(stamp, frame_id), poses=items))

    def string(self, topic: str, stamp: int, text: str) -> None:
        """A ``std_msgs/msg/String``."""
        self._write(topic, "std_msgs/msg/String", stamp, self._types["std_msgs/msg/String"](data=text))


def _json(obj: Mapping[str, Any]) -> str:
    return json.dumps(obj, allow_nan=False, ensure_ascii=False)


def _trigger_json(trigger: Trigger) -> str:
    return _json({"criterion": trigger.criterion, "step": trigger.step, "stamp": trigger.time_s,
                  "value": _finite(trigger.value) if trigger.value is not None else None,
                  "reason": trigger.reason})


# ---------------------------------------------------------------------------- the export
def export_run(run_dir: str | os.PathLike[str], out: str | os.PathLike[str], *, rerun: bool = True,
               progress: Callable[[StepRecord], None] | None = None) -> ExportSummary:
    """Write the run folder ``run_dir`` as a ROS 2 MCAP file ``out`` (see the module).

    Args:
        run_dir: a folder of ``slamstop explore`` or ``slamstop slam``.
        out: the ``.mcap`` file to write (complete or absent: on any error nothing is left).
        rerun: re-run an exploration for the per-step maps, graphs and scans (checked step by
            step against ``steps.jsonl``); False, or a ``slam`` folder: the folder's files only.
        progress: called with each step record as it is exported.

    Raises:
        ExportError: a bad folder, a re-run that differs from ``steps.jsonl``, or a bad ``out``.
        SlamstopError: the ``bags`` extra is missing, or the run's configuration fails to load.
    """
    folder = read_run_folder(run_dir)
    target = Path(out)
    if target.suffix.lower() != ".mcap":
        raise ExportError(f"the export must be a .mcap file, got {os.fspath(out)!r}")
    if target.resolve().is_relative_to(folder.path.resolve()):
        raise ExportError(f"{target}: write the export outside the run folder {folder.path}")
    do_rerun = rerun and folder.kind == "explore"
    writer = _ExportWriter(target)
    try:
        writer.transforms("/tf_static", 0, [("base_link", "laser", (0.0, 0.0, 0.0))])
        n = _export_rerun(folder, writer, progress) if do_rerun else _export_files(folder, writer, progress)
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return ExportSummary(target, folder.kind, do_rerun, n, dict(sorted(writer.counts.items())))


def _monitor_specs(config: RunConfig) -> list[str]:
    return [s.strip() for s in config.stopping.monitored()]


def _first_difference(expected: Mapping[str, Any], got: Mapping[str, Any]) -> str:
    for key in sorted(set(expected) | set(got)):
        if expected.get(key, "<absent>") != got.get(key, "<absent>"):
            return f"{key}: {got.get(key, '<absent>')!r} in the re-run, {expected.get(key, '<absent>')!r} in the file"
    return "?"


def _export_rerun(folder: RunFolder, writer: _ExportWriter, progress: Callable[[StepRecord], None] | None) -> int:
    """Re-run the exploration, publishing every step; returns the number of steps."""
    from .run import ExplorationResult, run_exploration

    expected = folder.steps
    steps_file = folder.path / "steps.jsonl"
    state: dict[str, Any] = {"nodes": 0, "previous": None, "fired": []}

    def on_step(res: ExplorationResult, rec: StepRecord) -> None:
        k = len(res.records) - 1
        got = json.loads(_json(rec.to_dict()))
        if k >= len(expected):
            raise ExportError(f"{steps_file}: the re-run of {folder.path / 'config.yaml'} makes more steps than "
                              f"the file's {len(expected)}: the folder was made by other code (or edited)")
        if got != expected[k]:
            raise ExportError(f"{steps_file}: line {k + 1} differs from the re-run of {folder.path / 'config.yaml'} "
                              f"({_first_difference(expected[k], got)}): the folder was made by other code "
                              "(or edited)")
        agent = res.agent
        slam = agent.slam
        angles = np.asarray(slam.angles, float)
        times = agent.scan_times
        poses = slam.graph.poses
        nodes = slam.nodes
        max_range = agent.max_range
        inc = float(angles[1] - angles[0]) if len(angles) > 1 else 0.0
        for n in range(state["nodes"], min(len(times), len(nodes))):
            t_ns = stamp_ns(times[n])
            writer.transforms("/tf", t_ns, [(MAP_FRAME, "base_link", poses[n])])
            writer.laser_scan("/scan", t_ns, "laser", np.where(nodes[n].hits, nodes[n].ranges, np.inf),
                              angle_min=float(angles[0]), angle_increment=inc, angle_max=float(angles[-1]),
                              range_min=0.0, range_max=max_range)
            state["nodes"] = n + 1
        t = stamp_ns(rec.time_s)
        grid = agent.grid
        if grid.log_odds.size:
            writer.occupancy_grid("/map", t, MAP_FRAME, grid.to_occupancy(), grid.resolution, grid.origin)
        writer.graph_markers("/slamstop/graph", t, MAP_FRAME, slam.graph)
        writer.nav_path("/slamstop/trajectory", t, MAP_FRAME, [stamp_ns(s) for s in times[:len(poses)]],
                    poses[:len(times)])
        triggers = [] if agent.monitor is None else agent.monitor.triggers
        fired = [tr.criterion for tr in triggers if tr.fired]
        writer.string("/slamstop/status", t, _json(status(rec, state["previous"], fired)))
        for tr in triggers:
            if tr.fired and tr.step == rec.step:
                writer.string("/slamstop/trigger", t, _trigger_json(tr))
        state["previous"] = rec
        if progress is not None:
            progress(rec)

    result = run_exploration(folder.config, on_step=on_step)
    if len(result.records) != len(expected):
        raise ExportError(f"{steps_file}: the re-run of {folder.path / 'config.yaml'} makes "
                          f"{len(result.records)} steps, the file has {len(expected)}: the folder was made by "
                          "other code (or edited)")
    return len(expected)


def _export_files(folder: RunFolder, writer: _ExportWriter, progress: Callable[[StepRecord], None] | None) -> int:
    """The status of every step from ``steps.jsonl``, then the final map, graph and trajectory."""
    from ..graph import read_graph
    from ..io.mapserver import read_map_yaml
    from ..io.tum import read_tum
    from ..stopping import replay

    p = folder.path
    try:
        records = [StepRecord.from_dict(d) for d in folder.steps]
    except SlamstopError as exc:
        raise ExportError(f"{p / 'steps.jsonl'}: {exc}") from None
    specs = _monitor_specs(folder.config)
    triggers = replay(records, specs) if specs else []
    previous: StepRecord | None = None
    for rec in records:
        t = stamp_ns(rec.time_s)
        fired = [tr.criterion for tr in triggers if tr.step is not None and tr.step <= rec.step]
        writer.string("/slamstop/status", t, _json(status(rec, previous, fired)))
        for tr in triggers:
            if tr.step == rec.step:
                writer.string("/slamstop/trigger", t, _trigger_json(tr))
        previous = rec
        if progress is not None:
            progress(rec)
    t_traj, traj = (read_tum(p / "trajectory.tum") if (p / "trajectory.tum").is_file()
                    else (np.zeros(0), np.zeros((0, 3))))
    if folder.kind == "slam" and len(t_traj):
        t_traj = t_traj - t_traj[0]  # the steps' clock: seconds since the first scan
    end = max(records[-1].time_s, float(t_traj[-1]) if len(t_traj) else 0.0)
    t_end = stamp_ns(end)
    if (p / "map.yaml").is_file():
        m = read_map_yaml(p / "map.yaml")
        writer.occupancy_grid("/map", t_end, MAP_FRAME, m.grid, m.resolution, m.origin[:2])
    if (p / "graph.g2o").is_file():
        writer.graph_markers("/slamstop/graph", t_end, MAP_FRAME, read_graph(p / "graph.g2o"))
    if len(t_traj):
        writer.nav_path("/slamstop/trajectory", t_end, MAP_FRAME, [stamp_ns(s) for s in t_traj], traj)
    return len(records)
