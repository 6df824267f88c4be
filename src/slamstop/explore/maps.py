"""What the explorer sees of the SLAM map: free / occupied / unknown cells and a costmap.

Layout: ``[row, col]`` with row = y index from the bottom (the layout of
:class:`slamstop.slam.OccupancyGrid` and ``nav_msgs/OccupancyGrid``); cell (r, c) has its centre
at ``origin + ((c + 0.5) res, (r + 0.5) res)``.

The costmap (:func:`costmap`) gives every cell the cost of entering it, per cell of travel:

* ``inf`` for unknown cells, cells that are not free, and *lethal* cells whose centre is closer
  than :func:`lethal_distance` ``= robot_radius + safety_margin + res/√2`` to the centre of an
  occupied cell (a disk robot there may come within ``safety_margin`` of its square, where the
  follower's safety stop would stop it: the planner never plans where the robot may not go);
* otherwise ``1 + obstacle_cost · exp(-(c - c0) / decay)`` with ``c`` the clearance (distance
  to the nearest occupied cell centre), ``c0 = robot_radius + inflation_margin``, capped at
  ``1 + 4 · obstacle_cost`` inside the margin, plus ``unknown_cost`` for free cells within
  ``robot_radius`` of unknown space (cells not yet seen may hide an obstacle).

Cells beyond the lethal zone but inside the margin are allowed (narrow doors) but expensive.

**Cost per step.** The costmap needs the clearance only at free cells (every other cell is
not traversable) and "within ``robot_radius`` of unknown space" only as a mask. A view made
by :class:`~slamstop.explore.mapper.Mapper` carries a :class:`LayerCache` that derives its
free-cell clearance from that of the last view it computed, recomputing the distance
transform only in a window around the cells whose nearest obstacle may have changed
(:meth:`LayerCache.free_clearance`); the near-unknown mask is stamped from the unknown
region's boundary cells (:func:`near_unknown`). Both equal the whole-map distance transforms
bit for bit (``MapView.clearance`` and ``MapView.unknown_distance`` stay the reference; tested).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np
from scipy import ndimage

from ..errors import ConfigError
from .config import ExploreConfig

__all__ = ["MapView", "costmap", "Costmap", "lethal_distance", "LayerCache", "dilate8", "near_unknown",
           "free_clearance"]


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def _classify(grid: object, lo: np.ndarray, occupied_above: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Free, occupied and known cells of the log-odds ``lo`` under ``grid``'s thresholds."""
    thr = grid.occupied_thresh if occupied_above is None else float(occupied_above)  # type: ignore[attr-defined]
    # p = 1 / (1 + exp(-l)) is increasing: compare the log-odds with the thresholds' logits
    # (p exactly at a threshold is neither; the rounding of logit is far below any l step)
    known = lo != 0
    occ = lo > _logit(thr)
    free = known & (lo < _logit(grid.free_thresh))  # type: ignore[attr-defined]
    return free, occ, known


