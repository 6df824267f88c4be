"""ActiveSlamAgent: blacklisting with a stuck robot, protocol checks, a seeded room exploration."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from _fakes import ScriptedRobot

from slamstop.errors import ConfigError
from slamstop.explore import ActiveSlamAgent, ExploreConfig, RobotInterface
from slamstop.stopping import StepRecord


def StuckRobot() -> ScriptedRobot:
    """Wheels spin, the robot never moves; its laser sees a 2 m half-disk with two open gaps
    (dense beams: a cell is free only after several rays crossed it, log-odds)."""
    r = np.full(1441, 2.0)
    r[120:480] = 5.0
    r[968:1328] = 5.0
    return ScriptedRobot(ranges=r)


def test_failed_goals_are_blacklisted_and_not_chosen_again() -> None:
    robot = StuckRobot()
    cfg = ExploreConfig(progress_timeout=5.0, blacklist_retry_steps=1000)
    agent = ActiveSlamAgent(robot, cfg, beam_step=1)
    before: list[np.ndarray] = []
    for _ in range(4):
        before.append(agent.blacklist.points.copy())
        rec = agent.step()
        assert isinstance(rec, StepRecord)
    goals = [o for o in agent.outcomes if o.goal is not None]
    assert len(goals) >= 2
    for k, o in enumerate(agent.outcomes):
        if o.goal is None:
            continue
        bl = before[k]
        # the chosen goal was not near any goal blacklisted before the step
        if len(bl):
            assert np.min(np.hypot(*(bl - np.array(o.goal)).T)) >= cfg.blacklist_radius
        # a goal that failed (the robot cannot move) is blacklisted by its step
        if o.status in ("no_progress", "timeout", "blocked", "unexplored"):
            after = before[k + 1] if k + 1 < len(before) else agent.blacklist.points
            assert any(np.allclose(p, o.goal) for p in after)
    assert any(o.status == "no_progress" for o in agent.outcomes)
    # velocity limits were respected throughout
    cmds = np.array(robot.commands)
    assert np.all(np.abs(cmds[:, 0]) <= 0.2 + 1e-12) and np.all(np.abs(cmds[:, 1]) <= 0.8 + 1e-12)
    # one record per step, increasing steps and times
    assert [r.step for r in agent.records] == list(range(4))
    assert all(a.time_s <= b.time_s for a, b in itertools.pairwise(agent.records))


def test_blacklist_is_cleared_for_a_retry_when_every_frontier_failed() -> None:
    cfg = ExploreConfig(progress_timeout=3.0, blacklist_retry_steps=4)
    agent = ActiveSlamAgent(StuckRobot(), cfg, beam_step=1)
    sizes = []
    for _ in range(9):
        agent.step()
        sizes.append(len(agent.blacklist))
    drops = [k for k in range(1, len(sizes)) if sizes[k] < sizes[k - 1]]
    assert drops, sizes                    # the blacklist was cleared (and goals retried)
    assert all(b - a >= cfg.blacklist_retry_steps for a, b in itertools.pairwise(drops))
    assert all(o.kind == "frontier" for o in agent.outcomes if o.goal is not None)


def test_robot_must_implement_the_protocol() -> None:
    assert isinstance(StuckRobot(), RobotInterface)
    with pytest.raises(ConfigError, match="RobotInterface"):
        ActiveSlamAgent(object())  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="beam_step"):
        ActiveSlamAgent(StuckRobot(), beam_step=0)
    agent = ActiveSlamAgent(StuckRobot())
    with pytest.raises(ConfigError, match="max_time"):
        agent.run(0.0)


@pytest.mark.parametrize("name, value, match", [
    ("robot_radius", 0.0, "robot_radius"), ("min_frontier_cells", 0, "min_frontier_cells"),
    ("min_overlap", 1.5, "min_overlap"), ("inflation_margin", -1.0, "inflation_margin"),
    ("plan_horizon", -1.0, "plan_horizon"), ("plan_horizon", float("nan"), "plan_horizon"),
])
def test_config_errors(name: str, value: float, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        ExploreConfig(**{name: value})


def test_room_exploration_is_reproducible_and_covers_the_room() -> None:
    from slamstop.bench.run import run_exploration

    a = run_exploration("room", seed=3, max_time=60.0)
    b = run_exploration("room", seed=3, max_time=60.0)
    ra = [r.to_dict() for r in a.records]
    rb = [r.to_dict() for r in b.records]
    assert ra == rb
    assert np.array_equal(a.agent.slam.graph.poses, b.agent.slam.graph.poses)
    assert np.array_equal(a.agent.grid.log_odds, b.agent.grid.log_odds)
    assert a.sim.collisions == 0
    final = a.records[-1].truth
    assert final["coverage"] >= 0.95
    assert final["ate_rmse_m"] < 0.05
    assert a.records[-1].time_s == pytest.approx(60.0)
    # another seed gives another run
    c = run_exploration("room", seed=4, max_time=20.0)
    assert [r.to_dict() for r in c.records] != ra[: len(c.records)]


def test_an_exploration_with_a_planning_horizon_plans_in_windows_and_covers_a_floor() -> None:
    """A 16 x 12 m generated office with a 4 m horizon: most steps are planned in the window
    (their costmap is ``inf`` far from the robot), some over the whole map when the window
    holds no frontier, and the floor is explored all the same (the runs are deterministic)."""
    from slamstop.bench.run import run_exploration
    from slamstop.explore import planner as planner_mod

    kinds: list[str] = []
    raw = planner_mod.Planner._plan_window

    def spy(self, view, start, cfg):  # type: ignore[no-untyped-def]
        plan, whole = raw(self, view, start, cfg)
        kinds.append("window" if plan is not None else "whole")
        if plan is not None:
            r0, r1, c0, c1 = self.horizon_box(view, start, cfg)
            outside = np.ones(view.shape, dtype=bool)
            outside[r0:r1, c0:c1] = False
            assert not np.isfinite(plan.costmap.cost[outside]).any()
            assert all(t.frontier.goal_cost * view.resolution <= cfg.plan_horizon for t in plan.targets)
        return plan, whole

    cfg = ExploreConfig(plan_horizon=4.0)
    planner_mod.Planner._plan_window = spy  # type: ignore[method-assign]
    try:
        a = run_exploration("office:size=16x12,seed=1", seed=0, max_time=600.0, config=cfg, truth_every_step=False)
    finally:
        planner_mod.Planner._plan_window = raw  # type: ignore[method-assign]
    assert kinds.count("window") > 10 and "whole" in kinds
    # (74.4 % at 600 s; 98.6 % without the horizon. The route decides: with simulator seeds 0-3
    # 74-99 %, and 81-97 % before the loop search's confirmation of corrections; the low ones
    # are the per-metre ranking's loop-closing detours, docs/slam.md "Tenth round")
    assert a.sim.collisions == 0 and a.truth()["coverage"] >= 0.7
    b = run_exploration("office:size=16x12,seed=1", seed=0, max_time=60.0, config=cfg, truth_every_step=False)
    n = len(b.records) - 1  # (b's last step is cut by its time limit)
    assert n > 5 and [r.to_dict() for r in b.records[:n]] == [r.to_dict() for r in a.records[:n]]


def _wall_grid():
    res = 0.05
    occ = np.zeros((60, 60), dtype=bool)
    occ[:, 40] = True  # a wall at x = 2.0 .. 2.05
    occ[10, 10:20] = True  # and a short one at y = 0.5 .. 0.55
    return occ, res


def _brute_clearance(occ, res, px, py):
    rc = np.argwhere(occ)
    lo = rc[:, ::-1] * res  # (x0, y0) of each occupied square
    dx = np.maximum(np.maximum(lo[:, 0] - px, px - lo[:, 0] - res), 0.0)
    dy = np.maximum(np.maximum(lo[:, 1] - py, py - lo[:, 1] - res), 0.0)
    return float(np.min(np.hypot(dx, dy)))


def test_clearance_is_the_distance_to_the_nearest_occupied_square() -> None:
    from slamstop.explore.driver import _clearance

    occ, res = _wall_grid()
    rng = np.random.default_rng(1)
    for _ in range(300):
        x, y = rng.uniform(0.0, 3.0), rng.uniform(0.0, 3.0)
        want = min(_brute_clearance(occ, res, x, y), 0.3)
        assert _clearance(occ, 0.0, 0.0, res, x, y, 0.3) == pytest.approx(want, abs=1e-12)
    assert _clearance(occ, 0.0, 0.0, res, 2.02, 1.0, 0.3) == 0.0  # inside the wall


def test_safety_stop_on_arcs_against_brute_force() -> None:
    from slamstop.explore.driver import _arc_unsafe

    occ, res = _wall_grid()

    def brute(x, y, th, v, w, horizon=0.25, radius=0.22):
        limit = min(radius, _brute_clearance(occ, res, x, y) - 1e-3)
        for k in range(1, int(math.ceil(horizon / 0.05)) + 1):
            s = math.copysign(0.05 * k, v)
            if abs(w) < 1e-6:
                px, py = x + s * math.cos(th), y + s * math.sin(th)
            else:
                r = v / w
                px = x + r * (math.sin(th + s / r) - math.sin(th))
                py = y - r * (math.cos(th + s / r) - math.cos(th))
            if _brute_clearance(occ, res, px, py) < limit:
                return True
        return False

    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(400):
        x, y, th = rng.uniform(1.2, 1.95), rng.uniform(0.2, 2.5), rng.uniform(-math.pi, math.pi)
        v = rng.uniform(0.05, 0.2) * rng.choice([1.0, -1.0])
        w = rng.choice([0.0, rng.uniform(-0.8, 0.8)])
        want = brute(x, y, th, v, w)
        assert _arc_unsafe(occ, 0.0, 0.0, res, x, y, th, v, w, 0.25, 0.22) == want
        seen.add(want)
    assert seen == {True, False}


def test_safety_stop_near_a_wall_allows_away_and_along_but_not_nearer() -> None:
    from slamstop.explore.driver import _arc_unsafe

    occ, res = _wall_grid()
    x, y = 1.85, 1.5  # 0.15 m from the wall's face at x = 2.0: already inside 0.22 m

    def unsafe(th, v=0.2, w=0.0):
        return bool(_arc_unsafe(occ, 0.0, 0.0, res, x, y, th, v, w, 0.25, 0.22))

    assert unsafe(0.0)  # straight at the wall
    assert unsafe(0.5)  # obliquely at it
    assert not unsafe(math.pi)  # straight away from it
    assert not unsafe(math.pi / 2)  # along it
    assert not unsafe(-math.pi / 2)
    assert unsafe(math.pi, v=-0.05)  # backing into it
    assert not unsafe(0.0, v=-0.05)  # backing away from it
    # far from everything, nothing is unsafe; 0.30 m ahead of the wall, driving at it is
    assert not bool(_arc_unsafe(occ, 0.0, 0.0, res, 1.0, 1.5, 0.0, 0.2, 0.0, 0.25, 0.22))
    assert bool(_arc_unsafe(occ, 0.0, 0.0, res, 1.70, 1.5, 0.0, 0.2, 0.0, 0.25, 0.22))


def _two_rooms(door: float, res: float = 0.05):
    """Two 3 x 3 m rooms side by side (x in [0, 3] and [3.1, 6.1]), one door of width ``door``
    in the wall between them; the robot starts in the left room."""
    from slamstop.sim import World

    n_x, n_y = int(round(6.3 / res)), int(round(3.2 / res))
    occ = np.zeros((n_y, n_x), dtype=bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    wall = slice(int(round(3.1 / res)), int(round(3.2 / res)))
    occ[:, wall] = True
    lo, hi = int(round((1.6 - door / 2) / res)), int(round((1.6 + door / 2) / res))
    occ[lo:hi, wall] = False
    return World(occ, res, (0.0, 0.0), start=(1.0, 1.6, 0.0), name="two rooms")


def test_a_door_too_narrow_for_the_margin_is_passed_without_it() -> None:
    """No frontier is reachable keeping the safety margin: the step plans and drives without it,
    through the door, and the next steps use the margin again."""
    from slamstop.bench.run import run_exploration
    from slamstop.explore.maps import MapView, costmap

    cfg = ExploreConfig(safety_margin=0.3)  # lethal 0.535 m from a cell centre: the 0.8 m door is
    world = _two_rooms(0.8)                 # closed with the margin, open (0.235 m) without it
    view = MapView(~world.occupied, world.occupied, np.ones_like(world.occupied), world.resolution, world.origin)
    door = world.cell_of(3.15, 1.6)
    assert not np.isfinite(costmap(view, cfg).cost[door])
    assert np.isfinite(costmap(view, ExploreConfig(safety_margin=0.0)).cost[door])

    res = run_exploration(world, seed=0, max_time=30.0, config=cfg)
    outcomes = res.agent.outcomes
    margins = [o.safety_margin for o in outcomes if o.kind != "recovery"]
    assert 0.0 in margins and 0.3 in margins
    assert res.sim.collisions == 0
    assert np.array(res.robot.scan_truth)[:, 0].max() > 3.4  # it went through the door
    # a relaxed step is followed by steps with the margin (it is per step, not sticky)
    k = margins.index(0.0)
    assert 0.3 in margins[k + 1:]


def test_backing_up_stops_before_a_mapped_obstacle_behind() -> None:
    """After a turn on the spot has mapped the wall behind the robot, the recovery back-up
    (blind: the laser sees 180 degrees ahead) stops short of it instead of hitting it."""
    from slamstop.bench.run import SimRobot
    from slamstop.sim import Simulation

    world = _two_rooms(0.8)
    # 0.27 m from the left wall's face (x = 0.1), facing it; the wall is mapped by the first scan
    sim = Simulation(world.with_start((0.37, 1.6, math.pi)), rng=np.random.default_rng(0))
    robot = SimRobot(sim)
    agent = ActiveSlamAgent(robot, ExploreConfig())
    turned = 0.0
    while turned < math.pi:  # turn around: the wall is now behind
        agent.motion.control(0.0, 0.8)
        turned += 0.8 * sim.dt
    x0 = sim.pose[0]
    cfg = agent.cfg
    assert cfg.recovery_backup > 0.1  # unchecked, it would back 0.15 m into the wall 0.07 m away
    agent.recovery.backup()
    assert sim.collisions == 0
    assert 0.0 <= x0 - sim.pose[0] < 0.07 - cfg.safety_margin + 0.01


def test_the_protocol_includes_the_control_period() -> None:
    class Bare:
        """StuckRobot's members but dt."""

        time = 0.0
        angles = np.zeros(3)
        max_range = 5.0
        scan_due = True

        def step(self, v: float, w: float) -> tuple[np.ndarray, bool]:
            return np.zeros(3), False

        def scan(self) -> np.ndarray:
            return np.ones(3)

    assert not isinstance(Bare(), RobotInterface)
    with pytest.raises(ConfigError, match="RobotInterface"):
        ActiveSlamAgent(Bare())  # type: ignore[arg-type]


def test_the_agent_state_is_that_of_its_parts() -> None:
    from slamstop.stopping import Monitor

    agent = ActiveSlamAgent(StuckRobot(), ExploreConfig(progress_timeout=2.0), beam_step=1)
    agent.step()
    assert agent.slam is agent.mapper.slam and agent.grid is agent.mapper.grid
    assert agent.view is agent.mapper.view and agent.blacklist is agent.planner.blacklist
    assert agent.records is agent.emitter.records and len(agent.records) == len(agent.outcomes) == 1
    assert agent.scan_times == agent.mapper.scan_times and agent.collisions == agent.motion.collisions == 0
    np.testing.assert_array_equal(agent.pose_estimate(), agent.mapper.pose_estimate())
    assert agent.monitor is None
    m = Monitor(["frontiers"])
    agent.monitor = m
    agent.step()
    assert agent.emitter.monitor is m and m.records_seen == 1
