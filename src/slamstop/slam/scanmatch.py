"""Correlative scan matching (Olson 2009, "Real-time correlative scan matching"; Karto style).

The reference (a set of 2D points in the world frame: a local map of recent scans, or a chain
of old scans for a loop closure) is rasterised into a *lookup grid*: every reference point
stamps a Gaussian of standard deviation ``smear_sigma`` (the cell value is the max over the
stamps, so values are in [0, 1]). The *response* of a query scan at pose x is the mean lookup
value at its transformed points.

Search (exact, multi-resolution): for every angle of the window the query points are rotated
once and rasterised; translations are integer cell shifts. Coarser levels h = 1..H of the grid
hold the max over 2^h x 2^h blocks, so the response at level h bounds the response of every
shift inside the block; a depth-first branch and bound over the levels finds the best shift of
the finest level without visiting most of the window (optionally with Karto's distance and
angle penalties). A refinement step (point-to-line Gauss-Newton, i.e. ICP, against the
reference points and their line normals) then moves the pose off the lattice.

Covariance (Olson 2009, Sec. IV): the response surface around the optimum is turned into a
likelihood ``p(x) ∝ exp(n_eff · (s(x) - s_max))`` (``n_eff`` = number of query points /
``point_correlation``), sampled on a local (x, y, theta) lattice, and its weighted covariance
(plus the lattice's quantisation variance) is the match covariance. It is large along a
corridor and small in a corner. The covariance is in world-additive coordinates (dx, dy,
dtheta) of the scan pose; :func:`covariance_in_body_frame` turns it into the frame of the
matched pose (the tangent space GTSAM and g2o use for an edge ending there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba as nb
import numpy as np

from ..errors import SlamstopError

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

_Bounds = tuple[np.ndarray, np.ndarray]  # (min, max) per axis of a point set
_Lattice = tuple[float, float, np.ndarray, np.ndarray, np.ndarray]  # ox, oy, hi, ixs, iys

__all__ = [
    "CorrelativeScanMatcher", "MatchResult", "scan_to_points", "decimate_points", "thin_indices",
    "covariance_in_body_frame", "transform_points", "point_normals",
]


# --------------------------------------------------------------------------------------------
# numba kernels
# --------------------------------------------------------------------------------------------
@nb.njit(cache=True)
def _buckets(ref: np.ndarray, ox: float, oy: float, cell: float) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Reference points bucketed in square cells of size ``cell`` from ``(ox, oy)``:
    ``(order, starts, nbx, nby)`` with ``order`` the point indices sorted by bucket key
    ``bx * nby + by`` (stable: a counting sort, the order of ``argsort(key, kind="stable")``)
    and ``starts[k]`` the number of points with a key below ``k`` (``len(starts) = nbx*nby + 1``)."""
    n = ref.shape[0]
    bx = np.empty(n, dtype=np.int64)
    by = np.empty(n, dtype=np.int64)
    nbx = 0
    nby = 0
    for i in range(n):
        bx[i] = int(math.floor((ref[i, 0] - ox) / cell))
        by[i] = int(math.floor((ref[i, 1] - oy) / cell))
        if bx[i] + 1 > nbx:
            nbx = bx[i] + 1
        if by[i] + 1 > nby:
            nby = by[i] + 1
    starts = np.zeros(nbx * nby + 1, dtype=np.int64)
    for i in range(n):
        starts[bx[i] * nby + by[i] + 1] += 1
    for k in range(nbx * nby):
        starts[k + 1] += starts[k]
    fill = starts[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        key = bx[i] * nby + by[i]
        order[fill[key]] = i
        fill[key] += 1
    return order, starts, nbx, nby


@nb.njit(cache=True)
def _nearest_within(
    ref: np.ndarray, order: np.ndarray, starts: np.ndarray, ox: float, oy: float, cell: float, nbx: int, nby: int,
    wx: np.ndarray, wy: np.ndarray,
) -> np.ndarray:
    """Index of the nearest reference point closer than ``cell`` (the gate) to each point
    (wx[i], wy[i]), -1 if none. The reference points are bucketed in cells of the gate's size
    (``order`` sorted by bucket, ``starts`` the offsets), so the 3 x 3 buckets around a point
    hold every candidate: the result is exact, as with a k-d tree query."""
    g2 = cell * cell
    out = np.full(wx.shape[0], -1, dtype=np.int64)
    for i in range(wx.shape[0]):
        px = wx[i]
        py = wy[i]
        bx = int(math.floor((px - ox) / cell))
        by = int(math.floor((py - oy) / cell))
        best = g2
        for u in range(bx - 1, bx + 2):
            if u < 0 or u >= nbx:
                continue
            for v in range(by - 1, by + 2):
                if v < 0 or v >= nby:
                    continue
                key = u * nby + v
                for t in range(starts[key], starts[key + 1]):
                    j = order[t]
                    dx = px - ref[j, 0]
                    dy = py - ref[j, 1]
                    d2 = dx * dx + dy * dy
                    if d2 < best:
                        best = d2
                        out[i] = j
    return out


@nb.njit(cache=True)
def _bounds(pts: np.ndarray) -> _Bounds:
    """(min, max) per column of (n, 2) points (n >= 1): the same values as
    ``pts.min(axis=0)`` / ``pts.max(axis=0)`` (min and max are exact), in one pass."""
    lo = np.empty(2)
    hi = np.empty(2)
    lo[0] = hi[0] = pts[0, 0]
    lo[1] = hi[1] = pts[0, 1]
    for i in range(1, pts.shape[0]):
        x = pts[i, 0]
        y = pts[i, 1]
        if x < lo[0]:
            lo[0] = x
        if x > hi[0]:
            hi[0] = x
        if y < lo[1]:
            lo[1] = y
        if y > hi[1]:
            hi[1] = y
    return lo, hi


@nb.njit(cache=True)
def _stamp_grid(
    cells_x: np.ndarray, cells_y: np.ndarray, sub: np.ndarray, nx: int, ny: int, kernels: np.ndarray
) -> np.ndarray:
    """Max-composite of precomputed kernels: reference point k lies in cell (cells_x[k],
    cells_y[k]) at sub-cell position ``sub[k]`` (index into ``kernels``). Each kernel row is
    cut to the grid first, so the inner loop is a plain running max over contiguous memory
    (unsigned offsets: no bounds or wraparound tests), which the compiler vectorises."""
    grid = np.zeros(nx * ny, dtype=np.float32)
    w = kernels.shape[1]
    r = (w - 1) // 2
    flat = kernels.reshape(-1)
    for k in range(cells_x.shape[0]):
        cx = cells_x[k]
        cy = cells_y[k]
        u0 = max(-r, -cx)
        u1 = min(r, nx - 1 - cx)
        v0 = max(-r, -cy)
        v1 = min(r, ny - 1 - cy)
        if v1 < v0:
            continue
        n = np.uint64(v1 - v0 + 1)
        base = sub[k] * w * w + v0 + r
        for u in range(u0, u1 + 1):
            go = np.uint64((cx + u) * ny + cy + v0)
            ko = np.uint64(base + (u + r) * w)
            for t in range(n):
                val = flat[ko + t]
                old = grid[go + t]
                grid[go + t] = val if val > old else old
    return grid.reshape(nx, ny)


@nb.njit(cache=True)
def _pyramid(grid: np.ndarray, n_levels: int) -> np.ndarray:
    """(n_levels + 1, nx, ny): level h holds the max over the 2^h x 2^h block starting at a cell
    (cut at the grid's edge). Level h is the max of four cells of level h - 1, 2^(h-1) apart,
    in one pass over the level (the pyramid of a wide loop search's grid is memory bound; flat
    unsigned offsets, so the inner loops have no wraparound tests and are vectorised)."""
    nx, ny = grid.shape
    out = np.empty((n_levels + 1, nx, ny), dtype=np.float32)
    out[0] = grid
    flat = out.reshape(-1)
    plane = nx * ny
    n_row = np.uint64(ny)
    for h in range(1, n_levels + 1):
        s = 1 << (h - 1)
        us = np.uint64(s)
        tail = np.uint64(max(ny - s, 0))
        for i in range(nx):
            r0 = np.uint64((h - 1) * plane + i * ny)   # row i of level h - 1
            c = np.uint64(h * plane + i * ny)          # row i of level h
            if i + s < nx:
                r1 = r0 + np.uint64(s * ny)            # row i + s of level h - 1
                for j in range(tail):
                    a = max(flat[r0 + j], flat[r1 + j])
                    b = max(flat[r0 + j + us], flat[r1 + j + us])
                    flat[c + j] = max(a, b)
                for j in range(tail, n_row):
                    flat[c + j] = max(flat[r0 + j], flat[r1 + j])
            else:
                for j in range(tail):
                    flat[c + j] = max(flat[r0 + j], flat[r0 + j + us])
                for j in range(tail, n_row):
                    flat[c + j] = flat[r0 + j]
    return out


@nb.njit(cache=True)
def _score(grid: np.ndarray, ix: np.ndarray, iy: np.ndarray, sx: int, sy: int) -> float:
    """Sum of ``grid`` at the cells (ix + sx, iy + sy) inside it (in the points' order; one
    unsigned comparison per axis tests both of its bounds)."""
    nx, ny = grid.shape
    unx = np.uint64(nx)
    uny = np.uint64(ny)
    flat = grid.reshape(-1)
    s = 0.0
    for p in range(ix.shape[0]):
        i = np.uint64(ix[p] + sx)
        j = np.uint64(iy[p] + sy)
        if i < unx and j < uny:
            s += flat[i * uny + j]
    return s


@nb.njit(cache=True)
def _penalty(x0: int, y0: int, size: int, k_xy: float, p_min: float) -> float:
    """Largest distance penalty factor over the block of shifts [x0, x0+size) x [y0, y0+size):
    ``max(1 - k_xy * d^2, p_min)`` at the block's shift closest to zero (d in cells)."""
    if k_xy <= 0.0:
        return 1.0
    cx = 0 if (x0 <= 0 and x0 + size - 1 >= 0) else (x0 if x0 > 0 else x0 + size - 1)
    cy = 0 if (y0 <= 0 and y0 + size - 1 >= 0) else (y0 if y0 > 0 else y0 + size - 1)
    p = 1.0 - k_xy * (cx * cx + cy * cy)
    return p if p > p_min else p_min


@nb.njit(cache=True)
def _inside(x0: int, y0: int, size: int, ex_x: int, ex_y: int, ex_r: int) -> bool:
    """Whether the block of shifts [x0, x0+size) x [y0, y0+size) lies entirely within ``ex_r``
    cells of (ex_x, ex_y) along both axes (never when ``ex_r < 0``)."""
    if ex_r < 0:
        return False
    return (x0 >= ex_x - ex_r and x0 + size - 1 <= ex_x + ex_r
            and y0 >= ex_y - ex_r and y0 + size - 1 <= ex_y + ex_r)


#: the runner-up search of the ambiguity test covers the optimum's angle and this many
#: angle steps either side (an alias is a shift: the next shelf, the next door)
_ALIAS_ANGLES = 2


@nb.njit(cache=True)
def _branch_and_bound(
    levels: np.ndarray, ixs: np.ndarray, iys: np.ndarray, wx: int, wy: int, min_score: float, ang_pen: np.ndarray,
    k_xy: float, p_min: float, ex_x: int, ex_y: int, ex_r: int,
) -> tuple[int, int, int, float]:
    """Best (angle index, sx, sy, score) over shifts [-wx, wx] x [-wy, wy] of every angle.

    Scores are multiplied by ``ang_pen[a]`` and by the distance penalty (see ``_penalty``),
    which is what makes a flat response (a corridor) prefer the initial guess. With
    ``ex_r >= 0`` the shifts within ``ex_r`` cells of (``ex_x``, ``ex_y``) along both axes are
    excluded (blocks entirely inside are not visited): the best pose away from a given one;
    ``ex_r = -1`` excludes nothing. (No defaults: numba dispatches a call that omits an argument
    through its Python fallback, about 0.5 ms a call here.)
"""
    H = levels.shape[0] - 1
    n_ang = ixs.shape[0]
    npts = ixs.shape[1]
    step = 1 << H
    nrx = (2 * wx) // step + 1
    nry = (2 * wy) // step + 1
    nroot = n_ang * nrx * nry
    ra = np.empty(nroot, np.int64)
    rx = np.empty(nroot, np.int64)
    ry = np.empty(nroot, np.int64)
    rs = np.empty(nroot, np.float64)
    k = 0
    top = levels[H]
    for a in range(n_ang):
        for bx in range(nrx):
            for by in range(nry):
                sx = -wx + bx * step
                sy = -wy + by * step
                if _inside(sx, sy, step, ex_x, ex_y, ex_r):
                    continue
                ra[k] = a
                rx[k] = sx
                ry[k] = sy
                rs[k] = _score(top, ixs[a], iys[a], sx, sy) * ang_pen[a] * _penalty(sx, sy, step, k_xy, p_min)
                k += 1
    nroot = k
    order = np.argsort(-rs[:nroot])
    best = min_score * npts
    ba, bx_, by_ = -1, 0, 0
    cap = 4 * (H + 1) + 8
    sa = np.empty(cap, np.int64)
    sxs = np.empty(cap, np.int64)
    sys_ = np.empty(cap, np.int64)
    sl = np.empty(cap, np.int64)
    ss = np.empty(cap, np.float64)
    cs = np.empty(4, np.float64)
    cx = np.empty(4, np.int64)
    cy = np.empty(4, np.int64)
    for r in range(nroot):
        q = order[r]
        if rs[q] <= best:
            break
        n = 0
        sa[0] = ra[q]
        sxs[0] = rx[q]
        sys_[0] = ry[q]
        sl[0] = H
        ss[0] = rs[q]
        n = 1
        while n > 0:
            n -= 1
            a = sa[n]
            x0 = sxs[n]
            y0 = sys_[n]
            lv = sl[n]
            sc = ss[n]
            if sc <= best:
                continue
            if lv == 0:
                best = sc
                ba, bx_, by_ = a, x0, y0
                continue
            half = 1 << (lv - 1)
            g = levels[lv - 1]
            m = 0
            for dx in range(2):
                xx = x0 + dx * half
                if xx > wx:
                    continue
                for dy in range(2):
                    yy = y0 + dy * half
                    if yy > wy or _inside(xx, yy, half, ex_x, ex_y, ex_r):
                        continue
                    cx[m] = xx
                    cy[m] = yy
                    cs[m] = _score(g, ixs[a], iys[a], xx, yy) * ang_pen[a] * _penalty(xx, yy, half, k_xy, p_min)
                    m += 1
            # push in increasing score so the best child is popped first
            for _ in range(m):
                lo = -1
                for t in range(m):
                    if cs[t] > -1e300 and (lo < 0 or cs[t] < cs[lo]):
                        lo = t
                if cs[lo] > best:
                    sa[n] = a
                    sxs[n] = cx[lo]
                    sys_[n] = cy[lo]
                    sl[n] = lv - 1
                    ss[n] = cs[lo]
                    n += 1
                cs[lo] = -1e301
    return ba, bx_, by_, best / npts


@nb.njit(cache=True)
def _bilinear_response(
    grid: np.ndarray, ox: float, oy: float, res: float, qx: np.ndarray, qy: np.ndarray, pose: np.ndarray,
    want_grad: bool,
) -> tuple[float, np.ndarray, np.ndarray]:
    """Mean bilinear lookup value of points q (scan frame) at pose, and its gradient."""
    nx, ny = grid.shape
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    total = 0.0
    g = np.zeros(3)
    H = np.zeros((3, 3))
    for p in range(qx.shape[0]):
        wx = pose[0] + c * qx[p] - s * qy[p]
        wy = pose[1] + s * qx[p] + c * qy[p]
        fx = (wx - ox) / res - 0.5
        fy = (wy - oy) / res - 0.5
        i = int(math.floor(fx))
        j = int(math.floor(fy))
        if i < 0 or j < 0 or i + 1 >= nx or j + 1 >= ny:
            continue
        ax = fx - i
        ay = fy - j
        v00 = grid[i, j]
        v10 = grid[i + 1, j]
        v01 = grid[i, j + 1]
        v11 = grid[i + 1, j + 1]
        v = (1 - ax) * (1 - ay) * v00 + ax * (1 - ay) * v10 + (1 - ax) * ay * v01 + ax * ay * v11
        total += v
        if want_grad:
            dvx = ((1 - ay) * (v10 - v00) + ay * (v11 - v01)) / res
            dvy = ((1 - ax) * (v01 - v00) + ax * (v11 - v10)) / res
            dth = dvx * (-s * qx[p] - c * qy[p]) + dvy * (c * qx[p] - s * qy[p])
            J0, J1, J2 = dvx, dvy, dth
            g[0] += (1.0 - v) * J0
            g[1] += (1.0 - v) * J1
            g[2] += (1.0 - v) * J2
            H[0, 0] += J0 * J0
            H[0, 1] += J0 * J1
            H[0, 2] += J0 * J2
            H[1, 1] += J1 * J1
            H[1, 2] += J1 * J2
            H[2, 2] += J2 * J2
    H[1, 0] = H[0, 1]
    H[2, 0] = H[0, 2]
    H[2, 1] = H[1, 2]
    return total / max(qx.shape[0], 1), g, H


@nb.njit(cache=True)
def _surface(grid: np.ndarray, ix: np.ndarray, iy: np.ndarray, sxs: np.ndarray, sys_: np.ndarray) -> np.ndarray:
    n_ang = ix.shape[0]
    out = np.empty((n_ang, sxs.shape[0], sys_.shape[0]))
    npts = ix.shape[1]
    for a in range(n_ang):
        for u in range(sxs.shape[0]):
            for v in range(sys_.shape[0]):
                out[a, u, v] = _score(grid, ix[a], iy[a], sxs[u], sys_[v]) / npts
    return out


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def scan_to_points(
    ranges: np.ndarray, angles: np.ndarray, hits: np.ndarray | None = None, min_range: float = 0.05
) -> np.ndarray:
    """(k, 2) end points (in the laser frame) of the returns of one scan."""
    r = np.asarray(ranges, dtype=float)
    a = np.asarray(angles, dtype=float)
    ok = np.isfinite(r) & (r > min_range)
    if hits is not None:
        ok &= np.asarray(hits, dtype=bool)
    return np.column_stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])])


