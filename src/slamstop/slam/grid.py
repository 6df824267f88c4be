"""Occupancy grid: log-odds ray updates from scans at (optimised) poses.

Every beam clears the cells it traverses (Bresenham line from the sensor cell) with
``l_free`` and, when it is a real return, marks its end cell with ``l_occ``; log-odds are
clamped to [``l_min``, ``l_max``]. Max-range readings (no return) only clear. The grid grows
as scans arrive; :meth:`OccupancyGrid.rebuild` recomputes it from scratch for a new set of
poses (done after each optimisation of the pose graph).

Layout follows ``nav_msgs/OccupancyGrid`` and :mod:`slamstop.io.mapserver`: ``log_odds[row,
col]``, row = y index (row 0 at the smallest y), col = x index; cell (row, col) covers
``x in [ox + col*res, ox + (col+1)*res)``, ``y in [oy + row*res, oy + (row+1)*res)``.

Statistics: a cell is *known* once any ray touched it (log-odds != 0), *occupied* when its
probability exceeds ``occupied_thresh`` and *free* below ``free_thresh``. Map entropy is the
Shannon entropy in bits summed over the cells of the grid's current extent,
``H = -Σ p log2 p + (1-p) log2 (1-p)`` (an unknown cell contributes 1 bit).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numba as nb
import numpy as np

from ..errors import SlamstopError

#: The largest occupancy grid (float32 log-odds) built, in bytes: 2 GiB.
MAX_GRID_BYTES = 2 * 2**30
#: :meth:`OccupancyGrid.redraw` works on square tiles of ``2**TILE_SHIFT`` cells (32: 1.6 m at 5 cm).
TILE_SHIFT = 5
#: the unit of a summed grid's integer sums (log-odds): ``OccupancyGrid(summed=True)``.
SUM_QUANTUM = 1e-3

__all__ = ["SUM_QUANTUM", "OccupancyGrid", "ray_boxes"]


@nb.njit(cache=True, inline="always")
def _line(x0: int, y0: int, x1: int, y1: int) -> tuple[int, int, int, int, int]:
    """Bresenham's state for the line from cell (x0, y0) to (x1, y1): ``dx, dy, stx, sty, err``."""
    dx = abs(x1 - x0)
    dy = -abs(y1 - y0)
    return dx, dy, 1 if x0 < x1 else -1, 1 if y0 < y1 else -1, dx + dy


@nb.njit(cache=True, inline="always")
def _advance(err: int, dx: int, dy: int) -> tuple[bool, bool, int]:
    """One Bresenham step: whether x moves, whether y moves, and the new error term."""
    e2 = 2 * err
    mx, my = e2 >= dy, e2 <= dx
    if mx:
        err += dy
    if my:
        err += dx
    return mx, my, err


@nb.njit(cache=True)
def _clear_line(lo: np.ndarray, x0: int, y0: int, x1: int, y1: int, l_free: float, l_min: float,
                tiles: np.ndarray, shift: int) -> None:
    """Add ``l_free`` (clamped at ``l_min``) to the cells of the Bresenham line from (x0, y0) to
    (x1, y1), its end excluded, that lie in the grid and in a tile ``(row >> shift, col >> shift)``
    set in ``tiles``."""
    ny, nx = lo.shape
    dx, dy, stx, sty, err = _line(x0, y0, x1, y1)
    x, y = x0, y0
    while x != x1 or y != y1:
        if 0 <= x < nx and 0 <= y < ny and tiles[y >> shift, x >> shift]:
            v = lo[y, x] + l_free
            lo[y, x] = l_min if v < l_min else v
        mx, my, err = _advance(err, dx, dy)
        if mx:
            x += stx
        if my:
            y += sty


@nb.njit(cache=True)
def _mark_end(lo: np.ndarray, x1: int, y1: int, hit: bool, l_free: float, l_occ: float, l_min: float,
              l_max: float) -> None:
    """The end cell of a ray (in the grid): ``l_occ`` for a return, else ``l_free``, clamped."""
    if hit:
        v = lo[y1, x1] + l_occ
        lo[y1, x1] = l_max if v > l_max else v
    else:
        v = lo[y1, x1] + l_free
        lo[y1, x1] = l_min if v < l_min else v


