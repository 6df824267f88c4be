"""Plain-Python Bresenham rays for the grid tests' references."""

from __future__ import annotations

import math
from collections.abc import Iterator


def ray_cells(kx: int, ky: int, res: float, sx, sy, ex, ey) -> Iterator[tuple[list[tuple[int, int]], int, int]]:
    """For each ray ``k`` from ``(sx[k], sy[k])`` to ``(ex[k], ey[k])``: the (x, y) cells of its
    Bresenham line from the sensor cell, the end cell excluded, and the end cell's x and y (cells
    of a grid whose origin is ``(kx, ky)`` whole cells of size ``res``: the point ``x`` is in
    column ``floor(x / res) - kx``; not clipped to any grid)."""
    for k in range(len(sx)):
        x, y = math.floor(sx[k] / res) - kx, math.floor(sy[k] / res) - ky
        x1, y1 = math.floor(ex[k] / res) - kx, math.floor(ey[k] / res) - ky
        dx, dy = abs(x1 - x), -abs(y1 - y)
        stx, sty = (1 if x < x1 else -1), (1 if y < y1 else -1)
        err = dx + dy
        cells = []
        while (x, y) != (x1, y1):
            cells.append((x, y))
            e2 = 2 * err
            if e2 >= dy:
                err, x = err + dy, x + stx
            if e2 <= dx:
                err, y = err + dx, y + sty
        yield cells, x1, y1