def decimate_points(points: np.ndarray, cell: float) -> np.ndarray:
    """Keep one point (the first) per ``cell`` x ``cell`` square: a voxel filter, with exact
    cell keys (:func:`thin_indices`).

    Until session 19 its keys were hashed into one integer, and two cells could share a hash:
    about 1 % of the scans of the Intel, fr079 and mit-csail logs lost a point to that."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    kept: np.ndarray = pts[thin_indices(pts, cell)]
    return kept


@nb.njit(cache=True)
def _first_per_cell(pts: np.ndarray, cell: float) -> np.ndarray:
    """Indices (ascending) of the first of the points ``pts`` (n, 2) in each ``cell`` x
    ``cell`` square (keys ``floor(p / cell)``): an open-addressing hash table of twice the
    points' size, O(n)."""
    n = pts.shape[0]
    size = 1
    while size < 2 * n:
        size *= 2
    tx = np.empty(size, dtype=np.int64)
    ty = np.empty(size, dtype=np.int64)
    used = np.zeros(size, dtype=np.bool_)
    out = np.empty(n, dtype=np.int64)
    m = 0
    for k in range(n):
        kx = np.int64(math.floor(pts[k, 0] / cell))
        ky = np.int64(math.floor(pts[k, 1] / cell))
        h = ((kx * 73856093) ^ (ky * 19349663)) & (size - 1)
        while used[h] and (tx[h] != kx or ty[h] != ky):
            h = (h + 1) & (size - 1)
        if not used[h]:
            used[h] = True
            tx[h] = kx
            ty[h] = ky
            out[m] = k
            m += 1
    return out[:m]