@nb.njit(cache=True)
def _integrate(
    lo: np.ndarray, kx: int, ky: int, res: float, sx: np.ndarray, sy: np.ndarray, ex: np.ndarray, ey: np.ndarray,
    hit: np.ndarray, l_free: float, l_occ: float, l_min: float, l_max: float,
) -> None:
    ny, nx = lo.shape
    flat = lo.reshape(-1)
    every = np.ones((1, 1), dtype=np.uint8)  # one tile holding every cell (row, col >> 62 = 0)
    for k in range(sx.shape[0]):
        x0 = int(math.floor(sx[k] / res)) - kx  # (the world's cell lattice: see _lattice)
        y0 = int(math.floor(sy[k] / res)) - ky
        x1 = int(math.floor(ex[k] / res)) - kx
        y1 = int(math.floor(ey[k] / res)) - ky
        if 0 <= x0 < nx and 0 <= y0 < ny and 0 <= x1 < nx and 0 <= y1 < ny:
            # both ends inside: so is every cell of the line (in their bounding box); the
            # same cells in the same order as _clear_line, by their flat index
            dx, dy, stx, sty, err = _line(x0, y0, x1, y1)
            x, y = x0, y0
            i = y0 * nx + x0
            step_y = sty * nx
            while x != x1 or y != y1:
                v = flat[i] + l_free
                flat[i] = l_min if v < l_min else v
                mx, my, err = _advance(err, dx, dy)
                if mx:
                    x += stx
                    i += stx
                if my:
                    y += sty
                    i += step_y
        else:
            _clear_line(lo, x0, y0, x1, y1, l_free, l_min, every, 62)
        if 0 <= x1 < nx and 0 <= y1 < ny:
            _mark_end(lo, x1, y1, hit[k], l_free, l_occ, l_min, l_max)


@nb.njit(cache=True)
def _integrate_within(
    lo: np.ndarray, kx: int, ky: int, res: float, sx: np.ndarray, sy: np.ndarray, ex: np.ndarray, ey: np.ndarray,
    hit: np.ndarray, l_free: float, l_occ: float, l_min: float, l_max: float, tiles: np.ndarray, shift: int,
) -> None:
    """:func:`_integrate` restricted to the cells whose tile ``(row >> shift, col >> shift)`` is
    set in ``tiles``: each of those cells gets the same updates in the same order. A ray whose
    box of cells meets no such tile is skipped (a summed-area table of ``tiles``)."""
    ny, nx = lo.shape
    ty, tx = tiles.shape
    sat = np.zeros((ty + 1, tx + 1), dtype=np.int64)
    for i in range(ty):
        for j in range(tx):
            sat[i + 1, j + 1] = sat[i, j + 1] + sat[i + 1, j] - sat[i, j] + (1 if tiles[i, j] else 0)
    for k in range(sx.shape[0]):
        x0 = int(math.floor(sx[k] / res)) - kx  # (the world's cell lattice: see _lattice)
        y0 = int(math.floor(sy[k] / res)) - ky
        x1 = int(math.floor(ex[k] / res)) - kx
        y1 = int(math.floor(ey[k] / res)) - ky
        a0 = max(min(x0, x1), 0) >> shift
        a1 = min(max(x0, x1), nx - 1) >> shift
        b0 = max(min(y0, y1), 0) >> shift
        b1 = min(max(y0, y1), ny - 1) >> shift
        if a0 > a1 or b0 > b1 or sat[b1 + 1, a1 + 1] - sat[b0, a1 + 1] - sat[b1 + 1, a0] + sat[b0, a0] == 0:
            continue
        _clear_line(lo, x0, y0, x1, y1, l_free, l_min, tiles, shift)
        if 0 <= x1 < nx and 0 <= y1 < ny and tiles[y1 >> shift, x1 >> shift]:
            _mark_end(lo, x1, y1, hit[k], l_free, l_occ, l_min, l_max)


