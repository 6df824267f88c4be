"""ActiveSlamAgent: blacklisting with a stuck robot, protocol checks, a seeded room exploration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamstop.errors import ConfigError
from slamstop.explore import ActiveSlamAgent, ExploreConfig, RobotInterface
from slamstop.stopping import StepRecord


class StuckRobot:
    """Wheels spin, the robot never moves; its laser sees a 2 m half-disk with two open gaps."""

    def __init__(self) -> None:
        self.t = 0.0
        self.dt = 0.05
        # dense beams: a cell is free only after several rays crossed it (log-odds)
        self._angles = np.linspace(-math.pi / 2, math.pi / 2, 1441)
        r = np.full(1441, 2.0)
        r[120:480] = 5.0
        r[968:1328] = 5.0
        self._ranges = r
        self.commands: list[tuple[float, float]] = []

    @property
    def time(self) -> float:
        return self.t

    @property
    def angles(self) -> np.ndarray:
        return self._angles

    @property
    def max_range(self) -> float:
        return 5.0

    @property
    def scan_due(self) -> bool:
        return True

    def step(self, v: float, w: float) -> tuple[np.ndarray, bool]:
        self.commands.append((v, w))
        self.t += self.dt
        return np.zeros(3), False

    def scan(self) -> np.ndarray:
        return self._ranges.copy()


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
    assert all(a.time_s <= b.time_s for a, b in zip(agent.records, agent.records[1:]))


def test_blacklist_is_cleared_for_a_retry_when_every_frontier_failed() -> None:
    cfg = ExploreConfig(progress_timeout=3.0, blacklist_retry_steps=4)
    agent = ActiveSlamAgent(StuckRobot(), cfg, beam_step=1)
    sizes = []
    for _ in range(9):
        agent.step()
        sizes.append(len(agent.blacklist))
    drops = [k for k in range(1, len(sizes)) if sizes[k] < sizes[k - 1]]
    assert drops, sizes                    # the blacklist was cleared (and goals retried)
    assert all(b - a >= cfg.blacklist_retry_steps for a, b in zip(drops, drops[1:]))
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


def test_safety_stop_on_arcs_against_brute_force() -> None:
    from slamstop.explore.agent import _arc_unsafe

    res = 0.05
    occ = np.zeros((60, 60), dtype=bool)
    occ[:, 40] = True  # a wall at x = 2.0 .. 2.05
    rc = np.argwhere(occ)
    centres = np.column_stack([(rc[:, 1] + 0.5) * res, (rc[:, 0] + 0.5) * res])

    def brute(x, y, th, v, w, horizon=0.25, radius=0.22):
        def near(px, py):
            return bool(np.any(np.hypot(centres[:, 0] - px, centres[:, 1] - py) < radius))
        if near(x, y):
            return False
        for k in range(1, int(math.ceil(horizon / 0.05)) + 1):
            s = 0.05 * k
            if abs(w) < 1e-6:
                px, py = x + s * math.cos(th), y + s * math.sin(th)
            else:
                r = v / w
                px = x + r * (math.sin(th + s / r) - math.sin(th))
                py = y - r * (math.cos(th + s / r) - math.cos(th))
            if near(px, py):
                return True
        return False

    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(300):
        x, y, th = rng.uniform(1.2, 1.9), rng.uniform(0.5, 2.5), rng.uniform(-math.pi, math.pi)
        v, w = rng.uniform(0.05, 0.2), rng.choice([0.0, rng.uniform(-0.8, 0.8)])
        want = brute(x, y, th, v, w)
        assert _arc_unsafe(occ, 0.0, 0.0, res, x, y, th, v, w, 0.25, 0.22) == want
        seen.add(want)
    assert seen == {True, False}