def thin_indices(points: np.ndarray, cell: float) -> np.ndarray:
    """Indices (ascending) of the first point in each ``cell`` x ``cell`` square, with exact
    cell keys (``floor(p / cell)``); every index when ``cell <= 0``."""
    pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
    if len(pts) == 0 or cell <= 0:
        return np.arange(len(pts))
    return _first_per_cell(pts, float(cell))


def point_normals(points: np.ndarray, tree: cKDTree | None = None, k: int = 7) -> np.ndarray:
    """(n, 2) unit normals of 2D points: minor axis of each point's k-neighbourhood (PCA)."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) < 3:
        return np.tile([0.0, 1.0], (len(pts), 1))
    tree = cKDTree(pts) if tree is None else tree
    _, nb = tree.query(pts, k=min(k, len(pts)))
    phi, _, _ = local_lines(pts[nb] - pts[nb].mean(axis=1, keepdims=True))
    return np.column_stack([-np.sin(phi), np.cos(phi)])


def local_lines(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PCA of neighbourhoods: ``d`` (n, k, 2), each neighbourhood's points less their mean
    (rows of zeros leave the fit unchanged) -> the direction (rad) of each one's line (its
    major axis), and the major and minor eigenvalues of its scatter matrix."""
    sxx = np.einsum("nk,nk->n", d[:, :, 0], d[:, :, 0])
    syy = np.einsum("nk,nk->n", d[:, :, 1], d[:, :, 1])
    sxy = np.einsum("nk,nk->n", d[:, :, 0], d[:, :, 1])
    phi: np.ndarray = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    half_trace = 0.5 * (sxx + syy)
    root = np.sqrt(np.maximum(0.25 * (sxx - syy) ** 2 + sxy**2, 0.0))
    return phi, half_trace + root, half_trace - root


