"""Independent reference geometry for the simulator tests: rays against rectangles.

Nothing here uses slamstop.sim's raycaster; distances come from the slab method on
axis-aligned rectangles (walls, boxes, or every occupied cell of a grid).
"""

from __future__ import annotations

import numpy as np

from slamstop.sim import World


def ray_rect(px: float, py: float, c: float, s: float, rect: tuple[float, float, float, float]
             ) -> float:
    """Parameter where the ray p + t (c, s), t >= 0, first meets the closed rectangle
    ``(x0, y0, x1, y1)``; inf if never; 0 if p is inside."""
    x0, y0, x1, y1 = rect
    t_lo, t_hi = 0.0, np.inf
    for p, d, lo, hi in ((px, c, x0, x1), (py, s, y0, y1)):
        if d == 0.0:
            if p < lo or p > hi:
                return np.inf
            continue
        a, b = (lo - p) / d, (hi - p) / d
        if a > b:
            a, b = b, a
        t_lo, t_hi = max(t_lo, a), min(t_hi, b)
        if t_lo > t_hi:
            return np.inf
    return t_lo


def ranges_rects(px: float, py: float, angles: np.ndarray,
                 rects: list[tuple[float, float, float, float]], max_range: float) -> np.ndarray:
    """Exact ranges of rays at ``angles`` (world frame) against a set of rectangles."""
    out = np.empty(len(angles))
    for i, a in enumerate(angles):
        c, s = np.cos(a), np.sin(a)
        t = min(ray_rect(px, py, c, s, r) for r in rects)
        out[i] = min(t, max_range)
    return out


def occupied_rects(world: World) -> list[tuple[float, float, float, float]]:
    """Every occupied cell of a world as a rectangle, plus the outside of the grid."""
    res = world.resolution
    ox, oy = world.origin
    rows, cols = np.nonzero(world.occupied)
    rects = [(ox + c * res, oy + r * res, ox + (c + 1) * res, oy + (r + 1) * res)
             for r, c in zip(rows, cols, strict=True)]
    x0, x1, y0, y1 = world.extent
    big = 1e3
    rects += [(x0 - big, y0 - big, x0, y1 + big), (x1, y0 - big, x1 + big, y1 + big),
              (x0 - big, y0 - big, x1 + big, y0), (x0 - big, y1, x1 + big, y1 + big)]
    return rects


def box_world(width: float, height: float, res: float = 0.05, wall_cells: int = 2,
              boxes: list[tuple[float, float, float, float]] = (), start=None) -> World:
    """A rectangular room whose free interior is exactly [0, width) x [0, height) (multiples
    of res), walls ``wall_cells`` thick, optional obstacle boxes (x0, y0, x1, y1) on cell
    boundaries."""
    nx = int(round(width / res)) + 2 * wall_cells
    ny = int(round(height / res)) + 2 * wall_cells
    occ = np.ones((ny, nx), dtype=bool)
    occ[wall_cells:-wall_cells, wall_cells:-wall_cells] = False
    origin = (-wall_cells * res, -wall_cells * res)
    for x0, y0, x1, y1 in boxes:
        c0, c1 = int(round(x0 / res)) + wall_cells, int(round(x1 / res)) + wall_cells
        r0, r1 = int(round(y0 / res)) + wall_cells, int(round(y1 / res)) + wall_cells
        occ[r0:r1, c0:c1] = True
    if start is None:
        start = (width / 2 + 0.013, height / 2 + 0.007, 0.0)
    return World(occ, res, origin, start, name="box")
