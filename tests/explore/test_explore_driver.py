"""Motion and Driver: safety stop, collision counting, following a path, frontier checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _fakes import ScriptedRobot, SimLike, box_world

from slamstop.explore import ExploreConfig
from slamstop.explore.driver import (
    Driver,
    Motion,
    _arc_unsafe,
    arc_unsafe,
    frontier_near,
    frontier_window,
    make_follower,
)
from slamstop.explore.frontiers import Frontier, frontier_cells
from slamstop.explore.mapper import Mapper, ScanObstacles
from slamstop.explore.maps import MapView
from slamstop.explore.planning import densify
from slamstop.sim import Laser


def _wall_view() -> MapView:
    """4 x 3 m of free space with a wall at x = 3.0 .. 3.05 (cells of 5 cm)."""
    free = np.ones((60, 80), dtype=bool)
    occ = np.zeros_like(free)
    occ[:, 60] = True
    free[occ] = False
    return MapView(free, occ, free | occ, 0.05, (0.0, 0.0))


def test_arc_unsafe_is_the_kernel_with_the_body_plus_margin() -> None:
    view = _wall_view()
    cfg = ExploreConfig(safety_margin=0.05)
    rng = np.random.default_rng(2)
    seen = set()
    for _ in range(200):
        pose = np.array([rng.uniform(2.3, 2.95), rng.uniform(0.5, 2.5), rng.uniform(-math.pi, math.pi)])
        v, w = rng.uniform(-0.2, 0.2), rng.choice([0.0, rng.uniform(-0.8, 0.8)])
        want = bool(_arc_unsafe(view.occupied, 0.0, 0.0, 0.05, *pose, v, w, cfg.safety_horizon,
                                cfg.robot_radius + cfg.safety_margin))
        assert arc_unsafe(view, pose, v, w, cfg) is want
        seen.add(want)
    assert seen == {True, False}


def _arc_unsafe_reference(pts_map: np.ndarray, pose: np.ndarray, v: float, w: float, horizon: float,
                          radius: float) -> bool:
    """The safety stop's rule against points, by its definition in the map frame: the arc of
    ``(v, w)`` as a complex exponential, sampled every 5 cm; a sample is unsafe if it is within
    ``radius`` of a point and nearer than the start is (1 mm tolerance)."""
    z = pts_map[:, 0] + 1j * pts_map[:, 1]
    z0, th = complex(pose[0], pose[1]), float(pose[2])
    d0 = float(np.min(np.abs(z - z0), initial=np.inf))
    limit = min(radius, d0 - 1e-3)
    sign = 1.0 if v >= 0 else -1.0
    for k in range(1, int(math.ceil(horizon / 0.05)) + 1):
        s = sign * 0.05 * k
        if abs(w) < 1e-6 or abs(v) < 1e-9:
            p = z0 + s * np.exp(1j * th)
        else:
            kappa = w / v
            p = z0 + np.exp(1j * th) * (np.exp(1j * kappa * s) - 1.0) / (1j * kappa)
        if float(np.min(np.abs(z - p), initial=np.inf)) < limit:
            return True
    return False


def test_the_scan_check_is_the_rule_against_the_scan_points_in_the_map() -> None:
    # a wall and clutter in a scan frame at a random map pose; arcs from random poses near them
    rng = np.random.default_rng(5)
    cfg = ExploreConfig()
    radius = cfg.robot_radius + cfg.safety_margin
    free = np.ones((4, 4), dtype=bool)
    empty = MapView(free, np.zeros_like(free), free, 0.05, (-10.0, -10.0))   # no obstacle mapped
    seen = set()
    for _ in range(300):
        frame = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi)])
        wall = np.column_stack([np.full(40, 0.6), np.linspace(-1.0, 1.0, 40)])
        pts = np.vstack([wall, rng.uniform(-1.0, 1.0, (15, 2))])
        c, s = math.cos(frame[2]), math.sin(frame[2])
        pts_map = frame[:2] + pts @ np.array([[c, s], [-s, c]])
        start = pts[rng.integers(len(pts))] + rng.normal(0.0, 0.25, 2)
        pose = np.array([*(frame[:2] + np.array([[c, -s], [s, c]]) @ start), rng.uniform(-math.pi, math.pi)])
        v, w = rng.choice([-0.05, 0.1, 0.2]), rng.choice([0.0, rng.uniform(-0.8, 0.8)])
        want = _arc_unsafe_reference(pts_map, pose, v, w, cfg.safety_horizon, radius)
        assert arc_unsafe(empty, pose, v, w, cfg, ScanObstacles.of(pts, frame)) is want
        # the frame is only where the points are given: the same points in the map frame agree
        assert arc_unsafe(empty, pose, v, w, cfg, ScanObstacles.of(pts_map, np.zeros(3))) is want
        seen.add(want)
    assert seen == {True, False}
    assert not arc_unsafe(empty, np.zeros(3), 0.2, 0.0, cfg, ScanObstacles.of(np.empty((0, 2)), np.zeros(3)))


def test_scan_obstacles_are_sorted_by_range() -> None:
    pts = np.array([[3.0, 0.0], [0.0, 1.0], [-2.0, 0.0], [0.6, 0.8]])
    scan = ScanObstacles.of(pts, np.array([1.0, 2.0, 0.5]))
    np.testing.assert_allclose(scan.ranges, [1.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(scan.points, pts[[1, 3, 2, 0]])      # stable on ties
    np.testing.assert_allclose(scan.frame, [1.0, 2.0, 0.5])


class _MapperWithAWallOnlyInTheScan:
    """What the safety stop sees of a mapper whose map misses a wall 0.3 m ahead of the robot
    (an empty view) that its latest scan holds (taken at a node 0.1 m behind the robot)."""

    def __init__(self) -> None:
        free = np.ones((60, 80), dtype=bool)
        self.view = MapView(free, np.zeros_like(free), free, 0.05, (-2.0, -1.5))
        ys = np.linspace(-1.0, 1.0, 81)
        self.last_scan = ScanObstacles.of(np.column_stack([np.full_like(ys, 0.4), ys]), np.array([-0.1, 0.0, 0.0]))


def test_the_safety_stop_sees_a_wall_that_only_the_scan_holds() -> None:
    mapper = _MapperWithAWallOnlyInTheScan()
    pose = np.zeros(3)
    on = Motion(ScriptedRobot(), mapper, ExploreConfig())                     # type: ignore[arg-type]
    off = Motion(ScriptedRobot(), mapper, ExploreConfig(safety_scan=False))   # type: ignore[arg-type]
    assert not arc_unsafe(mapper.view, pose, 0.2, 0.0, on.config)            # the map alone: safe
    assert off.safe_command(pose, 0.2, 0.0) == (0.2, 0.0)
    assert on.unsafe(pose, 0.2, 0.0) and not off.unsafe(pose, 0.2, 0.0)
    assert on.safe_command(pose, 0.2, 0.1) == (0.0, 0.3)                      # turns, the way of w
    # along the wall (heading north), 0.2 m from it: driving on is allowed, towards it is not
    along = np.array([0.1, 0.0, math.pi / 2])
    assert not on.unsafe(along, 0.2, 0.0) and on.unsafe(along, 0.2, -0.8)
    assert on.safe_command(along, 0.2, -0.8) == (0.2, 0.0)
    assert not on.unsafe(pose, -0.05, 0.0)                                   # backing away from it


def test_last_scan_is_the_last_nodes_returns_in_its_frame() -> None:
    ranges = np.full(181, 1.5)
    ranges[:30] = 5.0                                                        # no return
    ranges[100] = 0.7
    robot = ScriptedRobot(ranges, odometry=(0.1, 0.0, 0.0))
    mapper = Mapper(robot, beam_step=1)
    scan = mapper.last_scan
    assert scan.points.shape == (151, 2)
    np.testing.assert_allclose(scan.ranges, np.sort(ranges[30:]))
    np.testing.assert_allclose(np.hypot(scan.points[:, 0], scan.points[:, 1]), scan.ranges)
    np.testing.assert_allclose(np.arctan2(scan.points[0, 1], scan.points[0, 0]), robot.angles[100], atol=1e-12)
    np.testing.assert_allclose(np.sort(np.arctan2(scan.points[:, 1], scan.points[:, 0])), robot.angles[30:], atol=1e-12)
    np.testing.assert_allclose(scan.frame, mapper.slam.graph.poses[0])
    assert mapper.last_scan.points is scan.points                            # kept until a new node
    for _ in range(3):
        mapper.advance(robot.step(0.0, 0.0)[0])
    assert mapper.slam.n_nodes == 2
    scan2 = mapper.last_scan
    assert scan2.points is not scan.points
    np.testing.assert_allclose(scan2.frame, mapper.slam.graph.poses[1])


def _motion(robot: ScriptedRobot | SimLike, cfg: ExploreConfig | None = None) -> Motion:
    return Motion(robot, Mapper(robot, beam_step=1), cfg or ExploreConfig())


def test_safe_command_turns_instead_of_driving_at_a_wall() -> None:
    robot = ScriptedRobot(ranges=np.full(181, 0.35))      # a wall all around 0.35 m ahead
    motion = _motion(robot)
    pose = np.zeros(3)
    assert motion.unsafe(pose, 0.2, 0.0)
    assert motion.safe_command(pose, 0.2, 0.0) == (0.0, 0.3)
    assert motion.safe_command(pose, 0.2, -0.1) == (0.0, -0.3)
    assert motion.safe_command(pose, 0.2, 0.6) == (0.0, 0.6)
    assert motion.safe_command(pose, -0.05, 0.0) == (-0.05, 0.0)     # backwards: not checked here
    far = _motion(ScriptedRobot(ranges=np.full(181, 4.0)))
    assert far.safe_command(pose, 0.2, 0.1) == (0.2, 0.1)


def test_control_counts_collisions_move_does_not() -> None:
    robot = ScriptedRobot(collide_at=(1, 2), odometry=(0.01, 0.0, 0.0))
    motion = _motion(robot)
    assert not motion.control(0.1, 0.0)
    assert motion.control(0.1, 0.0)
    assert motion.move(0.1, 0.0)
    assert motion.collisions == 1 and robot.commands == [(0.1, 0.0)] * 3
    np.testing.assert_allclose(motion.mapper.odom, [0.03, 0.0, 0.0], atol=1e-12)
    assert motion.dt == 0.05 and not motion.time_up()
    motion.deadline = robot.time
    assert motion.time_up()


def _driver(robot: ScriptedRobot | SimLike, cfg: ExploreConfig | None = None) -> tuple[Driver, list[int]]:
    cfg = cfg or ExploreConfig()
    motion = _motion(robot, cfg)
    calls: list[int] = []
    return Driver(motion, cfg, on_collision=lambda: calls.append(len(calls))), calls


def test_follow_reaches_the_goal_of_a_straight_path() -> None:
    robot = SimLike(box_world(4.0, 3.0, start=(1.0, 1.5, 0.0)), laser=Laser(beams=181))
    driver, calls = _driver(robot)
    path = densify(np.array([[0.0, 0.0], [1.5, 0.0]]), 0.05)  # in the map frame (the start pose)
    assert driver.drive(path, None) == "reached"
    true = robot.sim.pose
    assert math.hypot(true[0] - 2.5, true[1] - 1.5) < driver.cfg.goal_tolerance + 0.05
    assert calls == [] and driver.motion.collisions == 0
    # about 1.5 m at <= 0.2 m/s
    assert 1.5 / 0.2 - 1.0 <= robot.time <= 1.5 / 0.2 + 5.0


def test_follow_gives_up_without_progress_and_at_the_deadline() -> None:
    robot = ScriptedRobot(ranges=np.full(181, 4.0))          # the wheels spin, nothing moves
    cfg = ExploreConfig(progress_timeout=2.0)
    driver, _ = _driver(robot, cfg)
    path = densify(np.array([[0.0, 0.0], [1.0, 0.0]]), 0.05)
    assert driver.follow(path, None) == "no_progress"
    # progress is checked every 10 periods, from the first check on (t = 10 dt)
    assert 2.0 + 10 * robot.dt < robot.time <= 2.0 + 20 * robot.dt + 1e-9
    robot2 = ScriptedRobot(ranges=np.full(181, 4.0))
    driver2, _ = _driver(robot2)
    driver2.motion.deadline = 1.0
    assert driver2.follow(path, None) == "time_limit"
    assert robot2.time == pytest.approx(1.0)


def test_a_collision_ends_the_step_after_the_recovery_hook() -> None:
    robot = ScriptedRobot(ranges=np.full(181, 4.0), collide_at=(3,))
    driver, calls = _driver(robot)
    path = densify(np.array([[0.0, 0.0], [1.0, 0.0]]), 0.05)
    assert driver.follow(path, None) == "collision"
    assert calls == [0] and len(robot.commands) == 4 and driver.motion.collisions == 1


def test_frontier_near_against_brute_force() -> None:
    rows = ["?" * 30] * 5 + ["." * 30] * 25          # unknown above y = 2.5 m (cells of 0.1 m)
    view = MapView.from_strings(rows, resolution=0.1)
    fc = np.argwhere(frontier_cells(view))
    centres = view.center_of(fc)
    rng = np.random.default_rng(0)
    for _ in range(50):
        target = np.array([rng.uniform(0.5, 2.5), rng.uniform(1.0, 2.9)])
        want = bool(np.min(np.hypot(*(centres - target).T)) <= 0.5)
        assert frontier_near(view, target, 0.5) is want


def _frontier_near_reference(view: MapView, target: np.ndarray, radius: float) -> bool:
    """frontier_near as it was written with whole-window arrays: the window cut out as a map
    of its own, its frontier cells (frontier_cells), the border left out, centres by the
    window map's center_of."""
    res = view.resolution
    window = frontier_window(view, target, radius)
    if window is None:
        return True
    r0, r1, c0, c1 = window
    sub = MapView(view.free[r0:r1, c0:c1], view.occupied[r0:r1, c0:c1], view.known[r0:r1, c0:c1],
                  res, (view.origin[0] + c0 * res, view.origin[1] + r0 * res))
    fc = frontier_cells(sub)
    fc[[0, -1], :] = False
    fc[:, [0, -1]] = False
    rr, cc = np.nonzero(fc)
    if len(rr) == 0:
        return False
    d = np.hypot(*(sub.center_of(np.column_stack([rr, cc])) - target).T)
    return bool(np.any(d <= radius))


