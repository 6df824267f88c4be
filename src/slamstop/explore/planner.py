"""Where to go next: the explorer's planning step (:class:`Planner`).

:meth:`Planner.plan` builds the costmap of the map view and runs Dijkstra from the robot's
cell, finds the frontier clusters with reachable goals, skips blacklisted goals (when every
reachable goal is blacklisted, the blacklist is cleared and they are retried, at most once
every ``blacklist_retry_steps`` steps) and keeps the ``max_candidates`` cheapest. With no
frontier goal left, or once :attr:`Planner.exploit` is set, it plans revisits of old nodes
instead (exploitation). If no frontier is
reachable keeping the safety margin but one is without it (a door narrower than the margin
allows), the plan is made on the map's exact geometry (``safety_margin = 0``; the
:class:`Plan` records the settings it was made with). With a planning horizon
(``explore.plan_horizon``) the plan is first made in the window of the cells within that path
cost of the robot (costmap, bounded Dijkstra, frontiers of the window), and over the whole map
only when no usable frontier goal is there (docs/explore.md, "Planning horizon").

:meth:`Planner.choose` turns the plan's targets into paths, scores them with the D-optimality
of the hypothetical graphs (:class:`~slamstop.explore.utility.UtilityModel`, one
factorisation) and returns the best as a :class:`Choice`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import overload

import numpy as np

from ..slam import GraphSlam
from .config import ExploreConfig
from .frontiers import Blacklist, Frontier, find_frontiers
from .maps import Costmap, MapView, costmap, grown, lethal_distance
from .planning import densify, dijkstra, extract_path, moves_box, smooth_path
from .utility import UtilityModel, odometry_information, rank

__all__ = ["Plan", "Target", "Choice", "Planner", "NodePoints", "path_xy", "cell_of"]


def cell_of(view: MapView, xy: np.ndarray) -> tuple[int, int]:
    """The (row, col) of the cell holding the world point ``xy`` (which may be outside the grid)."""
    rc = view.cell_of(np.asarray(xy, dtype=float)[:2])[0]
    return int(rc[0]), int(rc[1])


def path_xy(view: MapView, cm: Costmap, cells: np.ndarray, pose: np.ndarray, obstacle_cost: float) -> np.ndarray:
    """World polyline of a grid path: shortcut through cells no dearer than the inflation
    margin's edge (``1 + obstacle_cost``), starting at the robot, resampled every 5 cm."""
    keep = smooth_path(cells, cm.cost, 1.0 + obstacle_cost)
    xy = view.center_of(cells[keep])
    xy[0] = pose[:2]
    return densify(xy, 0.05)


@dataclass(frozen=True)
class Target:
    """A goal cell of a plan and the frontier it explores (``None`` for a revisit)."""

    cell: tuple[int, int]
    frontier: Frontier | None


@dataclass(frozen=True)
class Plan:
    """What :meth:`Planner.plan` found.

    Attributes:
        costmap: the costmap of the view under ``config``.
        parent: Dijkstra parents from the robot's cell (for :func:`extract_path`).
        frontiers: every frontier cluster found (with or without a goal).
        kind: ``"frontier"`` (targets explore frontiers) or ``"revisit"`` (targets are old
            nodes; also the kind of an empty plan).
        targets: the goals to score, cheapest first for frontiers (empty: nothing to go to).
        config: the settings the plan was made with (the explorer's, or with
            ``safety_margin = 0`` when only that made a frontier reachable).
    """

    costmap: Costmap
    parent: np.ndarray
    frontiers: tuple[Frontier, ...]
    kind: str
    targets: tuple[Target, ...]
    config: ExploreConfig


@dataclass(frozen=True)
class Choice:
    """The chosen candidate of a plan.

    Attributes:
        path_xy: the world path to follow (from the robot to the goal).
        target: the plan's target it leads to.
        goal: the path's end (x, y).
        utility: U of the candidate's hypothetical graph.
        candidates: how many candidates were scored.
    """

    path_xy: np.ndarray
    target: Target
    goal: tuple[float, float]
    utility: float
    candidates: int

    @property
    def frontier(self) -> Frontier | None:
        return self.target.frontier


