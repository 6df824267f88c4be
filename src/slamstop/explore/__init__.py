"""slamstop.explore: where to go (see DESIGN.md and docs/explore.md).

* :class:`ExploreConfig`: the explorer's settings.
* :class:`MapView` / :func:`costmap`: the SLAM map as free / occupied / unknown layers and the
  planner's costs.
* :func:`find_frontiers` (:class:`Frontier`), :class:`Blacklist`.
* :func:`astar`, :func:`dijkstra`, :func:`extract_path`: grid planning; :class:`PurePursuit`.
* :class:`UtilityModel`: hypothetical graphs of candidate paths scored by D-optimality.
* :class:`ActiveSlamAgent` and the :class:`RobotInterface` it drives; the agent's parts:
  :class:`Mapper` (SLAM, grid, view, pose), :class:`Planner` (a :class:`Plan`, a
  :class:`Choice`), :class:`Motion` and :class:`Driver` (safety stop, path following),
  :class:`Recovery`, :class:`Emitter` (step records).
"""

from .agent import ActiveSlamAgent, StepOutcome
from .config import UTILITY_MODES, ExploreConfig
from .driver import Driver, Motion
from .emitter import Emitter
from .follower import PurePursuit
from .frontiers import Blacklist, Frontier, find_frontiers, frontier_cells
from .mapper import Mapper
from .maps import Costmap, MapView, costmap
from .planner import Choice, Plan, Planner, Target
from .planning import astar, densify, dijkstra, extract_path, path_blocked, path_length, smooth_path
from .recovery import Recovery
from .robot import RobotInterface
from .utility import ScoredCandidate, UtilityModel, odometry_information, rank, resample_path

__all__ = [
    "ExploreConfig", "UTILITY_MODES", "MapView", "Costmap", "costmap", "Frontier", "frontier_cells",
    "find_frontiers", "Blacklist", "astar", "dijkstra", "smooth_path", "densify", "extract_path", "path_length",
    "path_blocked",
    "PurePursuit", "UtilityModel", "ScoredCandidate", "odometry_information", "rank", "resample_path",
    "ActiveSlamAgent", "RobotInterface", "StepOutcome",
    "Mapper", "Planner", "Plan", "Target", "Choice", "Motion", "Driver", "Recovery", "Emitter",
]
