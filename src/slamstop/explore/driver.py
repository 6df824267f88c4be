"""Driving: one control period at a time with a safety stop (:class:`Motion`), and following a
planned path to its goal (:class:`Driver`).

* **Safety stop** (:func:`arc_unsafe`): a command ``(v, w)`` is unsafe if its arc (backwards
  when ``v < 0``), sampled every 5 cm for ``safety_horizon`` metres, brings the body within
  ``safety_margin`` of a mapped obstacle cell's square, or, when the robot already stands that
  close, any nearer (it may move away or along, never nearer). With ``safety_scan`` the same
  holds for the returns of the latest scan (the last node's, placed by the odometry since),
  as a local costmap's obstacle layer does: a map that holds a wall off by a few decimetres
  (a pass not yet closed to this one), or has not yet marked it, does not hide it. An unsafe
  forward command becomes a turn on the spot.
* **Following** (:meth:`Driver.follow`): pure pursuit (:class:`~slamstop.explore.follower.
  PurePursuit`) until the goal is reached (``reached``), the frontier it explores is seen
  (``explored``: no frontier cell left within ``frontier_done_radius`` of its target), the
  next 3 m of the path are blocked and no new path to the goal (or near it) exists
  (``blocked``), the remaining path length has not dropped by ``progress_min`` for
  ``progress_timeout`` seconds (``no_progress``), the step's time is up (``timeout``), the
  robot collides (``collision``; the recovery backs up first) or the run's deadline comes
  (``time_limit``).
* **Looking** (:meth:`Driver.look_at`): at a reached frontier goal, turn until the frontier is
  well inside the field of view; ``unexplored`` if it is still there.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba as nb
import numpy as np

from .config import ExploreConfig
from .follower import PurePursuit
from .frontiers import Frontier
from .mapper import Mapper, ScanObstacles
from .maps import MapView, costmap, lethal_distance
from .planner import cell_of, path_xy
from .planning import astar, path_blocked, path_length, reachable
from .robot import RobotInterface

__all__ = ["Motion", "Driver", "ScanObstacles", "arc_unsafe", "nearest_safe_turn", "make_follower", "frontier_near",
           "frontier_window"]


def make_follower(path: np.ndarray, cfg: ExploreConfig) -> PurePursuit:
    """A pure-pursuit follower of ``path`` with the explorer's speed limits and tolerances."""
    return PurePursuit(path, lookahead=cfg.lookahead, max_v=cfg.max_v, max_w=cfg.max_w,
                       goal_tolerance=cfg.goal_tolerance, turn_in_place=cfg.turn_in_place)


