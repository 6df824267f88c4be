"""The explorer's belief: graph SLAM, the occupancy grid kept in step with it, the map view and
the pose estimate (:class:`Mapper`).

* **Sensing.** The robot's odometry increments are accumulated into the odometry pose
  (:meth:`Mapper.advance`); a scan is taken when the robot says one is due *and* the odometry
  moved enough since the last node for the front end to make a node of it
  (``node_distance`` / ``node_angle``), so every scan becomes a node. The first scan is taken
  when the mapper is made.
* **Map upkeep.** Each new node's scan is integrated into the grid at once (every
  ``beam_step``-th beam, no-return beams whole). When an optimisation moved a node by more
  than one cell (rotations weighted by the laser range) since it was drawn,
  :meth:`Mapper.refresh` brings the grid up to date (:class:`~slamstop.slam.mapkeeper.MapKeeper`):
  with ``redraw="move"`` (the default) the grid is a summed one and only the moved nodes'
  scans are erased and drawn at their new estimates, so the cost follows the correction, not
  the map's size; ``"rebuild"`` draws every node scan again at its estimate into a clamped
  grid; ``"partial"`` draws only the moved nodes at their new estimates into a clamped grid,
  redrawing the tiles their rays met.
* **Map view.** :attr:`Mapper.view` is the grid as free / occupied / known layers
  (:class:`~slamstop.explore.maps.MapView`), made again only when the grid changed (from the
  last view and the box of the cells written since, while the grid array is the same); the
  views share one :class:`~slamstop.explore.maps.LayerCache`, so each costmap's clearance is derived
  from the previous one around what changed.
* **Latest scan.** :attr:`Mapper.last_scan`: the last node's returns in its laser frame and
  that node's estimate, for the safety stop (``explore.safety_scan``).
* **Pose.** :meth:`Mapper.pose_estimate`: the last node's estimate composed with the odometry
  since that node.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..graph.se2 import between_one, compose_one
from ..slam import GraphSlam, OccupancyGrid, SlamConfig, scan_to_points
from ..slam.mapkeeper import MapKeeper
from .config import MAP_REDRAWS, MapRedraw
from .maps import LayerCache, MapView
from .robot import RobotInterface

__all__ = ["Mapper", "ScanObstacles"]


@dataclass(frozen=True)
class ScanObstacles:
    """The returns of a scan for the safety stop: ``points`` (k, 2) in the scan's laser frame,
    sorted by their distance from its origin (``ranges``, ascending), and ``frame``, that
    frame's pose in the map. Sorted, a check near the robot looks only at the returns whose
    range can be within its reach (:func:`~slamstop.explore.driver.arc_unsafe`)."""

    points: np.ndarray
    ranges: np.ndarray
    frame: np.ndarray

    @classmethod
    def of(cls, points: np.ndarray, frame: np.ndarray) -> ScanObstacles:
        """The returns ``points`` (any order) of a scan taken at ``frame``."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        r = np.hypot(pts[:, 0], pts[:, 1])
        order = np.argsort(r, kind="stable")
        return cls(np.ascontiguousarray(pts[order]), np.ascontiguousarray(r[order]),
                   np.asarray(frame, dtype=float))