@nb.njit(cache=True)
def _sum(
    lo: np.ndarray, acc: np.ndarray, kx: int, ky: int, res: float, sx: np.ndarray, sy: np.ndarray,
    ex: np.ndarray, ey: np.ndarray, hit: np.ndarray, q_free: int, q_occ: int, quantum: float, l_min: float,
    l_max: float,
) -> None:
    """The rays of :func:`_integrate` into a summed grid: every traversed cell's sum ``acc``
    gains ``q_free`` and the end cell ``q_occ`` (a return) or ``q_free`` (integers, in units of
    ``quantum``), and each changed cell's log-odds become ``clamp(acc * quantum)``. Integer sums
    do not depend on the order of the rays, and negated increments undo a draw exactly."""
    ny, nx = lo.shape
    flo, fa = lo.reshape(-1), acc.reshape(-1)
    for k in range(sx.shape[0]):
        x0 = int(math.floor(sx[k] / res)) - kx  # (the world's cell lattice: see _lattice)
        y0 = int(math.floor(sy[k] / res)) - ky
        x1 = int(math.floor(ex[k] / res)) - kx
        y1 = int(math.floor(ey[k] / res)) - ky
        inside = 0 <= x0 < nx and 0 <= y0 < ny and 0 <= x1 < nx and 0 <= y1 < ny
        dx, dy, stx, sty, err = _line(x0, y0, x1, y1)
        x, y = x0, y0
        while x != x1 or y != y1:  # the cells of _clear_line (bounds checked unless both ends are inside)
            if inside or (0 <= x < nx and 0 <= y < ny):
                i = y * nx + x
                a = fa[i] + q_free
                fa[i] = a
                v = a * quantum
                flo[i] = l_min if v < l_min else (l_max if v > l_max else v)
            mx, my, err = _advance(err, dx, dy)
            if mx:
                x += stx
            if my:
                y += sty
        if 0 <= x1 < nx and 0 <= y1 < ny:
            i = y1 * nx + x1
            a = fa[i] + (q_occ if hit[k] else q_free)
            fa[i] = a
            v = a * quantum
            flo[i] = l_min if v < l_min else (l_max if v > l_max else v)


@nb.njit(cache=True)
def _entropy_nats(lo: np.ndarray) -> tuple[float, int]:
    """The binary entropies (nats) of the known cells' occupancy, summed from their log-odds,
    and the number of unknown cells (log-odds 0; 1 bit each, left out of the sum). With
    ``a = |l|`` and ``q = exp(-a)``: ``H = log(1 + q) + a q / (1 + q)``, exact for every ``l``
    (no clipping of p). Most known cells hold a clamp value, so the last cell's value and
    entropy are reused for an equal one."""
    ny, nx = lo.shape
    total = 0.0
    unknown = 0
    last, h_last = 0.0, 0.0
    for r in range(ny):
        for c in range(nx):
            v = lo[r, c]
            if v == 0.0:
                unknown += 1
                continue
            if v != last:
                a = abs(np.float64(v))  # (float64 arithmetic for float32 grids)
                q = math.exp(-a)
                h_last = math.log1p(q) + a * q / (1.0 + q)
                last = v
            total += h_last
    return total, unknown


