"""Ground-truth worlds: an occupancy grid with a resolution, an origin and a start pose.

Grid convention: ``occupied[row, col]`` (row <-> y, col <-> x, row 0 at the bottom); cell
``(row, col)`` covers ``x in [ox + col*res, ox + (col+1)*res)``, ``y in [oy + row*res, oy +
(row+1)*res)``. Everything outside the grid is an obstacle. This is the ``nav_msgs/
OccupancyGrid`` layout, so :func:`slamstop.io.write_map_yaml` writes a world as it is.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy import ndimage

from ..errors import ConfigError, FormatError
from . import _kernels

__all__ = ["World", "disk_footprint", "close_obstacles"]


def disk_footprint(radius: float, resolution: float) -> np.ndarray:
    """Cell offsets whose squares a disk of ``radius`` centred on a cell centre overlaps.

    Returns a square boolean array of odd side ``2m + 1`` (offset (0, 0) in the middle).
    """
    m = int(math.ceil(radius / resolution + 0.5))
    off = np.arange(-m, m + 1, dtype=float)
    # distance from the centre cell's centre to the nearest point of the offset cell's square
    d = np.maximum(np.abs(off) - 0.5, 0.0) * resolution
    overlap: np.ndarray = d[None, :] ** 2 + d[:, None] ** 2 < radius**2
    return overlap


class World:
    """A ground-truth 2-D world (the only place that knows the truth).

    Args:
        occupied: boolean grid, True = obstacle (see the module for the layout).
        resolution: metres per cell (> 0).
        origin: ``(x, y)`` of the lower-left corner of cell (0, 0).
        start: the robot's start pose ``(x, y, theta)``; ``None`` picks the free cell farthest
            from any obstacle in the largest free region (ties: lowest row, then column).
        name: a label for listings and plots.
        unknown: optional boolean grid marking obstacles that are there only because the
            source map did not know the cell (used by :meth:`is_closed`).

    A World is immutable: its arrays are read-only and derived masks are cached.

    Raises:
        ConfigError: bad shapes, resolution, origin or a start pose inside an obstacle.
    """

    def __init__(
        self,
        occupied: np.ndarray,
        resolution: float,
        origin: Sequence[float] = (0.0, 0.0),
        start: Sequence[float] | None = None,
        *,
        name: str = "world",
        unknown: np.ndarray | None = None,
    ) -> None:
        occ = np.array(occupied, dtype=bool, copy=True)
        if occ.ndim != 2 or occ.shape[0] < 1 or occ.shape[1] < 1:
            raise ConfigError(f"world grid must be a non-empty 2-D array, got shape {occ.shape}")
        if not (isinstance(resolution, (int, float)) and math.isfinite(resolution)
                and resolution > 0):
            raise ConfigError(f"world resolution must be a positive number, got {resolution!r}")
        org = tuple(float(v) for v in origin)
        if len(org) != 2 or not all(math.isfinite(v) for v in org):
            raise ConfigError(f"world origin must be (x, y), got {origin!r}")
        if unknown is not None:
            unk = np.array(unknown, dtype=bool, copy=True)
            if unk.shape != occ.shape:
                raise ConfigError(f"unknown mask shape {unk.shape} != grid shape {occ.shape}")
            unk &= occ
        else:
            unk = np.zeros_like(occ)
        occ.setflags(write=False)
        unk.setflags(write=False)
        self._occ = occ
        self._unknown = unk
        self._res = float(resolution)
        self._origin = (org[0], org[1])
        self.name = str(name)
        self._cache: dict[tuple[str | float, ...], np.ndarray] = {}  # truth masks by query
        # raycasting acceleration (see _kernels): safe travel from any point of a cell
        dist = ndimage.distance_transform_edt(np.pad(~occ, 1, constant_values=False))
        self._skip = np.maximum(dist[1:-1, 1:-1] - 1.5, 0.0)
        self._skip.setflags(write=False)
        st = np.array(self._auto_start() if start is None else start, dtype=float).reshape(-1)
        if st.shape != (3,) or not np.all(np.isfinite(st)):
            raise ConfigError(f"start pose must be (x, y, theta), got {start!r}")
        if not self.is_free(st[0], st[1]):
            raise ConfigError(f"start pose ({st[0]:.3f}, {st[1]:.3f}) of world '{self.name}' "
                              f"is not in a free cell")
        st.setflags(write=False)
        self._start = st

    # ------------------------------------------------------------------ basic properties
    @property
    def occupied(self) -> np.ndarray:
        """Read-only boolean grid, True = obstacle."""
        return self._occ

    @property
    def free(self) -> np.ndarray:
        """Boolean grid of free cells (``~occupied``)."""
        return ~self._occ

    @property
    def unknown(self) -> np.ndarray:
        """Read-only boolean grid of obstacles that the source map did not know."""
        return self._unknown

    @property
    def resolution(self) -> float:
        """Metres per cell."""
        return self._res

    @property
    def origin(self) -> tuple[float, float]:
        """``(x, y)`` of the lower-left corner of cell (0, 0)."""
        return self._origin

    @property
    def start(self) -> np.ndarray:
        """The start pose ``(x, y, theta)`` (read-only)."""
        return self._start

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the grid."""
        return self._occ.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the grid in metres (matplotlib ``extent``)."""
        ny, nx = self._occ.shape
        ox, oy = self._origin
        return (ox, ox + nx * self._res, oy, oy + ny * self._res)

    @property
    def size(self) -> tuple[float, float]:
        """Width and height of the grid in metres."""
        ny, nx = self._occ.shape
        return (nx * self._res, ny * self._res)

    @property
    def free_area(self) -> float:
        """Area of all free cells, m^2."""
        return float(np.count_nonzero(~self._occ)) * self._res**2

    def cell_of(self, x: float | np.ndarray, y: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(row, col)`` indices of the cells holding points (x, y) (may be out of the grid)."""
        col = np.floor((np.asarray(x, dtype=float) - self._origin[0]) / self._res).astype(int)
        row = np.floor((np.asarray(y, dtype=float) - self._origin[1]) / self._res).astype(int)
        return row, col

    def cell_center(self, row: int | np.ndarray, col: int | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x, y)`` of cell centres."""
        x = self._origin[0] + (np.asarray(col, dtype=float) + 0.5) * self._res
        y = self._origin[1] + (np.asarray(row, dtype=float) + 0.5) * self._res
        return x, y

    def is_free(self, x: float, y: float) -> bool:
        """True if the point lies in a free cell of the grid."""
        row, col = self.cell_of(x, y)
        ny, nx = self._occ.shape
        return bool(0 <= row < ny and 0 <= col < nx and not self._occ[row, col])

    def disk_collides(self, x: float, y: float, radius: float) -> bool:
        """True if a disk of ``radius`` at (x, y) overlaps an obstacle cell or leaves the grid."""
        return bool(_kernels.disk_hits(self._occ, self._origin[0], self._origin[1], self._res,
                                       float(x), float(y), float(radius)))

    def with_start(self, start: Sequence[float]) -> World:
        """The same world with another start pose."""
        return World(self._occ, self._res, self._origin, start, name=self.name,
                     unknown=self._unknown)

    def __repr__(self) -> str:
        w, h = self.size
        return (f"World({self.name!r}, {self.shape[1]}x{self.shape[0]} cells at "
                f"{self._res:g} m, {w:.2f} x {h:.2f} m, free {self.free_area:.1f} m^2)")

    # ------------------------------------------------------------------ truth queries
    def clearance_mask(self, robot_radius: float) -> np.ndarray:
        """Cells whose centre can hold the centre of a disk robot of ``robot_radius``."""
        radius = float(robot_radius)
        if radius < 0 or not math.isfinite(radius):
            raise ConfigError(f"robot_radius must be >= 0, got {robot_radius!r}")
        key = ("clearance", radius)
        if key not in self._cache:
            if radius == 0.0:
                mask = ~self._occ
            else:
                foot = disk_footprint(radius, self._res)
                mask = ~ndimage.binary_dilation(self._occ, structure=foot, border_value=1)
            mask.setflags(write=False)
            self._cache[key] = mask
        return self._cache[key]

    def reachable_mask(self, robot_radius: float = 0.0) -> np.ndarray:
        """Cells whose centre the robot's centre can reach from the start pose.

        Cells are joined 4-connected through :meth:`clearance_mask`; the start pose's own cell
        must have clearance.

        Raises:
            ConfigError: the robot does not fit at the start pose.
        """
        key = ("reachable", float(robot_radius))
        if key not in self._cache:
            clear = self.clearance_mask(robot_radius)
            row, col = self.cell_of(self._start[0], self._start[1])
            if not clear[row, col]:
                raise ConfigError(f"a robot of radius {robot_radius} m does not fit at the "
                                  f"start pose of world '{self.name}'")
            labels, _ = ndimage.label(clear)
            mask = labels == labels[row, col]
            mask.setflags(write=False)
            self._cache[key] = mask
        return self._cache[key]

    def reachable_free_mask(self, robot_radius: float = 0.0) -> np.ndarray:
        """Free cells the robot's body can cover: reachable centres dilated by the radius."""
        key = ("reachable_free", float(robot_radius))
        if key not in self._cache:
            centres = self.reachable_mask(robot_radius)
            if robot_radius > 0:
                foot = disk_footprint(float(robot_radius), self._res)
                mask = ndimage.binary_dilation(centres, structure=foot) & ~self._occ
            else:
                mask = centres.copy()
            mask.setflags(write=False)
            self._cache[key] = mask
        return self._cache[key]

    def reachable_free_area(self, robot_radius: float = 0.0) -> float:
        """Area (m^2) of :meth:`reachable_free_mask`: for radius 0, the free region of the start."""
        return float(np.count_nonzero(self.reachable_free_mask(robot_radius))) * self._res**2

    def observable_mask(self, max_range: float = 5.0, robot_radius: float = 0.0,
                        spacing: float = 0.2) -> np.ndarray:
        """Cells a laser of ``max_range`` can observe from reachable space (coverage truth).

        The laser is placed at reachable robot centres (:meth:`reachable_mask`) on a lattice
        of ``spacing`` metres (every ``round(spacing / resolution)``-th cell in x and y, plus
        the start) and turned all around, with an angular step that leaves at most half a
        cell between neighbouring rays at ``max_range``. Every free cell a ray crosses and
        the obstacle cell that stops it count as observed, i.e. what a mapping robot would
        come to know. A smaller ``spacing`` is more complete (the lattices are nested, so the
        mask only grows) and slower.
        """
        if not (max_range > 0 and math.isfinite(max_range)):
            raise ConfigError(f"max_range must be a positive number, got {max_range!r}")
        if not (spacing > 0 and math.isfinite(spacing)):
            raise ConfigError(f"spacing must be a positive number, got {spacing!r}")
        step = max(1, int(round(spacing / self._res)))
        key = ("observable", float(max_range), float(robot_radius), step)
        if key not in self._cache:
            centres = self.reachable_mask(robot_radius)
            lattice = np.zeros_like(centres)
            lattice[::step, ::step] = True
            rows, cols = np.nonzero(centres & lattice)
            xs, ys = self.cell_center(rows, cols)
            xs = np.append(xs, self._start[0])
            ys = np.append(ys, self._start[1])
            n_rays = int(math.ceil(2.0 * math.pi * max_range / (0.5 * self._res)))
            angles = np.linspace(-math.pi, math.pi, n_rays, endpoint=False)
            mark = np.zeros(self._occ.shape, dtype=bool)
            _kernels.mark_visible(self._occ, self._origin[0], self._origin[1], self._res,
                                  np.ascontiguousarray(xs), np.ascontiguousarray(ys), angles,
                                  float(max_range), mark)
            mark.setflags(write=False)
            self._cache[key] = mark
        return self._cache[key]

    def observable_area(self, max_range: float = 5.0, robot_radius: float = 0.0,
                        spacing: float = 0.2) -> float:
        """Area (m^2) of :meth:`observable_mask` (free and obstacle cells)."""
        return float(np.count_nonzero(self.observable_mask(max_range, robot_radius, spacing))
                     ) * self._res**2

    def is_closed(self) -> bool:
        """True if no free cell can be reached from outside the grid.

        The walk from outside goes 8-connected through free cells and through obstacles that
        are only unknown space (:attr:`unknown`), so a wall gap opening onto unknown space
        counts as open.
        """
        passable = ~self._occ | self._unknown
        padded = np.pad(passable, 1, constant_values=True)
        labels, _ = ndimage.label(padded, structure=np.ones((3, 3), dtype=bool))
        outside = labels[0, 0]
        inner = labels[1:-1, 1:-1]
        return not bool(np.any((inner == outside) & ~self._occ))

    # ------------------------------------------------------------------ construction
    def _auto_start(self) -> np.ndarray:
        free = ~self._occ
        if not free.any():
            raise ConfigError(f"world '{self.name}' has no free cell")
        labels, n = ndimage.label(free)
        sizes = np.bincount(labels.ravel(), minlength=n + 1)
        sizes[0] = 0
        region = labels == int(np.argmax(sizes))
        dist = ndimage.distance_transform_edt(np.pad(region, 1, constant_values=False))[1:-1, 1:-1]
        flat = int(np.argmax(dist))
        row, col = np.unravel_index(flat, dist.shape)
        x, y = self.cell_center(int(row), int(col))
        return np.array([float(x), float(y), 0.0])

    @classmethod
    def from_map_yaml(
        cls,
        path: str | os.PathLike[str],
        *,
        start: Sequence[float] | None = None,
        close_gaps: float = 0.0,
        border: int = 1,
        name: str | None = None,
    ) -> World:
        """Load a ROS map_server map (YAML + PGM/PNG) as a closed world.

        Unknown cells become obstacles. Then, optionally, gaps narrower than ``close_gaps``
        metres are closed by a morphological closing of the obstacles
        (:func:`close_obstacles`: an opening of w cells survives iff ``w * resolution >
        close_gaps``). Finally ``border`` occupied cells are
        padded around the grid (the origin moves accordingly).

        Args:
            path: the map YAML file.
            start: the start pose; ``None`` chooses one (see :class:`World`).
            close_gaps: the widest gap to close, in metres (0 = no closing). Use at least the
                robot's diameter; the AWS bookstore needs 0.5 for its 5-45 cm wall gaps.
            border: occupied cells padded on every side (>= 0).
            name: the world's name (default: the YAML file's stem, or its folder's name if the
                stem is ``map``).

        Raises:
            FormatError: the map files are invalid, or the origin has a non-zero yaw.
            ConfigError: bad ``close_gaps`` (negative, or more than twice the map's size),
                ``border`` or ``start``.
        """
        from ..io.mapserver import read_map_yaml

        path = Path(path)
        if not (isinstance(close_gaps, (int, float)) and math.isfinite(close_gaps)
                and close_gaps >= 0):
            raise ConfigError(f"close_gaps must be a distance >= 0 in metres, got {close_gaps!r}")
        if not isinstance(border, (int, np.integer)) or isinstance(border, bool) or border < 0:
            raise ConfigError(f"border must be an integer >= 0, got {border!r}")
        mp = read_map_yaml(path)
        if abs(mp.origin[2]) > 1e-12:
            raise FormatError(f"field 'origin': a rotated map (yaw {mp.origin[2]}) is not "
                              f"supported as a world", path)
        unknown = mp.unknown
        occ = mp.occupied | unknown
        if close_gaps > 0:
            limit = 2 * max(occ.shape) * mp.resolution  # no gap is wider than the map
            if close_gaps > limit:
                raise ConfigError(f"close_gaps ({close_gaps:g} m) is beyond the limit of twice the size of the map "
                                  f"{path} ({limit:g} m: {occ.shape[1]} x {occ.shape[0]} cells at {mp.resolution:g} m)")
            occ = close_obstacles(occ, close_gaps, mp.resolution)
        unknown = unknown & occ
        # cells filled by the closing are walls now, not unknown space
        ox, oy = mp.origin[0], mp.origin[1]
        if border:
            # the padded frame is an obstacle only because nothing is known beyond the map
            occ = np.pad(occ, border, constant_values=True)
            unknown = np.pad(unknown, border, constant_values=True)
            ox -= border * mp.resolution
            oy -= border * mp.resolution
        if name is None:
            name = path.parent.name if path.stem == "map" else path.stem
        return cls(occ, mp.resolution, (ox, oy), start, name=name, unknown=unknown)

    def to_map_yaml(self, path: str | os.PathLike[str], image: str | None = None) -> Path:
        """Write the world as a map_server map (obstacles black, free white)."""
        from ..io.mapserver import write_map_yaml

        grid = np.where(self._occ, 100, 0).astype(np.int8)
        grid[self._unknown] = -1
        return write_map_yaml(path, grid, self._res, self._origin, image=image)


