"""Numba kernels of the simulator: exact grid raycasting (DDA) and visibility marking.

Grid convention (as :class:`slamstop.sim.World`): ``occ[row, col]`` is True for an obstacle;
cell ``(row, col)`` covers ``x in [ox + col*res, ox + (col+1)*res)`` and ``y in [oy + row*res,
oy + (row+1)*res)``. Everything outside the grid is an obstacle.

The ray walk is Amanatides & Woo's: from the cell holding the sensor, step to whichever cell
boundary (vertical or horizontal) the ray meets first; the range is the ray parameter at which
it enters the first obstacle cell, so it is exact up to floating point for cell-aligned walls.
To go fast through open space the walk may jump ahead using ``skip``: ``skip[row, col]`` is a
distance (in cells) that any point of the cell can travel in any direction without touching an
obstacle square: the Euclidean distance between the cell's centre and the nearest obstacle
cell's centre, minus 1.5 (> sqrt(2), half a diagonal at each end). The ray jumps that far and
resumes the exact walk; a jump never passes an obstacle, hence the result is the plain walk's
up to rounding.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

_INF = np.inf


@nb.njit(cache=True, nogil=True)
def _ray(occ: np.ndarray, skip: np.ndarray, gx: float, gy: float, c: float, s: float, max_cells: float) -> float:
    """Parameter (in cells) where the ray from grid point (gx, gy) along the unit vector
    (c, s) enters its first obstacle cell; -1.0 if none within ``max_cells``."""
    ny, nx = occ.shape
    ix = int(math.floor(gx))
    iy = int(math.floor(gy))
    if ix < 0 or iy < 0 or ix >= nx or iy >= ny or occ[iy, ix]:
        return 0.0
    step_x = 1 if c > 0.0 else -1
    step_y = 1 if s > 0.0 else -1
    t_dx = 1.0 / abs(c) if c != 0.0 else _INF
    t_dy = 1.0 / abs(s) if s != 0.0 else _INF
    t = 0.0
    t_mx = _INF
    t_my = _INF
    fresh = True
    while True:
        jump: float = skip[iy, ix]
        if jump >= 2.0:
            # no obstacle square within ``jump`` cells of any point of this cell
            t += jump
            if t >= max_cells:
                return -1.0
            ix = int(math.floor(gx + c * t))
            iy = int(math.floor(gy + s * t))
            if ix < 0 or iy < 0 or ix >= nx or iy >= ny or occ[iy, ix]:
                return t  # cannot happen with a correct skip map; kept as a guard
            fresh = True
            continue
        if fresh:
            x = gx + c * t
            y = gy + s * t
            if c > 0.0:
                t_mx = t + (ix + 1 - x) / c
            elif c < 0.0:
                t_mx = t + (x - ix) / (-c)
            else:
                t_mx = _INF
            if s > 0.0:
                t_my = t + (iy + 1 - y) / s
            elif s < 0.0:
                t_my = t + (y - iy) / (-s)
            else:
                t_my = _INF
            fresh = False
        if t_mx < t_my:
            t = t_mx
            ix += step_x
            t_mx += t_dx
        else:
            t = t_my
            iy += step_y
            t_my += t_dy
        if t >= max_cells:
            return -1.0
        if ix < 0 or iy < 0 or ix >= nx or iy >= ny or occ[iy, ix]:
            return t


@nb.njit(cache=True, nogil=True)
def cast_scan(
    occ: np.ndarray, skip: np.ndarray, ox: float, oy: float, res: float, px: float, py: float, theta: float,
    cos_a: np.ndarray, sin_a: np.ndarray, max_range: float, out: np.ndarray,
) -> None:
    """Fill ``out[i]`` with the range of the beam at ``theta + a_i`` (max_range if none),
    given ``cos_a[i] = cos(a_i)`` and ``sin_a[i] = sin(a_i)`` of the beam angles."""
    max_cells = max_range / res
    gx = (px - ox) / res
    gy = (py - oy) / res
    ct = math.cos(theta)
    st = math.sin(theta)
    for i in range(cos_a.shape[0]):
        c = ct * cos_a[i] - st * sin_a[i]
        s = st * cos_a[i] + ct * sin_a[i]
        t = _ray(occ, skip, gx, gy, c, s, max_cells)
        if t < 0.0:
            out[i] = max_range
        else:
            r = t * res
            out[i] = r if r < max_range else max_range


@nb.njit(cache=True, nogil=True)
def cast_plain(
    occ: np.ndarray, ox: float, oy: float, res: float, px: float, py: float, c: float, s: float, max_range: float
) -> float:
    """One ray by the plain exact walk (no jumps); the reference of the accelerated one."""
    ny, nx = occ.shape
    gx = (px - ox) / res
    gy = (py - oy) / res
    ix = int(math.floor(gx))
    iy = int(math.floor(gy))
    if ix < 0 or iy < 0 or ix >= nx or iy >= ny or occ[iy, ix]:
        return 0.0
    max_cells = max_range / res
    step_x = 1 if c > 0.0 else -1
    step_y = 1 if s > 0.0 else -1
    t_dx = 1.0 / abs(c) if c != 0.0 else _INF
    t_dy = 1.0 / abs(s) if s != 0.0 else _INF
    if c > 0.0:
        t_mx = (ix + 1 - gx) / c
    elif c < 0.0:
        t_mx = (gx - ix) / (-c)
    else:
        t_mx = _INF
    if s > 0.0:
        t_my = (iy + 1 - gy) / s
    elif s < 0.0:
        t_my = (gy - iy) / (-s)
    else:
        t_my = _INF
    while True:
        if t_mx < t_my:
            t = t_mx
            ix += step_x
            t_mx += t_dx
        else:
            t = t_my
            iy += step_y
            t_my += t_dy
        if t >= max_cells:
            return max_range
        if ix < 0 or iy < 0 or ix >= nx or iy >= ny or occ[iy, ix]:
            return t * res


@nb.njit(cache=True, nogil=True)
def mark_visible(
    occ: np.ndarray, ox: float, oy: float, res: float, xs: np.ndarray, ys: np.ndarray, angles: np.ndarray,
    max_range: float, mark: np.ndarray,
) -> None:
    """Set ``mark`` True on every cell a ray from any (xs[j], ys[j]) enters within max_range.

    Free cells crossed and the obstacle cell that stops the ray are marked (what a laser at
    those points, turning all around, would observe).
    """
    ny, nx = occ.shape
    max_cells = max_range / res
    for j in range(xs.shape[0]):
        gx = (xs[j] - ox) / res
        gy = (ys[j] - oy) / res
        ix0 = int(math.floor(gx))
        iy0 = int(math.floor(gy))
        if ix0 < 0 or iy0 < 0 or ix0 >= nx or iy0 >= ny:
            continue
        mark[iy0, ix0] = True
        if occ[iy0, ix0]:
            continue
        for i in range(angles.shape[0]):
            c = math.cos(angles[i])
            s = math.sin(angles[i])
            ix = ix0
            iy = iy0
            step_x = 1 if c > 0.0 else -1
            step_y = 1 if s > 0.0 else -1
            t_dx = 1.0 / abs(c) if c != 0.0 else _INF
            t_dy = 1.0 / abs(s) if s != 0.0 else _INF
            if c > 0.0:
                t_mx = (ix + 1 - gx) / c
            elif c < 0.0:
                t_mx = (gx - ix) / (-c)
            else:
                t_mx = _INF
            if s > 0.0:
                t_my = (iy + 1 - gy) / s
            elif s < 0.0:
                t_my = (gy - iy) / (-s)
            else:
                t_my = _INF
            while True:
                if t_mx < t_my:
                    t = t_mx
                    ix += step_x
                    t_mx += t_dx
                else:
                    t = t_my
                    iy += step_y
                    t_my += t_dy
                if t >= max_cells:
                    break
                if ix < 0 or iy < 0 or ix >= nx or iy >= ny:
                    break
                mark[iy, ix] = True
                if occ[iy, ix]:
                    break


@nb.njit(cache=True, nogil=True)
def disk_hits(occ: np.ndarray, ox: float, oy: float, res: float, x: float, y: float, r: float) -> bool:
    """True if the disk of radius r at (x, y) overlaps an obstacle cell (or leaves the grid)."""
    ny, nx = occ.shape
    c0 = int(math.floor((x - r - ox) / res))
    c1 = int(math.floor((x + r - ox) / res))
    r0 = int(math.floor((y - r - oy) / res))
    r1 = int(math.floor((y + r - oy) / res))
    rr = r * r
    for iy in range(r0, r1 + 1):
        y_lo = oy + iy * res
        dy = 0.0
        if y < y_lo:
            dy = y_lo - y
        elif y > y_lo + res:
            dy = y - (y_lo + res)
        for ix in range(c0, c1 + 1):
            x_lo = ox + ix * res
            dx = 0.0
            if x < x_lo:
                dx = x_lo - x
            elif x > x_lo + res:
                dx = x - (x_lo + res)
            if dx * dx + dy * dy < rr:
                if ix < 0 or iy < 0 or ix >= nx or iy >= ny:
                    return True
                if occ[iy, ix]:
                    return True
    return False


@nb.njit(cache=True, nogil=True)
def add_range_noise(out: np.ndarray, noise: np.ndarray, sigma: float, max_range: float) -> None:
    """``out[i] += sigma * noise[i]`` for beams that hit (< max_range), clipped to [0, max]."""
    for i in range(out.shape[0]):
        r = out[i]
        if r < max_range:
            r += sigma * noise[i]
            if r < 0.0:
                r = 0.0
            elif r > max_range:
                r = max_range
            out[i] = r


@nb.njit(cache=True, nogil=True)
def _arc(x: float, y: float, th: float, v: float, w: float, t: float) -> tuple[float, float, float]:
    """Exact unicycle motion for time t (heading not wrapped)."""
    dth = w * t
    if abs(dth) < 1e-9:
        mid = th + 0.5 * dth
        return x + v * t * math.cos(mid), y + v * t * math.sin(mid), th + dth
    rad = v / w
    return (x + rad * (math.sin(th + dth) - math.sin(th)),
            y - rad * (math.cos(th + dth) - math.cos(th)), th + dth)


@nb.njit(cache=True, nogil=True)
def move_disk(
    occ: np.ndarray, ox: float, oy: float, res: float, x: float, y: float, th: float, v: float, w: float, dt: float,
    radius: float,
) -> tuple[float, float, float, bool]:
    """Drive (v, w) for dt from (x, y, th) as a disk of ``radius``; stop before obstacles.

    Sub-steps of at most a quarter cell are checked; the first colliding one is refined by
    bisection to 1e-6 m of arc. Returns ``(x, y, th, collided)`` (heading not wrapped).
    """
    length = abs(v) * dt
    if length == 0.0:
        nx, ny, nth = _arc(x, y, th, v, w, dt)
        return nx, ny, nth, False
    n = max(1, int(math.ceil(length / (0.25 * res))))
    prev = 0.0
    for k in range(1, n + 1):
        f = k / n
        qx, qy, _ = _arc(x, y, th, v, w, f * dt)
        if disk_hits(occ, ox, oy, res, qx, qy, radius):
            lo = prev
            hi = f
            while (hi - lo) * length > 1e-6:
                mid = 0.5 * (lo + hi)
                mx, my, _ = _arc(x, y, th, v, w, mid * dt)
                if disk_hits(occ, ox, oy, res, mx, my, radius):
                    hi = mid
                else:
                    lo = mid
            nx, ny, nth = _arc(x, y, th, v, w, lo * dt)
            return nx, ny, nth, True
        prev = f
    nx, ny, nth = _arc(x, y, th, v, w, dt)
    return nx, ny, nth, False
