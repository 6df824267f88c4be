"""Correlative scan matcher: recovers known offsets, exact branch and bound, covariance."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from slamstop.errors import SlamstopError
from slamstop.graph.se2 import compose
from slamstop.sim import Laser, make_world
from slamstop.slam import CorrelativeScanMatcher, covariance_in_body_frame, decimate_points, scan_to_points
from slamstop.slam.scanmatch import transform_points

sys.path.insert(0, str(Path(__file__).parent))
from _worlds import corner_room, corridor, raycast


def _sim_pair(world_name: str, p0, offset, seed=0):
    world = make_world(world_name)
    laser = Laser()  # the paper's laser: 180 deg, 1500 beams, 5 m, 1 cm noise
    rng = np.random.default_rng(seed)
    p1 = compose(np.asarray(p0, float), np.asarray(offset, float))
    r0 = laser.scan(world, p0, rng)
    r1 = laser.scan(world, p1, rng)
    ref = transform_points(decimate_points(scan_to_points(r0, laser.angles, r0 < laser.max_range), 0.03), p0)
    q = decimate_points(scan_to_points(r1, laser.angles, r1 < laser.max_range), 0.05)
    return ref, q, p1


@pytest.mark.parametrize(
    "offset",
    [
        (0.15, -0.10, 0.0),
        (0.0, 0.0, math.radians(6.0)),
        (-0.12, 0.18, math.radians(-4.0)),
        (0.21, 0.05, math.radians(8.5)),
    ],
)
def test_recovers_known_offsets_on_simulated_scans(offset) -> None:
    p0 = np.array([-5.0, -2.0, 0.3])
    ref, q, p1 = _sim_pair("house", p0, offset)
    m = CorrelativeScanMatcher().match(ref, q, p0, window_xy=0.3, window_theta=math.radians(10.0))
    assert m is not None
    assert np.hypot(*(m.pose[:2] - p1[:2])) < 0.02
    assert abs(math.remainder(m.pose[2] - p1[2], 2 * math.pi)) < math.radians(0.5)
    assert m.score > 0.6
    # the guess was |offset| away: the match did move by it
    assert np.hypot(*(m.pose[:2] - p0[:2])) == pytest.approx(np.hypot(*(p1[:2] - p0[:2])), abs=0.02)


def _exhaustive(matcher, ref, q, p0, window_xy, window_theta, exclude=None, lattice_xy=None, angles=None):
    """Best lattice pose by trying every shift and angle, in plain numpy (``exclude``: (pose,
    radius): skip the shifts less than ``radius`` from the pose along both axes; ``lattice_xy``:
    the window the matcher's lattice was laid out for, if larger; ``angles``: (theta, n): only
    the angles within n steps of theta)."""
    res = matcher.resolution
    w = int(math.ceil(window_xy / res))
    w_lat = max(w, int(math.ceil((lattice_xy or 0.0) / res)))
    na = int(math.ceil(window_theta / matcher.angle_resolution))
    H = matcher._levels_for(w_lat, 2 * na + 1, len(q), ref, q)
    ox, oy, hi, _, _ = matcher._lattice(ref, q, p0, np.arange(-na, na + 1) * matcher.angle_resolution, w_lat, H)
    lo = np.array([ox, oy])                      # the matcher's lattice origin
    grid = matcher._lookup_grid(ref, ox, oy, hi)
    best = (-1.0, None)
    for da in np.arange(-na, na + 1) * matcher.angle_resolution:
        th = p0[2] + da
        if angles is not None and abs(th - angles[0]) > (angles[1] + 0.5) * matcher.angle_resolution:
            continue
        wx = p0[0] + np.cos(th) * q[:, 0] - np.sin(th) * q[:, 1]
        wy = p0[1] + np.sin(th) * q[:, 0] + np.cos(th) * q[:, 1]
        ix = np.floor((wx - lo[0]) / res).astype(int)
        iy = np.floor((wy - lo[1]) / res).astype(int)
        for sx in range(-w, w + 1):
            for sy in range(-w, w + 1):
                if exclude is not None and max(abs(p0[0] + sx * res - exclude[0][0]),
                                               abs(p0[1] + sy * res - exclude[0][1])) < exclude[1] - 1e-9:
                    continue
                i, j = ix + sx, iy + sy
                ok = (i >= 0) & (i < grid.shape[0]) & (j >= 0) & (j < grid.shape[1])
                s = grid[i[ok], j[ok]].sum() / len(q)
                if s > best[0] + 1e-9:
                    best = (s, (p0[0] + sx * res, p0[1] + sy * res, th))
    return best


@pytest.mark.parametrize("case", ["house", "corridor"])
def test_branch_and_bound_equals_exhaustive_search(case) -> None:
    if case == "house":
        p0 = np.array([-5.0, -2.0, 0.0])
        ref, q, _ = _sim_pair("house", p0, (0.07, -0.05, math.radians(2.0)), seed=4)
        matcher = CorrelativeScanMatcher(resolution=0.03, angle_resolution=math.radians(1.0))
        wxy, wth = 0.2, math.radians(4.0)
    else:
        # the query reaches past the reference's extent: coarse blocks start outside the grid
        rng = np.random.default_rng(0)
        ang = np.linspace(-np.pi / 2, np.pi / 2, 181)
        p0 = np.array([0.0, 0.0, 0.1])
        p1 = np.array([0.12, -0.07, 0.1 + math.radians(4)])
        r0 = raycast(corridor(), p0, ang, 5.0) + rng.normal(0, 0.01, 181)
        r1 = raycast(corridor(), p1, ang, 5.0) + rng.normal(0, 0.01, 181)
        ref = transform_points(scan_to_points(r0, ang, r0 < 4.99), p0)
        q = scan_to_points(r1, ang, r1 < 4.99)
        matcher = CorrelativeScanMatcher(angle_resolution=math.radians(1.0))
        wxy, wth = 0.3, math.radians(6.0)
    m = matcher.match(ref, q, p0, window_xy=wxy, window_theta=wth, refine=False)
    best = _exhaustive(matcher, ref, q, p0, wxy, wth)
    assert m.score == pytest.approx(best[0], rel=1e-5)
    np.testing.assert_allclose(m.pose, best[1], atol=1e-9)


@pytest.mark.parametrize("radius", [0.05, 0.12])
def test_alias_search_equals_exhaustive_search_away_from_the_optimum(radius) -> None:
    p0 = np.array([-5.0, -2.0, 0.0])
    ref, q, _ = _sim_pair("house", p0, (0.07, -0.05, math.radians(2.0)), seed=4)
    matcher = CorrelativeScanMatcher(resolution=0.03, angle_resolution=math.radians(1.0))
    wxy, wth = 0.2, math.radians(4.0)
    best = _exhaustive(matcher, ref, q, p0, wxy, wth)
    second = _exhaustive(matcher, ref, q, p0, wxy, wth, exclude=(np.asarray(best[1]), radius))
    assert 0 < second[0] < best[0]
    assert max(abs(second[1][0] - best[1][0]), abs(second[1][1] - best[1][1])) >= radius - 1e-9
    m = matcher.match(ref, q, p0, window_xy=wxy, window_theta=wth, refine=False, alias_radius=radius)
    assert m is not None and m.score == pytest.approx(best[0], rel=1e-5)
    assert m.alt_score == pytest.approx(second[0], rel=1e-5)
    # a floor above the runner-up: nothing (0); no radius: not searched
    m = matcher.match(ref, q, p0, window_xy=wxy, window_theta=wth, refine=False, alias_radius=radius,
                      alias_fraction=(second[0] + 1e-3) / best[0])
    assert m is not None and m.alt_score == 0.0
    assert matcher.match(ref, q, p0, window_xy=wxy, window_theta=wth, refine=False).alt_score == 0.0


def _posts(period: float) -> np.ndarray:
    """A wall along x with square posts every ``period`` m in front of it (perceptual aliasing:
    the place looks the same one period further along), and a plain far wall."""
    segs = [(-10.0, 1.0, 10.0, 1.0), (-10.0, -1.5, 10.0, -1.5)]
    for x in np.arange(-10.0, 10.0, period):
        segs += [(x, 0.9, x + 0.1, 0.9), (x, 0.8, x + 0.1, 0.8), (x, 0.8, x, 0.9), (x + 0.1, 0.8, x + 0.1, 0.9)]
    return np.array(segs, dtype=float)


def test_alias_search_sees_the_second_peak_of_an_aliased_place() -> None:
    """Posts every 0.6 m: the pose one period away scores nearly as well as the true one; a
    room with structure in every direction has no such second peak."""
    ang = np.linspace(-math.pi / 2, math.pi / 2, 361)
    rng = np.random.default_rng(1)
    matcher = CorrelativeScanMatcher()
    ratios = {}
    for name, segs, pose in (("posts", _posts(0.6), (0.03, 0.0, math.pi / 2)),
                             ("room", corner_room(), (0.0, 0.0, 0.3))):
        r0 = raycast(segs, pose, ang, 8.0)
        r1 = raycast(segs, pose, ang, 8.0) + rng.normal(0.0, 0.01, len(ang))
        ref = transform_points(scan_to_points(r0, ang, r0 < 8.0), pose)
        q = decimate_points(scan_to_points(r1, ang, r1 < 7.99), 0.05)
        m = matcher.match(ref, q, np.asarray(pose, float), window_xy=1.0, window_theta=math.radians(5.0),
                          alias_radius=0.2)
        assert m is not None and np.hypot(*(m.pose[:2] - np.asarray(pose[:2]))) < 0.03
        ratios[name] = m.alt_score / m.score
    assert ratios["posts"] > 0.8      # measured 0.85: the posts at the ends of the view differ
    assert ratios["room"] < 0.6       # measured 0.52: the flank of the one peak, 0.2 m away


def test_alias_window_sees_a_second_peak_outside_a_small_window() -> None:
    """Posts every 0.6 m, matched in a ±0.2 m window: the next post's peak is outside it, so the
    runner-up search of the window alone misses it; with ``alias_window`` = 1 m it is found
    (exhaustive search over the larger window at the optimum's angle and two steps either side,
    away from the optimum). The match itself is the same either way."""
    ang = np.linspace(-math.pi / 2, math.pi / 2, 361)
    rng = np.random.default_rng(1)
    segs, pose = _posts(0.6), np.array([0.03, 0.0, math.pi / 2])
    r0 = raycast(segs, pose, ang, 8.0)
    r1 = raycast(segs, pose, ang, 8.0) + rng.normal(0.0, 0.01, len(ang))
    ref = transform_points(scan_to_points(r0, ang, r0 < 8.0), pose)
    q = decimate_points(scan_to_points(r1, ang, r1 < 7.99), 0.05)
    matcher = CorrelativeScanMatcher(resolution=0.04, angle_resolution=math.radians(1.0))
    wth = math.radians(3.0)
    kw = dict(window_xy=0.2, window_theta=wth, refine=False, alias_radius=0.2)
    small = matcher.match(ref, q, pose, **kw)
    wide = matcher.match(ref, q, pose, **kw, alias_window=1.0)
    assert small is not None and wide is not None
    # the same optimum (the larger lattice may move the lookup grid's origin: within a cell)
    assert np.abs(small.pose[:2] - wide.pose[:2]).max() <= matcher.resolution + 1e-9
    assert small.alt_score / small.score < 0.8
    assert wide.alt_score / wide.score > 0.8
    best = _exhaustive(matcher, ref, q, pose, 0.2, wth, lattice_xy=1.0)
    assert best[0] == pytest.approx(wide.score, rel=1e-5)
    np.testing.assert_allclose(best[1], wide.pose, atol=1e-9)
    second = _exhaustive(matcher, ref, q, pose, 1.0, wth, exclude=(np.asarray(best[1]), 0.2),
                         angles=(best[1][2], 2))
    assert max(abs(second[1][0] - best[1][0]), abs(second[1][1] - best[1][1])) > 0.4   # the next post
    assert wide.alt_score == pytest.approx(second[0], rel=1e-5)


def _match_static(segments, pose, rng):
    ang = np.linspace(-math.pi / 2, math.pi / 2, 361)
    r0 = raycast(segments, pose, ang, 5.0)
    r1 = raycast(segments, pose, ang, 5.0) + rng.normal(0.0, 0.01, len(ang))
    ref = transform_points(scan_to_points(r0, ang, r0 < 5.0), pose)
    q = decimate_points(scan_to_points(r1, ang, r1 < 4.99), 0.05)
    return CorrelativeScanMatcher().match(ref, q, np.asarray(pose, float) + np.array([0.05, -0.04, 0.02]))


def test_covariance_is_large_along_a_corridor_and_small_in_a_corner() -> None:
    rng = np.random.default_rng(1)
    pose = (0.0, 0.0, 0.0)
    corr = _match_static(corridor(), pose, rng)
    corn = _match_static(corner_room(), pose, rng)
    s_corr = np.sqrt(np.linalg.eigvalsh(corr.covariance[:2, :2]))
    s_corn = np.sqrt(np.linalg.eigvalsh(corn.covariance[:2, :2]))
    # corridor along x: x is unobservable, y is observed
    assert math.sqrt(corr.covariance[0, 0]) > 5 * math.sqrt(corr.covariance[1, 1])
    assert s_corr[-1] > 5 * s_corn[-1]
    assert s_corn[-1] < 0.02 and corn.covariance[2, 2] < math.radians(1.0) ** 2
    # more structure: the corner's translational information dominates in every direction
    info_corn = np.linalg.inv(corn.covariance[:2, :2])
    info_corr = np.linalg.inv(corr.covariance[:2, :2])
    assert np.all(np.linalg.eigvalsh(info_corn - info_corr) > 0)
    # across the corridor the match is as good as in the corner
    assert corr.covariance[1, 1] < 4 * corn.covariance[1, 1]


def test_covariance_follows_the_corridor_direction() -> None:
    rng = np.random.default_rng(2)
    th = math.radians(30.0)
    c, s = math.cos(th), math.sin(th)
    segs = corridor()
    R = np.array([[c, -s], [s, c]])
    rot = np.column_stack([segs[:, 0:2] @ R.T, segs[:, 2:4] @ R.T])
    m = _match_static(rot, (0.0, 0.0, th), rng)
    _, v = np.linalg.eigh(m.covariance[:2, :2])
    major = v[:, -1]
    assert abs(major @ [c, s]) > 0.99
    # in the body frame of the matched pose, the corridor is the x axis again
    body = covariance_in_body_frame(m.covariance, m.pose[2])
    assert body[0, 0] > 25 * body[1, 1]


def test_no_points_or_no_overlap_gives_none_and_bad_settings_raise() -> None:
    m = CorrelativeScanMatcher()
    assert m.match(np.zeros((0, 2)), np.ones((3, 2)), np.zeros(3)) is None
    assert m.match(np.ones((3, 2)), np.zeros((0, 2)), np.zeros(3)) is None
    far = np.array([[100.0, 100.0], [100.5, 100.0]])
    assert m.match(far, np.array([[1.0, 0.0], [1.0, 0.5]]), np.zeros(3), min_score=0.1) is None
    with pytest.raises(SlamstopError, match="must be positive"):
        CorrelativeScanMatcher(resolution=0.0)
    with pytest.raises(SlamstopError, match="point_correlation >= 1"):
        CorrelativeScanMatcher(point_correlation=0.5)


def test_decimation_keeps_one_point_per_cell() -> None:
    pts = np.array([[0.01, 0.01], [0.02, 0.03], [0.06, 0.01], [0.07, 0.02], [-0.01, 0.0]])
    out = decimate_points(pts, 0.05)
    np.testing.assert_allclose(out, [[0.01, 0.01], [0.06, 0.01], [-0.01, 0.0]])


def test_decimation_keeps_cells_whose_hashed_keys_collided() -> None:
    # cells (-1, -1) and (1, 1): -73856093 ^ -19349663 == 73856093 ^ 19349663, so the hashed
    # keys used before session 19 kept only the first of these two points
    pts = np.array([[-0.03, -0.03], [0.06, 0.06], [0.07, 0.08]])
    np.testing.assert_allclose(decimate_points(pts, 0.05), pts[:2])


def test_covariance_is_conservative_against_the_empirical_spread() -> None:
    # 25 noisy scans from random offsets of a known pose in the simulated house: the spread
    # of the matched poses must not exceed the predicted standard deviations (the matcher may
    # be conservative, it must not be overconfident)
    rng = np.random.default_rng(0)
    world, laser = make_world("house"), Laser()
    p0 = np.array([-5.0, -2.0, 0.3])
    r0 = laser.scan(world, p0, None)
    ref = transform_points(decimate_points(scan_to_points(r0, laser.angles, r0 < 5.0), 0.03), p0)
    err, sig = [], []
    for _ in range(25):
        p1 = compose(p0, np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05)]))
        r1 = laser.scan(world, p1, rng)
        q = decimate_points(scan_to_points(r1, laser.angles, r1 < 5.0), 0.05)
        m = CorrelativeScanMatcher().match(ref, q, p0, 0.3, math.radians(8.0))
        e = m.pose - p1
        e[2] = math.remainder(e[2], 2 * math.pi)
        err.append(e)
        sig.append(np.sqrt(np.diag(m.covariance)))
    rms = np.sqrt(np.mean(np.array(err) ** 2, axis=0))
    predicted = np.mean(sig, axis=0)
    assert np.all(rms < predicted)
    # ... and within an order of magnitude (no absurd inflation): 7x in sigma today
    assert np.all(predicted < 15 * rms + 1e-3)


def test_buckets_equal_a_stable_argsort_of_the_bucket_keys() -> None:
    from slamstop.slam.scanmatch import _buckets

    rng = np.random.default_rng(0)
    for n in (1, 7, 300, 5000):
        ref = rng.uniform(-3.0, 7.0, (n, 2))
        ref[: n // 3] = ref[0]  # repeated points keep their input order
        lo, gate = ref.min(axis=0), 0.12
        b = np.floor((ref - lo) / gate).astype(np.int64)
        nbx, nby = int(b[:, 0].max()) + 1, int(b[:, 1].max()) + 1
        key = b[:, 0] * nby + b[:, 1]
        order = np.argsort(key, kind="stable")
        starts = np.searchsorted(key[order], np.arange(nbx * nby + 1))
        got = _buckets(ref, float(lo[0]), float(lo[1]), gate)
        assert got[2:] == (nbx, nby)
        assert np.array_equal(got[0], order) and np.array_equal(got[1], starts)


def test_stamp_grid_is_the_max_of_the_kernels_placed_at_the_points() -> None:
    from slamstop.slam.scanmatch import _stamp_grid

    rng = np.random.default_rng(3)
    kernels = rng.uniform(0.0, 1.0, (16, 7, 7)).astype(np.float32)
    nx, ny, r = 23, 17, 3
    cx = rng.integers(-5, nx + 5, 200)  # some windows hang over the borders or lie outside
    cy = rng.integers(-5, ny + 5, 200)
    sub = rng.integers(0, 16, 200)
    want = np.zeros((nx + 2 * 8, ny + 2 * 8), dtype=np.float32)  # padded: 8 > r + 5
    for x, y, k in zip(cx, cy, sub, strict=True):
        win = want[x + 8 - r: x + 8 + r + 1, y + 8 - r: y + 8 + r + 1]
        np.maximum(win, kernels[k], out=win)
    got = _stamp_grid(cx, cy, sub, nx, ny, kernels)
    assert got.dtype == np.float32 and np.array_equal(got, want[8:-8, 8:-8])


@pytest.mark.parametrize("shape", [(37, 23), (1, 9), (16, 16), (5, 1)])
def test_the_branch_and_bounds_levels_are_block_maxima(shape: tuple[int, int]) -> None:
    """Level h of the pyramid holds the max over the 2^h x 2^h block starting at each cell,
    cut at the grid's edge: against the brute-force max of every block."""
    from slamstop.slam.scanmatch import _pyramid

    g = np.random.default_rng(3).random(shape).astype(np.float32)
    n_levels = 6
    pyr = _pyramid(g, n_levels)
    assert pyr.shape == (n_levels + 1, *shape) and pyr.dtype == np.float32
    for h in range(n_levels + 1):
        b = 1 << h
        want = np.array([[g[i:i + b, j:j + b].max() for j in range(shape[1])] for i in range(shape[0])])
        np.testing.assert_array_equal(pyr[h], want)
