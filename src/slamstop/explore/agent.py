"""The active graph-SLAM agent: robot -> SLAM -> plan -> drive, one StepRecord per step.

One **active-SLAM step** = one goal chosen and driven to. At the start of a step the agent

1. refreshes the occupancy grid from the SLAM graph (rebuilt from all node scans when an
   optimisation moved a node by more than a cell since the last rebuild),
2. builds the costmap and runs Dijkstra from the robot's estimated cell,
3. finds frontier clusters with reachable goals (skipping blacklisted goals), keeps the
   ``max_candidates`` cheapest, and scores their paths with the D-optimality of the
   hypothetical graphs (:class:`~slamstop.explore.utility.UtilityModel`, one factorisation);
   with no frontier left it scores revisits of old nodes instead (exploitation phase); if no
   frontier is reachable keeping the safety margin but one is without it, the step plans and
   drives with ``safety_margin = 0`` (``StepOutcome.safety_margin``),
4. drives to the best with pure pursuit until the goal is reached, the frontier is seen
   (``explored``), the path is blocked and no new path exists, no progress is made, the step
   times out, or the robot collides (then it backs up: recovery). A safety stop checks every
   motion against the mapped obstacles (:func:`_arc_unsafe`: never nearer than the margin,
   and never nearer at all once inside it).

Failed goals are blacklisted. Scans are taken (when the robot says one is due) only if the
odometry moved enough for the front end to make a node, so every scan becomes a node.

The agent talks to the robot through :class:`RobotInterface` only; it never sees the truth.
Ground truth reaches the records through ``truth_fn`` (called with the agent, its result is
stored in the record's ``truth`` and never read back).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any, Protocol, runtime_checkable

import numba as nb
import numpy as np
from scipy import ndimage

from ..errors import ConfigError
from ..graph import graph_d_optimality, log_spanning_trees
from ..graph.se2 import between_one, compose_one
from ..slam import GraphSlam, OccupancyGrid, SlamConfig
from ..stopping import Monitor, StepRecord
from .config import ExploreConfig
from .follower import PurePursuit
from .frontiers import Blacklist, Frontier, find_frontiers, frontier_cells
from .maps import Costmap, MapView, costmap, lethal_distance
from .planning import astar, densify, dijkstra, extract_path, path_blocked, path_length, smooth_path
from .utility import UtilityModel, odometry_information, rank

__all__ = ["RobotInterface", "ActiveSlamAgent", "StepOutcome"]


@runtime_checkable
class RobotInterface(Protocol):
    """What the agent needs of a robot (bench/ implements it on the simulator)."""

    @property
    def time(self) -> float:
        """Seconds since the start."""

    @property
    def angles(self) -> np.ndarray:
        """Beam angles (rad) of the laser, robot frame."""

    @property
    def max_range(self) -> float:
        """Laser range (m); a beam at ``max_range`` hit nothing."""

    @property
    def scan_due(self) -> bool:
        """True when the laser can deliver a new scan."""

    def step(self, v: float, w: float) -> tuple[np.ndarray, bool]:
        """Drive ``(v, w)`` for one control period; the odometry increment and a collision flag."""

    def scan(self) -> np.ndarray:
        """The ranges of one scan at the current pose."""


@dataclass(frozen=True)
class StepOutcome:
    """How one step went.

    ``kind``: ``frontier``, ``revisit`` or ``recovery``; ``status``: ``reached``,
    ``explored``, ``unexplored`` (reached, but the frontier is still there), ``blocked``,
    ``no_progress``, ``timeout``, ``collision``, ``time_limit``, or for recoveries ``turned``
    and ``escaped``; ``goal``: the goal (x, y) in the map frame; ``utility``: U of the chosen
    candidate's hypothetical graph; ``candidates``: how many were scored; ``safety_margin``:
    the margin (m) the step planned and drove with (0 when no frontier was reachable with
    the configured one, see :meth:`ActiveSlamAgent.step`).
    """

    kind: str
    status: str
    goal: tuple[float, float] | None
    start_time: float
    end_time: float
    utility: float | None
    candidates: int
    safety_margin: float | None = None


_FAILED = ("blocked", "no_progress", "timeout", "collision")


class ActiveSlamAgent:
    """Explores with a robot through active graph SLAM.

    Args:
        robot: a :class:`RobotInterface`.
        config: explorer settings.
        slam_config: settings of the SLAM front end (:class:`slamstop.slam.SlamConfig`).
        monitor: optional stopping monitor, updated with every record.
        truth_fn: optional ``f(agent) -> mapping`` of ground-truth metrics for each record.
        grid_resolution: occupancy grid cell size (m).
        beam_step: every ``beam_step``-th beam goes into the occupancy grid (SLAM matching
            uses all of them).
    """

    def __init__(self, robot: RobotInterface, config: ExploreConfig | None = None,
                 slam_config: SlamConfig | None = None, *, monitor: Monitor | None = None,
                 truth_fn: Callable[[ActiveSlamAgent], Mapping[str, Any]] | None = None,
                 grid_resolution: float = 0.05, beam_step: int = 3) -> None:
        if not isinstance(robot, RobotInterface):
            raise ConfigError("robot must implement RobotInterface (time, angles, max_range, "
                              "scan_due, step, scan)")
        if isinstance(beam_step, bool) or not isinstance(beam_step, int) or beam_step < 1:
            raise ConfigError(f"beam_step must be an integer >= 1, got {beam_step!r}")
        self.robot = robot
        self.cfg = config or ExploreConfig()
        self.slam = GraphSlam(np.asarray(robot.angles, dtype=float), slam_config)
        self.grid = OccupancyGrid(resolution=grid_resolution)
        self.monitor = monitor
        self.truth_fn = truth_fn
        self.beam_step = beam_step
        angles = np.asarray(robot.angles, dtype=float)
        self.max_range = float(robot.max_range)
        self.fov = float(angles.max() - angles.min()) if len(angles) > 1 else 0.0
        self._grid_angles = angles[::beam_step]
        self.odom = np.zeros(3)
        self.blacklist = Blacklist(self.cfg.blacklist_radius)
        self._last_clear = 0  # steps at the last clear (the first clear comes after N steps)
        self.records: list[StepRecord] = []
        self.outcomes: list[StepOutcome] = []
        self.collisions = 0
        #: wall-clock seconds spent in the SLAM front end (``GraphSlam.add_scan``), for profiling
        self.slam_seconds = 0.0
        self.scan_times: list[float] = []
        self.scan_odometry: list[np.ndarray] = []
        self._grid_poses = np.zeros((0, 3))
        self._deadline = math.inf
        self._view: MapView | None = None
        self._step_cfg = self.cfg  # the settings of the current step (see step())
        self._sense(force=True)

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        return float(self.robot.time)

    def pose_estimate(self) -> np.ndarray:
        """The robot's pose in the map frame: last node's estimate ⊕ odometry since it."""
        k = self.slam.n_nodes - 1
        return compose_one(self.slam.graph.poses[k], between_one(self.slam.nodes[k].odom, self.odom))

    def node_trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Times and current pose estimates of every scan (every scan is a node)."""
        return np.asarray(self.scan_times), self.slam.graph.poses.copy()

    @property
    def view(self) -> MapView:
        if self._view is None:
            self._view = MapView.from_grid(self.grid, occupied_above=self.cfg.occupied_above)
        return self._view

    # ------------------------------------------------------------------ sensing and mapping
    def _sense(self, force: bool = False) -> bool:
        """Take a scan if one is due and the front end would make a node of it."""
        if not force:
            if not self.robot.scan_due:
                return False
            last = self.slam.nodes[-1].odom
            d = between_one(last, self.odom)
            sc = self.slam.config
            if math.hypot(d[0], d[1]) < sc.node_distance and abs(d[2]) < sc.node_angle:
                return False
        ranges = np.asarray(self.robot.scan(), dtype=float)
        hits = ranges < self.max_range
        t0 = time.perf_counter()
        made = self.slam.add_scan(self.odom.copy(), ranges, hits, self.time)
        self.slam_seconds += time.perf_counter() - t0
        if made:
            self.scan_times.append(self.time)
            self.scan_odometry.append(self.odom.copy())
            self._update_grid(full=False)
        return made

    def _update_grid(self, full: bool) -> None:
        """Integrate new nodes; with ``full``, rebuild if a node moved more than a cell."""
        s = self.slam
        P = s.graph.poses
        n_old = len(self._grid_poses)
        if full and n_old:
            d = P[:n_old] - self._grid_poses
            moved = np.hypot(d[:, 0], d[:, 1]) + self.max_range * np.abs(
                (d[:, 2] + math.pi) % (2 * math.pi) - math.pi)
            if float(moved.max()) > self.grid.resolution:
                self.grid.rebuild(P, [r[:: self.beam_step] for r in s.node_ranges], self._grid_angles,
                                  [h[:: self.beam_step] for h in s.node_hits])
                self._grid_poses = P.copy()
                self._view = None
                return
        if s.n_nodes > n_old:
            self.grid.integrate_many(P[n_old:], [r[:: self.beam_step] for r in s.node_ranges[n_old:]],
                                     self._grid_angles, [h[:: self.beam_step] for h in s.node_hits[n_old:]])
            self._grid_poses = np.vstack([self._grid_poses, P[n_old:]])
            self._view = None

    # ------------------------------------------------------------------ one step
    def run(self, max_time: float, *, stop_when_done: bool = False,
            progress: Callable[[ActiveSlamAgent], None] | None = None,
            should_stop: Callable[[ActiveSlamAgent], bool] | None = None) -> list[StepRecord]:
        """Steps until ``max_time`` seconds of robot time, or the monitor is done (if
        ``stop_when_done``), or ``should_stop(agent)`` says so after a step."""
        if not (isinstance(max_time, (int, float)) and max_time > 0 and math.isfinite(max_time)):
            raise ConfigError(f"max_time must be a positive number of seconds, got {max_time!r}")
        self._deadline = float(max_time)
        while self.time < self._deadline - 1e-9:
            self.step()
            if progress is not None:
                progress(self)
            if stop_when_done and self.monitor is not None and self.monitor.done:
                break
            if should_stop is not None and should_stop(self):
                break
        return self.records

    def step(self) -> StepRecord:
        """Choose one goal, drive to it and emit the step's record."""
        t0 = self.time
        if len(self.outcomes) >= 2 and all(o.end_time <= o.start_time for o in self.outcomes[-2:]):
            # two steps in a row ended without the robot acting (e.g. goals reached where it
            # stands): turn once on the spot so that time passes and the laser sees around
            return self._emit(self._recover_turn(t0), 0, None)
        self._update_grid(full=True)
        view = self.view
        pose = self.pose_estimate()
        start = tuple(int(v) for v in view.cell_of(pose[:2])[0])
        if not view.inside(np.array(start))[0]:
            raise ConfigError("the robot is outside its own map")  # cannot happen: scans grow it
        self._step_cfg = self.cfg
        cm, parent, frontiers, kind, targets = self._plan(view, start, pose, self.cfg)
        if kind != "frontier" and self.cfg.safety_margin > 0:
            # no frontier reachable keeping the safety margin (a door narrower than the
            # margin allows, or a room whose door the map now shows narrower): if there is
            # one without it, plan and drive this step on the map's exact geometry (the
            # safety stop still never lets the robot nearer to an obstacle)
            relaxed = replace(self.cfg, safety_margin=0.0)
            plan = self._plan(view, start, pose, relaxed)
            if plan[4] and (plan[3] == "frontier" or not targets):
                self._step_cfg = relaxed
                cm, parent, frontiers, kind, targets = plan
        if not targets:
            outcome = None
            if not math.isfinite(cm.cost[start]):
                outcome = self._escape(view, cm, start, pose, t0)
            if outcome is None:
                outcome = self._recover_turn(t0)
            return self._emit(outcome, len(frontiers), None)
        paths = []
        for cell, _ in targets:
            paths.append(self._path_xy(view, cm, extract_path(parent, cell), pose))
        model = self._utility_model(view)
        scored = model.score(paths, [kind] * len(paths), None)
        best = rank(scored)
        chosen = scored[best]
        cell, frontier = targets[best]
        goal_xy = tuple(float(v) for v in chosen.path_xy[-1])
        status = self._drive(chosen.path_xy, cell, frontier, cm)
        if status == "reached" and frontier is not None:
            status = self._look_at(frontier)
        if status in _FAILED or status == "unexplored":
            self.blacklist.add(goal_xy)
        outcome = StepOutcome(kind, status, goal_xy, t0, self.time, chosen.utility, len(scored),  # type: ignore[arg-type]
                              self._step_cfg.safety_margin)
        return self._emit(outcome, len(frontiers), chosen.utility)

    def _plan(self, view: MapView, start: tuple[int, int], pose: np.ndarray, cfg: ExploreConfig):
        """Costmap, Dijkstra parents, frontiers, step kind and goal targets under ``cfg``."""
        cm = costmap(view, cfg)
        reach, parent = dijkstra(cm.cost, start)  # type: ignore[arg-type]
        frontiers = [f for f in find_frontiers(view, min_cells=cfg.min_frontier_cells, reach_cost=reach,
                                               preferred=cm.preferred, search_radius=cfg.goal_search_radius)]
        goals = [f for f in frontiers if f.goal is not None and f.goal_xy not in self.blacklist]
        if not goals and any(f.goal is not None for f in frontiers) and \
                len(self.records) - self._last_clear >= cfg.blacklist_retry_steps:
            # every reachable frontier failed once: forget the failures and retry them (the
            # map has changed since), at most once every blacklist_retry_steps steps
            self.blacklist.clear()
            self._last_clear = len(self.records)
            goals = [f for f in frontiers if f.goal is not None]
        goals.sort(key=lambda f: f.goal_cost)
        goals = goals[: cfg.max_candidates]
        kind = "frontier"
        targets: list[tuple[tuple[int, int], Frontier | None]] = [(f.goal, f) for f in goals]  # type: ignore[misc]
        if not targets:
            kind = "revisit"
            targets = [(g, None) for g in self._revisit_goals(view, reach, pose)]
        return cm, parent, frontiers, kind, targets

    def _utility_model(self, view: MapView) -> UtilityModel:
        s = self.slam
        sc = s.config
        pts = [s.node_points_world(k) for k in range(s.n_nodes)]
        travel = np.array([nd.distance for nd in s.nodes])
        return UtilityModel(s.graph, pts, travel, s.distance, view, node_spacing=sc.node_distance,
                            loop_exclude_distance=sc.loop_exclude_distance,
                            odometry_info=odometry_information(s, sc.node_distance), fov=self.fov,
                            max_range=self.max_range, config=self.cfg)

    def _revisit_goals(self, view: MapView, reach: np.ndarray, pose: np.ndarray) -> list[tuple[int, int]]:
        P = self.slam.graph.poses
        rc = view.cell_of(P[:, :2])
        ok = view.inside(rc)
        far = np.hypot(P[:, 0] - pose[0], P[:, 1] - pose[1]) >= self.cfg.revisit_min_distance
        idx = np.flatnonzero(ok & far)
        idx = idx[np.isfinite(reach[rc[idx, 0], rc[idx, 1]])]
        idx = idx[~self.blacklist.contains_many(P[idx, :2])]
        if len(idx) == 0:
            return []
        pick = np.unique(np.linspace(0, len(idx) - 1, min(self.cfg.max_candidates, len(idx))).round().astype(int))
        return [(int(rc[i, 0]), int(rc[i, 1])) for i in idx[pick]]

    # ------------------------------------------------------------------ driving
    def _control(self, v: float, w: float) -> bool:
        """One control period; returns True on a collision."""
        odom, collided = self.robot.step(v, w)
        self.odom = compose_one(self.odom, odom)
        self._sense()
        if collided:
            self.collisions += 1
        return bool(collided)

    def _drive(self, path_xy: np.ndarray, goal_cell: tuple[int, int], frontier: Frontier | None,
               cm: Costmap) -> str:
        cfg = self.cfg
        follower = self._follower(path_xy)
        length = path_length(path_xy)
        t0 = self.time
        timeout = cfg.step_timeout_base + cfg.step_timeout_factor * length / cfg.max_v
        best_remaining = math.inf
        t_best = t0
        n_nodes = self.slam.n_nodes
        goal_xy = path_xy[-1]
        target = None
        if frontier is not None:
            d = np.hypot(*(self.view.center_of(frontier.cells) - goal_xy).T)
            target = self.view.center_of(frontier.cells[int(np.argmin(d))])[0]
        k = 0
        while True:
            if self.time >= self._deadline - 1e-9:
                return "time_limit"
            pose = self.pose_estimate()
            if follower.reached(pose):
                return "reached"
            v, w = follower.command(pose)
            if v > 0 and self._unsafe(pose, v, w):
                v = 0.0
                if abs(w) < 0.3:
                    w = math.copysign(0.3, w if w != 0 else 1.0)
            if self._control(v, w):
                self._backup()
                return "collision"
            k += 1
            if self.slam.n_nodes != n_nodes:
                n_nodes = self.slam.n_nodes
                view = self.view
                if target is not None and not self._frontier_near(view, target):
                    return "explored"
                pose = self.pose_estimate()
                rest = follower.path[follower._index:]
                ahead = rest[np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(rest, axis=0).T))]) < 3.0] \
                    if len(rest) > 1 else rest
                lethal_cells = lethal_distance(self._step_cfg, view.resolution) / view.resolution
                if path_blocked(view.occupied, view.cell_of(ahead[1:] if len(ahead) > 1 else ahead),
                                lethal_cells) >= 0:
                    new_path = self._replan(view, pose, goal_xy)
                    if new_path is None:
                        return "blocked"
                    follower = self._follower(new_path)
            if k % 10 == 0:
                rem = follower.remaining(pose)
                if rem < best_remaining - cfg.progress_min:
                    best_remaining, t_best = rem, self.time
                elif self.time - t_best > cfg.progress_timeout:
                    return "no_progress"
                if self.time - t0 > timeout:
                    return "timeout"

    def _unsafe(self, pose: np.ndarray, v: float, w: float) -> bool:
        """True if the arc of ``(v, w)`` (backwards when ``v < 0``) brings the body within
        ``safety_margin`` of a mapped obstacle cell in the next ``safety_horizon`` metres
        (checked every 5 cm), or, when the robot already stands that close, any nearer."""
        cfg = self._step_cfg
        view = self.view
        return bool(_arc_unsafe(view.occupied, view.origin[0], view.origin[1], view.resolution,
                                float(pose[0]), float(pose[1]), float(pose[2]), float(v), float(w),
                                cfg.safety_horizon, cfg.robot_radius + cfg.safety_margin))

    def _follower(self, path_xy: np.ndarray) -> PurePursuit:
        c = self.cfg
        return PurePursuit(path_xy, lookahead=c.lookahead, max_v=c.max_v, max_w=c.max_w,
                           goal_tolerance=c.goal_tolerance, turn_in_place=c.turn_in_place)

    def _replan(self, view: MapView, pose: np.ndarray, goal_xy: np.ndarray) -> np.ndarray | None:
        cm = costmap(view, self._step_cfg)
        start = tuple(int(v) for v in view.cell_of(pose[:2])[0])
        goal = tuple(int(v) for v in view.cell_of(goal_xy)[0])
        ins = view.inside(np.array([start, goal]))
        if not ins.all():
            return None
        cells, cost = astar(cm.cost, start, goal)  # type: ignore[arg-type]
        if not math.isfinite(cost):
            # the goal itself may have become untraversable (a newly seen obstacle next to
            # it): go to the reachable cell nearest to it within goal_search_radius instead
            reach, parent = dijkstra(cm.cost, start)  # type: ignore[arg-type]
            h = int(math.ceil(self.cfg.goal_search_radius / view.resolution))
            ny, nx = view.shape
            r0, r1 = max(goal[0] - h, 0), min(goal[0] + h + 1, ny)
            c0, c1 = max(goal[1] - h, 0), min(goal[1] + h + 1, nx)
            rr, cc = np.nonzero(np.isfinite(reach[r0:r1, c0:c1]))
            if len(rr) == 0:
                return None
            d = np.hypot(rr + r0 - goal[0], cc + c0 - goal[1]) * view.resolution
            k = int(np.argmin(d))
            if d[k] > self.cfg.goal_search_radius:
                return None
            cells = extract_path(parent, (int(rr[k] + r0), int(cc[k] + c0)))
        return self._path_xy(view, cm, cells, pose)

    def _path_xy(self, view: MapView, cm: Costmap, cells: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """World polyline of a grid path: shortcut through cells no dearer than the inflation
        margin's edge (``1 + obstacle_cost``), starting at the robot, resampled every 5 cm."""
        keep = smooth_path(cells, cm.cost, 1.0 + self.cfg.obstacle_cost)
        xy = view.center_of(cells[keep])
        xy[0] = pose[:2]
        return densify(xy, 0.05)

    def _frontier_near(self, view: MapView, target: np.ndarray) -> bool:
        r = self.cfg.frontier_done_radius
        res = view.resolution
        rc = view.cell_of(target)[0]
        h = int(math.ceil(r / res)) + 1
        ny, nx = view.shape
        r0, r1 = max(rc[0] - h, 0), min(rc[0] + h + 1, ny)
        c0, c1 = max(rc[1] - h, 0), min(rc[1] + h + 1, nx)
        if r0 >= r1 or c0 >= c1:
            return True
        sub = MapView(view.free[r0:r1, c0:c1], view.occupied[r0:r1, c0:c1], view.known[r0:r1, c0:c1],
                      res, (view.origin[0] + c0 * res, view.origin[1] + r0 * res))
        fc = frontier_cells(sub)
        # cells on the window border see outside-as-unknown: only count interior cells
        fc[[0, -1], :] = False
        fc[:, [0, -1]] = False
        rr, cc = np.nonzero(fc)
        if len(rr) == 0:
            return False
        d = np.hypot(*(sub.center_of(np.column_stack([rr, cc])) - target).T)
        return bool(np.any(d <= r))

    def _look_at(self, frontier: Frontier) -> str:
        """At a reached frontier goal: turn until the frontier's centroid is well inside the field
        of view (``fov/2 − 0.35`` rad off the heading); ``unexplored`` if it is still there."""
        cen = np.asarray(frontier.centroid)
        t_end = self.time + 2.0 * math.pi / self.cfg.max_w
        while self.time < min(t_end, self._deadline - 1e-9):
            pose = self.pose_estimate()
            a = math.atan2(cen[1] - pose[1], cen[0] - pose[0]) - pose[2]
            a = (a + math.pi) % (2 * math.pi) - math.pi
            if abs(a) < max(0.1, 0.5 * self.fov - 0.35):
                break  # the frontier is well inside the field of view
            if self._control(0.0, math.copysign(self.cfg.max_w, a) if abs(a) > 0.3 else 2.0 * a):
                self._backup()
                return "collision"
        d = np.hypot(*(self.view.center_of(frontier.cells) - cen).T)
        target = self.view.center_of(frontier.cells[int(np.argmin(d))])[0]
        return "unexplored" if self._frontier_near(self.view, target) else "reached"

    def _backup(self) -> None:
        """Recovery after a collision: reverse slowly along the heading for ``recovery_backup``."""
        n = int(math.ceil(self.cfg.recovery_backup / 0.05 / max(self._dt(), 1e-3)))
        for _ in range(n):
            if self.time >= self._deadline - 1e-9:
                break
            if self._unsafe(self.pose_estimate(), -0.05, 0.0):
                break  # a mapped obstacle behind
            odom, collided = self.robot.step(-0.05, 0.0)
            self.odom = compose_one(self.odom, odom)
            self._sense()
            if collided:
                break

    def _dt(self) -> float:
        return float(getattr(self.robot, "dt", 0.05))

    def _escape(self, view: MapView, cm: Costmap, start: tuple[int, int], pose: np.ndarray,
                t0: float) -> StepOutcome | None:
        """Recovery when the robot stands in a lethal cell: the cheapest way to the nearest
        preferred cell through free cells (lethal ones at a high cost), driven slowly."""
        cost = np.where(view.free & ~np.isfinite(cm.cost), 50.0, cm.cost)
        reach, parent = dijkstra(cost, start)
        ok = cm.preferred & np.isfinite(reach)
        if not ok.any():
            return None
        rr, cc = np.nonzero(ok)
        k = int(np.argmin(reach[rr, cc]))
        path = view.center_of(extract_path(parent, (int(rr[k]), int(cc[k]))))
        path[0] = pose[:2]
        goal = (float(path[-1, 0]), float(path[-1, 1]))
        follower = self._follower(path)
        t_end = self.time + 10.0
        while self.time < min(t_end, self._deadline - 1e-9):
            p = self.pose_estimate()
            if follower.reached(p):
                return StepOutcome("recovery", "escaped", goal, t0, self.time, None, 0)  # type: ignore[arg-type]
            v, w = follower.command(p)
            v *= 0.5
            if v > 0 and self._unsafe(p, v, w):
                v = 0.0  # the way out must not lead nearer to an obstacle: turn instead
                if abs(w) < 0.3:
                    w = math.copysign(0.3, w if w != 0 else 1.0)
            if self._control(v, w):
                self._backup()
                return StepOutcome("recovery", "collision", None, t0, self.time, None, 0)
        return StepOutcome("recovery", "timeout", goal, t0, self.time, None, 0)  # type: ignore[arg-type]

    def _recover_turn(self, t0: float) -> StepOutcome:
        """Nothing to go to: turn on the spot until the laser has seen all around
        (``2π − fov + 0.3`` rad)."""
        t_end = self.time + (2.0 * math.pi - self.fov + 0.3) / self.cfg.max_w
        while self.time < min(t_end, self._deadline - 1e-9):
            if self._control(0.0, self.cfg.max_w):
                self._backup()
                return StepOutcome("recovery", "collision", None, t0, self.time, None, 0)
        if self.time - t0 <= 0:  # at the deadline already
            return StepOutcome("recovery", "time_limit", None, t0, self.time, None, 0)
        return StepOutcome("recovery", "turned", None, t0, self.time, None, 0)

    # ------------------------------------------------------------------ records
    def _emit(self, outcome: StepOutcome, n_frontiers_planned: int, utility: float | None) -> StepRecord:
        self.outcomes.append(outcome)
        self._update_grid(full=True)
        g = self.slam.graph
        if g.n_nodes >= 2:
            log_t, d_opt = float(log_spanning_trees(g)), float(graph_d_optimality(g))
        else:
            log_t, d_opt = 0.0, 0.0
        view = self.view
        labels, n = ndimage.label(frontier_cells(view), structure=np.ones((3, 3), dtype=bool))
        n_front = int(np.count_nonzero(np.bincount(labels.ravel())[1:] >= self.cfg.min_frontier_cells)) if n else 0
        rec = StepRecord(
            step=len(self.records), time_s=self.time, distance_m=self.slam.distance, nodes=g.n_nodes,
            edges=g.n_edges, loop_closures=g.n_loop_closures, optimizations=self.slam.n_optimizations,
            log_spanning_trees=log_t, d_opt=d_opt, known_area_m2=self.grid.known_area,
            entropy=self.grid.entropy(), frontiers=n_front, best_utility=utility,
            truth=dict(self.truth_fn(self)) if self.truth_fn is not None else None,
        )
        self.records.append(rec)
        if self.monitor is not None:
            self.monitor.update(rec)
        return rec


@nb.njit(cache=True)
def _clearance(occ, ox, oy, res, x, y, cap):
    """Distance (m) from ``(x, y)`` to the nearest occupied cell *square* (0 inside one),
    or ``cap`` if none is closer than ``cap``."""
    ny, nx = occ.shape
    r0 = int(math.floor((y - oy) / res))
    c0 = int(math.floor((x - ox) / res))
    reach = int(math.ceil(cap / res)) + 1
    best2 = cap * cap
    half = 0.5 * res
    for r in range(max(r0 - reach, 0), min(r0 + reach + 1, ny)):
        dy = max(abs(oy + (r + 0.5) * res - y) - half, 0.0)
        if dy * dy >= best2:
            continue
        for c in range(max(c0 - reach, 0), min(c0 + reach + 1, nx)):
            if not occ[r, c]:
                continue
            dx = max(abs(ox + (c + 0.5) * res - x) - half, 0.0)
            d2 = dx * dx + dy * dy
            if d2 < best2:
                best2 = d2
    return math.sqrt(best2)


@nb.njit(cache=True)
def _arc_unsafe(occ, ox, oy, res, x, y, th, v, w, horizon, radius):
    """True if a point of the arc of ``(v, w)`` (forward or backward with the sign of ``v``),
    sampled every 5 cm up to ``horizon`` metres, is closer than ``radius`` to an occupied cell
    square *and* closer than the start point is (1 mm tolerance): a robot already within
    ``radius`` may move away or along, never nearer."""
    cap = radius + res
    d0 = _clearance(occ, ox, oy, res, x, y, cap)
    limit = min(radius, d0 - 1e-3)
    n = int(math.ceil(horizon / 0.05))
    sign = 1.0 if v >= 0 else -1.0
    for k in range(1, n + 1):
        s = sign * 0.05 * k
        if abs(w) < 1e-6 or abs(v) < 1e-9:
            px = x + s * math.cos(th)
            py = y + s * math.sin(th)
        else:
            rad = v / w
            t = th + s / rad
            px = x + rad * (math.sin(t) - math.sin(th))
            py = y - rad * (math.cos(t) - math.cos(th))
        if _clearance(occ, ox, oy, res, px, py, cap) < limit:
            return True
    return False
