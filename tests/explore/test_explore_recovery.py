"""Recovery: back-up length from the protocol's dt, turn on the spot, escape from a lethal cell."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _fakes import ScriptedRobot, SimLike, box_world

from slamstop.explore import ExploreConfig
from slamstop.explore.driver import Motion, nearest_safe_turn
from slamstop.explore.mapper import Mapper
from slamstop.explore.maps import costmap
from slamstop.explore.planner import cell_of
from slamstop.explore.recovery import Recovery
from slamstop.sim import Laser, World


def _recovery(robot: ScriptedRobot | SimLike, cfg: ExploreConfig | None = None) -> Recovery:
    cfg = cfg or ExploreConfig()
    return Recovery(Motion(robot, Mapper(robot, beam_step=1), cfg), cfg)


@pytest.mark.parametrize("dt", [0.05, 0.1])
def test_backup_reverses_recovery_backup_metres_at_5_cm_per_s(dt: float) -> None:
    robot = ScriptedRobot(ranges=np.full(181, 4.0), dt=dt)     # nothing mapped behind
    rec = _recovery(robot, ExploreConfig(recovery_backup=0.15))
    rec.backup()
    assert robot.commands == [(-0.05, 0.0)] * math.ceil(0.15 / 0.05 / dt)
    assert rec.motion.collisions == 0


def test_backup_stops_at_a_collision_and_at_the_deadline() -> None:
    robot = ScriptedRobot(ranges=np.full(181, 4.0), collide_at=(2,))
    rec = _recovery(robot)
    rec.backup()
    assert len(robot.commands) == 3 and rec.motion.collisions == 0   # back-ups do not count
    robot2 = ScriptedRobot(ranges=np.full(181, 4.0))
    rec2 = _recovery(robot2)
    rec2.motion.deadline = 0.1
    rec2.backup()
    assert len(robot2.commands) == 2


def test_turn_covers_what_the_laser_has_not_seen() -> None:
    robot = ScriptedRobot()
    rec = _recovery(robot)
    assert rec.turn() == "turned"
    cfg = rec.cfg
    seconds = (2 * math.pi - math.pi + 0.3) / cfg.max_w       # fov = pi
    assert robot.commands == [(0.0, cfg.max_w)] * math.ceil(seconds / robot.dt - 1e-9)
    robot2 = ScriptedRobot()
    rec2 = _recovery(robot2)
    rec2.motion.deadline = 0.0
    assert rec2.turn() == "time_limit" and robot2.commands == []
    robot3 = ScriptedRobot(collide_at=(4,))
    rec3 = _recovery(robot3)
    assert rec3.turn() == "collision"
    assert rec3.motion.collisions == 1
    assert robot3.commands[:5] == [(0.0, rec3.cfg.max_w)] * 5
    assert set(robot3.commands[5:]) == {(-0.05, 0.0)}        # then it backed up


def test_escape_drives_out_of_a_lethal_cell() -> None:
    # 12 cm from the wall at x = 0.1: inside the lethal zone (0.2 + 0.02 + 0.035 m)
    robot = SimLike(box_world(3.0, 3.0, start=(0.32, 1.5, 0.0)), laser=Laser(fov_deg=360.0, beams=360))
    rec = _recovery(robot)
    view = rec.mapper.view
    pose = rec.mapper.pose_estimate()
    cm = costmap(view, rec.cfg)
    start = cell_of(view, pose)
    assert not np.isfinite(cm.cost[start])
    out = rec.escape(view, cm, start, pose)
    assert out is not None and out[0] == "escaped"
    goal = out[1]
    assert goal is not None and cm.preferred[cell_of(view, np.array(goal))]
    # the nearest preferred cell is within the goal tolerance here: escaped where it stands
    p = rec.mapper.pose_estimate()
    assert math.hypot(goal[0] - p[0], goal[1] - p[1]) <= rec.cfg.goal_tolerance
    assert robot.sim.collisions == 0
    # nowhere preferred to go: no motion at all
    robot2 = ScriptedRobot(ranges=np.full(181, 0.3))
    rec2 = _recovery(robot2)
    view2 = rec2.mapper.view
    cm2 = costmap(view2, rec2.cfg)
    assert not cm2.preferred.any()
    assert rec2.escape(view2, cm2, cell_of(view2, np.zeros(3)), np.zeros(3)) is None
    assert robot2.commands == []


def test_escape_ends_outside_the_lethal_zone() -> None:
    # the nearest preferred cell is within the follower's goal tolerance (0.2 m): the escape
    # must still drive until the robot's cell is no longer lethal (else no path starts there
    # and the next step escapes again, for ever)
    robot = SimLike(box_world(3.0, 3.0, start=(0.32, 1.5, 0.0)), laser=Laser(fov_deg=360.0, beams=360))
    rec = _recovery(robot)
    view = rec.mapper.view
    cm = costmap(view, rec.cfg)
    pose = rec.mapper.pose_estimate()
    out = rec.escape(view, cm, cell_of(view, pose), pose)
    assert out is not None and out[0] == "escaped"
    p = rec.mapper.pose_estimate()
    assert np.isfinite(cm.cost[cell_of(view, p)])
    assert p[0] - pose[0] > 0.0 and robot.sim.collisions == 0


def _passage_world() -> World:
    """A 3 x 3 m box with a 0.6 m passage (x 1.2-1.8 m, y 0.1-1.6 m) open to the north."""
    w = box_world(3.0, 3.0)
    occ = w.occupied.copy()
    res = w.resolution
    rows = slice(int(round(0.1 / res)), int(round(1.6 / res)))
    occ[rows, int(round(1.1 / res)):int(round(1.2 / res))] = True
    occ[rows, int(round(1.8 / res)):int(round(1.9 / res))] = True
    return World(occ, res, (0.0, 0.0), start=(1.585, 0.8, math.pi / 2 - 0.05), name="passage")


def test_escape_from_a_passage_turns_to_a_safe_heading_instead_of_dithering() -> None:
    # 0.215 m from the east wall (lethal), heading 3 degrees towards it: the way north is
    # refused by the safety stop (it leads nearer the wall); turning by the sign of the
    # follower's w (near zero, flipping every period) left the robot dithering on the spot
    robot = SimLike(_passage_world(), laser=Laser(fov_deg=360.0, beams=720))
    rec = _recovery(robot)
    view = rec.mapper.view
    cm = costmap(view, rec.cfg)
    pose = rec.mapper.pose_estimate()
    start = cell_of(view, pose)
    assert not np.isfinite(cm.cost[start])
    assert rec.motion.unsafe(pose, 0.1, 0.0)
    assert nearest_safe_turn(view, pose, 0.05, rec.cfg, prefer=-1.0) == 1.0   # north is safe
    out = rec.escape(view, cm, start, pose)
    assert out is not None and out[0] == "escaped"
    p = rec.mapper.pose_estimate()
    assert np.isfinite(cm.cost[cell_of(view, p)]) and robot.sim.collisions == 0
    assert math.hypot(p[0] - pose[0], p[1] - pose[1]) > 0.05


def test_a_refused_command_goes_straight_on_or_turns_to_the_nearest_safe_heading() -> None:
    robot = SimLike(_passage_world(), laser=Laser(fov_deg=360.0, beams=720))
    rec = _recovery(robot)
    motion, view, cfg = rec.motion, rec.mapper.view, rec.cfg
    pose = rec.mapper.pose_estimate()
    # brute force over the same headings: which side is safe first, nearest first
    offsets = [s * k * 0.05 for k in range(1, 63) for s in (1.0, -1.0)]
    safe = [d for d in offsets if not motion.unsafe(pose + np.array([0.0, 0.0, d]), 0.05, 0.0)]
    assert safe and nearest_safe_turn(view, pose, 0.05, cfg, prefer=1.0) == math.copysign(1.0, safe[0])
    # straight on is refused here: a turn at >= 0.3 rad/s that way, whatever w's sign
    assert motion.unsafe(pose, 0.1, 0.0)
    for w in (-0.01, 0.01, -0.5):
        v2, w2 = motion.safe_command(pose, 0.1, w)
        assert v2 == 0.0 and abs(w2) == max(abs(w), 0.3)
        assert w2 * nearest_safe_turn(view, pose, 0.05, cfg, prefer=w) > 0
    # from the safe heading found: a refused arc becomes the straight drive, a safe one stays
    turned = pose + np.array([0.0, 0.0, safe[0]])
    assert not motion.unsafe(turned, 0.1, 0.0)
    bad = next(w for w in (-0.8, 0.8) if motion.unsafe(turned, 0.1, w))
    assert motion.safe_command(turned, 0.1, bad) == (0.1, 0.0)
    assert motion.safe_command(turned, 0.1, 0.0) == (0.1, 0.0)
    assert motion.safe_command(turned, 0.0, 0.7) == (0.0, 0.7)     # turning on the spot is never refused
