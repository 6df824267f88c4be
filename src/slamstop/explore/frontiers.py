"""Frontiers: known free cells next to unknown space, clustered, each with a reachable goal.

* A *frontier cell* is a free cell with at least one 4-neighbour that is unknown (neither
  free nor occupied) and not an obstacle surface (unknown cells 8-adjacent to an occupied
  cell have mixed evidence that another look would not resolve).
* Clusters are the 8-connected components of frontier cells; clusters with fewer than
  ``min_cells`` cells are dropped.
* The goal of a cluster is the reachable cell (finite planner cost from the robot) among the
  *preferred* cells (outside the inflation margin) within ``search_radius`` of the cluster
  (cells whose nearest frontier cell is in the cluster and at most ``search_radius`` away)
  that is closest to the cluster's centroid (ties: the cheaper path). If none is
  preferred, any reachable cell in that zone will do. A cluster without a reachable cell has
  no goal.
* :class:`Blacklist`: world points of goals that failed; goals closer than its radius to one
  are skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..errors import ConfigError
from .maps import MapView, dilate8

__all__ = ["Frontier", "frontier_cells", "find_frontiers", "zone_labels", "Blacklist"]

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class Frontier:
    """One frontier cluster.

    Attributes:
        cells: ``(k, 2)`` (row, col) of its frontier cells.
        centroid: world (x, y) of the mean of its cell centres.
        goal: (row, col) of its goal cell, or ``None`` if no cell near it is reachable.
        goal_xy: world (x, y) of the goal cell's centre (``None`` without a goal).
        goal_cost: planner cost (cells) from the robot to the goal (``inf`` without one).
    """

    cells: np.ndarray
    centroid: tuple[float, float]
    goal: tuple[int, int] | None
    goal_xy: tuple[float, float] | None
    goal_cost: float

    @property
    def size(self) -> int:
        return int(len(self.cells))


def frontier_cells(view: MapView) -> np.ndarray:
    """Boolean mask of frontier cells: free cells with an *open* unknown 4-neighbour (outside
    the grid counts as open unknown).

    An unknown cell (neither free nor occupied) that touches an occupied cell (8-neighbours)
    is an obstacle surface whose evidence is mixed (hits and grazing rays); looking again
    would not make it free, so it does not make a frontier."""
    unk = view.unknown
    surface = unk & dilate8(view.occupied)
    unknown = np.pad(unk & ~surface, 1, constant_values=True)
    near = unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
    cells: np.ndarray = view.free & near
    return cells


def _groups(boxes: np.ndarray, gap: int) -> list[np.ndarray]:
    """Indices of ``boxes`` (``(k, 4)`` inclusive ``r0, r1, c0, c1``) grouped so that boxes of
    different groups are more than ``gap`` cells apart along rows or columns (union-find over
    the pairs nearer than that)."""
    k = len(boxes)
    r0, r1, c0, c1 = boxes.T
    drow = np.maximum(r0[:, None] - r1[None, :], r0[None, :] - r1[:, None])
    dcol = np.maximum(c0[:, None] - c1[None, :], c0[None, :] - c1[:, None])
    near = (np.maximum(drow, dcol) <= gap)
    root = np.arange(k)

    def find(u: int) -> int:
        while root[u] != u:
            root[u] = root[root[u]]
            u = int(root[u])
        return u

    for u, v in zip(*np.nonzero(np.triu(near, 1)), strict=True):
        ru, rv = find(int(u)), find(int(v))
        if ru != rv:
            root[max(ru, rv)] = min(ru, rv)
    tops = np.array([find(u) for u in range(k)])
    return [np.flatnonzero(tops == t) for t in np.unique(tops)]


def zone_labels(mask: np.ndarray, labels: np.ndarray, resolution: float, search_radius: float) -> np.ndarray:
    """The label of the nearest cell of ``mask`` for every cell within ``search_radius`` (m) of
    one, else 0 (``labels`` labels the mask's cells with positive numbers).

    The labels are grouped by their boxes of cells, groups more than ``2 pad`` cells apart
    (``pad`` = the radius in cells + 1), and the distance transform (with indices) runs on
    each group's box grown by ``pad``, with that group's cells only: a cell within the radius
    of a group's cell is farther than the radius from every other group's cell, so the nearest
    cells are in its group, and a cell farther than ``pad`` from every box is farther than the
    radius from every mask cell. The cost follows the area near the frontiers, not the box of
    all of them (a big world's explored area). That the transform's choices among equally near
    cells are those of one transform over the box of every mask cell (grown by ``pad``, the
    way before) is checked bit for bit on random lattices of tied cells (tests)."""
    out = np.zeros(mask.shape, dtype=labels.dtype)
    lab = np.where(mask, labels, 0)
    objects = ndimage.find_objects(lab)
    ids = np.array([i + 1 for i, sl in enumerate(objects) if sl is not None], dtype=np.int64)
    if len(ids) == 0:
        return out
    boxes = np.array([[objects[i - 1][0].start, objects[i - 1][0].stop - 1, objects[i - 1][1].start,
                       objects[i - 1][1].stop - 1] for i in ids], dtype=np.int64)
    pad = int(math.ceil(search_radius / resolution)) + 1
    ny, nx = mask.shape
    for group in _groups(boxes, 2 * pad + 1):
        b = boxes[group]
        r0, r1 = max(int(b[:, 0].min()) - pad, 0), min(int(b[:, 1].max()) + pad + 1, ny)
        c0, c1 = max(int(b[:, 2].min()) - pad, 0), min(int(b[:, 3].max()) + pad + 1, nx)
        sub_lab = lab[r0:r1, c0:c1]
        sub = np.isin(sub_lab, ids[group])
        dist, (ir, ic) = ndimage.distance_transform_edt(~sub, return_indices=True)
        val = np.where(dist * resolution <= search_radius, sub_lab[ir, ic], 0)
        region = out[r0:r1, c0:c1]
        region[val != 0] = val[val != 0]
    return out


def find_frontiers(view: MapView, *, min_cells: int = 8, reach_cost: np.ndarray | None = None,
                   preferred: np.ndarray | None = None, search_radius: float = 0.6) -> list[Frontier]:
    """Frontier clusters of ``view``, largest first (ties: lowest first cell).

    Args:
        min_cells: smallest cluster kept.
        reach_cost: planner costs from the robot (:func:`slamstop.explore.planning.dijkstra`);
            without it no goals are chosen.
        preferred: cells a goal should preferably be (default: all).
        search_radius: metres around the cluster where the goal is looked for.
    """
    if isinstance(min_cells, bool) or not isinstance(min_cells, (int, np.integer)) or min_cells < 1:
        raise ConfigError(f"min_cells must be an integer >= 1, got {min_cells!r}")
    mask = frontier_cells(view)
    labels, n = ndimage.label(mask, structure=_EIGHT)
    if n == 0:
        return []
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    objects = ndimage.find_objects(labels)
    res = view.resolution
    pad = int(math.ceil(search_radius / res))
    ny, nx = view.shape
    zone_label = None
    if reach_cost is not None:
        # every cell within search_radius of a frontier cell belongs to the zone of the cluster
        # of its nearest frontier cell (one distance transform for all clusters)
        zone_label = zone_labels(mask, labels, res, search_radius)
    out: list[tuple[int, int, Frontier]] = []
    for lab in range(1, n + 1):
        if sizes[lab] < min_cells:
            continue
        sl = objects[lab - 1]
        r0, r1 = max(sl[0].start - pad, 0), min(sl[0].stop + pad, ny)
        c0, c1 = max(sl[1].start - pad, 0), min(sl[1].stop + pad, nx)
        local = labels[r0:r1, c0:c1] == lab
        rr, cc = np.nonzero(local)
        cells = np.column_stack([rr + r0, cc + c0])
        cen = view.center_of(cells).mean(axis=0)
        goal, goal_xy, goal_cost = None, None, math.inf
        if reach_cost is not None and zone_label is not None:
            zone = zone_label[r0:r1, c0:c1] == lab
            costs = reach_cost[r0:r1, c0:c1]
            ok = zone & np.isfinite(costs)
            if preferred is not None:
                better = ok & preferred[r0:r1, c0:c1]
                if better.any():
                    ok = better
            if ok.any():
                gr, gc = np.nonzero(ok)
                gcells = np.column_stack([gr + r0, gc + c0])
                d = np.hypot(*(view.center_of(gcells) - cen).T)
                order = np.lexsort((costs[gr, gc], d))
                best = gcells[order[0]]
                goal = (int(best[0]), int(best[1]))
                gxy = view.center_of(best)[0]
                goal_xy = (float(gxy[0]), float(gxy[1]))
                goal_cost = float(reach_cost[goal])
        first = cells[0]
        out.append((-int(sizes[lab]), int(first[0]) * nx + int(first[1]),
                    Frontier(cells, (float(cen[0]), float(cen[1])), goal, goal_xy, goal_cost)))
    out.sort(key=lambda t: (t[0], t[1]))
    return [f for _, _, f in out]


class Blacklist:
    """World points of failed goals; a goal closer than ``radius`` (m) to one is blacklisted."""

    def __init__(self, radius: float) -> None:
        if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
            raise ConfigError(f"blacklist radius must be a positive number, got {radius!r}")
        self.radius = float(radius)
        self._points: list[tuple[float, float]] = []

    def add(self, xy: tuple[float, float] | np.ndarray) -> None:
        p = np.asarray(xy, dtype=float).reshape(2)
        self._points.append((float(p[0]), float(p[1])))

    def __contains__(self, xy: object) -> bool:
        if not self._points:
            return False
        p = np.asarray(xy, dtype=float).reshape(2)
        pts = np.asarray(self._points)
        return bool(np.any(np.hypot(pts[:, 0] - p[0], pts[:, 1] - p[1]) < self.radius))

    def contains_many(self, xy: np.ndarray) -> np.ndarray:
        """Boolean array: which of the ``(k, 2)`` points ``xy`` are blacklisted (``p in self``
        for each, in one pass)."""
        q = np.asarray(xy, dtype=float).reshape(-1, 2)
        if not self._points or len(q) == 0:
            return np.zeros(len(q), dtype=bool)
        pts = np.asarray(self._points)
        d = np.hypot(pts[None, :, 0] - q[:, None, 0], pts[None, :, 1] - q[:, None, 1])
        near: np.ndarray = np.any(d < self.radius, axis=1)
        return near

    def clear(self) -> None:
        """Forget every blacklisted point."""
        self._points.clear()

    def __len__(self) -> int:
        return len(self._points)

    @property
    def points(self) -> np.ndarray:
        """``(k, 2)`` blacklisted points."""
        return np.asarray(self._points, dtype=float).reshape(-1, 2)
