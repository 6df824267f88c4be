"""Settings of the explorer (one frozen dataclass, every field documented and constrained).

The ``explore`` section of :class:`slamstop.config.RunConfig`; see :mod:`slamstop.settings`
for how the constraints are declared and checked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal, get_args

from ..settings import Fraction, NonNegative, OpenFraction, Positive, PositiveInt, Section

__all__ = ["ExploreConfig", "MAP_REDRAWS", "MapRedraw", "UTILITY_MODES", "UtilityMode"]

#: how candidates are ranked: ``"dopt"`` = argmax U of the hypothetical graph (the paper);
#: ``"per_metre"`` = the change of log U divided by the path length (gains) or multiplied by
#: it (losses), i.e. distance-normalised.
UtilityMode = Literal["dopt", "per_metre"]
UTILITY_MODES: tuple[str, ...] = get_args(UtilityMode)

#: how the grid follows a correction that moved nodes by more than a cell: ``"rebuild"`` = every
#: node drawn again at its estimate; ``"partial"`` = only the moved nodes get their estimate, and
#: only the tiles their rays met are redrawn; ``"move"`` = the grid keeps integer sums of its updates and
#: only the moved nodes' scans are erased and drawn again at their estimates
#: (:class:`slamstop.slam.mapkeeper.MapKeeper`).
MapRedraw = Literal["rebuild", "partial", "move"]
MAP_REDRAWS: tuple[str, ...] = get_args(MapRedraw)


@dataclass(frozen=True)
class ExploreConfig(Section):
    """Everything the explorer decides with (defaults: the paper's robot, Karto-like SLAM)."""

    _section: ClassVar[str] = "explore"

    #: robot body radius (m); the planner keeps the centre at least this far from obstacles
    robot_radius: Positive = 0.2
    #: occupancy probability above which a map cell is an obstacle for planning and safety
    #: (free cells are those below the grid's ``free_thresh``; cells between are not traversable)
    occupied_above: OpenFraction = 0.5
    #: extra clearance (m) the planner prefers (cells closer are allowed but expensive)
    inflation_margin: NonNegative = 0.15
    #: cost added per cell at the obstacle boundary of the margin zone (decays with distance)
    obstacle_cost: NonNegative = 8.0
    #: distance (m) over which the obstacle cost decays beyond the margin
    obstacle_cost_decay: Positive = 0.25
    #: extra cost per cell next to unknown space (unknown cells themselves are not traversable)
    unknown_cost: NonNegative = 4.0
    #: linear / angular speed limits of the follower (m/s, rad/s)
    max_v: Positive = 0.2
    max_w: Positive = 0.8
    #: pure-pursuit look-ahead distance (m)
    lookahead: Positive = 0.35
    #: heading error (rad) above which the follower turns in place
    turn_in_place: Positive = 0.7
    #: a goal is reached within this distance (m)
    goal_tolerance: Positive = 0.2
    #: frontier clusters with fewer cells are ignored
    min_frontier_cells: PositiveInt = 15
    #: goal cells are searched this far (m) around a frontier cluster
    goal_search_radius: Positive = 0.6
    #: a frontier step also ends once no frontier cell is left this close (m) to its target
    frontier_done_radius: Positive = 0.5
    #: failed goals are blacklisted; goals within this distance (m) of one are skipped
    blacklist_radius: Positive = 0.4
    #: when every reachable frontier goal is blacklisted, the blacklist is cleared and they are
    #: retried, at most once every this many steps (counted from the start)
    blacklist_retry_steps: PositiveInt = 10
    #: abort a step when the remaining path length has not dropped by ``progress_min`` (m)
    #: for ``progress_timeout`` seconds
    progress_timeout: Positive = 20.0
    progress_min: Positive = 0.1
    #: step time limit: ``step_timeout_base + step_timeout_factor * path_length / max_v`` (s)
    step_timeout_base: Positive = 20.0
    step_timeout_factor: NonNegative = 2.0
    #: ranking of candidates (see :data:`UTILITY_MODES`); ``"dopt"`` is the paper's pure argmax U
    #: (slower to cover: see docs/explore.md)
    utility: UtilityMode = "per_metre"
    #: at most this many candidates are scored per step (the nearest by path length)
    max_candidates: PositiveInt = 16
    #: planning horizon (m of path cost: the costmap's cost times the resolution, so a metre of
    #: open floor costs 1 m, a metre along a wall or next to unknown space more). With a
    #: horizon, a step plans (costmap, Dijkstra, frontiers) in the window of the cells within
    #: it, and scores the frontiers whose goals are there; only when none is (or all of them are
    #: blacklisted) does it plan over the whole map. Its cost per step is then that of the
    #: window, whatever the world's size. 0: the whole map every step (the paper's planner)
    plan_horizon: NonNegative = 0.0
    #: predicted information of a new chain edge: known fraction of the map within this
    #: half-size (m) of the new node decides between the scan-matched and odometry-only weight
    known_window: Positive = 1.5
    #: predicted weights from the place: a new node's chain edge gets the mean weight of the
    #: scan-matched edges at the old nodes within ``closure_radius`` (the ``closure_neighbours``
    #: nearest) instead of the graph's median, and an expected closure with an old node that has
    #: closures their mean weight instead of the median closure's (a corridor constrains scan
    #: matching less than a cluttered room); the medians where the place has no such edge
    local_weights: bool = False
    #: expected loop closures: old nodes within this distance (m) of a new node, with free line
    #: of sight and at least ``min_overlap`` of their scan points in view, are closed
    closure_radius: Positive = 2.5
    min_overlap: Fraction = 0.5
    #: nearest old nodes examined per new node
    closure_neighbours: PositiveInt = 4
    #: exploitation (no frontier left): revisit candidates are old nodes at least this far (m)
    #: from the robot, at most ``max_candidates`` of them spread over the graph
    revisit_min_distance: NonNegative = 2.0
    #: safety: motion stops (the robot turns) when the commanded arc would bring the body
    #: within ``safety_margin`` (m) of a mapped obstacle cell's square in the next
    #: ``safety_horizon`` (m), or nearer to it when it already stands that close
    safety_margin: NonNegative = 0.02
    safety_horizon: Positive = 0.25
    #: the safety stop also checks the arc against the latest scan's returns (the last node's
    #: scan, placed by the odometry since), as a local costmap's obstacle layer does, so that
    #: a wall the map holds a few decimetres off (a pass not yet closed to this one) or has not
    #: yet marked still stops the robot; False: the map only
    safety_scan: bool = True
    #: recovery: after a collision or when the planner finds no path, back up this far (m)
    recovery_backup: NonNegative = 0.15
    #: every this many-th beam of a scan goes into the explorer's occupancy grid (the SLAM
    #: front end matches all beams)
    map_beam_step: PositiveInt = 3
    #: how the grid follows a correction (``MapRedraw``): ``"move"`` (a summed grid: only the
    #: moved nodes' scans are erased and drawn again, exactly; the cost follows the correction,
    #: not the map), ``"rebuild"`` (every node drawn again into a clamped grid: exact at the
    #: current estimates) or ``"partial"`` (a clamped grid, the moved nodes' tiles only); with
    #: ``move`` and ``partial`` every node is drawn within a cell of its estimate
    map_redraw: MapRedraw = "move"
