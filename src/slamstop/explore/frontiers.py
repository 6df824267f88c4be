"""Frontiers: known free cells next to unknown space, clustered, each with a reachable goal.

* A *frontier cell* is a free cell with at least one 4-neighbour that is unknown (neither
  free nor occupied) and not an obstacle surface (unknown cells 8-adjacent to an occupied
  cell have mixed evidence that another look would not resolve).
* Clusters are the 8-connected components of frontier cells; clusters with fewer than
  ``min_cells`` cells are dropped. They are found from the frontier cells alone
  (:func:`frontier_clusters`, union-find), so their cost follows the number of frontier
  cells, not the size of the grid.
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

import numba as nb
import numpy as np
from scipy import ndimage

from ..errors import ConfigError
from .maps import MapView, dilate8, grown

__all__ = ["Frontier", "Clusters", "frontier_cells", "frontier_clusters", "find_frontiers", "zone_labels", "cell_zones",
           "Blacklist"]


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

    def shifted(self, dr: int, dc: int) -> Frontier:
        """The same frontier with its cells (and goal) ``dr`` rows and ``dc`` columns on (from a
        window's cells to the grid's)."""
        goal = None if self.goal is None else (self.goal[0] + dr, self.goal[1] + dc)
        return Frontier(self.cells + np.array([dr, dc]), self.centroid, goal, self.goal_xy, self.goal_cost)


def frontier_cells(view: MapView, box: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """Boolean mask of frontier cells: free cells with an *open* unknown 4-neighbour (outside
    the grid counts as open unknown).

    An unknown cell (neither free nor occupied) that touches an occupied cell (8-neighbours)
    is an obstacle surface whose evidence is mixed (hits and grazing rays); looking again
    would not make it free, so it does not make a frontier.

    With ``box`` = ``(r0, r1, c0, c1)``: the mask of that window only (the whole grid's mask
    there, bit for bit), from the window and the two cells around it."""
    if box is not None:
        r0, r1, c0, c1 = box
        a0, a1, b0, b1 = grown(box, 2, view.shape)
        # (the window's own edge counts as open unknown: cells within 2 of it where it is not
        # the grid's edge are cut off)
        big = frontier_cells(view.window((a0, a1, b0, b1)))
        return big[r0 - a0:r1 - a0, c0 - b0:c1 - b0]
    unk = view.unknown
    surface = unk & dilate8(view.occupied)
    unknown = np.pad(unk & ~surface, 1, constant_values=True)
    near = unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
    cells: np.ndarray = view.free & near
    return cells


@nb.njit(cache=True)
def _find(root: np.ndarray, u: int) -> int:
    while root[u] != u:
        root[u] = root[root[u]]
        u = root[u]
    return u


@nb.njit(cache=True)
def _union(root: np.ndarray, u: int, v: int) -> None:
    a = _find(root, u)
    b = _find(root, v)
    if a != b:
        root[max(a, b)] = min(a, b)


@nb.njit(cache=True)
def _label_cells(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Rows, columns (raster order) and 8-connected cluster labels of the cells of ``mask``,
    and the number of clusters: union-find over each cell's earlier neighbours (west and the
    three above), labels 1, 2, ... in the raster order of each cluster's first cell."""
    ny, nx = mask.shape
    n = np.count_nonzero(mask)
    rows = np.empty(n, dtype=np.int64)
    cols = np.empty(n, dtype=np.int64)
    root = np.arange(n)
    prev = np.full(nx, -1, dtype=np.int64)  # the cell index at each column of the row above
    cur = np.full(nx, -1, dtype=np.int64)
    k = 0
    for r in range(ny):
        for c in range(nx):
            cur[c] = -1
        for c in range(nx):
            if not mask[r, c]:
                continue
            rows[k] = r
            cols[k] = c
            cur[c] = k
            if c > 0 and cur[c - 1] >= 0:
                _union(root, k, cur[c - 1])
            for cc in range(max(c - 1, 0), min(c + 2, nx)):
                if prev[cc] >= 0:
                    _union(root, k, prev[cc])
            k += 1
        prev, cur = cur, prev
    labels = np.empty(n, dtype=np.int32)
    number = np.zeros(n, dtype=np.int32)
    m = 0
    for i in range(n):
        t = _find(root, i)
        if number[t] == 0:
            m += 1
            number[t] = m
        labels[i] = number[t]
    return rows, cols, labels, m


