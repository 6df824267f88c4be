"""slamstop.slam: what the robot believes — scan matching, occupancy grid, graph-SLAM front end
and GTSAM back end (see DESIGN.md and docs/slam.md)."""

from .backend import GtsamBackend
from .config import SlamConfig
from .frontend import GraphSlam, LoopClosure
from .grid import OccupancyGrid
from .pipeline import SlamRun, interpolate_trajectory, run_slam, write_outputs
from .plot import plot_graph_map, save_graph_map
from .scanmatch import (
    CorrelativeScanMatcher,
    MatchResult,
    covariance_in_body_frame,
    decimate_points,
    scan_to_points,
    thin_indices,
)
from .walls import WallDirection, direction_gap, largest_gap, wall_directions

__all__ = [
    "CorrelativeScanMatcher", "MatchResult", "scan_to_points", "decimate_points", "thin_indices",
    "covariance_in_body_frame",
    "OccupancyGrid", "GtsamBackend", "GraphSlam", "SlamConfig", "LoopClosure",
    "SlamRun", "run_slam", "write_outputs", "plot_graph_map", "save_graph_map", "interpolate_trajectory",
    "WallDirection", "wall_directions", "direction_gap", "largest_gap",
]