@pytest.mark.parametrize("seed", range(10))
def test_frontier_near_equals_the_window_map_reference(seed: int) -> None:
    """Random maps (free, occupied and unknown blobs; obstacle surfaces; the grid's edges),
    targets inside, at the edges and outside the grid, radii down to a cell: the one-pass
    window check against the window map's frontier cells, answer for answer."""
    from scipy import ndimage

    rng = np.random.default_rng(700 + seed)
    ny, nx = int(rng.integers(5, 60)), int(rng.integers(5, 60))
    smooth = ndimage.uniform_filter(rng.random((ny, nx)), size=int(rng.integers(1, 5)))
    free = smooth < np.quantile(smooth, rng.uniform(0.3, 0.7))
    occ = ~free & (rng.random((ny, nx)) < rng.uniform(0.0, 0.5))
    res = float(rng.choice([0.05, 0.1]))
    view = MapView(free, occ, free | occ, res, (float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3))))
    answers = set()
    for _ in range(200):
        target = np.array([view.origin[0] + rng.uniform(-0.5, nx * res + 0.5),
                           view.origin[1] + rng.uniform(-0.5, ny * res + 0.5)])
        radius = float(rng.choice([res, 0.25, 0.5, 1.0]))
        want = _frontier_near_reference(view, target, radius)
        assert frontier_near(view, target, radius) is want
        answers.add(want)
    assert answers == {True, False}