class Mapper:
    """SLAM and map upkeep for a robot.

    Args:
        robot: the robot (its laser geometry, scans, time).
        slam_config: settings of the SLAM front end.
        grid_resolution: occupancy grid cell size (m).
        beam_step: every ``beam_step``-th beam goes into the grid (matching uses all).
        occupied_above: occupancy probability above which a cell of the view is an obstacle.
        redraw: how the grid follows corrections (``explore.map_redraw``): ``"move"`` (a
            summed grid: moved scans only), ``"rebuild"`` or ``"partial"`` (partial redraws).
    """

    def __init__(self, robot: RobotInterface, slam_config: SlamConfig | None = None, *,
                 grid_resolution: float = 0.05, beam_step: int = 3, occupied_above: float = 0.5,
                 redraw: MapRedraw = "move") -> None:
        if redraw not in MAP_REDRAWS:
            raise ConfigError(f"redraw must be one of {', '.join(MAP_REDRAWS)}, got {redraw!r}")
        partial = redraw != "rebuild"
        angles = np.asarray(robot.angles, dtype=float)
        self.robot = robot
        self.slam = GraphSlam(angles, slam_config)
        self.grid = OccupancyGrid(resolution=grid_resolution, tight_growth=partial, summed=redraw == "move")
        #: laser range (m) and field of view (rad)
        self.max_range = float(robot.max_range)
        self.fov = float(angles.max() - angles.min()) if len(angles) > 1 else 0.0
        self.occupied_above = float(occupied_above)
        self.keeper = MapKeeper(self.slam, self.grid, beam_step=beam_step, no_return_range=None,
                                tolerance=1.0, rotation_arm=self.max_range, lazy=False,
                                partial=partial)
        #: odometry pose (the composition of every increment the robot reported)
        self.odom = np.zeros(3)
        #: robot time and odometry pose of every scan (every scan is a node)
        self.scan_times: list[float] = []
        self.scan_odometry: list[np.ndarray] = []
        #: wall-clock seconds spent in the SLAM front end (``GraphSlam.add_scan``), for profiling
        self.slam_seconds = 0.0
        #: the views' shared costmap layers (free-cell clearance kept up to date incrementally)
        self.layers = LayerCache()
        self._view: MapView | None = None
        self._view_revision = -1
        self._view_array: np.ndarray | None = None  # the grid array the view was made of
        #: views made from the previous one and the box of the cells written since (not the whole grid)
        self.view_updates = 0
        self._scan_node: object = None
        self._scan = ScanObstacles.of(np.empty((0, 2)), np.zeros(3))
        self.sense(force=True)

    @property
    def time(self) -> float:
        """The robot's time (s)."""
        return float(self.robot.time)

    # ------------------------------------------------------------------ sensing
    def node_due(self) -> bool:
        """True if the odometry moved enough since the last node for the front end to make one."""
        d = between_one(self.slam.nodes[-1].odom, self.odom)
        sc = self.slam.config
        return not (math.hypot(d[0], d[1]) < sc.node_distance and abs(d[2]) < sc.node_angle)

    def sense(self, force: bool = False) -> bool:
        """Take a scan if one is due and the front end would make a node of it (always with
        ``force``); True if a node was made (its scan is then in the grid)."""
        if not force and not (self.robot.scan_due and self.node_due()):
            return False
        ranges = np.asarray(self.robot.scan(), dtype=float)
        hits = ranges < self.max_range
        t0 = time.perf_counter()
        made = self.slam.add_scan(self.odom.copy(), ranges, hits, self.time)
        self.slam_seconds += time.perf_counter() - t0
        if made:
            self.scan_times.append(self.time)
            self.scan_odometry.append(self.odom.copy())
            self.keeper.update(check=False)
        return made

    def advance(self, odometry: np.ndarray) -> bool:
        """Add the odometry increment of one control period, then :meth:`sense`."""
        self.odom = compose_one(self.odom, odometry)
        return self.sense()

    # ------------------------------------------------------------------ map
    def refresh(self) -> MapView:
        """Rebuild the grid (or redraw / move the moved nodes, see ``redraw``) if a node moved more
        than a cell since it was drawn, and integrate any new node; the current view."""
        self.keeper.update()
        return self.view

    @property
    def view(self) -> MapView:
        """The grid as a :class:`MapView` (cached until the grid changes)."""
        if self._view is None or self._view_revision != self.keeper.revision:
            box = self.grid.take_touched()
            if self._view is not None and self.grid.log_odds is self._view_array:
                # same array since the last view (no growth, no rebuild): only the box changed
                self._view = self._view.updated(self.grid, box, self.occupied_above)
                self.view_updates += 1
            else:
                self._view = MapView.from_grid(self.grid, occupied_above=self.occupied_above, layers=self.layers)
            self._view_array = self.grid.log_odds
            self._view_revision = self.keeper.revision
        return self._view

    @property
    def last_scan(self) -> ScanObstacles:
        """The returns of the last node's scan (every beam that hit something) in its laser
        frame, and that node's current estimate: where the latest scan puts the obstacles
        around the robot, relative to :meth:`pose_estimate` by the odometry since the node
        (the safety stop's ``safety_scan``). Sorted once per node."""
        node = self.slam.nodes[-1]
        if self._scan_node is not node:
            self._scan = ScanObstacles.of(scan_to_points(node.ranges, self.slam.angles, node.hits), np.zeros(3))
            self._scan_node = node
        return ScanObstacles(self._scan.points, self._scan.ranges, self.slam.graph.poses[self.slam.n_nodes - 1])

    # ------------------------------------------------------------------ pose
    def pose_estimate(self) -> np.ndarray:
        """The robot's pose in the map frame: last node's estimate ⊕ odometry since it."""
        k = self.slam.n_nodes - 1
        return compose_one(self.slam.graph.poses[k], between_one(self.slam.nodes[k].odom, self.odom))

    def node_trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Times and current pose estimates of every scan (every scan is a node)."""
        return np.asarray(self.scan_times), self.slam.graph.poses.copy()