def ray_boxes(poses: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """``(n, 4)`` world boxes ``[x_min, y_min, x_max, y_max]`` of the rays of scan ``k`` taken at
    ``poses[k]`` (the sensor position and every end of a finite, positive range: the rays
    :meth:`OccupancyGrid.integrate_many` draws); a scan without such a ray has an empty box
    (``x_min > x_max``)."""
    P = np.asarray(poses, dtype=float).reshape(-1, 3)
    R = np.asarray(ranges, dtype=float).reshape(len(P), -1)
    th = P[:, 2:3] + np.asarray(angles, dtype=float).reshape(1, -1)
    ok = np.isfinite(R) & (R > 0)
    with np.errstate(invalid="ignore"):
        ex = np.where(ok, P[:, 0:1] + R * np.cos(th), np.nan)
        ey = np.where(ok, P[:, 1:2] + R * np.sin(th), np.nan)
    out = np.empty((len(P), 4))
    some = ok.any(axis=1)
    out[~some] = (np.inf, np.inf, -np.inf, -np.inf)
    if some.any():
        e_x, e_y, p = ex[some], ey[some], P[some]
        out[some] = np.column_stack([np.minimum(np.nanmin(e_x, axis=1), p[:, 0]),
                                     np.minimum(np.nanmin(e_y, axis=1), p[:, 1]),
                                     np.maximum(np.nanmax(e_x, axis=1), p[:, 0]),
                                     np.maximum(np.nanmax(e_y, axis=1), p[:, 1])])
    return out


class OccupancyGrid:
    """A log-odds occupancy grid (see the module docstring).

    With ``summed=True`` the grid keeps, per cell, the sum of its updates as an integer number of
    :data:`SUM_QUANTUM` log-odds (``sums``, ``int32``; ``l_occ`` and ``l_free`` must be multiples
    of it), and ``log_odds = clamp(sums * SUM_QUANTUM, l_min, l_max)``: the clamping is applied
    when the cell is read, not after every update (like the hit/miss counts of GMapping and
    Karto). Integer sums do not depend on the order of the rays, so :meth:`erase_many` removes
    a scan exactly and moving a scan costs two draws of it. The default (``summed=False``)
    clamps after every update, as the module docstring says: a later ray can override any
    number of earlier ones, but no update can be undone. (Either way a cell whose updates sum
    to exactly 0 reads as unknown: its probability is 0.5.)

    Args:
        resolution: cell size (m).
        l_occ, l_free: log-odds increments of a hit and of a traversed cell.
        l_min, l_max: clamping bounds of the log-odds.
        occupied_thresh, free_thresh: probability thresholds for occupied / free cells.
        tight_growth: a grid that must grow adds the 2 m margin on the sides the new rays pass
            only, not around the whole grid (for a grid that is never rebuilt, e.g. kept by
            partial redraws: it would otherwise gain the margin on every side at every growth).
        summed: keep integer sums of the updates (see above) instead of clamping after each.
    """

    def __init__(
        self,
        resolution: float = 0.05,
        l_occ: float = 0.9,
        l_free: float = -0.4,
        l_min: float = -4.0,
        l_max: float = 4.0,
        occupied_thresh: float = 0.65,
        free_thresh: float = 0.196,
        *,
        tight_growth: bool = False,
        summed: bool = False,
    ) -> None:
        if not (resolution > 0 and l_occ > 0 and l_free < 0 and l_min < 0 < l_max):
            raise SlamstopError("need resolution > 0, l_occ > 0 > l_free and l_min < 0 < l_max")
        if not 0.0 < free_thresh < 0.5 < occupied_thresh < 1.0:
            raise SlamstopError("need 0 < free_thresh < 0.5 < occupied_thresh < 1")
        self.resolution = float(resolution)
        self.l_occ, self.l_free, self.l_min, self.l_max = float(l_occ), float(l_free), float(l_min), float(l_max)
        self.occupied_thresh, self.free_thresh = float(occupied_thresh), float(free_thresh)
        self.tight_growth = bool(tight_growth)
        self.summed = bool(summed)
        if self.summed:
            q_occ, q_free = round(self.l_occ / SUM_QUANTUM), round(self.l_free / SUM_QUANTUM)
            if not (math.isclose(q_occ * SUM_QUANTUM, self.l_occ, abs_tol=1e-12)
                    and math.isclose(q_free * SUM_QUANTUM, self.l_free, abs_tol=1e-12)):
                raise SlamstopError(f"a summed grid needs l_occ and l_free in multiples of {SUM_QUANTUM:g}, got "
                                    f"{self.l_occ:g} and {self.l_free:g}")
            self._q = (int(q_occ), int(q_free))
        self.origin = np.zeros(2)
        self.log_odds = np.zeros((0, 0), dtype=np.float32)
        #: with ``summed``: every cell's sum of updates in units of :data:`SUM_QUANTUM` (else empty)
        self.sums = np.zeros((0, 0), dtype=np.int32)
        #: ``[row0, row1, col0, col1]`` (half-open) bounding box of the cells written since the
        #: last :meth:`take_touched` (``None``: none), in the cells of the current ``log_odds``
        #: (a new array, after a growth or a clear, starts without; readers check identity)
        self.touched: list[int] | None = None

    def take_touched(self) -> list[int] | None:
        """The box of the cells written since the last call (see :attr:`touched`), and forget it."""
        box, self.touched = self.touched, None
        return box

    # --- updates ----------------------------------------------------------------------------
    def clear(self) -> None:
        self.log_odds = np.zeros((0, 0), dtype=np.float32)
        self.sums = np.zeros((0, 0), dtype=np.int32)
        self.touched = None

    def _ensure(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Grow the grid so that it covers the box [lo, hi]: a new grid covers it with a 2 m
        margin; a grid grows to cover both with the margin (with ``tight_growth``: by the margin
        on the sides the box passes only)."""
        res = self.resolution
        ny, nx = self.log_odds.shape
        margin = 2.0
        if nx and ny:
            cur_lo = self.origin
            cur_hi = self.origin + np.array([nx, ny]) * res
            if np.all(lo >= cur_lo) and np.all(hi < cur_hi):
                return
            if self.tight_growth:
                new_lo = np.where(lo < cur_lo, np.floor((lo - margin) / res) * res, cur_lo)
                new_hi = np.where(hi >= cur_hi, np.ceil((hi + margin) / res) * res, cur_hi)
            else:
                lo = np.minimum(lo, cur_lo)
                hi = np.maximum(hi, cur_hi)
        if not (nx and ny and self.tight_growth):
            new_lo = np.floor((lo - margin) / res) * res
            new_hi = np.ceil((hi + margin) / res) * res
        cells = (new_hi - new_lo) / res
        if not (np.all(np.isfinite(cells)) and float(cells[0]) * float(cells[1]) * 4 <= MAX_GRID_BYTES):
            raise SlamstopError(
                f"the occupancy grid would cover {new_hi[0] - new_lo[0]:.6g} x {new_hi[1] - new_lo[1]:.6g} m "
                f"at {res:g} m per cell ({float(cells[0]) * float(cells[1]) * 4 / 2**30:.3g} GiB), beyond the "
                f"limit of {MAX_GRID_BYTES / 2**30:g} GiB: the poses are too far apart or the cells too small")
        nnx = int(round(float(cells[0])))
        nny = int(round(float(cells[1])))
        c0 = int(round((self.origin[0] - new_lo[0]) / res))
        r0 = int(round((self.origin[1] - new_lo[1]) / res))
        layers = ["log_odds", "sums"] if self.summed else ["log_odds"]
        for name in layers:
            old = getattr(self, name)
            new = np.zeros((nny, nnx), dtype=old.dtype)
            if nx and ny:
                new[r0 : r0 + ny, c0 : c0 + nx] = old
            setattr(self, name, new)
        self.origin = new_lo
        self.touched = None  # boxes are in the cells of one array

    def integrate(
        self, pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray, hits: np.ndarray | None = None
    ) -> None:
        """Add one scan taken by a laser at world ``pose`` (x, y, theta).

        ``hits`` marks real returns (default: all); other beams only clear free space.
        """
        self.integrate_many(np.asarray(pose, float).reshape(1, 3), [ranges], angles, None if hits is None else [hits])

    def integrate_many(
        self,
        poses: np.ndarray,
        ranges: Sequence[np.ndarray] | np.ndarray,
        angles: np.ndarray,
        hits: Sequence[np.ndarray] | np.ndarray | None = None,
    ) -> None:
        """Add scans (one per pose); ``ranges[k]``/``hits[k]`` belong to ``poses[k]``."""
        self._draw(poses, ranges, angles, hits, 1)

    def erase_many(
        self,
        poses: np.ndarray,
        ranges: Sequence[np.ndarray] | np.ndarray,
        angles: np.ndarray,
        hits: Sequence[np.ndarray] | np.ndarray | None = None,
    ) -> None:
        """Remove scans that :meth:`integrate_many` added with exactly these arguments (a
        ``summed`` grid only): the grid then holds what it would hold had they never been
        added, bit for bit (its extent stays). Erasing scans that were not added leaves sums
        that no set of scans gives; the grid cannot tell."""
        if not self.summed:
            raise SlamstopError("only a grid with summed=True can erase scans (clamped log-odds cannot be undone)")
        self._draw(poses, ranges, angles, hits, -1)

    def _draw(self, poses: np.ndarray, ranges: Sequence[np.ndarray] | np.ndarray, angles: np.ndarray,
              hits: Sequence[np.ndarray] | np.ndarray | None, sign: int) -> None:
        rays = self._rays(poses, ranges, angles, hits)
        if rays is None:
            return
        sx, sy, ex, ey, hm = rays
        lo = np.array([min(ex.min(), sx.min()), min(ey.min(), sy.min())])
        hi = np.array([max(ex.max(), sx.max()), max(ey.max(), sy.max())])
        self._ensure(lo, hi)
        ny, nx = self.log_odds.shape
        res = self.resolution
        kx, ky = self._lattice()
        (r0, c0), (r1, c1) = self.world_to_cell(np.array([lo, hi])).tolist()
        r1, c1 = r1 + 1, c1 + 1
        self._touch([max(r0, 0), min(r1, ny), max(c0, 0), min(c1, nx)])  # (every traced cell is in this box)
        if not self.summed:
            _integrate(self.log_odds, kx, ky, res, sx, sy, ex, ey, hm, self.l_free, self.l_occ, self.l_min,
                       self.l_max)
            return
        q_occ, q_free = self._q
        _sum(self.log_odds, self.sums, kx, ky, res, sx, sy, ex, ey, hm, sign * q_free, sign * q_occ, SUM_QUANTUM,
             self.l_min, self.l_max)

    def _lattice(self) -> tuple[int, int]:
        """The origin in whole cells, ``(kx, ky)`` = ``origin / resolution``.

        The ray kernels put a world point in column ``floor(x / res) - kx`` (and row alike),
        never ``floor((x - origin_x) / res)``. The first depends on the point alone, the second
        on the floating-point value of the origin, which changes when the grid grows. A point
        on a cell boundary then fell in one cell before a growth and in its neighbour after it:
        the start pose (0, 0) did, with origins -12.6 and -16.95 m at 5 cm. A scan erased after
        a growth then left a residue where it was drawn, and a grid grown in steps differed
        from one made at once."""
        res = self.resolution
        k = np.rint(np.asarray(self.origin, dtype=float) / res)
        if not np.all(np.abs(np.asarray(self.origin) / res - k) <= 1e-6):
            raise SlamstopError(f"the grid's origin {tuple(np.asarray(self.origin).tolist())} is not on its "
                                f"{res:g} m cell lattice (it must be a whole number of cells)")
        return int(k[0]), int(k[1])

    def _rays(self, poses: np.ndarray, ranges: Sequence[np.ndarray] | np.ndarray, angles: np.ndarray,
              hits: Sequence[np.ndarray] | np.ndarray | None) -> tuple[np.ndarray, ...] | None:
        """Starts, ends and hit flags of the rays of the scans (finite, positive ranges only);
        ``None`` if there are none."""
        P = np.asarray(poses, dtype=float).reshape(-1, 3)
        if len(P) == 0:
            return None
        R = np.asarray(ranges, dtype=float).reshape(len(P), -1)
        a = np.asarray(angles, dtype=float).reshape(-1)
        if R.shape[1] != len(a):
            raise SlamstopError(f"scans have {R.shape[1]} ranges but there are {len(a)} beam angles")
        Hm = np.ones(R.shape, dtype=bool) if hits is None else np.asarray(hits, dtype=bool).reshape(R.shape)
        ok = np.isfinite(R) & (R > 0)
        th = P[:, 2:3] + a[None, :]
        ex = P[:, 0:1] + R * np.cos(th)
        ey = P[:, 1:2] + R * np.sin(th)
        sx = np.broadcast_to(P[:, 0:1], R.shape)[ok]
        sy = np.broadcast_to(P[:, 1:2], R.shape)[ok]
        ex, ey, hm = ex[ok], ey[ok], Hm[ok]
        if len(ex) == 0:
            return None
        return np.ascontiguousarray(sx), np.ascontiguousarray(sy), ex, ey, hm

    def _touch(self, box: list[int]) -> None:
        t = self.touched
        self.touched = box if t is None else [min(t[0], box[0]), max(t[1], box[1]), min(t[2], box[2]),
                                              max(t[3], box[3])]

    # --- partial redraws (tiles of 2**TILE_SHIFT cells) -------------------------------------
    def cover(self, boxes: np.ndarray) -> None:
        """Grow the grid (as :meth:`integrate_many` does) so that it covers the world boxes
        ``[x_min, y_min, x_max, y_max]`` (empty boxes are ignored)."""
        b = np.asarray(boxes, dtype=float).reshape(-1, 4)
        b = b[b[:, 0] <= b[:, 2]]
        if len(b):
            self._ensure(np.array([b[:, 0].min(), b[:, 1].min()]), np.array([b[:, 2].max(), b[:, 3].max()]))

    def _tile_ranges(self, boxes: np.ndarray) -> tuple[np.ndarray, ...]:
        """Inclusive tile index ranges (row0, row1, col0, col1) of world boxes, clipped to the grid;
        a box outside the grid or empty gets row0 > row1."""
        b = np.asarray(boxes, dtype=float).reshape(-1, 4)
        ny, nx = self.log_odds.shape
        res = self.resolution
        kx, ky = self._lattice()
        with np.errstate(invalid="ignore"):  # (the kernels' cells of the boxes' corners)
            c0 = np.floor(b[:, 0] / res) - kx
            r0 = np.floor(b[:, 1] / res) - ky
            c1 = np.floor(b[:, 2] / res) - kx
            r1 = np.floor(b[:, 3] / res) - ky
        empty = ~((c0 <= c1) & (r0 <= r1) & (c1 >= 0) & (r1 >= 0) & (c0 < nx) & (r0 < ny))
        c0, c1 = (np.nan_to_num(np.clip(v, 0, max(nx - 1, 0))).astype(np.int64) >> TILE_SHIFT for v in (c0, c1))
        r0, r1 = (np.nan_to_num(np.clip(v, 0, max(ny - 1, 0))).astype(np.int64) >> TILE_SHIFT for v in (r0, r1))
        r0[empty], r1[empty] = 1, 0
        return r0, r1, c0, c1

    def tiles_of(self, boxes: np.ndarray) -> np.ndarray:
        """Boolean ``(tile rows, tile cols)`` mask of the tiles (``2**TILE_SHIFT`` cells square,
        from cell (0, 0)) that meet any of the world boxes."""
        ny, nx = self.log_odds.shape
        t = 1 << TILE_SHIFT
        mask = np.zeros(((ny + t - 1) >> TILE_SHIFT, (nx + t - 1) >> TILE_SHIFT), dtype=bool)
        for r0, r1, c0, c1 in zip(*self._tile_ranges(boxes), strict=True):
            mask[r0 : r1 + 1, c0 : c1 + 1] = True
        return mask

    def boxes_meet(self, tiles: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """For each world box, whether it meets a tile set in ``tiles`` (a :meth:`tiles_of` mask)."""
        r0, r1, c0, c1 = self._tile_ranges(boxes)
        s = np.zeros((tiles.shape[0] + 1, tiles.shape[1] + 1), dtype=np.int64)  # summed-area table
        s[1:, 1:] = np.cumsum(np.cumsum(tiles, axis=0), axis=1)
        ok = r0 <= r1
        r0, r1, c0, c1 = (np.where(ok, v, 0) for v in (r0, r1, c0, c1))
        n = s[r1 + 1, c1 + 1] - s[r0, c1 + 1] - s[r1 + 1, c0] + s[r0, c0]
        meet: np.ndarray = ok & (n > 0)
        return meet

    def redraw(
        self,
        tiles: np.ndarray,
        poses: np.ndarray,
        ranges: Sequence[np.ndarray] | np.ndarray,
        angles: np.ndarray,
        hits: Sequence[np.ndarray] | np.ndarray | None = None,
    ) -> None:
        """Clear the cells of the tiles set in ``tiles`` (a :meth:`tiles_of` mask of this grid)
        and draw the scans into those cells only: they then hold what :meth:`rebuild` with these
        scans would give them (in this grid's frame), provided every scan that reaches them is
        among these, in the same order. Cells outside the tiles are left alone; the grid does
        not grow (:meth:`cover` first)."""
        if self.summed:
            raise SlamstopError("a summed grid moves scans with erase_many and integrate_many, not redraw")
        ny, nx = self.log_odds.shape
        if tiles.shape != ((ny + (1 << TILE_SHIFT) - 1) >> TILE_SHIFT, (nx + (1 << TILE_SHIFT) - 1) >> TILE_SHIFT):
            raise SlamstopError(f"a tile mask of shape {tiles.shape} does not fit a grid of {ny} x {nx} cells")
        if not tiles.any():
            return
        cells = np.repeat(np.repeat(tiles, 1 << TILE_SHIFT, axis=0), 1 << TILE_SHIFT, axis=1)[:ny, :nx]
        self.log_odds[cells] = 0.0
        rows, cols = np.nonzero(tiles)
        t = 1 << TILE_SHIFT
        self._touch([int(rows.min()) * t, min(int(rows.max() + 1) * t, ny), int(cols.min()) * t,
                     min(int(cols.max() + 1) * t, nx)])
        rays = self._rays(poses, ranges, angles, hits)
        if rays is None:
            return
        sx, sy, ex, ey, hm = rays
        kx, ky = self._lattice()
        _integrate_within(self.log_odds, kx, ky, self.resolution,
                          sx, sy, ex, ey, hm, self.l_free, self.l_occ, self.l_min, self.l_max,
                          np.ascontiguousarray(tiles, dtype=np.uint8), TILE_SHIFT)

    def rebuild(
        self,
        poses: np.ndarray,
        ranges: Sequence[np.ndarray] | np.ndarray,
        angles: np.ndarray,
        hits: Sequence[np.ndarray] | np.ndarray | None = None,
    ) -> None:
        """Recompute the grid from scratch from the scans at ``poses``."""
        self.clear()
        self.integrate_many(poses, ranges, angles, hits)

    # --- read access ------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        rows, cols = self.log_odds.shape
        return rows, cols

    @property
    def cell_area(self) -> float:
        return self.resolution**2

    def probabilities(self) -> np.ndarray:
        """Occupancy probabilities (rows, cols); 0.5 where unknown."""
        p: np.ndarray = 1.0 / (1.0 + np.exp(-self.log_odds.astype(float)))
        return p

    @property
    def known(self) -> np.ndarray:
        touched: np.ndarray = self.log_odds != 0
        return touched

    @property
    def occupied(self) -> np.ndarray:
        return self.probabilities() > self.occupied_thresh

    @property
    def free(self) -> np.ndarray:
        out: np.ndarray = self.known & (self.probabilities() < self.free_thresh)
        return out

    @property
    def known_area(self) -> float:
        """Area (m2) of the cells any ray touched."""
        return float(np.count_nonzero(self.known)) * self.cell_area

    @property
    def free_area(self) -> float:
        return float(np.count_nonzero(self.free)) * self.cell_area

    @property
    def occupied_area(self) -> float:
        return float(np.count_nonzero(self.occupied)) * self.cell_area

    def entropy(self) -> float:
        """Shannon entropy (bits) of the grid's cells (unknown cells count 1 bit each)."""
        if self.log_odds.size == 0:
            return 0.0
        nats, unknown = _entropy_nats(self.log_odds)
        return float(unknown) + nats / math.log(2.0)

    def to_occupancy(self) -> np.ndarray:
        """``int8`` grid in the ``nav_msgs/OccupancyGrid`` convention: -1 unknown, else 0..100."""
        occ: np.ndarray = np.rint(self.probabilities() * 100.0).astype(np.int8)
        occ[~self.known] = -1
        return occ

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """(row, col) indices of world points (may be outside the grid)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        kx, ky = self._lattice()
        c = np.floor(xy[:, 0] / self.resolution).astype(np.int64) - kx
        r = np.floor(xy[:, 1] / self.resolution).astype(np.int64) - ky
        return np.column_stack([r, c])

    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid, for ``imshow(..., origin='lower')``."""
        ny, nx = self.log_odds.shape
        ox, oy = self.origin
        return (float(ox), float(ox + nx * self.resolution), float(oy), float(oy + ny * self.resolution))

    def save(self, yaml_path: str | Path) -> Path:
        """Save as a map_server YAML + PGM pair (via :func:`slamstop.io.mapserver.write_map_yaml`)."""
        from ..io.mapserver import write_map_yaml

        if self.log_odds.size == 0:
            raise SlamstopError("cannot save an empty occupancy grid")
        return write_map_yaml(yaml_path, self.to_occupancy(), self.resolution,
                              (float(self.origin[0]), float(self.origin[1]), 0.0),
                              occupied_thresh=self.occupied_thresh, free_thresh=self.free_thresh)