def covariance_in_body_frame(cov_world: np.ndarray, theta: float) -> np.ndarray:
    """World-additive (dx, dy, dtheta) covariance -> covariance of a right (body-frame)
    perturbation of a pose with heading ``theta``."""
    c, s = math.cos(theta), math.sin(theta)
    J = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    out = J @ np.asarray(cov_world) @ J.T
    sym: np.ndarray = 0.5 * (out + out.T)
    return sym


def transform_points(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Points of the frame ``pose`` (x, y, theta) in the world frame."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    p = np.asarray(points, dtype=float)
    return np.column_stack([pose[0] + c * p[:, 0] - s * p[:, 1], pose[1] + s * p[:, 0] + c * p[:, 1]])


@dataclass(frozen=True)
class MatchResult:
    """A scan match: the query scan's world pose, its response and covariance."""

    pose: np.ndarray
    score: float
    covariance: np.ndarray
    n_points: int
    #: the best lattice response in the window at least ``alias_radius`` away from the optimum
    #: (along x or y), if it reaches ``alias_fraction`` x :attr:`score` (else 0; 0 when not asked)
    alt_score: float = 0.0

    @property
    def information(self) -> np.ndarray:
        """Inverse of :attr:`covariance` (world-additive coordinates)."""
        return np.linalg.inv(self.covariance)


class CorrelativeScanMatcher:
    """Correlative scan matcher (see the module docstring).

    Args:
        resolution: lookup grid cell size (m); the finest translation step.
        smear_sigma: standard deviation (m) of the Gaussian each reference point stamps.
        angle_resolution: angle step (rad) of the search.
        levels: number of coarser grid levels for branch and bound (level h: 2^h cells).
        point_correlation: how many query points count as one independent measurement in
            the response-surface likelihood (>= 1; larger = more conservative covariance).
        cov_window: half-size (m) of the translation lattice used for the covariance.
        cov_angle_steps: half-size (in angle steps) of the angle lattice for the covariance.
        distance_variance_penalty, angle_variance_penalty, min_penalty: Karto's penalties
            for ``match(..., penalize=True)`` (m^2, rad^2, factor floor).
    """

    def __init__(
        self,
        resolution: float = 0.02,
        smear_sigma: float = 0.04,
        angle_resolution: float = math.radians(0.5),
        levels: int = 4,
        point_correlation: float = 4.0,
        cov_window: float = 0.3,
        cov_angle_steps: int = 4,
        distance_variance_penalty: float = 0.09,
        angle_variance_penalty: float = math.radians(20.0) ** 2,
        min_penalty: float = 0.5,
    ) -> None:
        if not (resolution > 0 and smear_sigma > 0 and angle_resolution > 0):
            raise SlamstopError("resolution, smear_sigma and angle_resolution must be positive")
        if levels < 0 or point_correlation < 1 or cov_window <= 0 or cov_angle_steps < 1:
            raise SlamstopError("levels >= 0, point_correlation >= 1, cov_window > 0, cov_angle_steps >= 1 required")
        self.resolution = float(resolution)
        self.smear_sigma = float(smear_sigma)
        self.angle_resolution = float(angle_resolution)
        self.levels = int(levels)
        self.point_correlation = float(point_correlation)
        self.cov_window = float(cov_window)
        self.cov_angle_steps = int(cov_angle_steps)
        if not (distance_variance_penalty > 0 and angle_variance_penalty > 0 and 0 < min_penalty <= 1):
            raise SlamstopError("penalty variances must be > 0 and min_penalty in (0, 1]")
        self.distance_variance_penalty = float(distance_variance_penalty)
        self.angle_variance_penalty = float(angle_variance_penalty)
        self.min_penalty = float(min_penalty)

    # ----------------------------------------------------------------------------------------
    def match(
        self,
        reference: np.ndarray,
        query: np.ndarray,
        guess: np.ndarray,
        window_xy: float | tuple[float, float] = 0.3,
        window_theta: float = math.radians(10.0),
        min_score: float = 0.0,
        refine: bool = True,
        reference_normals: np.ndarray | None = None,
        penalize: bool = False,
        alias_radius: float = 0.0,
        alias_fraction: float = 0.0,
        alias_window: float = 0.0,
    ) -> MatchResult | None:
        """Match ``query`` points (its own frame) against ``reference`` points (world frame).

        Args:
            guess: initial world pose (x, y, theta) of the query scan; the window is centred on it.
            window_xy: half-size of the translation window (m), or its (x, y) half sizes
                along the world axes (a box around an anisotropic uncertainty).
            window_theta: half-size of the angle window (rad).
            min_score: responses below this are not searched (the result is None if nothing
                in the window reaches it).
            refine: run the point-to-line refinement after the lattice search.
            reference_normals: (m, 2) unit line normals of the reference points for the
                refinement (default: estimated from neighbouring reference points).
            penalize: multiply the response by Karto's distance and angle penalties
                ``max(1 - 0.2 d^2 / distance_variance, min_penalty)`` (and the same for the
                angle), so that among equally good poses (a corridor) the one nearest to the
                guess wins. Used for sequential matching; the returned score is unpenalised.
            alias_radius: > 0: search the window once more without the translations within
                this distance (m, along both axes) of the optimum, for the runner-up response
                (:attr:`MatchResult.alt_score`; a second, distinct peak that scores nearly as
                well means the match is aliased). Ignored with ``penalize``.
            alias_fraction: the runner-up counts only when it reaches this fraction of the
                optimum's response (which prunes the second search).
            alias_window: the runner-up search covers at least this half size (m) around
                ``guess``, also when the window is smaller (a second peak just outside a
                small window is an alias all the same); the match itself stays in the window.

        Returns:
            the best match, or None when there are no points or no pose reaches ``min_score``.
        """
        ref = np.asarray(reference, dtype=float).reshape(-1, 2)
        q = np.asarray(query, dtype=float).reshape(-1, 2)
        g = np.asarray(guess, dtype=float).reshape(3)
        if len(ref) == 0 or len(q) == 0:
            return None
        res = self.resolution
        n_half = int(math.ceil(window_theta / self.angle_resolution))
        dth = np.arange(-n_half, n_half + 1) * self.angle_resolution
        if isinstance(window_xy, tuple):
            wx_c, wy_c = (int(math.ceil(float(v) / res)) for v in window_xy)
            w = max(wx_c, wy_c)
        else:
            w = wx_c = wy_c = int(math.ceil(window_xy / res))
        wa = int(math.ceil(alias_window / res)) if alias_radius > 0 and not penalize else 0
        w = max(w, wa)  # the lattice covers the runner-up search's window too
        ref = np.ascontiguousarray(ref)
        bounds = _bounds(ref)  # the reference's extent, used by the levels, lattice and refinement
        H = self._levels_for(w, len(dth), len(q), ref, q, bounds)
        lat = self._lattice(ref, q, g, dth, w, H, bounds)
        if lat is None:
            return None
        ox, oy, hi, ixs, iys = lat
        grid = self._lookup_grid(ref, ox, oy, hi)
        if penalize:
            ang_pen = np.maximum(1.0 - 0.2 * dth**2 / self.angle_variance_penalty, self.min_penalty)
            k_xy = 0.2 * res**2 / self.distance_variance_penalty
            p_min = self.min_penalty
        else:
            ang_pen = np.ones(len(dth))
            k_xy, p_min = 0.0, 1.0
        floor = float(min_score) * (p_min if penalize else 1.0)
        pyramid = _pyramid(grid, H)
        a, sx, sy, _ = _branch_and_bound(pyramid, ixs, iys, wx_c, wy_c, floor, ang_pen, k_xy, p_min, 0, 0, -1)
        if a < 0:
            return None
        pose = np.array([g[0] + sx * res, g[1] + sy * res, g[2] + dth[a]])
        score = float(_score(grid, ixs[a], iys[a], sx, sy) / len(q))
        if score < min_score:
            return None
        alt = 0.0
        if alias_radius > 0 and not penalize:
            r = max(int(math.ceil(alias_radius / res)) - 1, 0)
            # at the optimum's heading and its neighbours (an alias is a shift: the next shelf)
            a_lo, a_hi = max(int(a) - _ALIAS_ANGLES, 0), min(int(a) + _ALIAS_ANGLES + 1, len(dth))
            a2, _, _, s2 = _branch_and_bound(pyramid, ixs[a_lo:a_hi], iys[a_lo:a_hi], max(wx_c, wa), max(wy_c, wa),
                                             max(float(alias_fraction) * score, floor),
                                             ang_pen[a_lo:a_hi], k_xy, p_min, int(sx), int(sy), r)
            alt = float(s2) if a2 >= 0 else 0.0
        if refine:
            nrm = None if reference_normals is None else np.asarray(reference_normals, float).reshape(-1, 2)
            pose = self._refine(ref, q, pose, nrm, bounds[0])
        cov = self._covariance(grid, ox, oy, q, pose, score)
        pose[2] = (pose[2] + math.pi) % (2 * math.pi) - math.pi
        return MatchResult(pose=pose, score=score, covariance=cov, n_points=len(q), alt_score=alt)

    def response(self, reference: np.ndarray, query: np.ndarray, pose: np.ndarray) -> float:
        """The response (mean interpolated lookup value) of ``query`` at world ``pose``."""
        ref = np.asarray(reference, dtype=float).reshape(-1, 2)
        q = np.asarray(query, dtype=float).reshape(-1, 2)
        if len(ref) == 0 or len(q) == 0:
            return 0.0
        pts = transform_points(q, np.asarray(pose, float))
        pad = 3.0 * self.smear_sigma + 2 * self.resolution
        lo = np.minimum(ref.min(axis=0), pts.min(axis=0)) - pad
        hi = np.maximum(ref.max(axis=0), pts.max(axis=0)) + pad
        grid = self._lookup_grid(ref, float(lo[0]), float(lo[1]), hi)
        s, _, _ = _bilinear_response(grid, float(lo[0]), float(lo[1]), self.resolution, q[:, 0].copy(), q[:, 1].copy(),
                                     np.asarray(pose, float), False)
        return float(s)

    # ----------------------------------------------------------------------------------------
    _SUB = 4  # sub-cell positions per axis of the stamped kernels

    def _kernels(self) -> np.ndarray:
        """(SUB*SUB, 2r+1, 2r+1) Gaussian stamps for points at SUB x SUB sub-cell positions."""
        if getattr(self, "_kernel_cache", None) is None:
            S = self._SUB
            r = int(math.ceil(3.0 * self.smear_sigma / self.resolution)) + 1
            u = np.arange(-r, r + 1) + 0.5          # neighbour cell centres, in cells
            off = (np.arange(S) + 0.5) / S          # sub-cell point positions, in cells
            ks = np.empty((S * S, 2 * r + 1, 2 * r + 1), dtype=np.float32)
            for a in range(S):
                for b in range(S):
                    dx = (u - off[a])[:, None] * self.resolution
                    dy = (u - off[b])[None, :] * self.resolution
                    ks[a * S + b] = np.exp(-(dx**2 + dy**2) / (2.0 * self.smear_sigma**2))
            self._kernel_cache = ks
        return self._kernel_cache

    def _lookup_grid(self, ref: np.ndarray, ox: float, oy: float, hi: np.ndarray) -> np.ndarray:
        """Lookup grid over [o, hi]: a Gaussian stamped at every reference point (positions
        quantised to 1/4 cell)."""
        res = self.resolution
        S = self._SUB
        nx = int(math.ceil((hi[0] - ox) / res)) + 1
        ny = int(math.ceil((hi[1] - oy) / res)) + 1
        ks = self._kernels()
        r = (ks.shape[1] - 1) // 2
        fx = np.floor((ref[:, 0] - ox) / res * S).astype(np.int64)
        fy = np.floor((ref[:, 1] - oy) / res * S).astype(np.int64)
        keep = (fx >= -r * S) & (fx < (nx + r) * S) & (fy >= -r * S) & (fy < (ny + r) * S)
        # (duplicate positions are not merged: the max-composite is the same with them, and
        # the decimated scans of different nodes rarely share a 1/4-cell position)
        fx, fy = fx[keep], fy[keep]
        cx, cy = fx // S, fy // S
        sub = (fx - cx * S) * S + (fy - cy * S)
        return _stamp_grid(cx, cy, sub, nx, ny, ks)

    def _levels_for(
        self, w: int, n_angles: int, n_points: int, ref: np.ndarray, q: np.ndarray, bounds: _Bounds | None = None
    ) -> int:
        """Number of coarse levels: balances building the levels (cost ~ levels x grid cells)
        against scoring the roots of the search (cost ~ angles x roots x points).
        ``bounds``: (min, max) of ``ref`` per axis if already known."""
        ptp = np.ptp(ref, axis=0) if bounds is None else bounds[1] - bounds[0]
        ext = np.minimum(ptp, 2.0 * np.max(np.abs(q)) + 2 * w * self.resolution)
        cells = float(np.prod(ext / self.resolution + 1.0))
        best_h, best_c = 0, math.inf
        h_max = min(self.levels, max(0, int(math.floor(math.log2(max(2 * w, 1))))))
        for h in range(h_max + 1):
            roots = ((2 * w) // (1 << h) + 1) ** 2
            cost = 2.0 * h * cells + n_angles * roots * n_points
            if cost < best_c:
                best_h, best_c = h, cost
        return best_h

    def _lattice(
        self, ref: np.ndarray, q: np.ndarray, g: np.ndarray, dth: np.ndarray, w: int, H: int,
        bounds: _Bounds | None = None,
    ) -> _Lattice | None:
        """Grid origin and extent for a search, and the rasterised rotated query points.

        The grid covers where the query points can land (all angles, shifts up to ``w``
        cells) intersected with the reference's extent; its low side is padded by 2^H cells so
        that every coarse block overlapping the grid starts inside it (the bound stays valid).
        """
        res = self.resolution
        pad = 3.0 * self.smear_sigma + 2 * res
        th = g[2] + dth
        c = np.cos(th)[:, None]
        s = np.sin(th)[:, None]
        wx = g[0] + c * q[None, :, 0] - s * q[None, :, 1]
        wy = g[1] + s * q[None, :, 0] + c * q[None, :, 1]
        reach = (w + 1) * res + pad
        rlo, rhi = (ref.min(axis=0), ref.max(axis=0)) if bounds is None else bounds
        lo = np.maximum(rlo - pad, [wx.min() - reach, wy.min() - reach])
        hi = np.minimum(rhi + pad, [wx.max() + reach, wy.max() + reach])
        if np.any(hi <= lo):
            return None
        lo = lo - (1 << H) * res
        ox, oy = float(lo[0]), float(lo[1])
        ixs = np.floor((wx - ox) / res).astype(np.int64)
        iys = np.floor((wy - oy) / res).astype(np.int64)
        return ox, oy, hi, ixs, iys

    def _rasterise(
        self, q: np.ndarray, g: np.ndarray, dth: np.ndarray, ox: float, oy: float
    ) -> tuple[np.ndarray, np.ndarray]:
        th = g[2] + dth
        c = np.cos(th)[:, None]
        s = np.sin(th)[:, None]
        wx = g[0] + c * q[None, :, 0] - s * q[None, :, 1]
        wy = g[1] + s * q[None, :, 0] + c * q[None, :, 1]
        ixs = np.floor((wx - ox) / self.resolution).astype(np.int64)
        iys = np.floor((wy - oy) / self.resolution).astype(np.int64)
        return ixs, iys

    def _refine(self, ref: np.ndarray, q: np.ndarray, pose: np.ndarray, normals: np.ndarray | None = None,
                ref_min: np.ndarray | None = None) -> np.ndarray:
        """Point-to-line Gauss-Newton (ICP) from the lattice optimum.

        The lattice fixes the pose to one cell and one angle step; this moves it to the
        continuous optimum: each query point is paired with its nearest reference point,
        whose line normal (``normals``, else from its neighbours by PCA) is used; pairs farther than 3 smear sigmas
        are dropped, and the summed squared point-to-line distances are minimised. The result
        stays within two lattice steps of the discrete optimum (else it is discarded).
        """
        gate = 3.0 * self.smear_sigma
        if len(ref) < 3:
            return pose
        if normals is None:
            normals = point_normals(ref)
        # nearest reference point within the gate (numba, see _nearest_within; it replaced a
        # k-d tree, whose construction per match was the refinement's main cost)
        ref = np.ascontiguousarray(ref, dtype=float)
        lo = ref.min(axis=0) if ref_min is None else ref_min
        order, starts, nbx, nby = _buckets(ref, float(lo[0]), float(lo[1]), gate)
        cur: np.ndarray = pose.copy()
        for _ in range(4):
            c, s_ = math.cos(cur[2]), math.sin(cur[2])
            wx = cur[0] + c * q[:, 0] - s_ * q[:, 1]
            wy = cur[1] + s_ * q[:, 0] + c * q[:, 1]
            idx = _nearest_within(ref, order, starts, float(lo[0]), float(lo[1]), gate, nbx, nby, wx, wy)
            ok = idx >= 0
            if np.count_nonzero(ok) < 10:
                return pose
            idx = idx[ok]
            nx_, ny_ = normals[idx, 0], normals[idx, 1]
            rx, ry = ref[idx, 0], ref[idx, 1]
            px, py = wx[ok], wy[ok]
            e = nx_ * (px - rx) + ny_ * (py - ry)
            # d(p)/d(theta) = (-(p_y - y), p_x - x)
            J = np.column_stack([nx_, ny_, -nx_ * (py - cur[1]) + ny_ * (px - cur[0])])
            H = J.T @ J + np.diag([1e-9, 1e-9, 1e-9])
            step = -np.linalg.solve(H, J.T @ e)
            cur = cur + step
            if abs(step[0]) < 1e-5 and abs(step[1]) < 1e-5 and abs(step[2]) < 1e-6:
                break
        lim = np.array([2 * self.resolution, 2 * self.resolution, 2 * self.angle_resolution])
        if np.any(np.abs(cur - pose) > lim):
            return pose
        return cur

    def _cov_lattice(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(shifts, dth, X) of the covariance lattice: cell shifts, angle offsets and the
        (3, n) lattice points (x, y, theta offsets). They depend only on the matcher's
        settings, so they are built once (and again if a setting changes)."""
        key = (self.resolution, self.cov_window, self.cov_angle_steps, self.angle_resolution)
        cached: tuple[tuple[float, float, int, float], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = getattr(
            self, "_cov_lattice_cache", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        res = self.resolution
        step = 3  # sample every third cell
        n_t = max(2, int(round(self.cov_window / (step * res))))
        shifts = np.arange(-n_t, n_t + 1) * step
        na = self.cov_angle_steps
        dth = np.arange(-na, na + 1) * self.angle_resolution
        A, U, V = np.meshgrid(dth, shifts * res, shifts * res, indexing="ij")
        X = np.stack([U.ravel(), V.ravel(), A.ravel()])
        for a in (dth, X):  # (shifts stays writeable: the numba kernel is compiled for that)
            a.flags.writeable = False
        self._cov_lattice_cache = (key, (shifts, dth, X))
        return shifts, dth, X

    def _covariance(
        self, grid: np.ndarray, ox: float, oy: float, q: np.ndarray, pose: np.ndarray, score: float
    ) -> np.ndarray:
        res = self.resolution
        shifts, dth, X = self._cov_lattice()
        ixs, iys = self._rasterise(q, pose, dth, ox, oy)
        surf = _surface(grid, ixs, iys, shifts, shifts)
        n_eff = len(q) / self.point_correlation
        smax = surf.max()
        w = np.exp(n_eff * (surf - smax))
        W = w.sum()
        ww = w.ravel() / W
        mu = X @ ww
        D = X - mu[:, None]
        cov = (D * ww) @ D.T
        quant = np.diag([res**2 / 12.0, res**2 / 12.0, self.angle_resolution**2 / 12.0])
        cov = cov + quant
        sym: np.ndarray = 0.5 * (cov + cov.T)
        return sym