@dataclass(frozen=True)
class Clusters:
    """The 8-connected clusters of a mask's cells (:func:`frontier_clusters`).

    Attributes:
        rows, cols: the cells, raster order; labels: each cell's cluster, ``1..n``.
        n: number of clusters; sizes: cells per label (``sizes[0]`` = 0).
        boxes: ``(n, 4)`` inclusive ``r0, r1, c0, c1`` of cluster ``k + 1``.
        order: cell indices grouped by label (raster order within a label); cluster ``k``'s
            are ``order[starts[k - 1]:starts[k]]``.
    """

    rows: np.ndarray
    cols: np.ndarray
    labels: np.ndarray
    n: int
    sizes: np.ndarray
    boxes: np.ndarray
    order: np.ndarray
    starts: np.ndarray

    def cells(self, k: int) -> np.ndarray:
        """``(size, 2)`` (row, col) of cluster ``k`` (1-based), raster order."""
        idx = self.order[self.starts[k - 1]:self.starts[k]]
        return np.column_stack([self.rows[idx], self.cols[idx]])


def _boxes(index: np.ndarray, rows: np.ndarray, cols: np.ndarray, k: int) -> np.ndarray:
    """``(k, 4)`` inclusive boxes ``r0, r1, c0, c1`` of the cells ``(rows, cols)`` grouped by
    ``index`` (``0..k-1``; every group holds a cell)."""
    boxes = np.empty((k, 4), dtype=np.int64)
    boxes[:, 0], boxes[:, 1] = np.iinfo(np.int64).max, -1
    boxes[:, 2], boxes[:, 3] = np.iinfo(np.int64).max, -1
    np.minimum.at(boxes[:, 0], index, rows)
    np.maximum.at(boxes[:, 1], index, rows)
    np.minimum.at(boxes[:, 2], index, cols)
    np.maximum.at(boxes[:, 3], index, cols)
    return boxes


