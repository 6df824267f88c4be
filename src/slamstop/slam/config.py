"""Settings of the graph-SLAM system: the ``slam`` section of :class:`slamstop.config.RunConfig`.

One frozen dataclass, every field documented and constrained (see :mod:`slamstop.settings`).
The front end (:class:`slamstop.slam.GraphSlam`) reads the matching, node and loop-closure
fields; the map keepers read ``grid_resolution``; ``slamstop slam`` also reads the log fields
(``no_return_range``, ``final_batch``, ``max_range``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, ClassVar, Literal

from ..settings import Fraction, NonNegative, NonNegativeInt, OpenFraction, Positive, PositiveInt, Range, Section
from .scanmatch import CorrelativeScanMatcher

__all__ = ["SlamConfig"]


@dataclass(frozen=True)
class SlamConfig(Section):
    """Settings of the graph-SLAM system (defaults: Karto's, as used by the paper)."""

    _section: ClassVar[str] = "slam"

    #: travel (m) / rotation (rad) of the odometry since the last node that creates a node
    node_distance: Positive = 0.3
    node_angle: Positive = 0.3
    #: voxel size (m) of the query point decimation (makes cost independent of beam count)
    point_cell: Positive = 0.05
    #: returns farther than this (m) are not used for matching (they still go into the map);
    #: keeps the lookup grids of long-range (unclipped) scans small
    match_max_range: Positive = 10.0
    #: local map for sequential matching: scans of the last N nodes
    local_map_nodes: PositiveInt = 6
    #: sequential search window: half sizes (m, rad)
    seq_window_xy: Positive = 0.25
    seq_window_theta: Positive = math.radians(8.0)  # noqa: RUF009 (an immutable float)
    #: minimum response of a sequential match (else the edge is odometry only)
    seq_min_score: Fraction = 0.3
    #: odometry noise model (used when a sequential match fails, and as the prior that keeps
    #: a degenerate match, e.g. along a corridor, near the odometry): translation sigma =
    #: a + b * distance (m); rotation sigma = a + b * |turn| + c * distance (rad)
    odom_sigma_xy: tuple[Positive, NonNegative] = (0.05, 0.3)
    odom_sigma_theta: tuple[Positive, NonNegative, NonNegative] = (math.radians(3.0), 0.3, 0.1)
    #: also fuse the odometry's rotation with the match (off: wheel odometry headings are
    #: biased, e.g. on the Intel log, and a rotation is always well observed by a 180 deg scan)
    odom_prior_rotation: bool = False
    #: estimate the odometry's rotational precision from the data and fuse its rotation where
    #: it is the more precise (ignored with ``odom_prior_rotation``): over the last 200
    #: sequential matches, ``s = 1.4826 median |d|`` with ``d`` the match's rotation minus the
    #: odometry's (a robust standard deviation); while ``s`` is below the median rotational
    #: standard deviation the matches claim, the odometry's rotation is fused with variance
    #: ``s^2``, an upper bound of its error variance (``Var d = var_odometry + var_match`` for
    #: independent errors). Wheel odometry that disagrees with the matches by more than they
    #: claim (Intel: median |d| 1.2 deg on straight edges, the matches claim 0.36) is never
    #: fused; docs/slam.md, "Twelfth round"
    odom_rotation_auto: bool = False
    #: loop-closure search radius (m) around the new node
    loop_radius: Positive = 4.0
    #: minimum chain size (consecutive nodes within the radius)
    loop_chain_min: PositiveInt = 15
    #: a chain's reference with more points than this (a place passed or turned in many
    #: times) is thinned to its first point in each cell of the matcher's grid before it is
    #: matched, which bounds a match's cost by the place's size instead of the number of
    #: visits; smaller references are matched as they are; 0: never thinned
    loop_reference_max_points: NonNegativeInt = 20000
    #: nodes less than this path distance (m) behind the new node are the recent chain
    loop_exclude_distance: NonNegative = 6.0
    #: loop-closure search window: half sizes (m, rad)
    loop_window_xy: Positive = 1.5
    loop_window_theta: Positive = math.radians(15.0)  # noqa: RUF009 (an immutable float)
    #: a smaller window tried first (0 = off); the full window only if its optimum is on
    #: the small window's border or below the minimum response
    loop_near_window_xy: NonNegative = 0.4
    loop_near_window_theta: NonNegative = math.radians(5.0)  # noqa: RUF009 (an immutable float)
    #: verification: minimum response, maximum translational sigma (m), consistency gate
    loop_min_score: Fraction = 0.55
    loop_max_sigma: Positive = 0.1
    loop_chi2_gate: Positive = 30.0
    #: at most this many closures per new node (the nearest chains first); the next node
    #: tries again, so one is enough to close a loop, and it halves the search cost
    loop_max_per_node: NonNegativeInt = 1
    #: besides the nearest chains, node k is matched against the pass around the old node
    #: within ``loop_informative_radius`` (m) whose pose relative to k the graph knows least
    #: (the largest bound of ``EdgeCovariances.translation_bound``), when that bound's sigma is
    #: at least ``loop_informative_sigma`` (m) and ``loop_informative_ratio`` times the nearest
    #: old node's (ratio 0: off): a place tied to the rest only through weak edges (a turn
    #: seen through few features) gets its own closure, where the nearest chain (a later pass
    #: that already agrees with the estimate) would take it all (docs/slam.md, "Informative
    #: closures")
    loop_informative_ratio: NonNegative = 3.0
    loop_informative_sigma: NonNegative = 0.2
    loop_informative_radius: Positive = 2.0
    #: loop-closure search: ``"fixed"`` (the windows above around the estimate, candidates
    #: within ``loop_radius``) or ``"adaptive"`` (candidate region and window sized by the
    #: uncertainty of the relative pose, each match gated against the prediction and accepted
    #: only with a pairwise-consistent partner; docs/slam.md, "Adaptive loop search")
    loop_search: Literal["fixed", "adaptive"] = "fixed"
    #: adaptive: the window's half sizes and the candidate region's margin are this many
    #: standard deviations of the relative pose (3: 99.7 % per axis)
    loop_sigma_k: Positive = 3.0
    #: adaptive: caps of the window's half sizes (m, rad) and of the region's margin (m)
    loop_max_window_xy: Positive = 15.0
    loop_max_window_theta: Positive = math.radians(45.0)  # noqa: RUF009 (an immutable float)
    #: adaptive: unmodelled drift added to every edge's covariance per metre of the edge
    #: (translational variance m^2/m, heading variance rad^2/m); the scan-match covariances
    #: alone describe random error, not the systematic error that makes real drift
    loop_drift_xy: NonNegative = 0.002
    loop_drift_theta: NonNegative = 1e-4
    #: adaptive: confidence of the chi-square gates (the Mahalanobis test of a match against
    #: the predicted relative pose; the pairwise consistency of two closures), 3 dof
    loop_gate_confidence: OpenFraction = 0.99
    #: adaptive: closures found at the last N nodes are compared pairwise; a closure is
    #: accepted once it belongs to a mutually consistent set of at least ``loop_pcm_min``
    #: closures, and rejected if it leaves the window without one
    loop_pcm_window: PositiveInt = 10
    loop_pcm_min: PositiveInt = 2
    #: adaptive: closures whose new nodes are less than this travel (m of odometry path) apart
    #: share their aliasing (overlapping scans of one place): they count as one of the
    #: ``loop_pcm_min`` independent members of a consistent set
    loop_pcm_separation: NonNegative = 1.0
    #: adaptive: ambiguity test of a match: it is ``aliased`` (rejected) when the best pose of
    #: the window at least ``loop_alias_radius`` (m) away from the optimum along x or y scores
    #: at least ``loop_alias_ratio`` times the optimum (a second, distinct peak; ratio 1: no test).
    #: fixed (``loop_confirm``): a correction this large needs two views of the old place
    loop_alias_radius: Positive = 0.2
    loop_alias_ratio: Fraction = 0.9
    #: adaptive: the ambiguity test looks for the second peak within at least this half size
    #: (m) around the estimate, also when the match came from the smaller near window (shelves
    #: and doors repeat every 0.3-1 m, so the true pose can lie just outside it)
    loop_alias_window: NonNegative = 1.0
    #: adaptive: a match from the uncertainty-sized (wide) window is ``aliased`` when the best pose
    #: of the near window around the prediction, at a distinct place (``loop_alias_radius`` away),
    #: scores at least ``loop_wide_ratio`` times as well: where the prediction fits nearly as
    #: well, the far optimum is a repeat of the place (the next shelf), not drift (1: no test)
    loop_wide_ratio: Fraction = 0.75
    #: fixed: test a match of the full loop window (found where the near window had none)
    #: against the graph's relative pose of its two nodes: it is rejected (``innovation``) when
    #: its Mahalanobis distance, with the relative pose's covariance from the graph's Fisher
    #: information at the current estimates plus the match's, passes the ``loop_gate_confidence``
    #: chi-square quantile (3 dof). On by default since 2026-12-21 (docs/slam.md, "Fifth round")
    loop_prior_gate: bool = True
    #: fixed: accept a match only through the adaptive search's pairwise consistency check
    #: (``loop_pcm_window``, ``loop_pcm_min``, ``loop_pcm_separation``: a member of a mutually
    #: consistent set of independent closures) instead of at once
    loop_pcm_fixed: bool = False
    #: fixed: a match that would correct the estimate (its relative pose against the estimate's
    #: differs by more than ``loop_confirm_xy`` m or ``loop_confirm_theta`` rad) is not added at
    #: once but must be confirmed: accepted only as a member of a set of independent closures
    #: (``loop_pcm_*``: new nodes ``loop_pcm_separation`` apart, and old nodes too where a member
    #: would move the node by ``loop_alias_radius`` or more) that pairwise imply the same
    #: correction to these limits; one that agrees with the estimate is added at once. On by
    #: default since 2026-12-24 (docs/slam.md, "Tenth round")
    loop_confirm: bool = True
    loop_confirm_xy: Positive = 0.05
    loop_confirm_theta: Positive = math.radians(1.0)  # noqa: RUF009 (an immutable float)
    #: fixed (``loop_confirm``): a confirmed correction needs at least one member measured from
    #: an old node that looked within this angle (rad) of the new scan's heading (a direct
    #: view of the place: scans that look apart by more overlap only through the old chain's
    #: estimate between them, and a set of such closures shares that estimate's error); pi:
    #: no condition. pi/2 (half the simulator's 180 deg laser) by default since 2026-12-24
    #: (docs/slam.md, "Eleventh round")
    loop_confirm_view: Annotated[float, Range(ge=0, le=math.pi)] = math.pi / 2
    #: fixed: measure a chain match from the chain node nearest to the matched pose whose
    #: heading is closest to the matched one (among those within ``loop_alias_radius`` of the
    #: nearest distance), not from the nearest node whatever its heading
    loop_anchor_heading: bool = False
    #: fixed: a chain match is matched again, in the near window (``loop_near_window_*``),
    #: against the scans of its anchor and this many chain nodes either side only, and measured
    #: from that (no match there: ``ambiguous``); 0: the chain match as it is
    loop_refine_nodes: NonNegativeInt = 0
    #: adaptive: a match whose rotational standard deviation exceeds this (rad) is
    #: ``ambiguous`` too: close to walls (a 5 m laser in a room) the heading is weakly seen,
    #: and such matches err by 3-4 deg at a claimed 0.7-1 deg
    loop_max_sigma_theta: Positive = math.radians(0.6)  # noqa: RUF009 (an immutable float)
    #: scan matcher settings (``match_point_correlation``: how many query points count as one
    #: independent measurement in the match covariance, >= 1)
    match_resolution: Positive = 0.02
    match_smear_sigma: Positive = 0.04
    match_angle_resolution: Positive = math.radians(0.5)  # noqa: RUF009 (an immutable float)
    match_point_correlation: Annotated[float, Range(ge=1)] = 4.0
    #: back end
    robust_kernel: Literal["cauchy", "huber"] | None = "cauchy"
    robust_k: Positive = 3.0
    #: occupancy grid cell size (m) of the map built from the node scans
    grid_resolution: Positive = 0.05
    #: logs (``slamstop slam``): beams without a return (max-range readings) clear free space
    #: up to this range only (m); with the paper's 5 m laser this is the whole beam, for an
    #: 80 m log it keeps no-return readings from erasing the map through glass
    no_return_range: Positive = 5.0
    #: logs: one Levenberg-Marquardt batch optimisation at the end of the log
    final_batch: bool = True
    #: logs: laser range limit (m); readings beyond are no-return (``None``: the log's own)
    max_range: Positive | None = None

    def matcher(self, levels: int = 4) -> CorrelativeScanMatcher:
        """The scan matcher these settings describe (``levels``: the most coarse levels of
        its branch and bound; the adaptive loop search uses more for its large windows)."""
        return CorrelativeScanMatcher(
            resolution=self.match_resolution, smear_sigma=self.match_smear_sigma,
            angle_resolution=self.match_angle_resolution, point_correlation=self.match_point_correlation,
            levels=levels,
        )