@dataclass(frozen=True)
class MapView:
    """A snapshot of an occupancy grid as three boolean layers.

    Attributes:
        free, occupied: boolean arrays of the same shape; a cell in neither is unknown (or
            undecided, which the explorer treats the same).
        known: cells any ray touched (for statistics and for the known-area windows).
        resolution: cell size (m); origin: ``(x, y)`` of cell (0, 0)'s lower-left corner.
    """

    free: np.ndarray
    occupied: np.ndarray
    known: np.ndarray
    resolution: float
    origin: tuple[float, float]
    #: derives the costmap layers from an earlier view's (set by the mapper; ``None``: whole map)
    layers: LayerCache | None = field(default=None, compare=False, repr=False)

    @functools.cached_property
    def clearance(self) -> np.ndarray:
        """Distance (m) of every cell centre to the nearest occupied cell centre (``inf``
        without obstacles); computed once per view (a view is a snapshot: do not modify its
        layers)."""
        if not self.occupied.any():
            return np.full(self.shape, np.inf)
        return ndimage.distance_transform_edt(~self.occupied) * self.resolution

    @functools.cached_property
    def unknown_distance(self) -> np.ndarray:
        """Distance (m) of every cell centre to the nearest unknown cell centre (``inf`` if
        none); computed once per view."""
        unknown = self.unknown
        if not unknown.any():
            return np.full(self.shape, np.inf)
        return ndimage.distance_transform_edt(~unknown) * self.resolution

    @functools.cached_property
    def free_index(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns of the free cells (row-major order); computed once per view."""
        rows, cols = np.nonzero(self.free)
        return rows, cols

    @functools.cached_property
    def free_clearance(self) -> np.ndarray:
        """:attr:`clearance` at free cells, ``nan`` elsewhere (what the costmap needs), from the
        view's :class:`LayerCache` when it has one (equal bit for bit); computed once per view."""
        if self.layers is not None:
            return self.layers.free_clearance(self)
        return free_clearance(self)

    def near_unknown(self, radius: float, box: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Cells whose centre is within ``radius`` (m) of an unknown cell centre
        (``unknown_distance <= radius``, bit for bit; :func:`near_unknown`); with ``box`` =
        ``(r0, r1, c0, c1)``, the window's cells only (the same values there), from the
        window grown by the radius."""
        if box is None:
            return near_unknown(self.unknown, self.resolution, radius)
        r0, r1, c0, c1 = box
        a0, a1, b0, b1 = grown(box, int(math.ceil(radius / self.resolution)) + 1, self.shape)
        big = near_unknown(self.window((a0, a1, b0, b1)).unknown, self.resolution, radius)
        out: np.ndarray = big[r0 - a0:r1 - a0, c0 - b0:c1 - b0]
        return out

    def window(self, box: tuple[int, int, int, int]) -> MapView:
        """The view of the cells ``[r0:r1, c0:c1]`` (``box``), with its origin (the layers are
        views of this one's, not copies)."""
        r0, r1, c0, c1 = (int(v) for v in box)
        ny, nx = self.shape
        if not (0 <= r0 < r1 <= ny and 0 <= c0 < c1 <= nx):
            raise ConfigError(f"window {box} is not a non-empty part of the {ny} x {nx} grid")
        w = (slice(r0, r1), slice(c0, c1))
        o = (self.origin[0] + c0 * self.resolution, self.origin[1] + r0 * self.resolution)
        return MapView(self.free[w], self.occupied[w], self.known[w], self.resolution, o)

    def __post_init__(self) -> None:
        if not (self.free.shape == self.occupied.shape == self.known.shape) or self.free.ndim != 2:
            raise ConfigError("map layers must be 2-D arrays of one shape")
        if not self.resolution > 0:
            raise ConfigError(f"map resolution must be > 0, got {self.resolution!r}")

    @classmethod
    def from_grid(cls, grid: object, occupied_above: float | None = None,
                  layers: LayerCache | None = None) -> MapView:
        """From a :class:`slamstop.slam.OccupancyGrid`: free below its ``free_thresh``,
        occupied above ``occupied_above`` (default: its ``occupied_thresh``).

        The explorer passes 0.5: a cell with more evidence of an obstacle than of free space
        is an obstacle for planning. Thin obstacles (chair legs, one cell wide) are hit by few
        beams and grazed by many passing rays, so their probability often stays between 0.5
        and ``occupied_thresh``; planning through them ends in collisions.

        ``layers``: the :class:`LayerCache` the view derives its costmap layers from (the
        mapper's, shared by its successive views)."""
        free, occ, known = _classify(grid, grid.log_odds, occupied_above)  # type: ignore[attr-defined]
        o = grid.origin  # type: ignore[attr-defined]
        return cls(free, occ, known, float(grid.resolution), (float(o[0]), float(o[1])), layers)  # type: ignore[attr-defined]

    def updated(self, grid: object, box: list[int] | None, occupied_above: float | None = None) -> MapView:
        """The view of ``grid`` made from this one (a view of the same grid array, before the
        cells in ``box`` = ``[row0, row1, col0, col1]`` were written): the layers are copied and
        the box is classified again; equal to :meth:`from_grid` when nothing outside the box
        changed."""
        free, occ, known = self.free.copy(), self.occupied.copy(), self.known.copy()
        if box is not None:
            r0, r1, c0, c1 = box
            sub = grid.log_odds[r0:r1, c0:c1]  # type: ignore[attr-defined]
            free[r0:r1, c0:c1], occ[r0:r1, c0:c1], known[r0:r1, c0:c1] = _classify(grid, sub, occupied_above)
        return MapView(free, occ, known, self.resolution, self.origin, self.layers)

    @classmethod
    def from_strings(cls, rows: list[str], resolution: float = 1.0,
                     origin: tuple[float, float] = (0.0, 0.0)) -> MapView:
        """A hand-made map: ``.`` free, ``#`` occupied, ``?`` unknown; the first string is the
        *top* row (largest y), as the map is drawn."""
        chars = np.array([list(r) for r in rows[::-1]])
        bad = set(np.unique(chars)) - {".", "#", "?"}
        if bad:
            raise ConfigError(f"map strings may only hold '.', '#' and '?', got {sorted(bad)}")
        free, occ = chars == ".", chars == "#"
        return cls(free, occ, free | occ, float(resolution), (float(origin[0]), float(origin[1])))

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape

    @property
    def unknown(self) -> np.ndarray:
        """Cells neither free nor occupied."""
        unknown: np.ndarray = ~(self.free | self.occupied)
        return unknown

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """``(k, 2)`` int array of (row, col) of world points (may lie outside the grid)."""
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        col = np.floor((p[:, 0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((p[:, 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return np.column_stack([row, col])

    def center_of(self, rc: np.ndarray) -> np.ndarray:
        """``(k, 2)`` world (x, y) of cell centres."""
        c = np.asarray(rc, dtype=float).reshape(-1, 2)
        return np.column_stack([self.origin[0] + (c[:, 1] + 0.5) * self.resolution,
                                self.origin[1] + (c[:, 0] + 0.5) * self.resolution])

    def inside(self, rc: np.ndarray) -> np.ndarray:
        c = np.asarray(rc).reshape(-1, 2)
        ny, nx = self.shape
        return (c[:, 0] >= 0) & (c[:, 0] < ny) & (c[:, 1] >= 0) & (c[:, 1] < nx)


@dataclass(frozen=True)
class Costmap:
    """The per-cell entry costs of :func:`costmap` and the clearance behind them.

    Attributes:
        cost: float array, ``inf`` where not traversable.
        clearance: distance (m) of every free cell centre to the nearest occupied cell centre
            (``MapView.free_clearance``: ``nan`` at cells that are not free).
        preferred: traversable cells outside the inflation margin (goals are chosen here).
    """

    cost: np.ndarray
    clearance: np.ndarray
    preferred: np.ndarray
    lethal_distance: float


def lethal_distance(config: ExploreConfig, resolution: float) -> float:
    """Cell centres closer than this (m) to an occupied cell centre are not traversable."""
    return config.robot_radius + config.safety_margin + resolution / math.sqrt(2.0)


def grown(box: tuple[int, int, int, int], k: int, shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """The half-open box ``(r0, r1, c0, c1)`` grown by ``k`` cells on every side and clipped to
    a grid of ``shape``."""
    r0, r1, c0, c1 = box
    ny, nx = shape
    return max(r0 - k, 0), min(r1 + k, ny), max(c0 - k, 0), min(c1 + k, nx)


def costmap(view: MapView, config: ExploreConfig | None = None,
            box: tuple[int, int, int, int] | None = None) -> Costmap:
    """The planner's costmap of ``view`` (see the module docstring); only free cells are
    computed (every other cell costs ``inf``), their clearance is ``view.free_clearance``.

    With ``box`` = ``(r0, r1, c0, c1)`` only the free cells of that window are computed (the
    same values as without it, bit for bit); every cell outside costs ``inf`` and is not
    preferred."""
    cfg = config or ExploreConfig()
    res = view.resolution
    clearance = view.free_clearance
    lethal = lethal_distance(cfg, res)
    c0 = cfg.robot_radius + cfg.inflation_margin
    ny, nx = view.shape
    w = (slice(0, ny), slice(0, nx)) if box is None else (slice(box[0], box[1]), slice(box[2], box[3]))
    free = view.free[w]  # (boolean-mask indexing: the free cells in row-major order, as free_index)
    c = clearance[w][free]
    with np.errstate(over="ignore"):
        extra = cfg.obstacle_cost * np.exp(-(c - c0) / cfg.obstacle_cost_decay)
    extra = np.minimum(extra, 4.0 * cfg.obstacle_cost)
    cost_free = 1.0 + extra
    if cfg.unknown_cost > 0:
        near = view.near_unknown(cfg.robot_radius, box)[free]
        cost_free = cost_free + cfg.unknown_cost * near
    lethal_free = c < lethal
    cost = np.full(view.shape, np.inf)
    cost[w][free] = np.where(lethal_free, np.inf, cost_free)
    preferred = np.zeros(view.shape, dtype=bool)
    preferred[w][free] = ~lethal_free & (c >= c0)
    return Costmap(cost, clearance, preferred, lethal)


def dilate8(mask: np.ndarray) -> np.ndarray:
    """``ndimage.binary_dilation(mask, structure=np.ones((3, 3)))`` (cells outside count as
    False), as two separable passes of shifted ORs."""
    rows: np.ndarray = mask.copy()
    rows[1:] |= mask[:-1]
    rows[:-1] |= mask[1:]
    out: np.ndarray = rows.copy()
    out[:, 1:] |= rows[:, :-1]
    out[:, :-1] |= rows[:, 1:]
    return out


def _disk_offsets(resolution: float, radius: float) -> np.ndarray:
    """``(k, 2)`` integer offsets whose distance (computed as the EDT computes it:
    ``sqrt(float(dr² + dc²)) · resolution``) is at most ``radius``."""
    h = int(math.floor(radius / resolution)) + 1
    dr, dc = np.mgrid[-h : h + 1, -h : h + 1]
    d = np.sqrt((dr * dr + dc * dc).astype(np.float64)) * resolution
    keep = d <= radius
    return np.column_stack([dr[keep], dc[keep]]).astype(np.int64)


@nb.njit(cache=True)
def _stamp(out: np.ndarray, rows: np.ndarray, cols: np.ndarray, offsets: np.ndarray) -> None:
    ny, nx = out.shape
    for k in range(rows.shape[0]):
        r0 = rows[k]
        c0 = cols[k]
        for j in range(offsets.shape[0]):
            r = r0 + offsets[j, 0]
            c = c0 + offsets[j, 1]
            if 0 <= r < ny and 0 <= c < nx:
                out[r, c] = True


def near_unknown(unknown: np.ndarray, resolution: float, radius: float) -> np.ndarray:
    """Cells whose centre is within ``radius`` (m) of the centre of a cell of ``unknown``:
    ``distance_transform_edt(~unknown) * resolution <= radius`` bit for bit, without the
    transform: the unknown cells, and the disk of ``radius`` around each unknown cell with a
    known 4-neighbour (the unknown cell nearest to a known cell always has one: one step
    towards the known cell along its larger offset is nearer, hence known)."""
    unk = np.asarray(unknown, dtype=bool)
    out: np.ndarray = unk.copy()
    if not unk.any() or unk.all():
        return out
    known = ~unk
    edge = np.zeros_like(unk)
    edge[1:] |= known[:-1]
    edge[:-1] |= known[1:]
    edge[:, 1:] |= known[:, :-1]
    edge[:, :-1] |= known[:, 1:]
    rows, cols = np.nonzero(edge & unk)
    _stamp(out, rows, cols, _disk_offsets(resolution, radius))
    return out


def free_clearance(view: MapView) -> np.ndarray:
    """The whole-map reference of :attr:`MapView.free_clearance`: ``view.clearance`` at free
    cells, ``nan`` elsewhere."""
    out: np.ndarray = np.where(view.free, view.clearance, np.nan)
    return out


def _window_d2(occ: np.ndarray, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
    """Squared distances (cells²) from every cell of ``occ[r0:r1, c0:c1]`` to the nearest
    occupied cell *of that window* (int64; ``-1`` if the window has none)."""
    sub = occ[r0:r1, c0:c1]
    if not sub.any():
        return np.full(sub.shape, -1, dtype=np.int64)
    ft = ndimage.distance_transform_edt(~sub, return_distances=False, return_indices=True)
    dr = ft[0] - np.arange(sub.shape[0])[:, None]
    dc = ft[1] - np.arange(sub.shape[1])[None, :]
    d2: np.ndarray = dr.astype(np.int64) ** 2 + dc.astype(np.int64) ** 2
    return d2


@nb.njit(cache=True)
def _affected(occ: np.ndarray, free: np.ndarray, occ_r: np.ndarray, free_r: np.ndarray,
              d2_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns (row-major order) of the free cells whose squared distance must be
    computed again (:meth:`LayerCache.free_d2`): not free in the reference, without an
    obstacle there, or no farther from the box of the cells whose occupancy changed than
    their reference distance."""
    ny, nx = occ.shape
    a0, a1, b0, b1 = ny, -1, nx, -1  # the box of the changed cells (empty: a1 < 0)
    for r in range(ny):
        for c in range(nx):
            if occ[r, c] != occ_r[r, c]:
                a0 = min(a0, r)
                a1 = max(a1, r)
                b0 = min(b0, c)
                b1 = max(b1, c)
    n = 0
    for r in range(ny):
        for c in range(nx):
            if free[r, c]:
                n += 1
    rows = np.empty(n, dtype=np.int64)
    cols = np.empty(n, dtype=np.int64)
    k = 0
    for r in range(ny):
        dy = max(max(a0 - r, r - a1), 0)
        for c in range(nx):
            if not free[r, c]:
                continue
            need = not free_r[r, c]
            if not need and a1 >= 0:
                old = d2_r[r, c]
                dx = max(max(b0 - c, c - b1), 0)
                need = old < 0 or dy * dy + dx * dx <= old
            if need:
                rows[k] = r
                cols[k] = c
                k += 1
    return rows[:k], cols[:k]


@nb.njit(cache=True)
def _clearance_of(free: np.ndarray, d2: np.ndarray, resolution: float) -> np.ndarray:
    """``sqrt(d2) · resolution`` at free cells (``inf`` where ``d2 < 0``: no obstacle), ``nan``
    elsewhere."""
    ny, nx = free.shape
    out = np.full((ny, nx), np.nan)
    for r in range(ny):
        for c in range(nx):
            if free[r, c]:
                d = d2[r, c]
                out[r, c] = np.inf if d < 0 else math.sqrt(float(d)) * resolution
    return out


class LayerCache:
    """Derives a view's free-cell clearance from the last one computed, for a sequence of
    views of one growing grid (the mapper's).

    A free cell keeps its squared distance (in cells) to the nearest obstacle unless the
    bounding box ``D`` of the cells whose occupancy changed since the reference view is no
    farther from it than that distance (then neither a new nor a removed obstacle can change
    it), or it was not free in the reference. The other ("affected") cells get a distance
    transform of a window around them; a cell's window result is exact when it is no larger
    than the cell's distance to the window's inner border (an obstacle outside is farther),
    else the window grows (up to the whole grid). Grids that grew keep their cells at whole
    cell offsets; a reference that does not fit in the new grid (a rebuild shrank it) or of
    another resolution is not used (one whole-map transform).

    Attributes:
        n_full, n_window: transforms of the whole grid and of windows so far.
        window_cells: cells covered by window transforms so far.
    """

    def __init__(self) -> None:
        self._ref: tuple[float, float, float, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.n_full = 0
        self.n_window = 0
        self.window_cells = 0

    def _embed(self, view: MapView) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The reference's occupancy, free mask and squared distances in ``view``'s frame."""
        if self._ref is None:
            return None
        res, ox, oy, occ, free, d2 = self._ref
        if res != view.resolution:
            return None
        dr = int(round((oy - view.origin[1]) / res))
        dc = int(round((ox - view.origin[0]) / res))
        ny, nx = view.shape
        h, w = occ.shape
        if dr < 0 or dc < 0 or dr + h > ny or dc + w > nx:
            return None
        if (dr, dc, h, w) == (0, 0, ny, nx):
            return occ, free, d2
        o = np.zeros((ny, nx), dtype=bool)
        f = np.zeros((ny, nx), dtype=bool)
        d = np.zeros((ny, nx), dtype=np.int64)
        o[dr : dr + h, dc : dc + w] = occ
        f[dr : dr + h, dc : dc + w] = free
        d[dr : dr + h, dc : dc + w] = d2
        return o, f, d

    def free_d2(self, view: MapView) -> np.ndarray:
        """Squared distance (cells²) of every free cell to the nearest occupied cell (``-1``
        without obstacles; other cells: unspecified), and make ``view`` the reference (the
        array returned is the reference's: the next call updates it in place)."""
        occ, free = view.occupied, view.free
        ny, nx = view.shape
        ref = self._embed(view)
        if ref is None:
            d2 = _window_d2(occ, 0, ny, 0, nx)
            self.n_full += 1
        else:
            occ_r, free_r, d2 = ref  # (d2 is the reference's own array or a copy: updated in place)
            ar, ac = _affected(occ, free, occ_r, free_r, d2)
            if len(ar):
                self._fill(occ, d2, ar, ac)
        self._ref = (view.resolution, view.origin[0], view.origin[1], occ, free, d2)
        return d2

    def _fill(self, occ: np.ndarray, d2: np.ndarray, ar: np.ndarray, ac: np.ndarray) -> None:
        """Exact squared distances of the cells ``(ar, ac)`` into ``d2``, from windows."""
        ny, nx = occ.shape
        pad = 32
        while True:
            r0, r1 = max(int(ar.min()) - pad, 0), min(int(ar.max()) + pad + 1, ny)
            c0, c1 = max(int(ac.min()) - pad, 0), min(int(ac.max()) + pad + 1, nx)
            whole = (r0, r1, c0, c1) == (0, ny, 0, nx)
            w = _window_d2(occ, r0, r1, c0, c1)
            got = w[ar - r0, ac - c0]
            if whole:
                self.n_full += 1
                d2[ar, ac] = got
                return
            self.n_window += 1
            self.window_cells += w.size
            # distance (cells) to the nearest cell outside the window, on sides that have one
            big = np.int64(1 << 40)
            b = np.full(len(ar), big, dtype=np.int64)
            if r0 > 0:
                b = np.minimum(b, ar - r0 + 1)
            if r1 < ny:
                b = np.minimum(b, r1 - ar)
            if c0 > 0:
                b = np.minimum(b, ac - c0 + 1)
            if c1 < nx:
                b = np.minimum(b, c1 - ac)
            if np.all((got >= 0) & (got <= b * b)):
                d2[ar, ac] = got
                return
            pad *= 2

    def free_clearance(self, view: MapView) -> np.ndarray:
        """:attr:`MapView.free_clearance` of ``view`` (bit for bit), derived from the reference."""
        out: np.ndarray = _clearance_of(view.free, self.free_d2(view), view.resolution)
        return out