def frontier_clusters(mask: np.ndarray) -> Clusters:
    """The 8-connected clusters of ``mask``'s cells, labelled as ``ndimage.label`` labels
    them (tested), found from the cells alone: the cost follows the number of cells, not the
    grid (a big world's frontier cells are a few hundred of its 10⁵-10⁶ cells)."""
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ConfigError(f"frontier_clusters needs a 2-D mask, got shape {mask.shape}")
    rows, cols, labels, n = _label_cells(np.ascontiguousarray(mask, dtype=bool))
    sizes = np.bincount(labels, minlength=n + 1)
    sizes[0] = 0
    boxes = _boxes(labels.astype(np.int64) - 1, rows, cols, n)
    order = np.argsort(labels, kind="stable")
    return Clusters(rows, cols, labels, int(n), sizes, boxes, order, np.cumsum(sizes))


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
    one, else 0 (``labels`` labels the mask's cells with positive numbers): :func:`cell_zones`
    of the mask's cells."""
    rows, cols = np.nonzero(mask)
    return cell_zones(rows, cols, labels[rows, cols], mask.shape, resolution, search_radius)


def cell_zones(rows: np.ndarray, cols: np.ndarray, labels: np.ndarray, shape: tuple[int, int], resolution: float,
               search_radius: float, wanted: np.ndarray | None = None) -> np.ndarray:
    """:func:`zone_labels` of the cells ``(rows, cols)`` labelled ``labels`` (positive) in a
    grid of ``shape``; with ``wanted`` (a boolean array indexed by label), only the groups
    (below) that hold a wanted label are computed, and the zones of the others are left 0.

    The labels are grouped by their boxes of cells, groups more than ``2 pad`` cells apart
    (``pad`` = the radius in cells + 1), and the distance transform (with indices) runs on
    each group's box grown by ``pad``, with that group's cells only: a cell within the radius
    of a group's cell is farther than the radius from every other group's cell, so the nearest
    cells are in its group, and a cell farther than ``pad`` from every box is farther than the
    radius from every mask cell. The cost follows the area near the frontiers, not the box of
    all of them (a big world's explored area). That the transform's choices among equally near
    cells are those of one transform over the box of every mask cell (grown by ``pad``, the
    way before) is checked bit for bit on random lattices of tied cells (tests)."""
    labels = np.asarray(labels)
    out = np.zeros(shape, dtype=labels.dtype)
    if len(labels) == 0:
        return out
    ids, inverse = np.unique(labels, return_inverse=True)
    k = len(ids)
    boxes = _boxes(inverse, rows, cols, k)
    pad = int(math.ceil(search_radius / resolution)) + 1
    ny, nx = shape
    group_of = np.empty(k, dtype=np.int64)
    groups = _groups(boxes, 2 * pad + 1)
    for g, members in enumerate(groups):
        group_of[members] = g
    cell_group = group_of[inverse]
    for g, members in enumerate(groups):
        if wanted is not None and not wanted[ids[members]].any():
            continue  # (its zones cannot be a wanted label's: the nearest cells are in the group)
        b = boxes[members]
        r0, r1 = max(int(b[:, 0].min()) - pad, 0), min(int(b[:, 1].max()) + pad + 1, ny)
        c0, c1 = max(int(b[:, 2].min()) - pad, 0), min(int(b[:, 3].max()) + pad + 1, nx)
        mine = cell_group == g
        sub = np.zeros((r1 - r0, c1 - c0), dtype=bool)
        sub_lab = np.zeros((r1 - r0, c1 - c0), dtype=labels.dtype)
        sub[rows[mine] - r0, cols[mine] - c0] = True
        sub_lab[rows[mine] - r0, cols[mine] - c0] = labels[mine]
        dist, (ir, ic) = ndimage.distance_transform_edt(~sub, return_indices=True)
        val = np.where(dist * resolution <= search_radius, sub_lab[ir, ic], 0)
        region = out[r0:r1, c0:c1]
        region[val != 0] = val[val != 0]
    return out


def find_frontiers(view: MapView, *, min_cells: int = 8, reach_cost: np.ndarray | None = None,
                   preferred: np.ndarray | None = None, search_radius: float = 0.6,
                   box: tuple[int, int, int, int] | None = None) -> list[Frontier]:
    """Frontier clusters of ``view``, largest first (ties: lowest first cell).

    Args:
        min_cells: smallest cluster kept.
        reach_cost: planner costs from the robot (:func:`slamstop.explore.planning.dijkstra`);
            without it no goals are chosen.
        preferred: cells a goal should preferably be (default: all).
        search_radius: metres around the cluster where the goal is looked for.
        box: ``(r0, r1, c0, c1)``: the frontiers of that window of the grid only (cells, goals
            and costs in the grid's indices). A cluster the window cuts is the part inside it
            (its centroid and size are that part's), so the frontiers of a window equal the
            whole grid's where no cluster or goal zone reaches the window's edge. The work is
            the window's, whatever the grid's size.
    """
    if isinstance(min_cells, bool) or not isinstance(min_cells, (int, np.integer)) or min_cells < 1:
        raise ConfigError(f"min_cells must be an integer >= 1, got {min_cells!r}")
    if box is not None:
        r0, r1, c0, c1 = box
        window = (slice(r0, r1), slice(c0, c1))
        found = _frontiers_of(view.window(box), frontier_cells(view, box), min_cells,
                              None if reach_cost is None else reach_cost[window],
                              None if preferred is None else preferred[window], search_radius)
        return [f.shifted(r0, c0) for f in found]
    return _frontiers_of(view, frontier_cells(view), min_cells, reach_cost, preferred, search_radius)


def _frontiers_of(view: MapView, mask: np.ndarray, min_cells: int, reach_cost: np.ndarray | None,
                  preferred: np.ndarray | None, search_radius: float) -> list[Frontier]:
    """:func:`find_frontiers` of the frontier cells ``mask`` of ``view``."""
    cl = frontier_clusters(mask)
    if cl.n == 0:
        return []
    res = view.resolution
    pad = int(math.ceil(search_radius / res))
    ny, nx = view.shape
    zone_label = None
    if reach_cost is not None:
        # every cell within search_radius of a frontier cell belongs to the zone of the cluster
        # of its nearest frontier cell; only the zones of clusters that are kept are read
        zone_label = cell_zones(cl.rows, cl.cols, cl.labels, view.shape, res, search_radius,
                                wanted=cl.sizes >= min_cells)
    out: list[tuple[int, int, Frontier]] = []
    for lab in range(1, cl.n + 1):
        if cl.sizes[lab] < min_cells:
            continue
        br0, br1, bc0, bc1 = (int(v) for v in cl.boxes[lab - 1])
        r0, r1 = max(br0 - pad, 0), min(br1 + 1 + pad, ny)
        c0, c1 = max(bc0 - pad, 0), min(bc1 + 1 + pad, nx)
        cells = cl.cells(lab)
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
        out.append((-int(cl.sizes[lab]), int(first[0]) * nx + int(first[1]),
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
