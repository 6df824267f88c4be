"""The graph-SLAM front end: nodes, sequential edges, loop closures (Karto style).

* A node is created when the odometry has moved ``node_distance`` (m) or turned
  ``node_angle`` (rad) since the last node (Karto's minimum travel distance / heading).
* Its sequential edge is the scan match of the node's scan against a local map (the scans of
  the last ``local_map_nodes`` nodes), fused with the odometry increment as a Gaussian prior
  (so that a corridor, flat along its axis, keeps the odometry's estimate along it); the
  edge's information is the inverse of the fused covariance. Without a usable match the edge
  is the odometry increment with the odometry noise model.
* Loop-closure candidates: older nodes within ``loop_radius`` of the new node's estimate and
  more than ``loop_exclude_distance`` of travel away (outside the recent chain), grouped into
  chains of consecutive nodes; chains of at least ``loop_chain_min`` nodes are matched
  (largest search window) against the new scan. Besides the nearest chain, the informative
  try (``loop_informative_ratio``): the pass around the old node near k whose relative pose
  the graph knows least, when that is far less certain than the nearest one's.
* Verification: response >= ``loop_min_score`` and translational standard deviation <=
  ``loop_max_sigma``; then, after the optimisation the closure triggers, a consistency check:
  a closure whose residual chi2 exceeds ``loop_chi2_gate`` is removed again. Before that
  (``loop_prior_gate``, on by default), a match of the full window (where the near window had
  none) is tested against the graph's relative pose of its two nodes, with that pose's
  covariance from the graph's Fisher information (:func:`~slamstop.slam.loops.relative_covariance`).
* ``loop_search="adaptive"``: the candidate region and the window come from the uncertainty
  of the relative pose (:mod:`slamstop.slam.loops`), each match is gated against the
  prediction (Mahalanobis), rejected when a second, distinct peak of its response scores
  nearly as well (``aliased``), and accepted only in a pairwise-consistent set (PCM) that holds
  closures from scans at least ``loop_pcm_separation`` of travel apart (overlapping scans
  share their aliasing); rejections are counted by reason (``loop_rejections``). The
  default ``"fixed"`` is the search above.
* Back end: :class:`~slamstop.slam.backend.GtsamBackend` (ISAM2, robust loop factors).

The graph is exposed as a :class:`slamstop.graph.PoseGraph` (``GraphSlam.graph``) whose poses
are the latest estimate.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..errors import SlamstopError
from ..graph import PoseGraph
from ..graph.se2 import between, between_one, compose, wrap_angle
from .backend import GtsamBackend, edge_chi2
from .config import SlamConfig
from .loops import (
    EdgeCovariances,
    chi2_quantile,
    corrects,
    far_from_a_near_fit,
    information_factor,
    innovation_chi2,
    max_consistent_set,
    n_independent,
    pair_agrees,
    pair_chi2,
    relative_covariance,
    share_fate,
)
from .scanmatch import (
    MatchResult,
    covariance_in_body_frame,
    decimate_points,
    point_normals,
    scan_to_points,
    thin_indices,
)

__all__ = ["SlamConfig", "GraphSlam", "LoopClosure", "REJECTION_REASONS"]

#: why a loop-closure match was not kept: ``ambiguous`` (translational sigma above
#: ``loop_max_sigma``), ``aliased`` (adaptive: a second, distinct peak in the match's search
#: window scores nearly as well), ``innovation`` (Mahalanobis test against the predicted
#: relative pose: adaptive; fixed with ``loop_prior_gate``), ``inconsistent`` (adaptive, or
#: fixed with ``loop_pcm_fixed``: left the consistency window without a pairwise-consistent
#: set of ``loop_pcm_min`` closures), ``residual`` (chi2 after the optimisation above
#: ``loop_chi2_gate``), ``solver`` (the back end could not solve the graph with it and dropped
#: it: :meth:`GtsamBackend.update`)
REJECTION_REASONS = ("ambiguous", "aliased", "innovation", "inconsistent", "residual", "solver")

# coarse levels of the branch and bound for the adaptive (large) loop windows: 2^8 cells =
# 5 m blocks at 2 cm, so a 15 m window has few roots; the matcher picks fewer when cheaper
_WIDE_LEVELS = 8

# odom_rotation_auto: the statistics cover the last _ROT_WINDOW sequential matches and decide
# from _ROT_MIN_MATCHES on; the fused standard deviation is at least _ROT_MIN_SIGMA (rad)
_ROT_WINDOW = 200
_ROT_MIN_MATCHES = 50
_ROT_MIN_SIGMA = 1e-4
_NOT_FUSED = 1e6  # the rotation variance (rad^2) of a prior that leaves the match's rotation as it is


@dataclass(frozen=True)
class LoopClosure:
    """An accepted loop closure: edge i -> j with the match's response."""

    i: int
    j: int
    score: float


@dataclass
class _Hypothesis:
    """A loop-closure match waiting for (or having passed) the consistency check."""

    i: int                 # old node
    k: int                 # new node
    meas: np.ndarray       # T_ik
    info: np.ndarray       # information (tangent space of k)
    cov: np.ndarray        # its inverse
    score: float
    alt: float = 0.0       # runner-up response of the match (MatchResult.alt_score)
    accepted: bool = False
    shift: float = 0.0     # fixed search: how far (m) it would move k against the estimate


@dataclass
class _Node:
    odom: np.ndarray
    ranges: np.ndarray
    hits: np.ndarray
    distance: float               # odometry path length at the node
    time: float


