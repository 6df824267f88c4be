"""Summed occupancy grids (``OccupancyGrid(summed=True)``): integer sums against a plain
Bresenham count, independence of the order of the scans, exact erasing, growth, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _rays import ray_cells

from slamstop.errors import SlamstopError
from slamstop.slam import OccupancyGrid
from slamstop.slam.grid import SUM_QUANTUM

ANGLES = np.linspace(-math.pi / 2, math.pi / 2, 91)


def _scans(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses in a 6 m square, 0.1-5 m ranges (5 % without a finite range), 80 % returns."""
    rng = np.random.default_rng(seed)
    P = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), rng.uniform(-math.pi, math.pi, n)])
    R = rng.uniform(0.1, 5.0, (n, len(ANGLES)))
    R[rng.random(R.shape) < 0.05] = np.inf
    return P, R, rng.random(R.shape) < 0.8


def _count_reference(g: OccupancyGrid, P: np.ndarray, R: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Plain Python: every ray's Bresenham cells from the sensor cell get -400 (l_free = -0.4 in
    units of 0.001), its end cell +900 for a return, else -400; cells outside the grid skipped."""
    ny, nx = g.shape
    out = np.zeros((ny, nx), dtype=np.int64)
    ok = np.isfinite(R) & (R > 0)
    th = P[:, 2:3] + ANGLES[None, :]
    sx, sy = np.broadcast_to(P[:, :1], R.shape)[ok], np.broadcast_to(P[:, 1:2], R.shape)[ok]
    ex, ey = (P[:, :1] + R * np.cos(th))[ok], (P[:, 1:2] + R * np.sin(th))[ok]
    for (cells, x1, y1), hit in zip(ray_cells(*g._lattice(), g.resolution, sx, sy, ex, ey),
                                    H[ok], strict=True):
        for x, y in cells:
            if 0 <= x < nx and 0 <= y < ny:
                out[y, x] -= 400
        if 0 <= x1 < nx and 0 <= y1 < ny:
            out[y1, x1] += 900 if hit else -400
    return out


def _empty_like(g: OccupancyGrid) -> OccupancyGrid:
    """An empty summed grid with ``g``'s frame (origin and shape)."""
    e = OccupancyGrid(resolution=g.resolution, summed=True)
    e.origin = g.origin.copy()
    e.log_odds = np.zeros_like(g.log_odds)
    e.sums = np.zeros_like(g.sums)
    return e


def test_sums_and_log_odds_equal_a_plain_count() -> None:
    P, R, H = _scans(40, 1)
    P[20:30, 0] += 8.0  # beyond the first scans' grid and its margin
    P[30:], R[30:], H[30:] = P[30], R[30], True  # ten times the same scan: its ends clamp at l_max
    g = OccupancyGrid(resolution=0.05, summed=True)
    g.integrate_many(P[:20], R[:20], ANGLES, H[:20])
    ref = _empty_like(g)  # rays that leave the grid (bounds checked cell by cell) as well as inside ones
    g.integrate_many(P[20:], R[20:], ANGLES, H[20:])  # grows the grid: the sums move with it
    want = _count_reference(g, P, R, H)
    np.testing.assert_array_equal(g.sums, want)
    np.testing.assert_array_equal(g.log_odds, np.clip(want * SUM_QUANTUM, -4.0, 4.0).astype(np.float32))
    assert np.any(g.log_odds == 4.0) and np.any(g.log_odds == -4.0)  # both clamps reached
    assert ref.shape != g.shape


def test_the_sums_do_not_depend_on_the_order_and_erasing_is_exact() -> None:
    P, R, H = _scans(60, 2)
    g = OccupancyGrid(resolution=0.05, summed=True)
    g.integrate_many(P, R, ANGLES, H)
    perm = np.random.default_rng(0).permutation(len(P))
    shuffled = _empty_like(g)
    for k in perm:  # one scan at a time, in another order
        shuffled.integrate_many(P[k:k + 1], R[k:k + 1], ANGLES, H[k:k + 1])
    assert shuffled.log_odds.tobytes() == g.log_odds.tobytes()
    # a clamped grid does depend on the order (the reason the summed grid exists)
    a, b = OccupancyGrid(resolution=0.05), OccupancyGrid(resolution=0.05)
    a.integrate_many(P, R, ANGLES, H)
    b.integrate_many(P[::-1], R[::-1], ANGLES, H[::-1])
    assert a.shape == b.shape and a.log_odds.tobytes() != b.log_odds.tobytes()
    # erase 15 scans, then move 10 others: equal to drawing the rest (at the new poses) from scratch
    g.erase_many(P[:15], R[:15], ANGLES, H[:15])
    Q = P.copy()
    Q[15:25, :2] += 0.3
    Q[15:25, 2] += 0.05
    g.erase_many(P[15:25], R[15:25], ANGLES, H[15:25])
    g.integrate_many(Q[15:25], R[15:25], ANGLES, H[15:25])
    fresh = _empty_like(g)
    fresh.integrate_many(Q[15:], R[15:], ANGLES, H[15:])
    np.testing.assert_array_equal(g.sums, fresh.sums)
    assert g.log_odds.tobytes() == fresh.log_odds.tobytes()
    g.erase_many(Q[15:], R[15:], ANGLES, H[15:])
    assert not g.sums.any() and not g.log_odds.any() and g.known_area == 0.0