def arc_unsafe(view: MapView, pose: np.ndarray, v: float, w: float, cfg: ExploreConfig,
               scan: ScanObstacles | None = None) -> bool:
    """The safety stop: True if the arc of ``(v, w)`` (backwards when ``v < 0``) brings the body
    within ``safety_margin`` of a mapped obstacle of ``view`` in the next ``safety_horizon``
    metres (checked every 5 cm), or, when the robot already stands that close, any nearer;
    with ``scan`` (a scan's returns, see :attr:`Mapper.last_scan
    <slamstop.explore.mapper.Mapper.last_scan>`), the same against its points as well."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    radius = cfg.robot_radius + cfg.safety_margin
    if _arc_unsafe(view.occupied, view.origin[0], view.origin[1], view.resolution, x, y, th,
                   float(v), float(w), cfg.safety_horizon, radius):
        return True
    if scan is None:
        return False
    f = scan.frame
    return bool(_arc_unsafe_points(scan.points, scan.ranges, float(f[0]), float(f[1]), float(f[2]), x, y, th,
                                   float(v), float(w), cfg.safety_horizon, radius))


def nearest_safe_turn(view: MapView, pose: np.ndarray, v: float, cfg: ExploreConfig, *,
                      prefer: float = 0.0, step: float = 0.05, scan: ScanObstacles | None = None) -> float:
    """Which way to turn on the spot to the nearest heading (in ``step`` rad steps, up to
    half a turn either way) from which the straight drive at ``v`` is safe (:func:`arc_unsafe`,
    with ``scan``): +1 (counter-clockwise) or -1, the way of ``prefer`` on a tie; 0 if no
    heading is."""
    first = 1.0 if prefer >= 0 else -1.0
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    for k in range(1, int(math.pi / step) + 1):
        for side in (first, -first):
            if not arc_unsafe(view, np.array([x, y, th + side * k * step]), v, 0.0, cfg, scan):
                return side
    return 0.0


@nb.njit(cache=True)
def _window_frontiers(free: np.ndarray, occ: np.ndarray, r0: int, r1: int, c0: int,
                      c1: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns (relative to the window, raster order) of the frontier cells that
    :func:`~slamstop.explore.frontiers.frontier_cells` finds in the window ``[r0:r1, c0:c1]``
    of the layers cut out as a map of its own (outside it: unknown, not occupied), its border
    rows and columns left out (so every 4-neighbour looked at is inside)."""
    h, w = r1 - r0, c1 - c0
    rows = np.empty(max(h - 2, 0) * max(w - 2, 0), dtype=np.int64)
    cols = np.empty_like(rows)
    k = 0
    for r in range(1, h - 1):
        for c in range(1, w - 1):
            if not free[r0 + r, c0 + c]:
                continue
            for j in range(4):
                rr = r + 1 if j == 0 else r - 1 if j == 1 else r
                cc = c + 1 if j == 2 else c - 1 if j == 3 else c
                if free[r0 + rr, c0 + cc] or occ[r0 + rr, c0 + cc]:
                    continue
                surface = False  # an unknown cell with an occupied 8-neighbour (in the window)
                for a in range(max(rr - 1, 0), min(rr + 2, h)):
                    for b in range(max(cc - 1, 0), min(cc + 2, w)):
                        surface = surface or occ[r0 + a, c0 + b]
                if not surface:
                    rows[k] = r
                    cols[k] = c
                    k += 1
                    break
    return rows[:k], cols[:k]


def frontier_window(view: MapView, target: np.ndarray, radius: float) -> tuple[int, int, int, int] | None:
    """The window ``r0, r1, c0, c1`` of :func:`frontier_near`: ``radius`` plus a cell around
    the target's cell, cut to the grid (``None`` if nothing of it is inside)."""
    rc = view.cell_of(target)[0]
    h = int(math.ceil(radius / view.resolution)) + 1
    ny, nx = view.shape
    r0, r1 = max(int(rc[0]) - h, 0), min(int(rc[0]) + h + 1, ny)
    c0, c1 = max(int(rc[1]) - h, 0), min(int(rc[1]) + h + 1, nx)
    if r0 >= r1 or c0 >= c1:
        return None
    return r0, r1, c0, c1


def frontier_near(view: MapView, target: np.ndarray, radius: float) -> bool:
    """True if a frontier cell of ``view`` is within ``radius`` (m) of ``target`` (cells on the
    border of the window examined do not count).

    The window is ``radius`` plus a cell around the target's cell, looked at as a map of its
    own: the frontier cells of that map (:func:`~slamstop.explore.frontiers.frontier_cells` of
    the window's layers, which the tests keep as the reference) found in one pass, and the
    centres' distances computed as that map's :meth:`MapView.center_of` computes them."""
    res = view.resolution
    window = frontier_window(view, target, radius)
    if window is None:
        return True
    r0, r1, c0, c1 = window
    rr, cc = _window_frontiers(view.free, view.occupied, r0, r1, c0, c1)
    if len(rr) == 0:
        return False
    ox, oy = view.origin[0] + c0 * res, view.origin[1] + r0 * res
    centres = np.column_stack([ox + (cc.astype(float) + 0.5) * res, oy + (rr.astype(float) + 0.5) * res])
    d = np.hypot(*(centres - target).T)
    return bool(np.any(d <= radius))


def nearest_cell_centre(view: MapView, frontier: Frontier, xy: np.ndarray) -> np.ndarray:
    """The centre (x, y) of the frontier's cell nearest ``xy``."""
    centres = view.center_of(frontier.cells)
    d = np.hypot(*(centres - np.asarray(xy, dtype=float)).T)
    return np.asarray(centres[int(np.argmin(d))])


