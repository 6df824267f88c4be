"""Mapper: first scan, scans only when a node is due, map upkeep, view cache, pose estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _fakes import ScriptedRobot, SimLike, box_world

from slamstop.explore.mapper import Mapper
from slamstop.explore.maps import MapView
from slamstop.sim import Laser
from slamstop.slam import OccupancyGrid


def test_first_scan_is_taken_at_construction() -> None:
    robot = ScriptedRobot()
    m = Mapper(robot, beam_step=1)
    assert robot.scans == 1 and m.slam.n_nodes == 1 and m.scan_times == [0.0]
    assert m.keeper.n_integrated == 1 and m.grid.known_area > 0
    assert m.fov == pytest.approx(math.pi) and m.max_range == 5.0
    np.testing.assert_array_equal(m.pose_estimate(), np.zeros(3))


def test_a_scan_is_taken_only_when_due_and_a_node_would_be_made() -> None:
    robot = ScriptedRobot(odometry=(0.05, 0.0, 0.0))   # 5 cm of odometry per control period
    m = Mapper(robot, beam_step=1)
    node_distance = m.slam.config.node_distance
    made = []
    for _ in range(20):
        odom, _ = robot.step(0.2, 0.0)
        made.append(m.advance(odom))
    # a node every node_distance of odometry (the scan is the same: scan matching agrees)
    every = int(round(node_distance / 0.05))
    assert [k + 1 for k, x in enumerate(made) if x] == list(range(every, 21, every))
    assert robot.scans == 1 + 20 // every == m.slam.n_nodes == len(m.scan_times) == len(m.scan_odometry)
    np.testing.assert_allclose(m.scan_odometry[-1], [0.05 * every * (20 // every), 0.0, 0.0], atol=1e-12)
    robot.due = False
    for _ in range(10):
        assert not m.advance(robot.step(0.2, 0.0)[0])
    assert robot.scans == 1 + 20 // every
    np.testing.assert_allclose(m.odom, [1.5, 0.0, 0.0], atol=1e-12)
    assert m.slam_seconds > 0


def test_the_grid_follows_the_nodes_and_the_view_is_cached() -> None:
    robot = SimLike(box_world(), laser=Laser(beams=181))
    m = Mapper(robot, beam_step=3)
    v0 = m.view
    assert m.view is v0 and m.refresh() is v0            # nothing changed: the same view
    n0 = m.slam.n_nodes
    while m.slam.n_nodes == n0:
        m.advance(robot.step(0.2, 0.0)[0])
    assert m.keeper.n_integrated == m.slam.n_nodes       # integrated at once
    v1 = m.view
    assert v1 is not v0
    # the grid is the node scans (every 3rd beam) drawn at the node estimates
    fresh = OccupancyGrid(resolution=0.05)
    fresh.rebuild(m.slam.graph.poses, [r[::3] for r in m.slam.node_ranges], m.slam.angles[::3],
                  [h[::3] for h in m.slam.node_hits])
    assert m.grid.known_area == pytest.approx(fresh.known_area, rel=0.05)
    want = MapView.from_grid(m.grid, occupied_above=m.occupied_above)
    np.testing.assert_array_equal(v1.occupied, want.occupied)
    np.testing.assert_array_equal(v1.free, want.free)


def test_pose_estimate_composes_the_last_node_with_the_odometry_since() -> None:
    robot = ScriptedRobot(odometry=(0.02, 0.0, 0.01))
    m = Mapper(robot, beam_step=1)
    for _ in range(5):
        m.advance(robot.step(0.0, 0.0)[0])
    assert m.slam.n_nodes == 1                            # 10 cm, 0.05 rad: no node yet
    # move the node's estimate (as an optimisation would) and compose by hand
    x, y, th = 1.0, -2.0, 0.5
    m.slam.graph.poses[0] = (x, y, th)
    o0, o = m.slam.nodes[0].odom, m.odom
    c0 = math.cos(o0[2])
    s0 = math.sin(o0[2])
    dx, dy = o[0] - o0[0], o[1] - o0[1]
    lx, ly, lth = c0 * dx + s0 * dy, -s0 * dx + c0 * dy, o[2] - o0[2]
    want = [x + math.cos(th) * lx - math.sin(th) * ly, y + math.sin(th) * lx + math.cos(th) * ly, th + lth]
    np.testing.assert_allclose(m.pose_estimate(), want, atol=1e-12)
    t, poses = m.node_trajectory()
    np.testing.assert_array_equal(t, [0.0])
    np.testing.assert_array_equal(poses, [[x, y, th]])


@pytest.mark.parametrize("redraw", ["partial", "move"])
def test_map_redraw_partial_keeps_the_grid_equal_to_a_rebuild_at_the_drawn_poses(redraw: str) -> None:
    from slamstop.bench.run import run_exploration
    from slamstop.explore import ExploreConfig

    res = run_exploration("bookstore", seed=0, max_time=240.0, config=ExploreConfig(map_redraw=redraw),
                          truth_every_step=False)
    res.agent.mapper.refresh()            # (the drive after the last step's refresh moved nodes)
    keeper = res.agent.mapper.keeper
    assert keeper.partial and keeper.n_rebuilds > 0 and keeper.n_redrawn < keeper.n_rebuilds * keeper.n_integrated
    assert keeper.grid.summed == (redraw == "move")
    ref = OccupancyGrid(resolution=keeper.grid.resolution, summed=keeper.grid.summed)
    ref.origin, ref.log_odds = keeper.grid.origin.copy(), np.zeros_like(keeper.grid.log_odds)
    ref.sums = np.zeros_like(keeper.grid.sums)
    r, h = keeper._scans(0, keeper.n_integrated)
    ref.integrate_many(keeper.built, r, keeper.angles, h)
    np.testing.assert_array_equal(keeper.grid.log_odds, ref.log_odds)
    d = res.agent.slam.graph.poses[: keeper.n_integrated] - keeper.built
    shift = np.hypot(d[:, 0], d[:, 1]) + keeper.rotation_arm * np.abs(np.angle(np.exp(1j * d[:, 2])))
    assert shift.max() <= 0.05 + 1e-9
    assert ExploreConfig().map_redraw == "move"      # (the default)


@pytest.mark.parametrize("value", ["tiles", "", 1, None])
def test_map_redraw_takes_rebuild_partial_or_move_only(value: object) -> None:
    from slamstop.errors import ConfigError
    from slamstop.explore import ExploreConfig

    with pytest.raises(ConfigError, match=r"explore\.map_redraw must be one of 'rebuild', 'partial', 'move'"):
        ExploreConfig(map_redraw=value)  # type: ignore[arg-type]


def test_the_mappers_redraw_modes_choose_the_grid_and_a_bad_one_is_refused() -> None:
    from slamstop.errors import ConfigError

    assert Mapper(ScriptedRobot(), beam_step=1).grid.summed                      # move: the default
    assert not Mapper(ScriptedRobot(), beam_step=1, redraw="rebuild").grid.summed
    partial = Mapper(ScriptedRobot(), beam_step=1, redraw="partial")
    assert not partial.grid.summed and partial.keeper.partial and partial.grid.tight_growth
    with pytest.raises(ConfigError, match=r"redraw must be one of rebuild, partial, move, got 'tiles'"):
        Mapper(ScriptedRobot(), beam_step=1, redraw="tiles")  # type: ignore[arg-type]
