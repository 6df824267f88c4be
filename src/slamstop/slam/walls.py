"""Wall directions of an occupancy map: is a building's map rectilinear?

A map of a building whose walls meet at right angles should show one wall direction (modulo
90°) everywhere; a wing turned against the rest by a SLAM error shows another. Without ground
truth this is what "right angles where the building has them" can be measured by
(``slamstop evaluate walls``; docs/slam.md, "The four real logs").

* **Line directions.** Every occupied cell's ``neighbours`` nearest occupied cells (within
  ``radius``) are fitted by PCA; a cell whose neighbourhood is a line (major over minor
  eigenvalue at least ``linearity``) has that line's direction, modulo 90°. Neighbourhoods of
  about 20 cells (1 m of wall at 5 cm cells) average out the raster's steps, which a 3-cell
  neighbourhood would read as 0° or 45°.
* **A part's direction.** The peak of the histogram of its cells' line directions (0.5° bins,
  smoothed over 3.5°, circular modulo 90°), refined to the mean of the directions within 5° of
  it. ``spread_deg``: their standard deviation.
* **Parts.** The map is cut at ``x_cuts`` and ``y_cuts`` (map frame, metres) into boxes; each
  box with at least ``min_lines`` line cells gets a direction, and :func:`direction_gap` is
  how far two directions are apart (0-45°).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import SlamstopError
from .scanmatch import local_lines

__all__ = ["WallDirection", "wall_directions", "direction_gap", "largest_gap"]


@dataclass(frozen=True)
class WallDirection:
    """The dominant wall direction of one part of a map (``direction_deg`` None when the part
    has fewer than ``min_lines`` cells on straight walls)."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    cells: int
    lines: int
    direction_deg: float | None
    spread_deg: float | None

    def as_dict(self) -> dict[str, object]:
        return {"x_min": self.x_min, "x_max": self.x_max, "y_min": self.y_min, "y_max": self.y_max,
                "cells": self.cells, "lines": self.lines, "direction_deg": self.direction_deg,
                "spread_deg": self.spread_deg}


def direction_gap(a: float, b: float) -> float:
    """How far two wall directions (degrees, modulo 90) are apart: 0 to 45 degrees."""
    d = (a - b) % 90.0
    return float(min(d, 90.0 - d))


def largest_gap(parts: Sequence[WallDirection]) -> float | None:
    """The largest :func:`direction_gap` between two parts with a direction (None if fewer
    than two have one)."""
    dirs = [p.direction_deg for p in parts if p.direction_deg is not None]
    if len(dirs) < 2:
        return None
    return max(direction_gap(a, b) for i, a in enumerate(dirs) for b in dirs[i + 1:])


def _line_directions(xy: np.ndarray, neighbours: int, radius: float, linearity: float) -> np.ndarray:
    """Per point, the direction (degrees modulo 90) of the line through its neighbourhood, NaN
    where the neighbourhood is not a line or has fewer than 6 points within ``radius``."""
    from scipy.spatial import cKDTree

    out = np.full(len(xy), np.nan)
    if len(xy) < 6:
        return out
    k = min(neighbours, len(xy))
    dist, idx = cKDTree(xy).query(xy, k=k, distance_upper_bound=radius)
    ok = np.isfinite(dist)
    enough = ok.sum(axis=1) >= 6
    nb = np.where(ok, idx, 0)
    pts = xy[nb]                                              # (n, k, 2); missing ones masked below
    w = ok.astype(float)
    cnt = np.maximum(w.sum(axis=1), 1.0)
    mean = (pts * w[:, :, None]).sum(axis=1) / cnt[:, None]
    phi, major, minor = local_lines((pts - mean[:, None, :]) * w[:, :, None])
    line = enough & (major >= linearity * np.maximum(minor, 1e-12))
    out[line] = np.degrees(phi[line]) % 90.0
    return out


