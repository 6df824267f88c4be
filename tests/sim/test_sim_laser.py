"""Laser raycasting against analytic geometry, beam layout, noise, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamstop import ConfigError
from slamstop.sim import Laser, World, _kernels, make_world

from _simgeom import box_world, occupied_rects, ranges_rects


def _square_ranges(px, py, angles, w, h, max_range):
    """Distances from (px, py) inside [0, w] x [0, h] to its boundary along angles."""
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (w - px) / c, np.where(c < 0, -px / c, np.inf))
        ty = np.where(s > 0, (h - py) / s, np.where(s < 0, -py / s, np.inf))
    return np.minimum(np.minimum(tx, ty), max_range)


def test_beam_angles_span_180_degrees_ccw_from_minus_90():
    laser = Laser()
    a = laser.angles
    assert a.shape == (1500,)
    assert a[0] == -math.pi / 2
    assert a[-1] == math.pi / 2
    assert a[-1] - a[0] == pytest.approx(math.pi, abs=1e-15)
    d = np.diff(a)
    assert np.all(d > 0)
    np.testing.assert_allclose(d, math.pi / 1499, rtol=1e-9)
    assert laser.angle_increment == pytest.approx(math.pi / 1499)
    assert (laser.angle_min, laser.angle_max) == (-math.pi / 2, math.pi / 2)
    assert not a.flags.writeable


def test_360_laser_does_not_repeat_a_direction():
    a = Laser(fov_deg=360, beams=8).angles
    np.testing.assert_allclose(a, -math.pi + np.arange(8) * math.pi / 4)


def test_square_room_matches_analytic_distances():
    w, h = 4.0, 3.0
    world = box_world(w, h)
    laser = Laser(max_range=5.0)
    rng = np.random.default_rng(3)
    for _ in range(25):
        px, py = rng.uniform(0.05, w - 0.05), rng.uniform(0.05, h - 0.05)
        th = rng.uniform(-math.pi, math.pi)
        got = laser.scan(world, (px, py, th))
        want = _square_ranges(px, py, th + laser.angles, w, h, 5.0)
        np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)
    # somewhere in a 4 x 3 room some beams reach the 5 m limit only from corners; here none
    assert np.all(got < 5.0)


def test_beam_zero_points_to_the_right_of_the_robot():
    world = box_world(4.0, 2.0)
    laser = Laser(beams=3)  # -90, 0, +90 degrees
    r = laser.scan(world, (1.3, 0.4, 0.0))
    np.testing.assert_allclose(r, [0.4, 2.7, 1.6], atol=1e-12)
    r = laser.scan(world, (1.3, 0.4, math.pi / 2))  # facing +y: beam 0 looks along +x
    np.testing.assert_allclose(r, [2.7, 1.6, 1.3], atol=1e-12)


def test_max_range_reported_where_nothing_is_hit():
    world = box_world(12.0, 2.0)
    laser = Laser(max_range=5.0)
    r = laser.scan(world, (1.0, 1.0, 0.0))
    want = _square_ranges(1.0, 1.0, laser.angles, 12.0, 2.0, 5.0)
    np.testing.assert_allclose(r, want, atol=1e-9)
    assert np.sum(r == 5.0) == np.sum(want == 5.0) > 0


def test_corner_of_a_box_and_of_the_room_match_slab_intersection():
    boxes = [(1.0, 1.0, 1.6, 1.4)]
    world = box_world(4.0, 3.0, boxes=boxes)
    laser = Laser(beams=721)
    rects = [(-1, -1, 0, 4), (4, -1, 5, 4), (-1, -1, 5, 0), (-1, 3, 5, 4), *boxes]
    # looking at the box's corner (1.0, 1.0) from below-left, and into the room's corner
    for pose in [(0.503, 0.401, math.pi / 4), (3.71, 2.77, math.pi / 4),
                 (0.231, 0.187, -3 * math.pi / 4)]:
        got = laser.scan(world, pose)
        want = ranges_rects(pose[0], pose[1], pose[2] + laser.angles, rects, laser.max_range)
        np.testing.assert_allclose(got, want, atol=1e-9)
    # a beam aimed just above the box's top-left corner (1.0, 1.4) passes over the box, one
    # aimed just below it hits the box's left face
    px, py = 0.5, 0.9
    a_corner = math.atan2(0.5, 0.5)
    thin = Laser(fov_deg=1e-6, beams=2)
    a0 = a_corner + 1e-4
    over = thin.scan(world, (px, py, a0))[0]
    assert over == pytest.approx((3.0 - py) / math.sin(a0 + thin.angles[0]), abs=1e-9)
    a0 = a_corner - 1e-4
    under = thin.scan(world, (px, py, a0))[0]
    assert under == pytest.approx(0.5 / math.cos(a0 + thin.angles[0]), abs=1e-9)


def test_random_clutter_matches_brute_force_over_all_cells():
    rng = np.random.default_rng(7)
    occ = rng.random((40, 50)) < 0.08
    occ[18:22, 23:27] = False
    world = World(occ, 0.1, (-2.5, -2.0), (0.003, 0.004, 0.0))
    laser = Laser(beams=90, max_range=3.0)
    rects = occupied_rects(world)
    for th in (0.1, 1.7, -2.2):
        pose = (0.003 + 0.01 * th, 0.004, th)
        got = laser.scan(world, pose)
        want = ranges_rects(pose[0], pose[1], th + laser.angles, rects, 3.0)
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_accelerated_walk_equals_plain_walk_in_bookstore():
    world = make_world("bookstore")
    laser = Laser()
    rng = np.random.default_rng(11)
    cells = np.argwhere(world.reachable_mask(0.2))
    ox, oy = world.origin
    for k in rng.choice(len(cells), 6, replace=False):
        x, y = world.cell_center(*cells[k])
        x, y = float(x) + 0.011, float(y) - 0.007
        th = float(rng.uniform(-math.pi, math.pi))
        got = laser.scan(world, (x, y, th))
        a = th + laser.angles
        plain = np.array([_kernels.cast_plain(world.occupied, ox, oy, world.resolution, x, y,
                                              math.cos(t), math.sin(t), 5.0) for t in a])
        np.testing.assert_allclose(got, plain, atol=1e-9)


def test_pose_inside_an_obstacle_reads_zero():
    world = box_world(2.0, 2.0, boxes=[(0.5, 0.5, 1.0, 1.0)])
    assert np.all(Laser(beams=10).scan(world, (0.7, 0.7, 0.0)) == 0.0)


def test_noise_statistics():
    world = box_world(4.0, 3.0)
    laser = Laser(noise_std=0.01)
    pose = (1.237, 1.113, 0.3)
    exact = laser.scan(world, pose)
    rng = np.random.default_rng(123)
    res = np.stack([laser.scan(world, pose, rng) for _ in range(200)]) - exact
    n = res.size
    assert abs(res.mean()) < 4 * 0.01 / math.sqrt(n)
    assert res.std() == pytest.approx(0.01, rel=0.03)
    # per-beam noise is independent between beams
    corr = np.corrcoef(res[:, 100], res[:, 101])[0, 1]
    assert abs(corr) < 0.25


def test_noise_keeps_max_range_readings_and_clips():
    world = box_world(12.0, 2.0)
    laser = Laser(noise_std=0.05)
    rng = np.random.default_rng(1)
    exact = laser.scan(world, (1.0, 1.0, 0.0))
    noisy = laser.scan(world, (1.0, 1.0, 0.0), rng)
    assert np.all(noisy[exact == 5.0] == 5.0)
    assert np.all((noisy >= 0) & (noisy <= 5.0))
    assert np.any(noisy[exact < 5.0] != exact[exact < 5.0])


def test_seeded_scans_identical_and_seeds_differ():
    world = make_world("room")
    laser = Laser()
    a = laser.scan(world, world.start, np.random.default_rng(5))
    b = laser.scan(world, world.start, np.random.default_rng(5))
    c = laser.scan(world, world.start, np.random.default_rng(6))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.array_equal(laser.scan(world, world.start), laser.scan(world, world.start))


def test_endpoints_lie_on_walls():
    world = box_world(4.0, 3.0)
    laser = Laser(beams=50)
    pose = (1.5, 1.2, 0.4)
    pts = laser.endpoints(pose, laser.scan(world, pose))
    on_wall = (np.isclose(pts[:, 0], 0) | np.isclose(pts[:, 0], 4) | np.isclose(pts[:, 1], 0)
               | np.isclose(pts[:, 1], 3))
    assert on_wall.all() and len(pts) == 50


@pytest.mark.parametrize(
    "kwargs, match",
    [({"fov_deg": 0}, "fov_deg"), ({"fov_deg": 400}, "fov_deg"), ({"beams": 1}, "beams"),
     ({"beams": 2.5}, "beams"), ({"max_range": -1.0}, "max_range"),
     ({"noise_std": -0.1}, "noise_std"), ({"max_range": float("inf")}, "max_range")],
)
def test_bad_laser_parameters(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        Laser(**kwargs)


def test_bad_pose_shape():
    with pytest.raises(ConfigError, match=r"pose must be \(x, y, theta\)"):
        Laser().scan(make_world("room"), (0.0, 0.0))