class Motion:
    """The robot's motion one control period at a time, seen by the mapper, with the safety stop.

    Args:
        robot: the robot driven.
        mapper: the belief every motion updates (odometry, scans).
        config: the settings in force (the agent swaps in a step's relaxed settings).

    Attributes:
        deadline: robot time (s) at which every motion stops (``inf`` until a run sets it).
        collisions: collisions reported during :meth:`control` (not during back-ups).
    """

    def __init__(self, robot: RobotInterface, mapper: Mapper, config: ExploreConfig) -> None:
        self.robot = robot
        self.mapper = mapper
        self.config = config
        self.deadline = math.inf
        self.collisions = 0

    @property
    def time(self) -> float:
        return float(self.robot.time)

    @property
    def dt(self) -> float:
        """The robot's control period (s)."""
        return float(self.robot.dt)

    def time_up(self) -> bool:
        """True at (or within 1 ns before) the deadline."""
        return self.time >= self.deadline - 1e-9

    def move(self, v: float, w: float) -> bool:
        """Drive ``(v, w)`` for one control period and update the mapper; True on a collision."""
        odom, collided = self.robot.step(v, w)
        self.mapper.advance(odom)
        return bool(collided)

    def control(self, v: float, w: float) -> bool:
        """:meth:`move`, counting a collision."""
        collided = self.move(v, w)
        if collided:
            self.collisions += 1
        return collided

    def scan(self) -> ScanObstacles | None:
        """The latest scan's returns for the safety stop (``None`` without ``safety_scan``)."""
        return self.mapper.last_scan if self.config.safety_scan else None

    def unsafe(self, pose: np.ndarray, v: float, w: float) -> bool:
        """:func:`arc_unsafe` on the current map (and the latest scan, with ``safety_scan``)
        with the settings in force."""
        return arc_unsafe(self.mapper.view, pose, v, w, self.config, self.scan())

    def safe_command(self, pose: np.ndarray, v: float, w: float) -> tuple[float, float]:
        """``(v, w)`` if its arc is safe (:meth:`unsafe`); else straight on at ``v`` if that is
        safe; else a turn on the spot (at least 0.3 rad/s) the way of the nearest heading from
        which driving straight on is safe (:func:`nearest_safe_turn`; the way of ``w`` when no
        heading is).

        Turning by the sign of ``w`` alone flips from one control period to the next when the
        unsafe heading is the path's (``w`` near zero), and so does turning back to the path as
        soon as a safe heading is reached: either way the robot dithers on the spot, with no
        new node to correct its odometry (found in bookstore seed 2 on an AMD host: 25 s of
        it in a 0.5 m gap, 12 degrees of heading error, then 270 s of escapes)."""
        if v > 0 and self.unsafe(pose, v, w):
            if w != 0 and not self.unsafe(pose, v, 0.0):
                return v, 0.0
            side = nearest_safe_turn(self.mapper.view, pose, 0.05, self.config, prefer=w, scan=self.scan())
            sign = side if side != 0.0 else (w if w != 0 else 1.0)
            return 0.0, math.copysign(max(abs(w), 0.3), sign)
        return v, w