def test_look_at_turns_to_the_frontier() -> None:
    robot = SimLike(box_world(4.0, 3.0, start=(1.0, 1.5, 0.0)), laser=Laser(beams=181))
    driver, _ = _driver(robot)
    # a (made-up) frontier straight behind the robot: it turns about pi - (fov/2 - 0.35)
    cells = np.array([[30, 0], [31, 0]])
    frontier = Frontier(cells, (-1.0, 0.0), None, None, math.inf)
    status = driver.look_at(frontier)
    assert status == "reached"                          # no frontier cell is left near it
    heading = driver.mapper.pose_estimate()[2]
    off = abs((math.pi - heading + math.pi) % (2 * math.pi) - math.pi)
    assert off < max(0.1, 0.5 * driver.mapper.fov - 0.35) + 0.1
    assert robot.time < (math.pi / driver.cfg.max_w) + 1.0


def test_path_ahead_is_the_rest_of_the_path() -> None:
    path = densify(np.array([[0.0, 0.0], [2.0, 0.0]]), 0.05)
    f = make_follower(path, ExploreConfig())
    np.testing.assert_array_equal(f.path_ahead, path)
    f.command(np.array([1.02, 0.01, 0.0]))
    k = int(np.argmin(np.hypot(path[:, 0] - 1.02, path[:, 1] - 0.01)))
    np.testing.assert_array_equal(f.path_ahead, path[k:])