def _line_element(extent: int, angle: float) -> np.ndarray:
    """A digital line segment from the centre, ``extent`` cells long in direction ``angle``
    (an axis-parallel one has exactly ``extent`` cells)."""
    t = np.linspace(0.0, extent - 1.0, 4 * extent + 1)
    cols = np.floor(t * math.cos(angle) + 0.5).astype(int)
    rows = np.floor(t * math.sin(angle) + 0.5).astype(int)
    m = extent + 1
    elem = np.zeros((2 * m + 1, 2 * m + 1), dtype=bool)
    elem[rows + m, cols + m] = True
    return elem


def close_obstacles(occ: np.ndarray, width: float, resolution: float,
                    directions: int = 16) -> np.ndarray:
    """Fill every opening between obstacles that is at most ``width`` metres wide.

    The union, over ``directions`` orientations in [0, pi), of the morphological closings
    of the obstacles with a digital line segment ``E = floor(width / resolution) + 1`` cells
    long: a free cell is filled when, in some direction, no free segment of E cells through
    it exists, i.e. obstacles lie on both sides closer than E cells. A straight gap of ``w``
    cells in a wall of any thickness is filled iff ``w < E``, i.e. ``w * resolution <=
    width``; so are corridors that narrow and the tips of sharp concave corners. Obstacles
    are never removed. (A disk closing would not do: disk caps poke into gaps of thin walls.)
    """
    extent = int(math.floor(width / resolution + 1e-9)) + 1
    if extent < 2:
        same: np.ndarray = occ.copy()
        return same
    pad = extent + 2
    big = np.pad(occ, pad, constant_values=False)
    out = big.copy()
    for k in range(directions):
        elem = _line_element(extent, math.pi * k / directions)
        dil = ndimage.binary_dilation(big, structure=elem)
        out |= ndimage.binary_erosion(dil, structure=elem, border_value=1)
    closed: np.ndarray = out[pad:-pad, pad:-pad] | occ
    return closed