def _dominant(directions: np.ndarray) -> tuple[float, float]:
    """The peak of the circular (modulo 90) histogram of ``directions``, refined to the mean
    within 5 degrees of it, and the standard deviation there."""
    hist, edges = np.histogram(directions, bins=180, range=(0.0, 90.0))
    smooth = np.convolve(np.concatenate([hist[-3:], hist, hist[:3]]), np.ones(7), "valid")
    k = int(np.argmax(smooth))
    peak = 0.5 * (edges[k] + edges[k + 1])
    dev = (directions - peak + 45.0) % 90.0 - 45.0
    near = dev[np.abs(dev) <= 5.0]
    return float((peak + near.mean()) % 90.0), float(near.std())


def wall_directions(occupied: np.ndarray, resolution: float, origin: Sequence[float], *,
                    x_cuts: Sequence[float] = (), y_cuts: Sequence[float] = (), neighbours: int = 21,
                    radius: float = 0.6, linearity: float = 8.0, min_lines: int = 30) -> list[WallDirection]:
    """The dominant wall direction of each part of a map (see the module docstring).

    Args:
        occupied: (rows, cols) occupied cells, row 0 at the bottom (map_server's convention;
            :attr:`slamstop.io.mapserver.MapServerMap.occupied`).
        resolution: metres per cell. origin: ``(x, y[, yaw])`` of cell (0, 0)'s lower-left corner.
        x_cuts, y_cuts: where the map is cut into parts (map frame, m).
        neighbours, radius, linearity: the line fit of each cell (nearest cells, their largest
            distance in m, the eigenvalue ratio of a line).
        min_lines: a part with fewer cells on lines has no direction.

    Raises:
        SlamstopError: a bad mask, resolution, origin, cut or setting.
    """
    occ = np.asarray(occupied, dtype=bool)
    if occ.ndim != 2:
        raise SlamstopError(f"occupied must be a 2D mask, got shape {occ.shape}")
    if not (math.isfinite(resolution) and resolution > 0):
        raise SlamstopError(f"resolution must be a positive number, got {resolution!r}")
    if len(origin) not in (2, 3) or not all(math.isfinite(float(v)) for v in origin):
        raise SlamstopError(f"origin must be (x, y) or (x, y, yaw) numbers, got {tuple(origin)!r}")
    cuts = [float(v) for v in (*x_cuts, *y_cuts)]
    if not all(math.isfinite(v) for v in cuts):
        raise SlamstopError(f"the cuts must be finite numbers (m), got {cuts}")
    if neighbours < 6 or radius <= 0 or linearity < 1 or min_lines < 1:
        raise SlamstopError("neighbours must be >= 6, radius > 0, linearity >= 1 and min_lines >= 1")
    yaw = float(origin[2]) if len(origin) == 3 else 0.0
    rows, cols = np.nonzero(occ)
    local = np.column_stack([(cols + 0.5) * resolution, (rows + 0.5) * resolution])
    c, s = math.cos(yaw), math.sin(yaw)
    xy = np.column_stack([origin[0] + c * local[:, 0] - s * local[:, 1], origin[1] + s * local[:, 0] + c * local[:, 1]])
    dirs = _line_directions(xy, neighbours, radius, linearity)
    xs = [-math.inf, *sorted(float(v) for v in x_cuts), math.inf]
    ys = [-math.inf, *sorted(float(v) for v in y_cuts), math.inf]
    parts = []
    for y0, y1 in itertools.pairwise(ys):
        for x0, x1 in itertools.pairwise(xs):
            inside = (xy[:, 0] >= x0) & (xy[:, 0] < x1) & (xy[:, 1] >= y0) & (xy[:, 1] < y1)
            d = dirs[inside & np.isfinite(dirs)]
            direction = spread = None
            if len(d) >= min_lines:
                direction, spread = _dominant(d)
            parts.append(WallDirection(x0, x1, y0, y1, int(inside.sum()), len(d), direction, spread))
    return parts