class NodePoints(Sequence[np.ndarray]):
    """The world scan points of every node of ``slam`` at its current estimate, made when read
    (``slam.node_points_world(k)``): a step's candidates look at the few nodes near their
    paths, not at every node."""

    def __init__(self, slam: GraphSlam) -> None:
        self.slam = slam

    def __len__(self) -> int:
        return self.slam.n_nodes

    @overload
    def __getitem__(self, k: int) -> np.ndarray: ...

    @overload
    def __getitem__(self, k: slice) -> list[np.ndarray]: ...

    def __getitem__(self, k: int | slice) -> np.ndarray | list[np.ndarray]:
        if isinstance(k, slice):
            return [self.slam.node_points_world(i) for i in range(len(self))[k]]
        n = len(self)
        i = int(k) + n if int(k) < 0 else int(k)
        if not 0 <= i < n:
            raise IndexError(f"node {k} out of range ({n} nodes)")
        return self.slam.node_points_world(i)


class Planner:
    """Frontiers, candidates and their utility over the map of ``slam``.

    Args:
        slam: the SLAM front end (graph, node scans, travel) the candidates extend.
        config: explorer settings.
        fov, max_range: the laser's field of view (rad) and range (m), for expected closures.

    Attributes:
        blacklist: world points of failed goals (the caller adds to it).
        last_clear: the step of the last blacklist clear (0 at the start: the first clear
            comes ``blacklist_retry_steps`` steps in).
    """

    def __init__(self, slam: GraphSlam, config: ExploreConfig, *, fov: float, max_range: float) -> None:
        self.slam = slam
        self.cfg = config
        self.fov = float(fov)
        self.max_range = float(max_range)
        self.blacklist = Blacklist(config.blacklist_radius)
        self.last_clear = 0
        #: exploitation only: plan revisits of old nodes (active loop closing), never frontiers
        #: (set by :meth:`ActiveSlamAgent.exploit`, the "stop or switch" mode)
        self.exploit = False

    def plan(self, view: MapView, start: tuple[int, int], pose: np.ndarray, step: int) -> Plan:
        """The plan of step ``step`` from the robot at ``pose`` (in cell ``start``), relaxing
        the safety margin to 0 if only that makes a frontier reachable (or any goal, when
        there is none with it)."""
        plan = self.plan_with(view, start, pose, step, self.cfg)
        if plan.kind != "frontier" and self.cfg.safety_margin > 0:
            # no frontier reachable keeping the safety margin (a door narrower than the
            # margin allows, or a room whose door the map now shows narrower): if there is
            # one without it, plan and drive this step on the map's exact geometry (the
            # safety stop still never lets the robot nearer to an obstacle)
            relaxed = self.plan_with(view, start, pose, step, replace(self.cfg, safety_margin=0.0))
            if relaxed.targets and (relaxed.kind == "frontier" or not plan.targets):
                return relaxed
        return plan

    def plan_with(self, view: MapView, start: tuple[int, int], pose: np.ndarray, step: int,
                  cfg: ExploreConfig) -> Plan:
        """The plan under the settings ``cfg`` (no relaxing): within the planning horizon when
        ``cfg.plan_horizon`` is set and a frontier goal that is not blacklisted lies within it,
        else over the whole map."""
        cm = None
        if cfg.plan_horizon > 0 and not self.exploit:
            near, cm = self._plan_window(view, start, cfg)
            if near is not None:
                return near
        return self._plan_whole(view, start, pose, step, cfg, cm)

    def horizon_box(self, view: MapView, start: tuple[int, int], cfg: ExploreConfig) -> tuple[int, int, int, int]:
        """The window ``(r0, r1, c0, c1)`` of the cells within ``cfg.plan_horizon`` of path cost
        of ``start``, with a margin for the goal search around frontiers (every move costs at
        least one cell, so those cells are within horizon / resolution cells of the start)."""
        k = int(math.ceil(cfg.plan_horizon / view.resolution)) + 2
        k += int(math.ceil(cfg.goal_search_radius / view.resolution)) + 1
        r, c = start
        return grown((r, r + 1, c, c + 1), k, view.shape)

    def horizon_cells_box(self, view: MapView, start: tuple[int, int], cfg: ExploreConfig,
                          box: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
        """The part of ``box`` (:meth:`horizon_box`) whose costmap the bounded search needs: the
        box of the traversable cells at most horizon / resolution moves from ``start`` (every
        move costs at least one cell), from a flood (the costmap is computed there only)."""
        r0, r1, c0, c1 = box
        w = (slice(r0, r1), slice(c0, c1))
        with np.errstate(invalid="ignore"):
            trav = view.free[w] & (view.free_clearance[w] >= lethal_distance(cfg, view.resolution))
        depth = int(math.floor(cfg.plan_horizon / view.resolution)) + 1  # (+1: a margin for rounding)
        a0, a1, b0, b1 = moves_box(trav, (start[0] - r0, start[1] - c0), depth)
        return a0 + r0, a1 + r0, b0 + c0, b1 + c0

    def _plan_window(self, view: MapView, start: tuple[int, int],
                     cfg: ExploreConfig) -> tuple[Plan | None, Costmap | None]:
        """The plan within the horizon, or ``None`` if no frontier goal there is usable; and its
        costmap when the window is the whole grid (the whole map's plan can use it)."""
        box = self.horizon_box(view, start, cfg)
        near = self.horizon_cells_box(view, start, cfg, box)
        cm = costmap(view, cfg, near)
        whole = cm if near == (0, view.shape[0], 0, view.shape[1]) else None
        reach, parent = dijkstra(cm.cost, start, max_cost=cfg.plan_horizon / view.resolution)
        frontiers = find_frontiers(view, min_cells=cfg.min_frontier_cells, reach_cost=reach,
                                   preferred=cm.preferred, search_radius=cfg.goal_search_radius, box=box)
        goals = [f for f in frontiers if f.goal is not None and f.goal_xy not in self.blacklist]
        if not goals:
            return None, whole
        goals.sort(key=lambda f: f.goal_cost)
        targets = tuple(Target(f.goal, f) for f in goals[: cfg.max_candidates] if f.goal is not None)
        return Plan(cm, parent, tuple(frontiers), "frontier", targets, cfg), whole

    def _plan_whole(self, view: MapView, start: tuple[int, int], pose: np.ndarray, step: int,
                    cfg: ExploreConfig, cm: Costmap | None = None) -> Plan:
        """The plan over the whole map (``cm``: its costmap, if already made)."""
        cm = costmap(view, cfg) if cm is None else cm
        reach, parent = dijkstra(cm.cost, start)
        frontiers = find_frontiers(view, min_cells=cfg.min_frontier_cells, reach_cost=reach,
                                   preferred=cm.preferred, search_radius=cfg.goal_search_radius)
        goals = [] if self.exploit else [f for f in frontiers if f.goal is not None and f.goal_xy not in self.blacklist]
        if not goals and not self.exploit and any(f.goal is not None for f in frontiers) and \
                step - self.last_clear >= cfg.blacklist_retry_steps:
            # every reachable frontier failed once: forget the failures and retry them (the
            # map has changed since), at most once every blacklist_retry_steps steps
            self.blacklist.clear()
            self.last_clear = step
            goals = [f for f in frontiers if f.goal is not None]
        goals.sort(key=lambda f: f.goal_cost)
        goals = goals[: cfg.max_candidates]
        targets = tuple(Target(f.goal, f) for f in goals if f.goal is not None)
        kind = "frontier"
        if not targets:
            kind = "revisit"
            targets = tuple(Target(cell, None) for cell in self.revisit_goals(view, reach, pose))
        return Plan(cm, parent, tuple(frontiers), kind, targets, cfg)

    def revisit_goals(self, view: MapView, reach: np.ndarray, pose: np.ndarray) -> list[tuple[int, int]]:
        """Cells of up to ``max_candidates`` reachable, not blacklisted old nodes at least
        ``revisit_min_distance`` from the robot, spread evenly over the node order."""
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

    def utility_model(self, view: MapView) -> UtilityModel:
        """The utility of candidate paths extending the current graph on ``view``."""
        s = self.slam
        sc = s.config
        return UtilityModel(s.graph, NodePoints(s), s.node_distances, s.distance, view, node_spacing=sc.node_distance,
                            loop_exclude_distance=sc.loop_exclude_distance,
                            odometry_info=odometry_information(s, sc.node_distance), fov=self.fov,
                            max_range=self.max_range, config=self.cfg)

    def choose(self, plan: Plan, view: MapView, pose: np.ndarray) -> Choice:
        """Score the paths to every target of a non-empty ``plan`` and pick the best (highest
        rank score; ties: the shorter path, then the cheaper target)."""
        paths = [path_xy(view, plan.costmap, extract_path(plan.parent, t.cell), pose, self.cfg.obstacle_cost)
                 for t in plan.targets]
        scored = self.utility_model(view).score(paths, [plan.kind] * len(paths), None)
        best = rank(scored)
        chosen = scored[best]
        end = chosen.path_xy[-1]
        return Choice(chosen.path_xy, plan.targets[best], (float(end[0]), float(end[1])), chosen.utility,
                      len(scored))
