"""Robot kinematics, collisions, odometry noise and the Simulation loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamstop import ConfigError
from slamstop.sim import DiffDriveRobot, Laser, OdometryNoise, Simulation, make_world, unicycle

from _simgeom import box_world

# ----------------------------------------------------------------------------- kinematics


def test_unicycle_straight_line_is_exact():
    p = unicycle((1.0, -2.0, 0.6), 0.2, 0.0, 7.0)
    assert p == pytest.approx([1.0 + 1.4 * math.cos(0.6), -2.0 + 1.4 * math.sin(0.6), 0.6],
                              abs=1e-12)
    back = unicycle((0.0, 0.0, math.pi / 2), -0.1, 0.0, 2.0)
    assert back == pytest.approx([0.0, -0.2, math.pi / 2], abs=1e-12)


def test_unicycle_arc_stays_on_its_circle():
    v, w, th0 = 0.2, 0.5, 0.3
    rad = v / w
    # the centre of the turning circle is rad to the left of the robot
    cx, cy = 1.0 - rad * math.sin(th0), 2.0 + rad * math.cos(th0)
    for t in (0.1, 1.0, 3.0, 2 * math.pi / w):
        p = unicycle((1.0, 2.0, th0), v, w, t)
        assert math.hypot(p[0] - cx, p[1] - cy) == pytest.approx(rad, abs=1e-12)
        # position angle around the centre advances by w t; heading = th0 + w t (wrapped)
        ang = math.atan2(p[1] - cy, p[0] - cx)
        assert math.remainder(ang - (th0 - math.pi / 2) - w * t, 2 * math.pi) == \
            pytest.approx(0.0, abs=1e-12)
        assert math.remainder(p[2] - th0 - w * t, 2 * math.pi) == pytest.approx(0, abs=1e-12)
    full = unicycle((1.0, 2.0, th0), v, w, 2 * math.pi / w)
    assert full == pytest.approx([1.0, 2.0, th0], abs=1e-12)


def test_unicycle_rotation_in_place():
    p = unicycle((0.5, 0.5, 3.0), 0.0, 0.8, 1.0)
    assert p[:2] == pytest.approx([0.5, 0.5])
    assert p[2] == pytest.approx(3.8 - 2 * math.pi)
    assert -math.pi <= p[2] < math.pi


def test_robot_move_matches_the_exact_motion_in_free_space():
    world = box_world(6.0, 6.0)
    robot = DiffDriveRobot(radius=0.2)
    pose = np.array([3.0, 3.0, 0.1])
    for v, w in [(0.2, 0.0), (0.15, 0.8), (-0.1, -0.3), (0.0, 0.5)]:
        new, hit = robot.move(world, pose, v, w, 0.05)
        assert not hit
        assert new == pytest.approx(unicycle(pose, v, w, 0.05), abs=1e-12)


def test_commands_are_clamped_to_the_limits():
    world = box_world(6.0, 6.0)
    robot = DiffDriveRobot(max_v=0.2, max_w=0.8)
    new, _ = robot.move(world, (3.0, 3.0, 0.0), 5.0, -9.0, 0.5)
    assert new == pytest.approx(unicycle((3.0, 3.0, 0.0), 0.2, -0.8, 0.5), abs=1e-12)
    fast = DiffDriveRobot(max_v=1.0, max_w=2.0)
    assert fast.clamp(5.0, -9.0) == (1.0, -2.0)
    with pytest.raises(ConfigError, match="finite"):
        robot.clamp(float("nan"), 0.0)


@pytest.mark.parametrize("dt", [0.05, 2.0, 30.0])
def test_collision_stops_at_the_wall_and_never_passes(dt):
    # a thin (one cell) wall across a 4 m room at x = 2.0 .. 2.05
    world = box_world(4.0, 2.0, boxes=[(2.0, 0.0, 2.05, 2.0)], start=(1.0, 1.0, 0.0))
    robot = DiffDriveRobot(radius=0.2, max_v=0.5)
    pose = np.array([1.0, 1.0, 0.0])
    for _ in range(int(math.ceil(4.0 / (0.5 * dt))) + 1):
        pose, hit = robot.move(world, pose, 0.5, 0.0, dt)
        if hit:
            break
    assert hit
    # stopped on the line, touching the wall's face x = 2.0 within the bisection tolerance
    assert pose[1] == pytest.approx(1.0, abs=1e-12)
    assert 2.0 - 0.2 - 2e-6 <= pose[0] < 2.0 - 0.2
    # pushing again does not move it; backing off works; turning in place is always fine
    again, hit2 = robot.move(world, pose, 0.5, 0.0, dt)
    assert hit2 and again[0] == pytest.approx(pose[0], abs=1e-6) and again[0] < 1.8
    turned, hit3 = robot.move(world, pose, 0.0, 0.8, 1.0)
    assert not hit3 and turned[:2] == pytest.approx(pose[:2])
    backed, hit4 = robot.move(world, pose, -0.2, 0.0, 1.0)
    assert not hit4 and backed[0] == pytest.approx(pose[0] - 0.2, abs=1e-9)


def test_collision_on_an_arc_stays_on_the_arc():
    world = box_world(3.0, 3.0, start=(1.5, 1.5, 0.0))
    robot = DiffDriveRobot(radius=0.1, max_v=1.0, max_w=1.0)
    start = np.array([1.5, 1.5, 0.0])
    new, hit = robot.move(world, start, 1.0, 0.25, 10.0)  # radius 4 m arc: hits x = 3 wall
    assert hit
    rad = 4.0
    cx, cy = 1.5, 1.5 + rad
    assert math.hypot(new[0] - cx, new[1] - cy) == pytest.approx(rad, abs=1e-9)
    # contact: the disk touches a wall (distance 0.1 to the nearest wall line)
    gap = min(new[0], 3.0 - new[0], new[1], 3.0 - new[1])
    assert gap == pytest.approx(0.1, abs=2e-6)


def test_robot_parameter_errors():
    with pytest.raises(ConfigError, match="radius"):
        DiffDriveRobot(radius=-0.1)
    with pytest.raises(ConfigError, match="max_v"):
        DiffDriveRobot(max_v=0.0)
    with pytest.raises(ConfigError, match="max_w"):
        DiffDriveRobot(max_w=float("inf"))
    with pytest.raises(ConfigError, match="alpha3"):
        OdometryNoise(alpha3=-1.0)


# ----------------------------------------------------------------------------- odometry


def test_decompose_compose_round_trip_forward_and_backward():
    inc = np.array([[0.3, 0.1, 0.4], [-0.2, 0.05, -0.1], [0.0, 0.0, 0.7], [-0.01, 0.0, 0.0]])
    rot1, trans, rot2 = OdometryNoise.decompose(inc)
    assert trans[1] < 0 and trans[3] < 0  # driving backwards
    assert np.all(np.abs(rot1) <= math.pi / 2)
    np.testing.assert_allclose(OdometryNoise.compose(rot1, trans, rot2), inc, atol=1e-15)


def test_zero_alphas_give_exact_odometry():
    model = OdometryNoise(0.0, 0.0, 0.0, 0.0)
    rng = np.random.default_rng(0)
    inc = np.array([0.01, 0.002, 0.03])
    np.testing.assert_allclose(model.sample(inc, rng), inc, atol=1e-16)


@pytest.mark.parametrize("d", [0.01, 0.1, 0.5])
def test_single_increment_noise_grows_with_distance_as_the_model_says(d):
    model = OdometryNoise(alpha1=0.05, alpha2=0.02, alpha3=0.01, alpha4=0.001)
    rng = np.random.default_rng(42)
    n = 40000
    inc = np.tile([d, 0.0, 0.0], (n, 1))
    out = model.sample(inc, rng)
    # straight move: rot1 = rot2 = 0, so var(trans) = alpha3 d^2, var(rot_i) = alpha2 d^2
    along = out[:, 0] / np.cos(np.arctan2(out[:, 1], out[:, 0]))
    assert along.std() == pytest.approx(math.sqrt(0.01) * d, rel=0.03)
    assert out[:, 2].std() == pytest.approx(math.sqrt(2 * 0.02) * d, rel=0.03)
    # E[trans cos(rot1)] = d exp(-var(rot1) / 2) for Gaussian rot1
    assert out[:, 0].mean() == pytest.approx(d * math.exp(-0.02 * d * d / 2),
                                             abs=4 * 0.1 * d / math.sqrt(n))
    assert np.hypot(out[:, 0], out[:, 1]).mean() == pytest.approx(d, abs=4 * 0.1 * d / 200)
    # the first-order covariance agrees with the samples
    cov = model.covariance(np.array([d, 0.0, 0.0]))
    np.testing.assert_allclose(np.cov(out.T), cov, rtol=0.06, atol=1e-3 * d * d)


def test_turning_noise_and_covariance_on_an_arc():
    model = OdometryNoise(alpha1=0.05, alpha2=0.02, alpha3=0.01, alpha4=0.002)
    inc = unicycle((0, 0, 0), 0.2, 0.8, 0.5)  # a real arc increment
    rng = np.random.default_rng(9)
    out = model.sample(np.tile(inc, (60000, 1)), rng)
    rot1, trans, rot2 = (float(v) for v in OdometryNoise.decompose(inc))
    var = model.variances(inc)
    assert var == pytest.approx([0.05 * rot1**2 + 0.02 * trans**2,
                                 0.01 * trans**2 + 0.002 * (rot1**2 + rot2**2),
                                 0.05 * rot2**2 + 0.02 * trans**2])
    assert out[:, 2].var() == pytest.approx(var[0] + var[2], rel=0.03)
    np.testing.assert_allclose(np.cov(out.T), model.covariance(inc), rtol=0.08, atol=1e-7)


def test_accumulated_drift_grows_with_path_length():
    # along-track variance after N straight steps of length s: N alpha3 s^2
    model = OdometryNoise(alpha1=0.0, alpha2=0.0, alpha3=0.01, alpha4=0.0)
    rng = np.random.default_rng(3)
    s, runs = 0.01, 4000
    for n_steps in (25, 100):
        total = model.sample(np.tile([s, 0.0, 0.0], (runs, n_steps, 1)), rng)[..., 0].sum(1)
        assert total.var() == pytest.approx(n_steps * 0.01 * s * s, rel=0.07)


def test_scalar_and_vector_sampling_agree():
    model = OdometryNoise()
    inc = np.array([0.008, -0.001, 0.03])
    a = model.sample(inc, np.random.default_rng(5))
    b = model.sample(inc[None, :], np.random.default_rng(5))[0]
    np.testing.assert_allclose(a, b, atol=1e-15)


# ----------------------------------------------------------------------------- simulation


def _drive(sim: Simulation, steps: int, cmd_rng: np.random.Generator):
    odo, scans, hits = [], [], 0
    v, w = 0.2, 0.0
    for k in range(steps):
        step = sim.step(v, w)
        odo.append(step.odometry)
        if step.collided:
            hits += 1
            v, w = 0.0, 0.8
        elif k % 20 == 0:
            v, w = 0.2, float(cmd_rng.uniform(-0.6, 0.6))
        if sim.scan_due:
            scans.append(sim.scan())
    return np.array(odo), scans, hits


def test_seeded_simulations_are_identical():
    world = make_world("room", 1)
    runs = []
    for seed in (7, 7, 8):
        sim = Simulation(world, rng=np.random.default_rng(seed))
        odo, scans, _ = _drive(sim, 200, np.random.default_rng(0))
        runs.append((odo, np.array(scans), sim.pose))
    assert np.array_equal(runs[0][0], runs[1][0])
    assert np.array_equal(runs[0][1], runs[1][1])
    assert np.array_equal(runs[0][2], runs[1][2])
    assert not np.array_equal(runs[0][0], runs[2][0])


def test_noiseless_simulation_odometry_is_the_truth_and_scans_are_exact():
    world = make_world("room", 0)
    sim = Simulation(world, rng=None)
    _, scans, _ = _drive(sim, 300, np.random.default_rng(1))
    assert sim.odom_pose == pytest.approx(sim.pose, abs=1e-9)
    assert np.array_equal(sim.scan(), Laser().scan(world, sim.pose))
    assert len(scans) == 300 // 4
    assert sim.time == pytest.approx(15.0)
    assert sim.distance <= 0.2 * 15.0 + 1e-9


def test_noisy_odometry_drifts_and_never_walks_through_walls():
    world = make_world("room", 0)
    sim = Simulation(world, rng=np.random.default_rng(2))
    _, _, hits = _drive(sim, 2000, np.random.default_rng(2))
    assert hits > 0 and sim.collisions == hits
    assert np.linalg.norm(sim.odom_pose[:2] - sim.pose[:2]) > 1e-3
    assert not world.disk_collides(sim.pose[0], sim.pose[1], sim.robot.radius)


def test_scan_due_follows_the_scan_period():
    sim = Simulation(make_world("room"), dt=0.05, scan_period=0.2)
    due = []
    for _ in range(12):
        due.append(sim.scan_due)
        if sim.scan_due:
            sim.scan()
        sim.step(0.0, 0.0)
    assert due == [True, False, False, False] * 3


def test_simulation_errors():
    world = box_world(2.0, 2.0, start=(0.1, 1.0, 0.0))
    with pytest.raises(ConfigError, match="does not fit at the start pose"):
        Simulation(world)
    with pytest.raises(ConfigError, match="dt"):
        Simulation(make_world("room"), dt=0.0)
    with pytest.raises(ConfigError, match="scan_period"):
        Simulation(make_world("room"), scan_period=-1.0)
    with pytest.raises(ConfigError, match=r"rng must be a numpy\.random\.Generator"):
        Simulation(make_world("room"), rng=42)
    with pytest.raises(ConfigError, match="start pose"):
        Simulation(make_world("room"), start=(0.0, 0.0))
