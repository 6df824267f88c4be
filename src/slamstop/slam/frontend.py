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
  (largest search window) against the new scan.
* Verification: response >= ``loop_min_score`` and translational standard deviation <=
  ``loop_max_sigma``; then, after the optimisation the closure triggers, a consistency check:
  a closure whose residual chi2 exceeds ``loop_chi2_gate`` is removed again.
* Back end: :class:`~slamstop.slam.backend.GtsamBackend` (ISAM2, robust loop factors).

The graph is exposed as a :class:`slamstop.graph.PoseGraph` (``GraphSlam.graph``) whose poses
are the latest estimate.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..errors import SlamstopError
from ..graph import PoseGraph
from ..graph.se2 import between, compose, wrap_angle
from .backend import GtsamBackend, edge_chi2
from .config import SlamConfig
from .scanmatch import (
    covariance_in_body_frame,
    decimate_points,
    point_normals,
    scan_to_points,
)

__all__ = ["SlamConfig", "GraphSlam", "LoopClosure"]


@dataclass(frozen=True)
class LoopClosure:
    """An accepted loop closure: edge i -> j with the match's response."""

    i: int
    j: int
    score: float


@dataclass
class _Node:
    odom: np.ndarray
    points: np.ndarray           # decimated hit points, laser frame
    normals: np.ndarray          # their line normals, laser frame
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
        self.n_rejected_loops = 0
        self.n_sequential_fallbacks = 0
        self.poses_version = 0      # bumps whenever existing node poses change (optimisation)
        self._world_pts: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
        self._distance = 0.0
        self._last_odom: np.ndarray | None = None

    # ----------------------------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return self.graph.n_nodes

    @property
    def n_optimizations(self) -> int:
        return self.backend.n_optimizations

    @property
    def distance(self) -> float:
        """Odometry path length so far (m)."""
        return self._distance

    @property
    def node_ranges(self) -> list[np.ndarray]:
        return [n.ranges for n in self.nodes]

    @property
    def node_hits(self) -> list[np.ndarray]:
        return [n.hits for n in self.nodes]

    @property
    def node_odometry(self) -> np.ndarray:
        return np.array([n.odom for n in self.nodes]).reshape(-1, 3)

    def node_points_world(self, k: int) -> np.ndarray:
        """The decimated scan points of node k in the world frame (current estimate)."""
        return self._world(k)[0]

    def _world(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        cached = self._world_pts.get(k)
        if cached is not None and cached[0] == self.poses_version:
            return cached[1], cached[2]
        pose = self.graph.poses[k]
        pts, nrm = _transform_with_normals(self.nodes[k].points, self.nodes[k].normals,
                                           float(pose[0]), float(pose[1]), float(pose[2]))
        self._world_pts[k] = (self.poses_version, pts, nrm)
        return pts, nrm

    def _reference(self, nodes: Iterable[int]) -> tuple[np.ndarray, np.ndarray]:
        parts = [self._world(int(k)) for k in nodes]
        return np.vstack([p[0] for p in parts]), np.vstack([p[1] for p in parts])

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
                prior[2, 2] = 1e6
            pose, cov_world = _fuse(m.pose, m.covariance, guess, prior)
            meas = between(prev_pose, pose)
            info = np.linalg.inv(covariance_in_body_frame(cov_world, pose[2]))
        else:
            self.n_sequential_fallbacks += 1
        k = self._new_node(pose, odom, r, h, time, pts)
        self.graph.add_edge(k_prev, k, meas, _sym(info))
        self.backend.add_edge(k_prev, k, meas, _sym(info))
        self._close_loops(k)
        return True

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
        self.nodes.append(_Node(odom.copy(), pts, point_normals(pts), r.copy(), h.copy(), self._distance, float(time)))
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
        dist = np.array([n.distance for n in self.nodes[:k]])
        old = np.flatnonzero(dist < self.nodes[k].distance - cfg.loop_exclude_distance)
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

    def _close_loops(self, k: int) -> None:
        cfg = self.config
        chains = self._candidate_chains(k)[: cfg.loop_max_per_node]
        added: list[tuple[int, np.ndarray, np.ndarray, float]] = []
        pose_k = self.graph.poses[k].copy()
        for chain in chains:
            ref, nrm = self._reference(chain)
            m = None
            if cfg.loop_near_window_xy > 0:
                # the graph is usually consistent near a place seen before: a small window
                # first; its optimum counts only if it is inside the window, not on its border
                wxy, wth = cfg.loop_near_window_xy, cfg.loop_near_window_theta
                m = self.matcher.match(ref, self.nodes[k].points, pose_k, wxy, wth,
                                       min_score=cfg.loop_min_score, reference_normals=nrm)
                if m is not None:
                    d = np.abs(m.pose - pose_k)
                    d[2] = abs(wrap_angle(d[2]))
                    if max(d[0], d[1]) > wxy - 2 * cfg.match_resolution or d[2] > wth - 2 * cfg.match_angle_resolution:
                        m = None
            if m is None:
                m = self.matcher.match(ref, self.nodes[k].points, pose_k, cfg.loop_window_xy, cfg.loop_window_theta,
                                       min_score=cfg.loop_min_score, reference_normals=nrm)
            if m is None:
                continue
            ev = np.linalg.eigvalsh(m.covariance[:2, :2])
            if math.sqrt(max(ev[-1], 0.0)) > cfg.loop_max_sigma:
                continue
            P = self.graph.poses
            i = int(chain[np.argmin(np.hypot(P[chain, 0] - m.pose[0], P[chain, 1] - m.pose[1]))])
            meas = between(P[i], m.pose)
            info = _sym(np.linalg.inv(covariance_in_body_frame(m.covariance, m.pose[2])))
            self.backend.add_edge(i, k, meas, info, loop=True)
            added.append((i, meas, info, m.score))
        factor_ids = self.backend.update()
        if not added:
            return
        poses = self.backend.poses()
        bad = []
        keep = []
        for (i, meas, info, score), fid in zip(added, factor_ids, strict=True):
            if edge_chi2(poses[i], poses[k], meas, info) > cfg.loop_chi2_gate:
                bad.append(fid)
            else:
                keep.append((i, meas, info, score))
        if bad:
            self.backend.remove_factors(bad)
            self.n_rejected_loops += len(bad)
            poses = self.backend.poses()
        for i, meas, info, score in keep:
            self.graph.add_edge(i, k, meas, info)
            self.loop_closures.append(LoopClosure(i, k, float(score)))
        self.graph.set_poses(poses)
        self.poses_version += 1

    def finish(self, batch: bool = True) -> None:
        """Final optimisation (one Levenberg-Marquardt run over the whole graph)."""
        if batch and self.loop_closures:
            self.graph.set_poses(self.backend.optimize_batch())
            self.poses_version += 1


@nb.njit(cache=True)
def _transform_with_normals(
    points: np.ndarray, normals: np.ndarray, x: float, y: float, th: float
) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 2) and their unit normals of a frame at pose (x, y, th), in the world frame
    (one compiled loop: this runs for every scan of every local map and loop chain)."""
    c = math.cos(th)
    s = math.sin(th)
    n = points.shape[0]
    pts = np.empty((n, 2))
    nrm = np.empty((n, 2))
    for i in range(n):
        px, py = points[i, 0], points[i, 1]
        pts[i, 0] = x + c * px - s * py
        pts[i, 1] = y + s * px + c * py
        ux, uy = normals[i, 0], normals[i, 1]
        nrm[i, 0] = c * ux - s * uy
        nrm[i, 1] = s * ux + c * uy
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
