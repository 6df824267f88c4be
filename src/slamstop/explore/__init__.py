"""slamstop.explore: where to go (see DESIGN.md and docs/explore.md).

* :class:`ExploreConfig`: the explorer's settings.
* :class:`MapView` / :func:`costmap`: the SLAM map as free / occupied / unknown layers and the
  planner's costs.
* :func:`find_frontiers` (:class:`Frontier`), :class:`Blacklist`.
* :func:`astar`, :func:`dijkstra`, :func:`extract_path`: grid planning; :class:`PurePursuit`.
* :class:`UtilityModel`: hypothetical graphs of candidate paths scored by D-optimality.
* :class:`ActiveSlamAgent` and the :class:`RobotInterface` it drives.
"""

from .agent import ActiveSlamAgent, RobotInterface, StepOutcome
from .config import UTILITY_MODES, ExploreConfig
from .follower import PurePursuit
from .frontiers import Blacklist, Frontier, find_frontiers, frontier_cells
from .maps import Costmap, MapView, costmap
from .planning import astar, densify, dijkstra, extract_path, path_blocked, path_length, smooth_path
from .utility import ScoredCandidate, UtilityModel, odometry_information, rank, resample_path

__all__ = [
    "ExploreConfig", "UTILITY_MODES", "MapView", "Costmap", "costmap", "Frontier", "frontier_cells",
    "find_frontiers", "Blacklist", "astar", "dijkstra", "smooth_path", "densify", "extract_path", "path_length", "path_blocked",
    "PurePursuit", "UtilityModel", "ScoredCandidate", "odometry_information", "rank", "resample_path",
    "ActiveSlamAgent", "RobotInterface", "StepOutcome",
]