def test_a_summed_grid_reads_like_a_clamped_one_where_nothing_clamps() -> None:
    """One scan: no cell is updated often enough to clamp, so both kinds give the same map."""
    P, R, H = _scans(1, 3)
    s, c = OccupancyGrid(resolution=0.05, summed=True), OccupancyGrid(resolution=0.05)
    s.integrate_many(P, R, ANGLES, H)
    c.integrate_many(P, R, ANGLES, H)
    np.testing.assert_allclose(s.log_odds, c.log_odds, atol=1e-6)
    assert np.array_equal(s.known, c.known) and np.array_equal(s.occupied, c.occupied)


def test_summed_grid_errors() -> None:
    with pytest.raises(SlamstopError, match=r"multiples of 0\.001"):
        OccupancyGrid(summed=True, l_occ=0.85432)
    with pytest.raises(SlamstopError, match="only a grid with summed=True can erase"):
        OccupancyGrid().erase_many(np.zeros((1, 3)), np.ones((1, 2)), np.zeros(2))
    g = OccupancyGrid(summed=True)
    g.integrate_many(np.zeros((1, 3)), np.ones((1, 2)), np.array([0.0, 1.0]))
    with pytest.raises(SlamstopError, match="summed grid moves scans with erase_many"):
        g.redraw(g.tiles_of(np.array([[0.0, 0.0, 1.0, 1.0]])), np.zeros((1, 3)), np.ones((1, 2)),
                 np.array([0.0, 1.0]))


def test_a_scan_drawn_before_a_growth_is_erased_after_it_exactly() -> None:
    """The start pose (0, 0) lies on a cell boundary. Its cell must not depend on the grid's
    origin, which a growth moves from -12.6 to -16.95 m (float values of whole cells at 5 cm).
    Otherwise a scan drawn before the growth and erased after it leaves a residue, and the grid
    grown in steps differs from both scans drawn at once in its final frame."""
    angles = np.linspace(-0.3, 0.3, 61)
    a = (np.array([[0.0, 0.0, -np.pi / 2]]), np.full((1, 61), 10.6))   # reaches y = -10.6: origin -12.6
    b = (np.array([[0.0, -5.0, -np.pi / 2]]), np.full((1, 61), 9.95))  # reaches -14.95: origin -16.95
    g = OccupancyGrid(resolution=0.05, summed=True, tight_growth=True)
    g.integrate_many(a[0], a[1], angles)
    first = g.origin.copy()
    g.integrate_many(b[0], b[1], angles)
    assert first[1] == pytest.approx(-12.6) and g.origin[1] == pytest.approx(-16.95)

    def fresh(*scans: tuple[np.ndarray, np.ndarray]) -> OccupancyGrid:
        ref = OccupancyGrid(resolution=0.05, summed=True)
        ref.origin, ref.log_odds, ref.sums = g.origin.copy(), np.zeros_like(g.log_odds), np.zeros_like(g.sums)
        for p, r in scans:
            ref.integrate_many(p, r, angles)
        assert ref.shape == g.shape  # (no growth: the same frame)
        return ref

    assert np.array_equal(g.sums, fresh(a, b).sums)
    g.erase_many(a[0], a[1], angles)
    assert np.array_equal(g.sums, fresh(b).sums) and np.array_equal(g.log_odds, fresh(b).log_odds)
    g.erase_many(b[0], b[1], angles)
    assert not g.sums.any()


def test_an_origin_off_the_cell_lattice_is_refused() -> None:
    g = OccupancyGrid(resolution=0.05, summed=True)
    g.integrate_many(np.zeros((1, 3)), np.ones((1, 3)), np.array([-0.1, 0.0, 0.1]))
    g.origin = g.origin + 0.01
    with pytest.raises(SlamstopError, match=r"not on its 0\.05 m cell lattice"):
        g.integrate_many(np.zeros((1, 3)), np.ones((1, 3)), np.array([-0.1, 0.0, 0.1]))