class GraphSlam:
    """Online graph SLAM for a 2D laser with odometry.

    Feed every scan with :meth:`add_scan`; read :attr:`graph` (a PoseGraph with the current
    estimate), :attr:`node_ranges`, :attr:`n_optimizations`, :attr:`loop_closures`.

    Args:
        angles: the laser's beam angles (rad, laser frame).
        config: :class:`SlamConfig` (default: Karto-like settings).
    """

    def __init__(self, angles: np.ndarray, config: SlamConfig | None = None) -> None:
        self.config = config or SlamConfig()
        self.angles = np.asarray(angles, dtype=float).reshape(-1)
        if len(self.angles) == 0:
            raise SlamstopError("the laser needs at least one beam")
        self.matcher = self.config.matcher()
        self.backend = GtsamBackend(robust=self.config.robust_kernel, robust_k=self.config.robust_k)
        self.graph = PoseGraph()
        self.nodes: list[_Node] = []
        self.loop_closures: list[LoopClosure] = []
        #: loop-closure matches not kept, by reason (see ``REJECTION_REASONS``)
        self.loop_rejections: dict[str, int] = dict.fromkeys(REJECTION_REASONS, 0)
        self.n_sequential_fallbacks = 0
        #: ``odom_rotation_auto``: sequential edges that fused the odometry's rotation
        self.n_odometry_rotation_fusions = 0
        #: loop chains whose reference was thinned (``loop_reference_max_points``)
        self.n_thinned_references = 0
        self._rot_disagreement: deque[float] = deque(maxlen=_ROT_WINDOW)
        self._rot_sigma: deque[float] = deque(maxlen=_ROT_WINDOW)
        #: adaptive search: matches tried in a window larger than the near one
        self.n_wide_searches = 0
        self._edges = EdgeCovariances(self.config.loop_drift_xy, self.config.loop_drift_theta)
        c = self.config  # the edges' covariances are kept where a consistency check may need them
        self._keep_edges = (c.loop_search == "adaptive" or c.loop_pcm_fixed or c.loop_confirm
                            or c.loop_informative_ratio > 0)
        #: matches tried against the least certain old pass near the new node
        #: (``loop_informative_ratio``)
        self.n_informative_tries = 0
        #: fixed search (``loop_confirm``): matches that would correct the estimate by more than
        #: ``loop_confirm_xy`` / ``loop_confirm_theta`` and so waited for confirmation
        self.n_confirmation_waits = 0
        self._hyps: list[_Hypothesis] = []
        self._pair_cache: dict[tuple[tuple[int, int], tuple[int, int]], bool] = {}
        self._wide_matcher = self.config.matcher(levels=_WIDE_LEVELS)
        self._gate = chi2_quantile(self.config.loop_gate_confidence, 3)
        self.poses_version = 0      # bumps whenever existing node poses change (optimisation)
        self._scans = _NodeScans()  # every node's decimated scan points and their normals
        self._distances = np.zeros(64)  # odometry path length at each node (first n_nodes entries)
        self._distance = 0.0
        self._last_odom: np.ndarray | None = None

    # ----------------------------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return self.graph.n_nodes

    @property
    def n_rejected_loops(self) -> int:
        """Loop-closure matches not kept, all reasons (``loop_rejections``)."""
        return sum(self.loop_rejections.values())

    @property
    def n_optimizations(self) -> int:
        return self.backend.n_optimizations

    @property
    def distance(self) -> float:
        """Odometry path length so far (m)."""
        return self._distance

    @property
    def node_distances(self) -> np.ndarray:
        """Odometry path length (m) at which each node was made (``nodes[k].distance``; a
        read-only view, one entry per node)."""
        d: np.ndarray = self._distances[: len(self.nodes)]
        d.flags.writeable = False
        return d

    @property
    def node_ranges(self) -> list[np.ndarray]:
        return [n.ranges for n in self.nodes]

    @property
    def node_hits(self) -> list[np.ndarray]:
        return [n.hits for n in self.nodes]

    @property
    def node_odometry(self) -> np.ndarray:
        return np.array([n.odom for n in self.nodes]).reshape(-1, 3)

    def node_points(self, k: int) -> np.ndarray:
        """The decimated scan points of node k in its laser frame (read-only)."""
        return self._scans.points(k)

    def node_normals(self, k: int) -> np.ndarray:
        """The unit line normals of :meth:`node_points` (laser frame, read-only)."""
        return self._scans.normals(k)

    def node_points_world(self, k: int) -> np.ndarray:
        """The decimated scan points of node k in the world frame (current estimate)."""
        return self._scans.world_of(k, self.graph.poses)

    def _reference(self, nodes: range | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The scan points and normals of ``nodes`` (in that order) in the world frame at
        their current estimates."""
        if isinstance(nodes, range):
            idx = np.arange(nodes.start, nodes.stop, nodes.step, dtype=np.int64)
        else:
            idx = np.asarray(nodes, dtype=np.int64).reshape(-1)
        return self._scans.world(idx, self.graph.poses)

    def _chain_reference(self, chain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A loop chain's reference points and normals, thinned to the first point per grid
        cell when they are more than ``loop_reference_max_points``."""
        ref, nrm = self._reference(chain)
        limit = self.config.loop_reference_max_points
        if limit and len(ref) > limit:
            keep = thin_indices(ref, self.matcher.resolution)
            self.n_thinned_references += 1
            ref, nrm = ref[keep], nrm[keep]
        return ref, nrm

    # ----------------------------------------------------------------------------------------
    def add_scan(
        self, odometry: np.ndarray, ranges: np.ndarray, hits: np.ndarray | None = None, time: float = 0.0
    ) -> bool:
        """Process one scan taken at odometry pose ``odometry`` (of the laser).

        Returns True when the scan became a node.
        """
        odom = np.asarray(odometry, dtype=float).reshape(3)
        r = np.asarray(ranges, dtype=float).reshape(-1)
        if len(r) != len(self.angles):
            raise SlamstopError(f"scan has {len(r)} ranges, the laser has {len(self.angles)} beams")
        h = np.ones(len(r), dtype=bool) if hits is None else np.asarray(hits, dtype=bool).reshape(-1)
        if self._last_odom is not None:
            self._distance += float(np.hypot(*(odom[:2] - self._last_odom[:2])))
        self._last_odom = odom
        cfg = self.config
        if not self.nodes:
            self._new_node(odom, odom, r, h, time)
            self.backend.update()
            return True
        last = self.nodes[-1]
        delta = between(last.odom, odom)
        if math.hypot(delta[0], delta[1]) < cfg.node_distance and abs(delta[2]) < cfg.node_angle:
            return False

        k_prev = self.n_nodes - 1
        prev_pose = self.graph.poses[k_prev].copy()
        guess = compose(prev_pose, delta)
        pts = self._points(r, h)
        odo_cov = self.odometry_covariance(delta)
        meas, info = delta, np.linalg.inv(odo_cov)
        pose = guess
        ref, nrm = self._reference(range(max(0, k_prev - cfg.local_map_nodes + 1), k_prev + 1))
        m = self.matcher.match(ref, pts, guess, cfg.seq_window_xy, cfg.seq_window_theta, min_score=cfg.seq_min_score,
                               reference_normals=nrm, penalize=True)
        if m is None:  # odometry far off (a fast turn): once more with a larger window (2x, 3x)
            m = self.matcher.match(ref, pts, guess, 2 * cfg.seq_window_xy, 3 * cfg.seq_window_theta,
                                   min_score=cfg.seq_min_score, reference_normals=nrm, penalize=True)
        if m is not None:
            prior = _world_cov(odo_cov, prev_pose, guess)
            if not cfg.odom_prior_rotation:
                prior[2, :] = prior[:, 2] = 0.0
                prior[2, 2] = self._odometry_rotation_variance(m, guess)
            pose, cov_world = _fuse(m.pose, m.covariance, guess, prior)
            meas = between(prev_pose, pose)
            info = np.linalg.inv(covariance_in_body_frame(cov_world, pose[2]))
        else:
            self.n_sequential_fallbacks += 1
        k = self._new_node(pose, odom, r, h, time, pts)
        self.graph.add_edge(k_prev, k, meas, _sym(info))
        self.backend.add_edge(k_prev, k, meas, _sym(info))
        if self._keep_edges:  # (the consistency check's covariances)
            self._edges.add(k_prev, k, meas, _sym(info))
        if cfg.loop_search == "adaptive":
            self._close_loops_adaptive(k)
        else:
            self._close_loops(k, consistent=cfg.loop_pcm_fixed)
        return True

    def _odometry_rotation_variance(self, m: MatchResult, guess: np.ndarray) -> float:
        """The variance (rad^2) the odometry's rotation is fused with in a sequential edge:
        ``_NOT_FUSED`` unless ``odom_rotation_auto`` finds the odometry the more precise (see
        :class:`SlamConfig`); the statistics take every match as matched (before the fusion)."""
        if not self.config.odom_rotation_auto:
            return _NOT_FUSED
        self._rot_disagreement.append(abs(math.remainder(float(m.pose[2] - guess[2]), 2 * math.pi)))
        self._rot_sigma.append(math.sqrt(max(float(m.covariance[2, 2]), 0.0)))
        if len(self._rot_disagreement) < _ROT_MIN_MATCHES:
            return _NOT_FUSED
        s = 1.4826 * float(np.median(self._rot_disagreement))
        if s >= float(np.median(self._rot_sigma)):
            return _NOT_FUSED
        self.n_odometry_rotation_fusions += 1
        return max(s, _ROT_MIN_SIGMA) ** 2

    # ----------------------------------------------------------------------------------------
    def _points(self, r: np.ndarray, h: np.ndarray) -> np.ndarray:
        use = h & (r <= self.config.match_max_range)
        return decimate_points(scan_to_points(r, self.angles, use), self.config.point_cell)

    def _new_node(
        self, pose: np.ndarray, odom: np.ndarray, r: np.ndarray, h: np.ndarray, time: float,
        pts: np.ndarray | None = None,
    ) -> int:
        if pts is None:
            pts = self._points(r, h)
        k = self.graph.add_node(pose)
        self.backend.add_node(pose)
        self._scans.add(pts, point_normals(pts))
        self.nodes.append(_Node(odom.copy(), r.copy(), h.copy(), self._distance, float(time)))
        if k >= len(self._distances):
            self._distances = np.concatenate([self._distances, np.zeros(len(self._distances))])
        self._distances[k] = self._distance
        return k

    def odometry_covariance(self, delta: np.ndarray) -> np.ndarray:
        """Covariance (frame of the new pose) of an odometry increment ``delta`` under the
        configured odometry noise model (the information of a fallback sequential edge)."""
        c = self.config
        d = math.hypot(delta[0], delta[1])
        sxy = c.odom_sigma_xy[0] + c.odom_sigma_xy[1] * d
        sth = c.odom_sigma_theta[0] + c.odom_sigma_theta[1] * abs(delta[2]) + c.odom_sigma_theta[2] * d
        return np.diag([sxy**2, sxy**2, sth**2])

    _odometry_covariance = odometry_covariance  # the name the explorer used first

    def _candidate_chains(self, k: int) -> list[np.ndarray]:
        cfg = self.config
        dist = self._distances[:k]
        old = np.flatnonzero(dist < self._distances[k] - cfg.loop_exclude_distance)
        if len(old) < cfg.loop_chain_min:
            return []
        P = self.graph.poses
        d = np.hypot(P[old, 0] - P[k, 0], P[old, 1] - P[k, 1])
        near = old[d <= cfg.loop_radius]
        if len(near) < cfg.loop_chain_min:
            return []
        splits = np.flatnonzero(np.diff(near) != 1) + 1
        chains = [c for c in np.split(near, splits) if len(c) >= cfg.loop_chain_min]
        chains.sort(key=lambda c: float(np.min(np.hypot(P[c, 0] - P[k, 0], P[c, 1] - P[k, 1]))))
        return chains

    def _near_match(self, ref: np.ndarray, nrm: np.ndarray, pts: np.ndarray,
                    pose_k: np.ndarray, alias: bool = False) -> MatchResult | None:
        """The cheap first try of a loop closure (``loop_near_window_*``; None when off): the
        graph is usually consistent near a place seen before, so a small window first; its
        optimum counts only if it is inside the window, not on its border."""
        return self._near_search(ref, nrm, pts, pose_k, alias)[0]

    def _near_search(self, ref: np.ndarray, nrm: np.ndarray, pts: np.ndarray, pose_k: np.ndarray,
                     alias: bool = False, floor: float | None = None) -> tuple[MatchResult | None, MatchResult | None]:
        """:meth:`_near_match`, and the best pose of the near window whatever its response and
        place (None if below ``floor``, default ``loop_min_score``; responses below
        ``loop_min_score`` give no match)."""
        cfg = self.config
        wxy, wth = cfg.loop_near_window_xy, cfg.loop_near_window_theta
        if wxy <= 0:
            return None, None
        lo = cfg.loop_min_score if floor is None else min(floor, cfg.loop_min_score)
        if alias:
            m = self.matcher.match(ref, pts, pose_k, wxy, wth, min_score=lo, reference_normals=nrm,
                                   alias_radius=cfg.loop_alias_radius, alias_fraction=cfg.loop_alias_ratio,
                                   alias_window=cfg.loop_alias_window)
        else:
            m = self.matcher.match(ref, pts, pose_k, wxy, wth, min_score=lo, reference_normals=nrm)
        if m is None or m.score < cfg.loop_min_score:
            return None, m
        d = np.abs(m.pose - pose_k)
        d[2] = abs(wrap_angle(d[2]))
        if max(d[0], d[1]) > wxy - 2 * cfg.match_resolution or d[2] > wth - 2 * cfg.match_angle_resolution:
            return None, m
        return m, m

    def _anchor(self, chain: np.ndarray, pose: np.ndarray, by_heading: bool = False) -> int:
        """The old node a chain match is measured from: the chain's node nearest to the matched
        pose; ``by_heading``, among the nodes within ``loop_alias_radius`` of the nearest one's
        distance, the one whose heading is closest to the matched heading (where the robot
        turned on the spot, the node that looked the same way)."""
        P = self.graph.poses
        d = np.hypot(P[chain, 0] - pose[0], P[chain, 1] - pose[1])
        if not by_heading:
            return int(chain[np.argmin(d)])
        near = np.flatnonzero(d <= d.min() + self.config.loop_alias_radius)
        turn = np.abs(wrap_angle(P[chain[near], 2] - pose[2]))
        return int(chain[near[np.argmin(turn)]])

    def _refine(self, chain: np.ndarray, i: int, k: int, pose: np.ndarray) -> MatchResult | None:
        """Node k's chain match at ``pose`` matched again, in the near window, against the
        anchor ``i``'s neighbourhood only (``loop_refine_nodes`` chain nodes either side): a
        measurement from ``i`` that the rest of the chain (its estimate's own errors, such as a
        turn's heading step) does not bend. None when it does not hold there."""
        cfg = self.config
        j = int(np.searchsorted(chain, i))
        n = cfg.loop_refine_nodes
        ref, nrm = self._reference(chain[max(j - n, 0): j + n + 1])
        return self.matcher.match(ref, self.node_points(k), pose, cfg.loop_near_window_xy,
                                  cfg.loop_near_window_theta, min_score=cfg.loop_min_score, reference_normals=nrm)

    def _close_loops(self, k: int, consistent: bool = False) -> None:
        """The fixed search at node k. A match that agrees with the estimate (within
        ``loop_confirm_xy`` / ``loop_confirm_theta``, or ``loop_confirm`` off) is added at once;
        one that would correct it by more waits for confirmation (:meth:`_consistent`: a set of
        independent corrections that pairwise imply the same one,
        :func:`~slamstop.slam.loops.pair_agrees`). With ``consistent`` (``loop_pcm_fixed``)
        every match waits, and the pairs are tested by the adaptive search's chi-square."""
        cfg = self.config
        chains = self._candidate_chains(k)[: cfg.loop_max_per_node]
        pred = None
        if chains and cfg.loop_informative_ratio > 0:
            var, pred = self._edges.translation_bound(k, self.graph.poses)
            extra = self._informative_chain(k, var, chains)
            if extra is not None:
                chains.append(extra)
        now: list[_Hypothesis] = []
        new: list[_Hypothesis] = []
        pose_k = self.graph.poses[k].copy()
        factor = None  # the graph's information factor, for the prior gate (the graph is that of node k)
        for chain in chains:
            ref, nrm = self._chain_reference(chain)
            m = self._near_match(ref, nrm, self.node_points(k), pose_k)
            wide = m is None
            if m is None:
                m = self.matcher.match(ref, self.node_points(k), pose_k, cfg.loop_window_xy, cfg.loop_window_theta,
                                       min_score=cfg.loop_min_score, reference_normals=nrm)
            if m is None:
                continue
            ev = np.linalg.eigvalsh(m.covariance[:2, :2])
            if math.sqrt(max(ev[-1], 0.0)) > cfg.loop_max_sigma:
                self.loop_rejections["ambiguous"] += 1
                continue
            P = self.graph.poses
            i = self._anchor(chain, m.pose, cfg.loop_anchor_heading)
            if cfg.loop_refine_nodes:
                m = self._refine(chain, i, k, m.pose)
                if m is None:
                    self.loop_rejections["ambiguous"] += 1
                    continue
            meas = between(P[i], m.pose)
            cov_m = covariance_in_body_frame(m.covariance, m.pose[2])
            predicted = between(P[i], P[k])
            if wide and cfg.loop_prior_gate:
                if factor is None:  # (one factorisation for every full-window match of node k)
                    factor = information_factor(self.graph)
                if innovation_chi2(predicted, meas,
                                   relative_covariance(self.graph, i, k, factor) + _sym(cov_m)) > self._gate:
                    self.loop_rejections["innovation"] += 1
                    continue
            h = _Hypothesis(i, k, meas, _sym(np.linalg.inv(cov_m)), _sym(cov_m), float(m.score),
                            shift=float(np.hypot(*between_one(predicted, meas)[:2])))
            waits = cfg.loop_confirm and corrects(predicted, meas, cfg.loop_confirm_xy, cfg.loop_confirm_theta)
            self.n_confirmation_waits += waits
            (new if consistent or waits else now).append(h)
        confirmed: list[_Hypothesis] = []
        if new or self._hyps:
            # the shortest-path tree of the pairwise tests is needed only with new hypotheses
            if pred is None:
                pred = self._edges.translation_bound(k, self.graph.poses)[1] if new else np.zeros(0, np.int64)
            confirmed = self._consistent(k, new, pred)
        self._commit(k, now, confirmed)

    def _informative_chain(self, k: int, var: np.ndarray, tried: list[np.ndarray]) -> np.ndarray | None:
        """The least certain old pass near node k (``loop_informative_ratio``), or None.

        Among the old nodes (outside the recent chain) within ``loop_informative_radius`` of
        node k's estimate, i* has the largest bound ``var`` of k's translational variance
        relative to it (:meth:`EdgeCovariances.translation_bound` from k). When
        ``sqrt(var[i*])`` is at least ``loop_informative_sigma`` and ``loop_informative_ratio``
        times that of the nearest old node, the chain returned is the run of consecutive old
        nodes within ``loop_radius`` that holds i*, cut to ``loop_chain_min`` nodes either side
        of i*: that pass alone, so a match against it measures from its own scans, not from a
        later pass's that dominate a long chain. None when no node qualifies, the run is
        shorter than ``loop_chain_min``, or it equals a chain in ``tried``."""
        cfg = self.config
        old = np.flatnonzero(self._distances[:k] < self._distances[k] - cfg.loop_exclude_distance)
        if len(old) < cfg.loop_chain_min:
            return None
        P = self.graph.poses
        d = np.hypot(P[old, 0] - P[k, 0], P[old, 1] - P[k, 1])
        inner = np.flatnonzero(d <= cfg.loop_informative_radius)
        if len(inner) == 0:
            return None
        v = var[old]
        j = int(inner[np.argmax(v[inner])])
        nearest = int(np.argmin(d))
        if (not math.isfinite(v[j]) or v[j] < cfg.loop_informative_sigma**2
                or v[j] < cfg.loop_informative_ratio**2 * v[nearest]):
            return None
        # the run of near old nodes around j (old is 0..len(old)-1: node distances never decrease)
        near = d <= cfg.loop_radius
        lo = j
        while lo > 0 and near[lo - 1] and j - lo < cfg.loop_chain_min:
            lo -= 1
        hi = j
        while hi + 1 < len(old) and near[hi + 1] and hi - j < cfg.loop_chain_min:
            hi += 1
        chain = old[lo: hi + 1]
        if len(chain) < cfg.loop_chain_min or any(np.array_equal(chain, c) for c in tried):
            return None
        self.n_informative_tries += 1
        return chain

    # ----------------------------------------------------------------------------------------
    # adaptive loop search (loop_search="adaptive"; docs/slam.md, "Adaptive loop search")
    def _adaptive_chains(self, k: int) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
        """Candidate chains of node k (nearest first), the path tree of the uncertainty bound
        from k and the bound itself: a node is a candidate when its distance to k is at most
        ``loop_radius`` plus ``loop_sigma_k`` bounds on the translational sigma of k relative to
        it (the margin capped at ``loop_max_window_xy``)."""
        cfg = self.config
        dist = self._distances[:k]
        old = np.flatnonzero(dist < self._distances[k] - cfg.loop_exclude_distance)
        if len(old) < cfg.loop_chain_min:
            return [], np.zeros(0, np.int64), np.zeros(0)
        P = self.graph.poses
        var, pred = self._edges.translation_bound(k, P)
        margin = np.minimum(cfg.loop_sigma_k * np.sqrt(var[old]), cfg.loop_max_window_xy)
        d = np.hypot(P[old, 0] - P[k, 0], P[old, 1] - P[k, 1])
        near = old[d <= cfg.loop_radius + margin]
        if len(near) < cfg.loop_chain_min:
            return [], pred, var
        splits = np.flatnonzero(np.diff(near) != 1) + 1
        chains = [c for c in np.split(near, splits) if len(c) >= cfg.loop_chain_min]
        chains.sort(key=lambda c: float(np.min(np.hypot(P[c, 0] - P[k, 0], P[c, 1] - P[k, 1]))))
        return chains, pred, var

    def _adaptive_window(self, cov: np.ndarray, theta: float) -> tuple[float, float, float]:
        """Half sizes (x, y along the world axes, theta) of the window: ``loop_sigma_k``
        marginal sigmas of the relative pose (covariance ``cov`` in the tangent space of the
        new node at heading ``theta``), at least the near window, at most the caps."""
        cfg = self.config
        c, s_ = math.cos(theta), math.sin(theta)
        R = np.array([[c, -s_], [s_, c]])
        cw = R @ cov[:2, :2] @ R.T
        lo_xy = max(cfg.loop_near_window_xy, 2 * cfg.match_resolution)
        lo_th = max(cfg.loop_near_window_theta, 2 * cfg.match_angle_resolution)
        k = cfg.loop_sigma_k
        wx = min(max(k * math.sqrt(max(cw[0, 0], 0.0)), lo_xy), cfg.loop_max_window_xy)
        wy = min(max(k * math.sqrt(max(cw[1, 1], 0.0)), lo_xy), cfg.loop_max_window_xy)
        wth = min(max(k * math.sqrt(max(cov[2, 2], 0.0)), lo_th), cfg.loop_max_window_theta)
        return wx, wy, wth

    def _close_loops_adaptive(self, k: int) -> None:
        cfg = self.config
        chains, pred, var = self._adaptive_chains(k)
        chains = chains[: cfg.loop_max_per_node]
        if chains and cfg.loop_informative_ratio > 0:
            extra = self._informative_chain(k, var, chains)
            if extra is not None:
                chains.append(extra)
        pose_k = self.graph.poses[k].copy()
        pts = self.node_points(k)
        new: list[_Hypothesis] = []
        for chain in chains:
            P = self.graph.poses
            ref, nrm = self._chain_reference(chain)
            wxy, wth = cfg.loop_near_window_xy, cfg.loop_near_window_theta
            m, near = self._near_search(ref, nrm, pts, pose_k, alias=cfg.loop_alias_ratio < 1.0,
                                             floor=cfg.loop_wide_ratio * cfg.loop_min_score)
            alt = 0.0 if m is None else m.alt_score
            wide = m is None
            if m is None:
                i0 = int(chain[np.argmin(np.hypot(P[chain, 0] - pose_k[0], P[chain, 1] - pose_k[1]))])
                _, cov0 = self._edges.relative(i0, k, P, pred)
                wx, wy, wt = self._adaptive_window(cov0, float(pose_k[2]))
                if wxy <= 0 or max(wx, wy) > wxy or wt > wth:
                    self.n_wide_searches += 1
                    m = self._wide_matcher.match(ref, pts, pose_k, (wx, wy), wt, min_score=cfg.loop_min_score,
                                                 reference_normals=nrm, alias_radius=cfg.loop_alias_radius,
                                                 alias_fraction=cfg.loop_alias_ratio,
                                                 alias_window=cfg.loop_alias_window)
                    if m is not None:
                        alt = m.alt_score
            if m is None:
                continue
            ev = np.linalg.eigvalsh(m.covariance[:2, :2])
            if (math.sqrt(max(ev[-1], 0.0)) > cfg.loop_max_sigma
                    or math.sqrt(max(m.covariance[2, 2], 0.0)) > cfg.loop_max_sigma_theta):
                self.loop_rejections["ambiguous"] += 1
                continue
            if cfg.loop_alias_ratio < 1.0 and alt >= cfg.loop_alias_ratio * m.score:
                self.loop_rejections["aliased"] += 1
                continue
            if wide and near is not None and far_from_a_near_fit(near.score, near.pose, m.score, m.pose,
                                                                 cfg.loop_wide_ratio, cfg.loop_alias_radius):
                self.loop_rejections["aliased"] += 1
                continue
            i = self._anchor(chain, m.pose)
            meas = between(P[i], m.pose)
            cov_m = _sym(covariance_in_body_frame(m.covariance, m.pose[2]))
            t_pred, cov_pred = self._edges.relative(i, k, P, pred)
            if innovation_chi2(t_pred, meas, cov_pred + cov_m) > self._gate:
                self.loop_rejections["innovation"] += 1
                continue
            new.append(_Hypothesis(i, k, meas, _sym(np.linalg.inv(cov_m)), cov_m, float(m.score), alt))
        self._accept(k, new, pred)

    def _accept(self, k: int, new: list[_Hypothesis], pred: np.ndarray) -> None:
        """Node k's new hypotheses through the consistency check (:meth:`_consistent`), then
        :meth:`_commit`."""
        self._commit(k, [], self._consistent(k, new, pred))

    def _commit(self, k: int, now: list[_Hypothesis], confirmed: list[_Hypothesis]) -> None:
        """Node k's closures into the graph (``now``: accepted on their own; ``confirmed``: the
        consistency check's, members of ``self._hyps``), one optimisation, then the residual
        gate: a closure whose chi2 exceeds ``loop_chi2_gate`` is removed again; one of a
        confirmed set takes the closures of its overlapping scans (one piece of evidence) with
        it (:func:`~slamstop.slam.loops.share_fate`)."""
        cfg = self.config
        hyps = now + confirmed
        fids = [self.backend.add_edge(h.i, h.k, h.meas, h.info, loop=True) for h in hyps]
        live = set(self.backend.update())
        pairs: list[tuple[_Hypothesis, int]] = []
        for h, fid in zip(hyps, fids, strict=True):
            if fid in live:
                pairs.append((h, fid))
                continue
            self.loop_rejections["solver"] += 1
            if h.accepted:
                self._hyps.remove(h)
        if not pairs:
            if self.backend.n_rebuilds:
                self._sync_poses()
            return
        poses = self.backend.poses()
        failed = [edge_chi2(poses[h.i], poses[h.k], h.meas, h.info) > cfg.loop_chi2_gate for h, _ in pairs]
        sets = [j for j, (h, _) in enumerate(pairs) if h.accepted]
        shared = share_fate([self.nodes[pairs[j][0].k].distance for j in sets], [failed[j] for j in sets],
                            cfg.loop_pcm_separation)
        for j, out in zip(sets, shared, strict=True):
            failed[j] = bool(out)
        bad: list[int] = []
        for (h, fid), out in zip(pairs, failed, strict=True):
            if out:
                bad.append(fid)
                if h.accepted:
                    self._hyps.remove(h)
            else:
                self.graph.add_edge(h.i, h.k, h.meas, h.info)
                if self._keep_edges:
                    self._edges.add(h.i, h.k, h.meas, h.info)
                self.loop_closures.append(LoopClosure(h.i, h.k, h.score))
        if bad:
            self.backend.remove_factors(bad)
            self.loop_rejections["residual"] += len(bad)
            poses = self.backend.poses()
        self.graph.set_poses(poses)
        self.poses_version += 1

    def _consistent(self, k: int, new: list[_Hypothesis], pred: np.ndarray) -> list[_Hypothesis]:
        """Pairwise consistency over the sliding window: the hypotheses of the last
        ``loop_pcm_window`` nodes (accepted or pending) and the new ones; the pending members
        of a largest mutually consistent set holding at least ``loop_pcm_min`` independent
        closures (:func:`~slamstop.slam.loops.n_independent`: closures of overlapping
        scans against one place count once) are accepted (and returned); pending ones that
        leave the window unaccepted are rejected."""
        cfg = self.config
        keep: list[_Hypothesis] = []
        for h in self._hyps:
            if k - h.k < cfg.loop_pcm_window:
                keep.append(h)
            elif not h.accepted:
                self.loop_rejections["inconsistent"] += 1
        self._hyps = keep + new
        live = {(h.i, h.k) for h in self._hyps}
        self._pair_cache = {key: v for key, v in self._pair_cache.items() if key[0] in live and key[1] in live}
        if not new:
            return []
        H = self._hyps
        n = len(H)
        C = np.eye(n, dtype=bool)
        for a in range(n):
            for b in range(a + 1, n):
                C[a, b] = C[b, a] = (H[a].accepted and H[b].accepted) or self._pair_consistent(H[a], H[b], pred)
        clique = max_consistent_set(C)
        d_new = [self.nodes[H[c].k].distance for c in clique]
        d_old = None
        confirming = cfg.loop_search == "fixed" and not cfg.loop_pcm_fixed  # (loop_confirm)
        if confirming and any(H[c].shift >= cfg.loop_alias_radius for c in clique):
            # a correction as large as an alias (a distinct peak) needs two views of the old place too
            d_old = [self.nodes[H[c].i].distance for c in clique]
        if n_independent(d_new, cfg.loop_pcm_separation, d_old) < cfg.loop_pcm_min:
            return []
        if confirming and not any(abs(H[c].meas[2]) <= cfg.loop_confirm_view for c in clique):
            return []  # (loop_confirm_view) no member saw the place directly; at pi every one does
        out = [H[c] for c in clique if not H[c].accepted]
        for h in out:
            h.accepted = True
        return out

    def _pair_consistent(self, h1: _Hypothesis, h2: _Hypothesis, pred: np.ndarray) -> bool:
        """PCM's test for two closures: the cycle through both and the graph between their
        ends (sequential chains when the nodes are close in time, else the path in the
        shortest-path tree ``pred`` of the current node; pairs are cached, so a pair is
        tested when its newer member arrives, which is the current node)."""
        key = ((h1.i, h1.k), (h2.i, h2.k))
        cache: dict[tuple[tuple[int, int], tuple[int, int]], bool] = self._pair_cache
        if key in cache:
            return cache[key]
        P = self.graph.poses
        cfg = self.config
        t_new, c_new = self._relative_between(h1.k, h2.k, P, pred)
        t_old, c_old = self._relative_between(h1.i, h2.i, P, pred)
        if cfg.loop_search == "fixed" and not cfg.loop_pcm_fixed:  # (loop_confirm: the same correction)
            ok = pair_agrees(h1.meas, h2.meas, t_new, t_old, cfg.loop_confirm_xy, cfg.loop_confirm_theta)
        else:
            ok = pair_chi2(h1.meas, h1.cov, h2.meas, h2.cov, t_new, c_new, t_old, c_old) <= self._gate
        cache[key] = ok
        return ok

    def _relative_between(self, a: int, b: int, P: np.ndarray, pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if abs(a - b) <= 4 * self.config.loop_pcm_window:
            return self._edges.chain_relative(a, b, P)
        return self._edges.tree_relative(a, b, P, pred)

    def _sync_poses(self) -> None:
        """Take the back end's estimate (after a rebuild of the smoother, which re-optimises)."""
        poses = self.backend.poses()
        if not np.array_equal(poses, self.graph.poses):
            self.graph.set_poses(poses)
            self.poses_version += 1

    def finish(self, batch: bool = True) -> None:
        """Final optimisation (one Levenberg-Marquardt run over the whole graph)."""
        if batch and self.loop_closures:
            self.graph.set_poses(self.backend.optimize_batch())
            self.poses_version += 1


class _NodeScans:
    """Every node's decimated scan points and their line normals (laser frame), in two flat
    arrays (grown by doubling) with each node's offset, so that the reference of any set of
    nodes is put together in the world frame in one compiled pass (:func:`_gather_world`;
    this runs for every local map and loop chain)."""

    def __init__(self) -> None:
        self._points = np.empty((4096, 2))
        self._normals = np.empty((4096, 2))
        self._starts = np.zeros(65, dtype=np.int64)  # node k: rows starts[k]:starts[k + 1]
        self._n = 0

    def add(self, points: np.ndarray, normals: np.ndarray) -> None:
        start = int(self._starts[self._n])
        end = start + len(points)
        if end > len(self._points):
            size = max(end, 2 * len(self._points))
            self._points = np.concatenate([self._points[:start], np.empty((size - start, 2))])
            self._normals = np.concatenate([self._normals[:start], np.empty((size - start, 2))])
        if self._n + 2 > len(self._starts):
            self._starts = np.concatenate([self._starts, np.zeros(len(self._starts), dtype=np.int64)])
        self._points[start:end] = points
        self._normals[start:end] = normals
        self._n += 1
        self._starts[self._n] = end

    def _rows(self, k: int) -> slice:
        if not 0 <= k < self._n:
            raise IndexError(f"node {k} of {self._n}")
        return slice(int(self._starts[k]), int(self._starts[k + 1]))

    def points(self, k: int) -> np.ndarray:
        view = self._points[self._rows(k)]
        view.flags.writeable = False
        return view

    def normals(self, k: int) -> np.ndarray:
        view = self._normals[self._rows(k)]
        view.flags.writeable = False
        return view

    def world_of(self, k: int, poses: np.ndarray) -> np.ndarray:
        """Node k's points at ``poses[k]`` (world frame; the planner asks for many, one by one)."""
        self._rows(k)
        return _gather_world(self._points, self._normals, self._starts, np.array([k], dtype=np.int64), poses)[0]

    def world(self, nodes: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The points and normals of ``nodes`` at ``poses[nodes]`` (world frame), stacked."""
        if len(nodes) and (int(nodes.min()) < 0 or int(nodes.max()) >= self._n):
            raise IndexError(f"nodes {nodes.min()}..{nodes.max()} of {self._n}")
        return _gather_world(self._points, self._normals, self._starts, nodes, poses)


@nb.njit(cache=True)
def _gather_world(
    points: np.ndarray, normals: np.ndarray, starts: np.ndarray, nodes: np.ndarray, poses: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The points and normals of ``nodes`` (node k: rows ``starts[k]:starts[k + 1]``), each
    node's moved to its pose ``poses[k]``, stacked in the order of ``nodes``."""
    total = 0
    for k in nodes:
        total += starts[k + 1] - starts[k]
    pts = np.empty((total, 2))
    nrm = np.empty((total, 2))
    o = 0
    for k in nodes:
        x = poses[k, 0]
        y = poses[k, 1]
        c = math.cos(poses[k, 2])
        s = math.sin(poses[k, 2])
        for i in range(starts[k], starts[k + 1]):
            px, py = points[i, 0], points[i, 1]
            pts[o, 0] = x + c * px - s * py
            pts[o, 1] = y + s * px + c * py
            ux, uy = normals[i, 0], normals[i, 1]
            nrm[o, 0] = c * ux - s * uy
            nrm[o, 1] = s * ux + c * uy
            o += 1
    return pts, nrm


def _sym(m: np.ndarray) -> np.ndarray:
    sym: np.ndarray = 0.5 * (m + m.T)
    return sym


def _world_cov(odo_cov_body: np.ndarray, prev_pose: np.ndarray, guess: np.ndarray) -> np.ndarray:
    """Odometry covariance (frame of the new pose) in world-additive coordinates."""
    c, s = math.cos(guess[2]), math.sin(guess[2])
    J = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    cov: np.ndarray = J @ odo_cov_body @ J.T
    return cov


def _fuse(m: np.ndarray, cov_m: np.ndarray, g: np.ndarray, cov_g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Product of two Gaussians on (x, y, theta) (angles relative to the match)."""
    Lm = np.linalg.inv(cov_m)
    Lg = np.linalg.inv(cov_g)
    d = g - m
    d[2] = wrap_angle(d[2])
    cov = np.linalg.inv(Lm + Lg)
    mean = m + cov @ (Lg @ d)
    mean[2] = wrap_angle(mean[2])
    return mean, _sym(cov)
