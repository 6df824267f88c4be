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
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..errors import ConfigError
from .config import ExploreConfig

__all__ = ["MapView", "costmap", "Costmap", "lethal_distance"]


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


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

    def __post_init__(self) -> None:
        if not (self.free.shape == self.occupied.shape == self.known.shape) or self.free.ndim != 2:
            raise ConfigError("map layers must be 2-D arrays of one shape")
        if not self.resolution > 0:
            raise ConfigError(f"map resolution must be > 0, got {self.resolution!r}")

    @classmethod
    def from_grid(cls, grid: object, occupied_above: float | None = None) -> MapView:
        """From a :class:`slamstop.slam.OccupancyGrid`: free below its ``free_thresh``,
        occupied above ``occupied_above`` (default: its ``occupied_thresh``).

        The explorer passes 0.5: a cell with more evidence of an obstacle than of free space
        is an obstacle for planning. Thin obstacles (chair legs, one cell wide) are hit by few
        beams and grazed by many passing rays, so their probability often stays between 0.5
        and ``occupied_thresh``; planning through them ends in collisions."""
        lo = grid.log_odds  # type: ignore[attr-defined]
        thr = grid.occupied_thresh if occupied_above is None else float(occupied_above)  # type: ignore[attr-defined]
        # p = 1 / (1 + exp(-l)) is increasing: compare the log-odds with the thresholds' logits
        # (p exactly at a threshold is neither; the rounding of logit is far below any l step)
        known = lo != 0
        occ = lo > _logit(thr)
        free = known & (lo < _logit(grid.free_thresh))  # type: ignore[attr-defined]
        o = grid.origin  # type: ignore[attr-defined]
        return cls(free, occ, known, float(grid.resolution), (float(o[0]), float(o[1])))  # type: ignore[attr-defined]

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
        clearance: distance (m) of every cell centre to the nearest occupied cell centre.
        preferred: traversable cells outside the inflation margin (goals are chosen here).
    """

    cost: np.ndarray
    clearance: np.ndarray
    preferred: np.ndarray
    lethal_distance: float


def lethal_distance(config: ExploreConfig, resolution: float) -> float:
    """Cell centres closer than this (m) to an occupied cell centre are not traversable."""
    return config.robot_radius + config.safety_margin + resolution / math.sqrt(2.0)


def costmap(view: MapView, config: ExploreConfig | None = None) -> Costmap:
    """The planner's costmap of ``view`` (see the module docstring)."""
    cfg = config or ExploreConfig()
    res = view.resolution
    clearance = view.clearance
    lethal = lethal_distance(cfg, res)
    c0 = cfg.robot_radius + cfg.inflation_margin
    with np.errstate(over="ignore"):
        extra = cfg.obstacle_cost * np.exp(-(clearance - c0) / cfg.obstacle_cost_decay)
    extra = np.minimum(extra, 4.0 * cfg.obstacle_cost)
    cost = 1.0 + extra
    if cfg.unknown_cost > 0 and view.unknown.any():
        near_unknown = view.unknown_distance <= cfg.robot_radius
        cost = cost + cfg.unknown_cost * near_unknown
    blocked = ~view.free | (clearance < lethal)
    cost = np.where(blocked, np.inf, cost)
    preferred = ~blocked & (clearance >= c0)
    return Costmap(cost, clearance, preferred, lethal)
