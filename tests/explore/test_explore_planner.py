"""Planner: frontier targets, blacklist and its retry, revisits, the relaxed margin, the choice."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _fakes import ScriptedRobot

from slamstop.explore import ExploreConfig
from slamstop.explore.mapper import Mapper
from slamstop.explore.maps import MapView
from slamstop.explore.planner import NodePoints, Plan, Planner, cell_of, path_xy
from slamstop.explore.planning import extract_path

RES = 0.1
ORIGIN = (-1.05, -1.25)        # the robot (world origin) stands in the middle of cell (12, 10)


def _corridor_map(width_cells: int, left_door: bool = False) -> MapView:
    """A 2.4 x 2.4 m room (cols 1..24) and a corridor (cols 25..44) of ``width_cells`` rows
    centred on row 12 into unknown space (cols 45..49); ``left_door`` opens the room's left
    wall (rows 10..14) to the outside (unknown)."""
    ny, nx = 24, 50
    grid = np.full((ny, nx), "#")
    grid[1:23, 1:25] = "."
    lo = 12 - width_cells // 2
    grid[lo:lo + width_cells, 25:45] = "."
    grid[:, 45:] = "?"
    if left_door:
        grid[10:15, 0] = "."
    rows = ["".join(r) for r in grid[::-1]]      # from_strings: the first string is the top row
    return MapView.from_strings(rows, resolution=RES, origin=ORIGIN)


class _Graph:
    def __init__(self, poses: np.ndarray) -> None:
        self.poses = poses


class _NodesOnly:
    """What revisit_goals reads of a GraphSlam: the node estimates."""

    def __init__(self, poses: list[tuple[float, float, float]]) -> None:
        self.graph = _Graph(np.array(poses, dtype=float))


def _planner(cfg: ExploreConfig, nodes: list[tuple[float, float, float]] | None = None) -> Planner:
    slam = _NodesOnly(nodes or [(0.0, 0.0, 0.0)])
    return Planner(slam, cfg, fov=np.pi, max_range=5.0)  # type: ignore[arg-type]


POSE = np.zeros(3)


def test_frontier_targets_cheapest_first_and_at_most_max_candidates() -> None:
    view = _corridor_map(15, left_door=True)
    start = cell_of(view, POSE)
    assert start == (12, 10)
    cfg = ExploreConfig(min_frontier_cells=3)
    plan = _planner(cfg).plan(view, start, POSE, step=0)
    assert isinstance(plan, Plan) and plan.kind == "frontier" and plan.config is cfg
    assert len(plan.targets) == 2 and all(t.frontier is not None for t in plan.targets)
    costs = [t.frontier.goal_cost for t in plan.targets]  # type: ignore[union-attr]
    assert costs == sorted(costs)
    # the left door (col 0) is nearer than the corridor's end (col 44)
    assert plan.targets[0].cell[1] < 10 < plan.targets[1].cell[1]
    assert all(np.isfinite(plan.costmap.cost[t.cell]) for t in plan.targets)
    with pytest.raises(dataclasses.FrozenInstanceError):
        plan.kind = "revisit"  # type: ignore[misc]
    one = _planner(dataclasses.replace(cfg, max_candidates=1)).plan(view, start, POSE, step=0)
    assert [t.cell for t in one.targets] == [plan.targets[0].cell]


def test_blacklisted_goals_are_skipped_then_retried_after_the_retry_steps() -> None:
    view = _corridor_map(15, left_door=True)
    start = cell_of(view, POSE)
    cfg = ExploreConfig(min_frontier_cells=3, blacklist_retry_steps=5)
    far_nodes = [(0.0, 0.0, 0.0), (1.1, 0.9, 0.0), (-0.8, -1.0, 0.0), (2.5, 0.0, 0.0)]
    planner = _planner(cfg, far_nodes)
    first = planner.plan(view, start, POSE, step=0)
    for t in first.targets:
        planner.blacklist.add(t.frontier.goal_xy)  # type: ignore[union-attr]
    skipped = planner.plan(view, start, POSE, step=4)
    # every frontier blacklisted, too early to retry: revisit the far old nodes instead
    assert skipped.kind == "revisit" and all(t.frontier is None for t in skipped.targets)
    far = [p for p in far_nodes if np.hypot(p[0], p[1]) >= cfg.revisit_min_distance]
    assert sorted(t.cell for t in skipped.targets) == sorted(cell_of(view, np.array(p)) for p in far)
    assert len(planner.blacklist) == 2 and planner.last_clear == 0
    retried = planner.plan(view, start, POSE, step=5)
    assert retried.kind == "frontier" and [t.cell for t in retried.targets] == [t.cell for t in first.targets]
    assert len(planner.blacklist) == 0 and planner.last_clear == 5


def test_the_margin_is_relaxed_only_when_that_makes_a_frontier_reachable() -> None:
    cfg = ExploreConfig(min_frontier_cells=3, safety_margin=0.3)   # lethal 0.57 m from a centre
    narrow = _corridor_map(9)                                      # 0.9 m: closed with the margin
    start = cell_of(narrow, POSE)
    planner = _planner(cfg)
    strict = planner.plan_with(narrow, start, POSE, 0, cfg)
    assert strict.kind == "revisit" and strict.targets == ()
    plan = planner.plan(narrow, start, POSE, step=0)
    assert plan.kind == "frontier" and plan.config.safety_margin == 0.0 and len(plan.targets) == 1
    assert plan.config == dataclasses.replace(cfg, safety_margin=0.0)
    wide = _corridor_map(15)
    plan = planner.plan(wide, cell_of(wide, POSE), POSE, step=0)
    assert plan.kind == "frontier" and plan.config is cfg
    # no margin to relax: the plan stays empty
    flat = dataclasses.replace(cfg, safety_margin=0.0)
    closed = _corridor_map(3)
    assert _planner(flat).plan(closed, cell_of(closed, POSE), POSE, step=0).targets == ()


def test_choice_is_the_best_scored_candidate() -> None:
    mapper = Mapper(ScriptedRobot(), beam_step=1)      # one node at the origin
    cfg = ExploreConfig(min_frontier_cells=3)
    planner = Planner(mapper.slam, cfg, fov=mapper.fov, max_range=mapper.max_range)
    view = _corridor_map(15, left_door=True)
    plan = planner.plan(view, cell_of(view, POSE), POSE, step=0)
    choice = planner.choose(plan, view, POSE)
    assert choice.candidates == len(plan.targets) == 2
    np.testing.assert_allclose(choice.path_xy[0], POSE[:2])
    end = view.center_of(np.array(choice.target.cell))[0]
    np.testing.assert_allclose(choice.path_xy[-1], end)
    assert choice.goal == (float(end[0]), float(end[1])) and choice.frontier is choice.target.frontier
    # independently: score every target's path and take the highest rank score
    paths = [path_xy(view, plan.costmap, extract_path(plan.parent, t.cell), POSE, cfg.obstacle_cost)
             for t in plan.targets]
    scored = planner.utility_model(view).score(paths, ["frontier"] * 2)
    best = max(range(2), key=lambda k: (scored[k].score, -scored[k].length))
    assert choice.target == plan.targets[best] and choice.utility == scored[best].utility
    assert np.all(np.diff(np.hypot(*np.diff(choice.path_xy, axis=0).T)) < 0.05 + 1e-9)


def test_node_points_are_the_nodes_world_points_made_when_read() -> None:
    robot = ScriptedRobot(odometry=np.array([0.02, 0.0, 0.01]))
    mapper = Mapper(robot, beam_step=1)
    for _ in range(80):
        mapper.advance(robot.odometry)
    slam = mapper.slam
    assert slam.n_nodes >= 3
    pts = NodePoints(slam)
    assert len(pts) == slam.n_nodes
    for k in range(slam.n_nodes):
        np.testing.assert_array_equal(pts[k], slam.node_points_world(k))
    np.testing.assert_array_equal(pts[-1], slam.node_points_world(slam.n_nodes - 1))
    assert [p.shape for p in pts[1:3]] == [slam.node_points_world(k).shape for k in (1, 2)]
    with pytest.raises(IndexError, match="out of range"):
        pts[slam.n_nodes]
    # the planner's utility model reads the nodes' travel and points from the front end
    model = Planner(slam, ExploreConfig(), fov=mapper.fov, max_range=mapper.max_range).utility_model(mapper.view)
    np.testing.assert_array_equal(model.node_travel, [nd.distance for nd in slam.nodes])
    assert len(model.node_points) == slam.n_nodes


def test_a_planning_horizon_plans_in_its_window_and_falls_back_to_the_whole_map() -> None:
    """``plan_horizon``: beyond every goal, the whole map's plan; between the door (near) and
    the corridor's end (far), the door alone, from a costmap that is ``inf`` outside the
    window; short of the door's goal, a goal of the door's zone within it; with the door
    blacklisted, or no zone within the horizon, the whole map's plan."""
    view = _corridor_map(15, left_door=True)
    start = cell_of(view, POSE)
    cfg = ExploreConfig(min_frontier_cells=3)
    whole = _planner(cfg).plan(view, start, POSE, step=0)
    door, end = whole.targets
    c_door, c_end = door.frontier.goal_cost, end.frontier.goal_cost  # type: ignore[union-attr]
    assert c_door < c_end

    def plan(horizon_cells: float, planner: Planner | None = None) -> Plan:
        h = dataclasses.replace(cfg, plan_horizon=horizon_cells * RES)
        return (planner or _planner(h)).plan(view, start, POSE, step=0)

    far = plan(c_end + 1.0)
    assert [(t.cell, t.frontier.goal_cost) for t in far.targets] == \
        [(t.cell, t.frontier.goal_cost) for t in whole.targets]  # type: ignore[union-attr]
    for t in far.targets:
        assert np.array_equal(extract_path(far.parent, t.cell), extract_path(whole.parent, t.cell))
    mid = plan(0.5 * (c_door + c_end))
    assert mid.kind == "frontier" and [t.cell for t in mid.targets] == [door.cell]
    assert mid.targets[0].frontier.goal_cost == c_door  # type: ignore[union-attr]
    assert np.array_equal(extract_path(mid.parent, door.cell), extract_path(whole.parent, door.cell))
    p = _planner(mid.config)
    box = p.horizon_box(view, start, mid.config)
    r0, r1, c0, c1 = p.horizon_cells_box(view, start, mid.config, box)
    assert box[0] <= r0 < r1 <= box[1] and box[2] <= c0 < c1 <= box[3]
    outside = np.ones(view.shape, dtype=bool)
    outside[r0:r1, c0:c1] = False
    assert outside.any() and np.all(np.isinf(mid.costmap.cost[outside]))
    inside = ~outside
    assert np.array_equal(mid.costmap.cost[inside], whole.costmap.cost[inside])
    h = dataclasses.replace(cfg, plan_horizon=0.5 * (c_door + c_end) * RES)
    planner = _planner(h)
    planner.blacklist.add(door.frontier.goal_xy)  # type: ignore[union-attr]
    rest = planner.plan(view, start, POSE, step=0)
    assert [t.cell for t in rest.targets] == [end.cell] and np.isfinite(rest.costmap.cost[end.cell])
    near = plan(0.5 * c_door)  # the door's zone reaches into the horizon: its goal is there
    assert [t.cell for t in near.targets] != [door.cell] and len(near.targets) == 1
    assert near.targets[0].frontier.goal_cost <= 0.5 * c_door  # type: ignore[union-attr]
    short = plan(1.0)  # no zone within a cell of the robot
    assert [t.cell for t in short.targets] == [t.cell for t in whole.targets]
    assert np.array_equal(short.costmap.cost, whole.costmap.cost)