class Driver:
    """Follows planned paths (see the module docstring).

    Args:
        motion: the robot's motion (with the step's settings in ``motion.config``).
        config: the explorer's settings (speeds, tolerances, timeouts).
        on_collision: called right after a collision (the recovery's back-up).
    """

    def __init__(self, motion: Motion, config: ExploreConfig, *, on_collision: Callable[[], None]) -> None:
        self.motion = motion
        self.mapper = motion.mapper
        self.cfg = config
        self.on_collision = on_collision

    def drive(self, path: np.ndarray, frontier: Frontier | None) -> str:
        """:meth:`follow` the path, then (goal reached, frontier step) :meth:`look_at`."""
        status = self.follow(path, frontier)
        if status == "reached" and frontier is not None:
            status = self.look_at(frontier)
        return status

    def follow(self, path: np.ndarray, frontier: Frontier | None) -> str:
        """Follow ``path`` (see the module docstring); the status it ended with."""
        cfg, motion, mapper = self.cfg, self.motion, self.mapper
        follower = make_follower(path, cfg)
        t0 = motion.time
        timeout = cfg.step_timeout_base + cfg.step_timeout_factor * path_length(path) / cfg.max_v
        best_remaining = math.inf
        t_best = t0
        n_nodes = mapper.slam.n_nodes
        goal_xy = path[-1]
        target = None if frontier is None else nearest_cell_centre(mapper.view, frontier, goal_xy)
        k = 0
        while True:
            if motion.time_up():
                return "time_limit"
            pose = mapper.pose_estimate()
            if follower.reached(pose):
                return "reached"
            v, w = motion.safe_command(pose, *follower.command(pose))
            if motion.control(v, w):
                self.on_collision()
                return "collision"
            k += 1
            if mapper.slam.n_nodes != n_nodes:
                # a new node changed the map: is the frontier seen, is the path ahead blocked?
                n_nodes = mapper.slam.n_nodes
                view = mapper.view
                if target is not None and not frontier_near(view, target, cfg.frontier_done_radius):
                    return "explored"
                pose = mapper.pose_estimate()
                if self._blocked_ahead(view, follower.path_ahead):
                    new_path = self.replan(view, pose, goal_xy)
                    if new_path is None:
                        return "blocked"
                    follower = make_follower(new_path, cfg)
            if k % 10 == 0:
                rem = follower.remaining(pose)
                if rem < best_remaining - cfg.progress_min:
                    best_remaining, t_best = rem, motion.time
                elif motion.time - t_best > cfg.progress_timeout:
                    return "no_progress"
                if motion.time - t0 > timeout:
                    return "timeout"

    def _blocked_ahead(self, view: MapView, rest: np.ndarray) -> bool:
        """True if an obstacle of ``view`` is in the lethal zone of the next 3 m of ``rest``
        (its first point, the one the robot is at, excluded)."""
        if len(rest) > 1:
            along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(rest, axis=0).T))])
            ahead = rest[along < 3.0]
        else:
            ahead = rest
        lethal_cells = lethal_distance(self.motion.config, view.resolution) / view.resolution
        cells = view.cell_of(ahead[1:] if len(ahead) > 1 else ahead)
        return bool(path_blocked(view.occupied, cells, lethal_cells) >= 0)

    def replan(self, view: MapView, pose: np.ndarray, goal_xy: np.ndarray) -> np.ndarray | None:
        """A new path to ``goal_xy``, or to the reachable cell nearest it within
        ``goal_search_radius`` when the goal itself became untraversable; ``None`` if neither."""
        cm = costmap(view, self.motion.config)
        start = cell_of(view, pose)
        goal = cell_of(view, goal_xy)
        if not view.inside(np.array([start, goal])).all():
            return None
        cells, cost = astar(cm.cost, start, goal)
        if not math.isfinite(cost):
            # the goal itself may have become untraversable (a newly seen obstacle next to
            # it): go to the reachable cell nearest to it within goal_search_radius instead
            reach = reachable(cm.cost, start)
            radius = self.cfg.goal_search_radius
            h = int(math.ceil(radius / view.resolution))
            ny, nx = view.shape
            r0, r1 = max(goal[0] - h, 0), min(goal[0] + h + 1, ny)
            c0, c1 = max(goal[1] - h, 0), min(goal[1] + h + 1, nx)
            rr, cc = np.nonzero(reach[r0:r1, c0:c1])
            if len(rr) == 0:
                return None
            d = np.hypot(rr + r0 - goal[0], cc + c0 - goal[1]) * view.resolution
            k = int(np.argmin(d))
            if d[k] > radius:
                return None
            near = (int(rr[k] + r0), int(cc[k] + c0))
            # the path to it: A* (goal-directed) instead of a Dijkstra over every reachable cell
            cells = np.array([near]) if near == tuple(start) else astar(cm.cost, start, near)[0]
        return path_xy(view, cm, cells, pose, self.cfg.obstacle_cost)

    def look_at(self, frontier: Frontier) -> str:
        """At a reached frontier goal: turn until the frontier's centroid is well inside the field
        of view (``fov/2 − 0.35`` rad off the heading); ``unexplored`` if it is still there,
        else ``reached`` (``collision`` after a collision)."""
        motion, mapper = self.motion, self.mapper
        cen = np.asarray(frontier.centroid)
        t_end = motion.time + 2.0 * math.pi / self.cfg.max_w
        while motion.time < min(t_end, motion.deadline - 1e-9):
            pose = mapper.pose_estimate()
            a = math.atan2(cen[1] - pose[1], cen[0] - pose[0]) - pose[2]
            a = (a + math.pi) % (2 * math.pi) - math.pi
            if abs(a) < max(0.1, 0.5 * mapper.fov - 0.35):
                break  # the frontier is well inside the field of view
            if motion.control(0.0, math.copysign(self.cfg.max_w, a) if abs(a) > 0.3 else 2.0 * a):
                self.on_collision()
                return "collision"
        target = nearest_cell_centre(mapper.view, frontier, cen)
        return "unexplored" if frontier_near(mapper.view, target, self.cfg.frontier_done_radius) else "reached"


