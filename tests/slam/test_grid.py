"""Occupancy grid: ray updates against hand-counted cells, areas, entropy, map_server output."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from _rays import ray_cells

from slamstop.errors import SlamstopError
from slamstop.io import read_map_yaml
from slamstop.slam import OccupancyGrid


def test_one_beam_clears_its_cells_and_marks_its_end() -> None:
    g = OccupancyGrid(resolution=0.1, l_occ=0.9, l_free=-0.4, l_max=4.0)
    # sensor at the centre of a cell, beam along +x, 1.0 m: 10 cells free, the 11th occupied
    g.integrate((0.05, 0.05, 0.0), np.array([1.0]), np.array([0.0]))
    r0, c0 = g.world_to_cell(np.array([[0.05, 0.05]]))[0]
    row = g.log_odds[r0]
    np.testing.assert_allclose(row[c0 : c0 + 10], -0.4)
    assert row[c0 + 10] == pytest.approx(0.9)
    # one observation (p = 0.40) is not yet free by the map_server threshold (0.196)
    assert g.free_area == 0.0 and g.occupied_area == pytest.approx(0.01)
    for _ in range(4):
        g.integrate((0.05, 0.05, 0.0), np.array([1.0]), np.array([0.0]))
    np.testing.assert_allclose(row[c0 : c0 + 10], -2.0, rtol=1e-6)
    assert row[c0 + 10] == pytest.approx(4.0)             # 4.5 clamped
    assert np.count_nonzero(g.known) == 11
    assert g.known_area == pytest.approx(11 * 0.01)
    assert g.free_area == pytest.approx(10 * 0.01)
    assert g.occupied_area == pytest.approx(0.01)
    # entropy: unknown cells 1 bit, known cells the binary entropy of their probability
    def h(p):
        return -(p * math.log2(p) + (1 - p) * math.log2(1 - p))
    n = g.log_odds.size
    expected = (n - 11) + 10 * h(1 / (1 + math.exp(2.0))) + h(1 / (1 + math.exp(-4.0)))
    assert g.entropy() == pytest.approx(expected, rel=1e-6)


def test_entropy_is_the_sum_of_binary_entropies_of_every_cell() -> None:
    """The one-pass kernel against the dense sum of -p log2 p - (1-p) log2 (1-p) over every
    cell: unknown cells, clamp values (repeated), arbitrary values of both signs, a huge one."""
    rng = np.random.default_rng(5)
    g = OccupancyGrid(resolution=0.1)
    lo = rng.uniform(-6.0, 6.0, (37, 53)).astype(np.float32)
    lo[rng.random(lo.shape) < 0.4] = 0.0
    lo[rng.random(lo.shape) < 0.2] = -4.0
    lo[rng.random(lo.shape) < 0.1] = 4.0
    lo[3, 4], lo[5, 6] = 30.0, -1e-6
    g.log_odds = lo
    expected = 0.0
    for v in lo.ravel().astype(float):
        p = 1.0 / (1.0 + math.exp(-v))
        expected += 0.0 if p in (0.0, 1.0) else -(p * math.log2(p) + (1 - p) * math.log2(1 - p))
    assert g.entropy() == pytest.approx(expected, rel=1e-12)
    assert OccupancyGrid(resolution=0.1).entropy() == 0.0   # empty: no cells


def test_max_range_beams_only_clear_and_log_odds_clamp() -> None:
    g = OccupancyGrid(resolution=0.1, l_min=-1.0, l_max=1.0)
    pose = (0.05, 0.05, math.pi / 2)
    for _ in range(10):
        g.integrate(pose, np.array([0.5, 0.5]), np.array([0.0, math.pi / 2]), np.array([True, False]))
    assert g.log_odds.max() == pytest.approx(1.0)          # 10 hits clamp at l_max
    assert g.log_odds.min() == pytest.approx(-1.0)
    assert np.count_nonzero(g.log_odds > 0) == 1          # the no-return beam marks nothing
    g2 = OccupancyGrid(resolution=0.1)
    g2.integrate(pose, np.array([0.5]), np.array([0.0]), np.array([False]))
    assert g2.occupied_area == 0.0 and np.count_nonzero(g2.known) == 6


def test_room_scan_from_the_centre_and_rebuild() -> None:
    # a square room 4 x 4 m seen with 360 beams from its centre: every wall cell the beams hit
    ang = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    r = 2.0 / np.maximum(np.abs(np.cos(ang)), np.abs(np.sin(ang)))
    g = OccupancyGrid(resolution=0.05)
    for _ in range(5):
        g.integrate((0.0, 0.0, 0.0), r, ang)
    p = g.probabilities()
    ys, xs = np.nonzero(p > 0.65)
    wx = g.origin[0] + (xs + 0.5) * 0.05
    wy = g.origin[1] + (ys + 0.5) * 0.05
    # occupied cells lie on the walls (|x| or |y| = 2 within a cell)
    assert np.all(np.abs(np.maximum(np.abs(wx), np.abs(wy)) - 2.0) < 0.06)
    # the free area is the room's, within the wall cells' width
    assert 4.0 * 4.0 * 0.85 < g.free_area < 16.0
    # rebuild from scratch gives the same grid; a second pose changes it
    g2 = OccupancyGrid(resolution=0.05)
    g2.rebuild(np.zeros((5, 3)), [r] * 5, ang)
    np.testing.assert_array_equal(g2.log_odds, g.log_odds)
    # rebuilding for other poses forgets the old ones: same scans shifted by 0.5 m, as a fresh
    # grid of those scans (not the first grid shifted: a wall exactly on a cell boundary at
    # x = 2 m lies on one at 2.5 m too, and floor(x / res) rounds the two differently)
    g2.rebuild(np.tile([0.5, 0.0, 0.0], (5, 1)), [r] * 5, ang)
    assert g2.origin[0] == pytest.approx(g.origin[0] + 0.5)
    g3 = OccupancyGrid(resolution=0.05)
    for _ in range(5):
        g3.integrate((0.5, 0.0, 0.0), r, ang)
    np.testing.assert_array_equal(g2.log_odds, g3.log_odds)
    assert np.count_nonzero(g2.log_odds != g.log_odds) < 0.01 * g.log_odds.size


def test_save_as_map_server(tmp_path: Path) -> None:
    g = OccupancyGrid(resolution=0.05)
    ang = np.linspace(-math.pi / 2, math.pi / 2, 181)
    g.integrate((1.0, 2.0, 0.0), np.full(181, 1.5), ang)
    g.save(tmp_path / "map.yaml")
    m = read_map_yaml(tmp_path / "map.yaml")
    assert m.resolution == 0.05
    np.testing.assert_allclose(m.origin[:2], g.origin)
    assert m.grid.shape == g.shape
    np.testing.assert_array_equal(m.occupied, g.occupied)
    np.testing.assert_array_equal(m.unknown, ~g.known | ((g.probabilities() >= g.free_thresh) & ~g.occupied))


def test_errors(tmp_path: Path) -> None:
    with pytest.raises(SlamstopError, match="need resolution > 0"):
        OccupancyGrid(resolution=0.0)
    with pytest.raises(SlamstopError, match=r"free_thresh < 0\.5 < occupied_thresh"):
        OccupancyGrid(occupied_thresh=0.4)
    with pytest.raises(SlamstopError, match="cannot save an empty occupancy grid"):
        OccupancyGrid().save(tmp_path / "m.yaml")
    with pytest.raises(SlamstopError, match="3 ranges but there are 2 beam angles"):
        OccupancyGrid().integrate((0, 0, 0), np.ones(3), np.zeros(2))


def _trace_reference(lo: np.ndarray, kx: int, ky: int, res: float, sx, sy, ex, ey, hit,
                     l_free: float, l_occ: float, l_min: float, l_max: float) -> None:
    """The ray update in plain Python: Bresenham from the sensor cell, cells outside the grid
    skipped, sums in double precision stored as float32 (what the kernel does)."""
    ny, nx = lo.shape
    for k, (cells, x1, y1) in enumerate(ray_cells(kx, ky, res, sx, sy, ex, ey)):
        for x, y in cells:
            if 0 <= x < nx and 0 <= y < ny:
                lo[y, x] = max(float(lo[y, x]) + l_free, l_min)
        if 0 <= x1 < nx and 0 <= y1 < ny:
            v = float(lo[y1, x1]) + (l_occ if hit[k] else l_free)
            lo[y1, x1] = min(v, l_max) if hit[k] else max(v, l_min)


def test_ray_kernel_equals_a_plain_bresenham_bit_for_bit() -> None:
    """Rays with both ends inside the grid (the kernel's fast path, by flat index) and rays
    leaving it (cell by cell, bounds checked), many through the same cells (clamping)."""
    from slamstop.slam.grid import _integrate

    rng = np.random.default_rng(5)
    n = 3000
    sx, sy = rng.uniform(-0.2, 3.2, n), rng.uniform(-0.2, 2.2, n)
    th, r = rng.uniform(-math.pi, math.pi, n), rng.uniform(0.0, 1.5, n)
    ex, ey = sx + r * np.cos(th), sy + r * np.sin(th)
    hit = rng.random(n) < 0.6
    ex[-200:], ey[-200:], hit[-200:] = 1.525, 1.025, True  # the last rays hit one cell: the upper clamp
    got = np.zeros((40, 60), dtype=np.float32)
    want = got.copy()
    # a grid whose origin is (-0.15, 0.1) m = (-3, 2) cells: the world points are shifted by it
    args = (-3, 2, 0.05, sx - 0.15, sy + 0.1, ex - 0.15, ey + 0.1, hit, -0.4, 0.9, -4.0, 4.0)
    _integrate(got, *args)
    _trace_reference(want, *args)
    inside = (sx >= 0) & (sx < 3.0) & (sy >= 0) & (sy < 2.0) & (ex >= 0) & (ex < 3.0) & (ey >= 0) & (ey < 2.0)
    assert 0.1 < inside.mean() < 0.9
    assert got.tobytes() == want.tobytes()
    assert np.any(got == -4.0) and np.any(got == 4.0)  # both clamps reached


def test_a_grid_grows_with_the_margin_around_it_or_with_tight_growth_on_the_passed_sides() -> None:
    angles = np.array([0.0])
    g = OccupancyGrid(resolution=0.05)
    g.integrate(np.array([0.0, 0.0, 0.0]), np.array([1.0]), angles)   # a 1 m ray along +x
    assert g.extent() == pytest.approx((-2.0, 3.0, -2.0, 2.0))        # the ray's box and a 2 m margin
    g.integrate(np.array([0.0, 0.0, 0.0]), np.array([4.0]), angles)   # the old box and the new, 2 m around
    assert g.extent() == pytest.approx((-4.0, 6.0, -4.0, 4.0))
    g = OccupancyGrid(resolution=0.05, tight_growth=True)
    g.integrate(np.array([0.0, 0.0, 0.0]), np.array([1.0]), angles)
    x0, x1, y0, y1 = g.extent()
    assert (x0, x1, y0, y1) == pytest.approx((-2.0, 3.0, -2.0, 2.0))
    g.integrate(np.array([0.0, 0.0, 0.0]), np.array([4.0]), angles)   # passes the +x side only
    assert g.extent() == pytest.approx((x0, 6.0, y0, y1))
    g.integrate(np.array([0.0, 0.0, np.pi / 2]), np.array([3.0]), angles)  # the +y side only
    assert g.extent() == pytest.approx((x0, 6.0, y0, 5.0))
    r, c = g.world_to_cell(np.array([[0.525, 0.025], [0.025, 2.525]])).T
    assert np.all(g.log_odds[r, c] < 0)                                  # both rays' cells, in place
