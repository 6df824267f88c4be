"""Settings of the explorer (one frozen dataclass, every field documented)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from ..errors import ConfigError

__all__ = ["ExploreConfig", "UTILITY_MODES"]

#: how candidates are ranked: ``"dopt"`` = argmax U of the hypothetical graph (the paper);
#: ``"per_metre"`` = the change of log U divided by the path length (gains) or multiplied by
#: it (losses), i.e. distance-normalised.
UTILITY_MODES = ("dopt", "per_metre")


@dataclass(frozen=True)
class ExploreConfig:
    """Everything the explorer decides with (defaults: the paper's robot, Karto-like SLAM)."""

    #: robot body radius (m); the planner keeps the centre at least this far from obstacles
    robot_radius: float = 0.2
    #: occupancy probability above which a map cell is an obstacle for planning and safety
    #: (free cells are those below the grid's ``free_thresh``; cells between are not traversable)
    occupied_above: float = 0.5
    #: extra clearance (m) the planner prefers (cells closer are allowed but expensive)
    inflation_margin: float = 0.15
    #: cost added per cell at the obstacle boundary of the margin zone (decays with distance)
    obstacle_cost: float = 8.0
    #: distance (m) over which the obstacle cost decays beyond the margin
    obstacle_cost_decay: float = 0.25
    #: extra cost per cell next to unknown space (unknown cells themselves are not traversable)
    unknown_cost: float = 4.0
    #: linear / angular speed limits of the follower (m/s, rad/s)
    max_v: float = 0.2
    max_w: float = 0.8
    #: pure-pursuit look-ahead distance (m)
    lookahead: float = 0.35
    #: heading error (rad) above which the follower turns in place
    turn_in_place: float = 0.7
    #: a goal is reached within this distance (m)
    goal_tolerance: float = 0.2
    #: frontier clusters with fewer cells are ignored
    min_frontier_cells: int = 15
    #: goal cells are searched this far (m) around a frontier cluster
    goal_search_radius: float = 0.6
    #: a frontier step also ends once no frontier cell is left this close (m) to its target
    frontier_done_radius: float = 0.5
    #: failed goals are blacklisted; goals within this distance (m) of one are skipped
    blacklist_radius: float = 0.4
    #: when every reachable frontier goal is blacklisted, the blacklist is cleared and they are
    #: retried, at most once every this many steps (counted from the start)
    blacklist_retry_steps: int = 10
    #: abort a step when the remaining path length has not dropped by ``progress_min`` (m)
    #: for ``progress_timeout`` seconds
    progress_timeout: float = 20.0
    progress_min: float = 0.1
    #: step time limit: ``step_timeout_base + step_timeout_factor * path_length / max_v`` (s)
    step_timeout_base: float = 20.0
    step_timeout_factor: float = 2.0
    #: ranking of candidates (see :data:`UTILITY_MODES`); ``"dopt"`` is the paper's pure argmax U
    #: (slower to cover: see docs/explore.md)
    utility: str = "per_metre"
    #: at most this many candidates are scored per step (the nearest by path length)
    max_candidates: int = 16
    #: predicted information of a new chain edge: known fraction of the map within this
    #: half-size (m) of the new node decides between the scan-matched and odometry-only weight
    known_window: float = 1.5
    #: expected loop closures: old nodes within this distance (m) of a new node, with free line
    #: of sight and at least ``min_overlap`` of their scan points in view, are closed
    closure_radius: float = 2.5
    min_overlap: float = 0.5
    #: nearest old nodes examined per new node
    closure_neighbours: int = 4
    #: exploitation (no frontier left): revisit candidates are old nodes at least this far (m)
    #: from the robot, at most ``max_candidates`` of them spread over the graph
    revisit_min_distance: float = 2.0
    #: safety: motion stops (the robot turns) when the commanded arc would bring the body
    #: within ``safety_margin`` (m) of a mapped obstacle cell's square in the next
    #: ``safety_horizon`` (m), or nearer to it when it already stands that close
    safety_margin: float = 0.02
    safety_horizon: float = 0.25
    #: recovery: after a collision or when the planner finds no path, back up this far (m)
    recovery_backup: float = 0.15

    def __post_init__(self) -> None:
        positive = ("robot_radius", "max_v", "max_w", "lookahead", "turn_in_place", "goal_tolerance",
                    "goal_search_radius", "frontier_done_radius", "blacklist_radius", "progress_timeout",
                    "progress_min", "step_timeout_base", "known_window", "closure_radius",
                    "obstacle_cost_decay", "safety_horizon")
        for name in positive:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"explore.{name} must be a positive number, got {v!r}")
        non_negative = ("inflation_margin", "obstacle_cost", "unknown_cost", "step_timeout_factor",
                        "revisit_min_distance", "recovery_backup", "safety_margin")
        for name in non_negative:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"explore.{name} must be a number >= 0, got {v!r}")
        for name in ("min_frontier_cells", "max_candidates", "closure_neighbours", "blacklist_retry_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"explore.{name} must be an integer >= 1, got {v!r}")
        if not 0.0 < self.occupied_above < 1.0:
            raise ConfigError(f"explore.occupied_above must be in (0, 1), got {self.occupied_above!r}")
        if not 0.0 <= self.min_overlap <= 1.0:
            raise ConfigError(f"explore.min_overlap must be in [0, 1], got {self.min_overlap!r}")
        if self.utility not in UTILITY_MODES:
            raise ConfigError(f"explore.utility must be one of {', '.join(UTILITY_MODES)}, got {self.utility!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain data (for ``run.json`` / ``config.yaml``)."""
        return asdict(self)