@nb.njit(cache=True)
def _clearance(occ: np.ndarray, ox: float, oy: float, res: float, x: float, y: float, cap: float) -> float:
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
def _arc_point(x: float, y: float, th: float, v: float, w: float, s: float) -> tuple[float, float]:
    """The point ``s`` metres along the arc of ``(v, w)`` from ``(x, y, th)`` (a straight line
    when ``w`` or ``v`` is zero; ``s < 0`` goes backwards)."""
    if abs(w) < 1e-6 or abs(v) < 1e-9:
        return x + s * math.cos(th), y + s * math.sin(th)
    rad = v / w
    t = th + s / rad
    return x + rad * (math.sin(t) - math.sin(th)), y - rad * (math.cos(t) - math.cos(th))


@nb.njit(cache=True)
def _arc_unsafe(occ: np.ndarray, ox: float, oy: float, res: float, x: float, y: float, th: float,
                v: float, w: float, horizon: float, radius: float) -> bool:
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
        px, py = _arc_point(x, y, th, v, w, sign * 0.05 * k)
        if _clearance(occ, ox, oy, res, px, py, cap) < limit:
            return True
    return False


@nb.njit(cache=True)
def _point_clearance(pts: np.ndarray, x: float, y: float, cap: float) -> float:
    """Distance (m) from ``(x, y)`` to the nearest of ``pts`` (k, 2), or ``cap`` if none is closer."""
    best2 = cap * cap
    for i in range(pts.shape[0]):
        dx = pts[i, 0] - x
        dy = pts[i, 1] - y
        d2 = dx * dx + dy * dy
        if d2 < best2:
            best2 = d2
    return math.sqrt(best2)


@nb.njit(cache=True)
def _arc_unsafe_points(pts: np.ndarray, ranges: np.ndarray, fx: float, fy: float, fth: float, x: float,
                       y: float, th: float, v: float, w: float, horizon: float, radius: float) -> bool:
    """:func:`_arc_unsafe` against points: ``pts`` (k, 2) in the frame whose map pose is
    ``(fx, fy, fth)``, sorted by their distance ``ranges`` from its origin; the arc from the map
    pose ``(x, y, th)``. The arc is looked at in the points' frame, among the points within its
    reach (``horizon + radius`` + 5 cm), which lie in the band of ranges around the start's
    distance from the origin that the reach spans (the triangle inequality; 1 µm of slack)."""
    c, s = math.cos(fth), math.sin(fth)
    dx, dy = x - fx, y - fy
    xr, yr, thr = c * dx + s * dy, -s * dx + c * dy, th - fth
    reach = horizon + radius + 0.05
    q = math.hypot(xr, yr)
    lo = np.searchsorted(ranges, q - reach - 1e-6)
    hi = np.searchsorted(ranges, q + reach + 1e-6, side="right")
    band = pts[lo:hi]
    reach2 = reach ** 2
    keep = np.empty(band.shape[0], dtype=np.bool_)
    for i in range(band.shape[0]):
        keep[i] = (band[i, 0] - xr) ** 2 + (band[i, 1] - yr) ** 2 < reach2
    near = band[keep]
    if near.shape[0] == 0:
        return False
    cap = radius + 0.01
    limit = min(radius, _point_clearance(near, xr, yr, cap) - 1e-3)
    n = int(math.ceil(horizon / 0.05))
    sign = 1.0 if v >= 0 else -1.0
    for k in range(1, n + 1):
        px, py = _arc_point(xr, yr, thr, v, w, sign * 0.05 * k)
        if _point_clearance(near, px, py, cap) < limit:
            return True
    return False