def test_a_planning_horizon_in_a_big_map_reads_only_its_window() -> None:
    """A room inside a much bigger map: the plan within the horizon is the same whatever lies
    beyond the window (here: a second, unexplored wing with frontiers of its own)."""
    base = _corridor_map(15, left_door=True)
    ny, nx = base.shape
    def embed(extra: bool) -> MapView:
        free = np.zeros((ny + 200, nx + 300), dtype=bool)
        occ = np.zeros_like(free)
        free[:ny, :nx], occ[:ny, :nx] = base.free, base.occupied
        if extra:
            free[150:190, 250:340] = True  # a free wing far away: unknown all round, frontiers
        return MapView(free, occ, free | occ, RES, ORIGIN)
    cfg = ExploreConfig(min_frontier_cells=3, plan_horizon=2.0)
    plans = []
    for extra in (False, True):
        view = embed(extra)
        plans.append(_planner(cfg).plan(view, cell_of(view, POSE), POSE, step=0))
    a, b = plans
    assert a.kind == b.kind == "frontier" and [t.cell for t in a.targets] == [t.cell for t in b.targets]
    assert np.array_equal(a.costmap.cost, b.costmap.cost) and np.array_equal(a.parent, b.parent)
    assert len(a.frontiers) == len(b.frontiers)
