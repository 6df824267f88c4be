"""The occupancy grid of a graph-SLAM run, kept in step with the graph's node estimates.

:class:`MapKeeper` draws every node scan of a :class:`~slamstop.slam.GraphSlam` into an
:class:`~slamstop.slam.OccupancyGrid` at the node's estimated pose. New nodes are integrated
into the grid as they come; when an optimisation has moved the nodes already drawn, the grid
is brought up to date, but only if some node moved by more than ``tolerance`` cells. A node's
movement is ``|Δxy| + arm · |Δθ|``: a rotation counts by how far it moves a beam end at
distance ``arm`` (``rotation_arm`` if given, else the longest beam integrated so far).

There are two ways of bringing it up to date:

* **rebuild** (``partial=False``): every node scan is drawn again at its current estimate;
  the grid is then exactly a fresh :meth:`~slamstop.slam.OccupancyGrid.rebuild`.
* **partial redraw** (``partial=True``): only the nodes that moved by more than ``tolerance``
  get their current estimate as their drawn pose. The tiles (32 x 32 cells) their rays met,
  before and after, are cleared and redrawn from every node whose rays reach them, each at
  its drawn pose, in node order. Every cell then holds exactly what a rebuild at the drawn
  poses (:attr:`MapKeeper.built`) gives it in this grid's frame, and every drawn pose is
  within ``tolerance`` of the current estimate, as with a rebuild: the cost follows the
  nodes that moved and their neighbourhood, not the whole map. ``update(force=True)``
  still rebuilds.

* **moves** (``partial=True`` on a summed grid, ``OccupancyGrid(summed=True)``): the grid
  holds integer sums of the updates, which do not depend on their order, so each node that
  moved by more than ``tolerance`` is erased at its drawn pose and drawn at its current
  estimate, and nothing else is touched. Every cell then holds exactly what a rebuild of a
  summed grid at the drawn poses gives it (in this grid's frame), and the cost is two draws
  per moved node, whatever the size of the map or the number of nodes near the moved ones.

Both users of the grid are parameterisations of the one keeper:

* the explorer (:class:`slamstop.explore.mapper.Mapper`): ``beam_step`` decimation, no
  shortening of no-return beams, ``tolerance=1`` cell, ``rotation_arm=max_range``, and
  ``lazy=False`` (the movement is checked at every :meth:`MapKeeper.update`; new nodes are
  integrated with ``update(check=False)`` as soon as they are made), rebuilds or, with
  ``explore.map_redraw: partial``, partial redraws (and a grid with ``tight_growth``), or with
  ``explore.map_redraw: move``, moves (a summed grid with ``tight_growth``);
* the log pipeline (:func:`slamstop.slam.run_slam`): every beam, no-return beams shortened to
  ``no_return_range``, ``tolerance=0.5`` cell, the rotation weighted by the longest beam
  integrated, and ``lazy=True`` (the movement is only checked when the graph's
  ``poses_version`` changed since the last update), with rebuilds (``partial=False``); its
  final map is a forced rebuild either way.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..graph.se2 import wrap_angle
from .frontend import GraphSlam
from .grid import OccupancyGrid, ray_boxes

__all__ = ["MapKeeper"]


class MapKeeper:
    """Keeps ``grid`` equal (within ``tolerance`` cells) to a rebuild from ``slam``'s nodes.

    Args:
        slam: the SLAM front end whose node scans and estimates are drawn.
        grid: the grid to draw into (cleared on every rebuild).
        beam_step: every ``beam_step``-th beam goes into the grid.
        no_return_range: beams without a return are shortened to this range (m); ``None``
            draws them whole.
        tolerance: rebuild when a node moved by more than this many cells (> 0).
        rotation_arm: metres a rotation of one radian counts for; ``None``: the longest
            (shortened) beam integrated so far.
        lazy: check the movement only when ``slam.poses_version`` changed since the last
            :meth:`update`; else at every checking update.
        partial: redraw the moved nodes' tiles, or on a summed grid move the moved
            nodes' scans (see the module docstring), instead of rebuilding the whole grid.

    Attributes:
        revision: bumped whenever the grid changes (integration or rebuild), so views of the
            grid can be cached.
        n_rebuilds: number of rebuilds (or partial redraws) so far.
        n_redrawn: node scans drawn again by them (all nodes per rebuild).
        built: ``(n_integrated, 3)`` the pose each node's scan is drawn at.
        boxes: ``(n_integrated, 4)`` world box ``[x_min, y_min, x_max, y_max]`` of each node's
            drawn rays (kept for partial redraws only; else empty).
    """

    def __init__(self, slam: GraphSlam, grid: OccupancyGrid, *, beam_step: int = 1,
                 no_return_range: float | None = None, tolerance: float = 0.5,
                 rotation_arm: float | None = None, lazy: bool = True, partial: bool = False) -> None:
        if isinstance(beam_step, bool) or not isinstance(beam_step, int) or beam_step < 1:
            raise ConfigError(f"beam_step must be an integer >= 1, got {beam_step!r}")
        if no_return_range is not None and not no_return_range > 0:
            raise ConfigError(f"no_return_range must be > 0, got {no_return_range!r}")
        if not tolerance > 0:
            raise ConfigError(f"tolerance must be > 0 cells, got {tolerance!r}")
        if rotation_arm is not None and not rotation_arm >= 0:
            raise ConfigError(f"rotation_arm must be >= 0 m, got {rotation_arm!r}")
        self.slam = slam
        self.grid = grid
        self.beam_step = beam_step
        self.no_return_range = None if no_return_range is None else float(no_return_range)
        self.tolerance = float(tolerance)
        self.rotation_arm = None if rotation_arm is None else float(rotation_arm)
        self.lazy = bool(lazy)
        self.partial = bool(partial)
        self._boxes = self.partial and not grid.summed  # the tiles of partial redraws need the rays' boxes
        self.angles = slam.angles[::beam_step]
        self.n_integrated = 0
        self.version = -1                    # slam.poses_version at the last update
        self.n_rebuilds = 0
        self.n_redrawn = 0
        self.revision = 0
        self.built = np.zeros((0, 3))        # the poses the integrated scans were drawn at
        self.boxes = np.zeros((0, 4))        # the world boxes of their rays
        self.reach = 0.0                     # the longest beam integrated (m)

    def _scans(self, k0: int, k1: int) -> tuple[np.ndarray, np.ndarray]:
        """Ranges (decimated; no-return beams shortened) and hits of nodes ``k0 .. k1-1``."""
        return self._scans_of(self.slam.nodes[k0:k1])  # (not node_ranges: that lists every node)

    def _scans_of(self, nodes: list) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]
        b = len(self.slam.angles)
        n = len(nodes)
        r = np.array([nd.ranges for nd in nodes], dtype=float).reshape(n, b)[:, :: self.beam_step]
        h = np.array([nd.hits for nd in nodes], dtype=bool).reshape(n, b)[:, :: self.beam_step]
        if self.no_return_range is not None:
            r = np.where(h, r, np.minimum(r, self.no_return_range))
        return np.ascontiguousarray(r), np.ascontiguousarray(h)

    def _shifts(self) -> np.ndarray:
        """How far (m) each drawn node is from where it was drawn (see the module docstring)."""
        d = self.slam.graph.poses[: len(self.built)] - self.built
        arm = self.reach if self.rotation_arm is None else self.rotation_arm
        shift: np.ndarray = np.hypot(d[:, 0], d[:, 1]) + np.abs(wrap_angle(d[:, 2])) * arm
        return shift

    def moved(self) -> bool:
        """True if a node drawn into the grid is now more than ``tolerance`` cells from where
        it was drawn."""
        return len(self.built) > 0 and bool(np.max(self._shifts()) > self.tolerance * self.grid.resolution)

    def _redraw_moved(self) -> None:
        """The partial redraw (or, on a summed grid, the moves) of the module docstring."""
        nodes, poses = self.slam.nodes, self.slam.graph.poses
        moved = np.flatnonzero(self._shifts() > self.tolerance * self.grid.resolution)
        if self.grid.summed:
            r, h = self._scans_of([nodes[i] for i in moved])
            self.grid.erase_many(self.built[moved], r, self.angles, h)
            self.built[moved] = poses[moved]
            self.grid.integrate_many(self.built[moved], r, self.angles, h)
            self.n_redrawn += len(moved)
            return
        old = self.boxes[moved]
        self.built[moved] = poses[moved]
        r, _ = self._scans_of([nodes[i] for i in moved])
        self.boxes[moved] = ray_boxes(self.built[moved], r, self.angles)
        self.grid.cover(self.boxes[moved])
        tiles = self.grid.tiles_of(np.vstack([old, self.boxes[moved]]))
        again = np.flatnonzero(self.grid.boxes_meet(tiles, self.boxes))
        r, h = self._scans_of([nodes[i] for i in again])
        self.grid.redraw(tiles, self.built[again], r, self.angles, h)
        self.n_redrawn += len(again)

    def update(self, *, check: bool = True, force: bool = False) -> OccupancyGrid:
        """Bring the grid up to date and return it.

        Rebuilds from every node when ``force``, or when ``check`` and :meth:`moved` (with
        ``lazy``: only if the poses changed since the last update; with ``partial``: redraws
        the moved nodes' tiles instead); then integrates the nodes made since the last update.
        """
        s = self.slam
        n = s.n_nodes
        poses = s.graph.poses
        k0 = self.n_integrated
        recheck = check and (not self.lazy or s.poses_version != self.version)
        if force or (recheck and self.moved()):
            if self.partial and not force:
                self._redraw_moved()
            else:
                r, h = self._scans(0, n)
                self.grid.rebuild(poses[:n], r, self.angles, h)
                self.built = poses[:n].copy()
                if self._boxes:
                    self.boxes = ray_boxes(self.built, r, self.angles)
                self.reach = float(r.max()) if r.size else 0.0
                self.n_redrawn += n
                k0 = n
            self.n_rebuilds += 1
            self.revision += 1
        if n > k0:
            r, h = self._scans(k0, n)
            self.grid.integrate_many(poses[k0:n], r, self.angles, h)
            self.built = np.vstack([self.built, poses[k0:n]])
            if self._boxes:
                self.boxes = np.vstack([self.boxes, ray_boxes(poses[k0:n], r, self.angles)])
            self.reach = max(self.reach, float(r.max()) if r.size else 0.0)
            self.revision += 1
        self.version = s.poses_version
        self.n_integrated = n
        return self.grid
