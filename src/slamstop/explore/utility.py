"""The utility of a candidate path: D-optimality of the pose graph after following it.

For a path (world polyline from the robot to a goal) the hypothetical graph is the current
graph plus (:meth:`UtilityModel.candidate`):

* **new nodes** every ``node_spacing`` metres along the path (the SLAM front end's
  ``node_distance``; the last one at the goal if at least half a spacing remains), chained from
  the graph's last node;
* **odometry edges** of predicted weight ``γ = γ_odo + f · (γ_match − γ_odo)``: ``γ_odo`` is
  the D-optimality of the front end's odometry-only information for a step of one spacing,
  ``γ_match`` the median weight of the graph's sequential (scan-matched) edges, and ``f`` the
  known fraction of the map in a square of half-size ``known_window`` around the new node, so
  edges into unknown space are predicted worse (scan matching has little to match there);
* **expected loop closures**, deterministic: for each new node, the nearest old nodes within
  ``closure_radius`` that are not in the recent chain (more than the front end's
  ``loop_exclude_distance`` of travel behind the new node) are examined in order of distance;
  the first with a straight line of sight on the map (no occupied cell) and whose recorded scan
  points are at least ``min_overlap`` in view of the new node (within range and the field of
  view around the path's heading) is closed, with weight ``overlap · γ_loop`` (``γ_loop`` =
  median weight of the graph's loop closures, or ``γ_match`` while there are none).

With ``local_weights`` the two medians are the place's own: a new node's ``γ_match`` is the mean
weight of the scan-matched edges at its old neighbours (the ``closure_neighbours`` nearest
within ``closure_radius``), and a closure with an old node that has closures gets the mean
weight of those; the medians where the place has none (unknown space, a node never closed).

All candidates of a step are scored by one call of :func:`slamstop.graph.evaluate_candidates`
(one factorisation). Ranking: ``"dopt"`` takes argmax U; ``"per_metre"`` ranks by
``Δ = log U − log U_now`` divided by the path length when positive and multiplied by it when
negative (losses grow with distance, gains are per metre).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from ..errors import ConfigError
from ..graph import Candidate, PoseGraph, d_optimality, evaluate_candidates, graph_d_optimality
from .config import ExploreConfig
from .maps import MapView

__all__ = ["resample_path", "odometry_information", "UtilityModel", "ScoredCandidate", "rank"]


def resample_path(xy: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``spacing`` metres along a polyline (not its start) and the path heading
    at each; the end point is added when more than half a spacing remains after the last one.
    A path shorter than half a spacing gives one node at its end."""
    if not (math.isfinite(spacing) and spacing > 0):
        raise ConfigError(f"node spacing must be > 0, got {spacing!r}")
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(p) == 0:
        raise ConfigError("cannot resample an empty path")
    seg = np.hypot(*np.diff(p, axis=0).T) if len(p) > 1 else np.zeros(0)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(cum[-1])
    n_full = int(math.floor(total / spacing + 1e-9))
    s = spacing * np.arange(1, n_full + 1, dtype=float)
    if total - (s[-1] if len(s) else 0.0) > 0.5 * spacing or len(s) == 0:
        s = np.append(s, total)
    x = np.interp(s, cum, p[:, 0])
    y = np.interp(s, cum, p[:, 1])
    # heading: direction of the path segment holding each point
    k = np.clip(np.searchsorted(cum, s, side="left") - 1, 0, max(len(p) - 2, 0))
    if len(p) > 1:
        d = p[k + 1] - p[k]
        head = np.arctan2(d[:, 1], d[:, 0])
    else:
        head = np.zeros(len(s))
    return np.column_stack([x, y]), head


def odometry_information(slam: object, distance: float) -> np.ndarray:
    """Information of an odometry-only edge of ``distance`` metres straight ahead, from the
    front end's own odometry model (``GraphSlam.odometry_covariance``, the model it uses when
    a sequential scan match fails)."""
    cov = slam.odometry_covariance(np.array([float(distance), 0.0, 0.0]))  # type: ignore[attr-defined]
    return np.linalg.inv(np.asarray(cov, dtype=float))


@nb.njit(cache=True)
def _line_clear(occ: np.ndarray, r0: int, c0: int, r1: int, c1: int) -> bool:
    ny, nx = occ.shape
    dx = abs(c1 - c0)
    dy = -abs(r1 - r0)
    sx = 1 if c0 < c1 else -1
    sy = 1 if r0 < r1 else -1
    err = dx + dy
    c, r = c0, r0
    while True:
        if 0 <= r < ny and 0 <= c < nx and occ[r, c]:
            return False
        if c == c1 and r == r1:
            return True
        e2 = 2 * err
        if e2 >= dy:
            err += dy
            c += sx
        if e2 <= dx:
            err += dx
            r += sy


@nb.njit(cache=True)
def _in_view(pts: np.ndarray, x: float, y: float, heading: float, max_range: float, half_fov: float) -> int:
    n = 0
    for k in range(pts.shape[0]):
        dx = pts[k, 0] - x
        dy = pts[k, 1] - y
        if dx * dx + dy * dy >= max_range * max_range:
            continue
        b = math.atan2(dy, dx) - heading
        b = (b + math.pi) % (2.0 * math.pi) - math.pi
        if abs(b) <= half_fov:
            n += 1
    return n


def _mean_by_node(n: int, edge_i: np.ndarray, edge_j: np.ndarray, w: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Mean weight of the kept edges at each of ``n`` nodes (an edge counts at both ends); NaN
    at nodes with none."""
    ends = np.concatenate([edge_i[keep], edge_j[keep]])
    ww = np.concatenate([w[keep], w[keep]])
    total = np.bincount(ends, weights=ww, minlength=n)
    count = np.bincount(ends, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean: np.ndarray = total / count
    return mean


@dataclass(frozen=True)
class ScoredCandidate:
    """A candidate with its path, hypothetical-graph utility and ranking score."""

    path_xy: np.ndarray
    candidate: Candidate
    utility: float
    score: float
    length: float
    kind: str = "frontier"
    goal_xy: tuple[float, float] | None = None


class UtilityModel:
    """Builds and scores hypothetical graphs for one step (see the module docstring).

    Args:
        graph: the current pose graph (poses = current estimate).
        node_points: world (x, y) scan points recorded at each node (``len == n_nodes``; a
            sequence read only at the nodes a candidate may close a loop with, so it may make
            them on demand).
        node_travel: odometry path length (m) at which each node was created.
        travel: path length (m) travelled so far.
        view: the current map.
        node_spacing, loop_exclude_distance: the front end's ``node_distance`` and
            ``loop_exclude_distance``.
        odometry_info: information of an odometry-only edge of one spacing.
        fov, max_range: the laser's field of view (rad) and range (m).
        config: explorer settings (``known_window``, ``closure_radius``, ``min_overlap``,
            ``closure_neighbours``, ``utility``).
    """

    def __init__(self, graph: PoseGraph, node_points: Sequence[np.ndarray], node_travel: np.ndarray,
                 travel: float, view: MapView, *, node_spacing: float, loop_exclude_distance: float,
                 odometry_info: np.ndarray, fov: float, max_range: float,
                 config: ExploreConfig | None = None) -> None:
        if graph.n_nodes == 0:
            raise ConfigError("the utility needs a graph with at least one node")
        if len(node_points) != graph.n_nodes or len(node_travel) != graph.n_nodes:
            raise ConfigError("node_points and node_travel need one entry per graph node")
        self.graph = graph
        self.cfg = config or ExploreConfig()
        self.node_points = node_points
        self.node_travel = np.asarray(node_travel, dtype=float)
        self.travel = float(travel)
        self.view = view
        self.spacing = float(node_spacing)
        self.exclude = float(loop_exclude_distance)
        self.fov = float(fov)
        self.max_range = float(max_range)
        self.gamma_odo = float(d_optimality(odometry_info))
        w = graph.weights
        lc = graph.is_loop_closure
        seq = w[~lc]
        self.gamma_match = float(np.median(seq)) if len(seq) else self.gamma_odo
        self.gamma_loop = float(np.median(w[lc])) if lc.any() else self.gamma_match
        if self.cfg.local_weights:  # mean weight of each node's scan-matched edges and closures (NaN: none)
            self._node_match = _mean_by_node(graph.n_nodes, graph.edge_i, graph.edge_j, w, ~lc)
            self._node_loop = _mean_by_node(graph.n_nodes, graph.edge_i, graph.edge_j, w, lc)
        known = view.known.astype(np.int64)
        self._sat = np.pad(known.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
        self._tree = cKDTree(graph.poses[:, :2])

    @functools.cached_property
    def u_now(self) -> float:
        """U of the current graph (1 below two nodes); computed when first needed (only the
        ``per_metre`` ranking uses it)."""
        return float(graph_d_optimality(self.graph)) if self.graph.n_nodes > 1 else 1.0

    # -------------------------------------------------------------------------- pieces
    def known_fraction(self, xy: np.ndarray) -> np.ndarray:
        """Known fraction of the map in the square of half-size ``known_window`` around points
        (cells outside the grid count as unknown)."""
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        half = int(round(self.cfg.known_window / self.view.resolution))
        rc = self.view.cell_of(p)
        ny, nx = self.view.shape
        r0 = np.clip(rc[:, 0] - half, 0, ny)
        r1 = np.clip(rc[:, 0] + half + 1, 0, ny)
        c0 = np.clip(rc[:, 1] - half, 0, nx)
        c1 = np.clip(rc[:, 1] + half + 1, 0, nx)
        s = self._sat
        cnt = s[r1, c1] - s[r0, c1] - s[r1, c0] + s[r0, c0]
        frac: np.ndarray = cnt / float((2 * half + 1) ** 2)
        return frac

    def overlap(self, node: int, xy: np.ndarray, heading: float) -> float:
        """Fraction of ``node``'s scan points within range and field of view of a laser at
        ``xy`` looking along ``heading``."""
        pts = self.node_points[node]
        if len(pts) == 0:
            return 0.0
        p = np.asarray(xy, dtype=float).reshape(2)
        return float(_in_view(np.ascontiguousarray(pts, dtype=float), float(p[0]), float(p[1]), float(heading),
                              self.max_range, 0.5 * self.fov)) / len(pts)

    def line_of_sight(self, a: np.ndarray, b: np.ndarray) -> bool:
        """No occupied cell on the straight (Bresenham) line between two world points' cells."""
        v = self.view
        res, (ox, oy) = v.resolution, v.origin
        return bool(_line_clear(v.occupied, int(math.floor((a[1] - oy) / res)), int(math.floor((a[0] - ox) / res)),
                                int(math.floor((b[1] - oy) / res)), int(math.floor((b[0] - ox) / res))))

    def neighbours(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances and indices (one row per point, nearest first) of the ``closure_neighbours``
        nearest old nodes within ``closure_radius`` of each point (``inf`` / ``n_nodes``: none)."""
        k = min(self.cfg.closure_neighbours, self.graph.n_nodes)
        dist, idx = self._tree.query(pts, k=k, distance_upper_bound=self.cfg.closure_radius)
        return np.asarray(dist).reshape(len(pts), k), np.asarray(idx).reshape(len(pts), k)

    def match_weights(self, idx: np.ndarray) -> np.ndarray:
        """The predicted scan-matched weight at each point: ``gamma_match``, or with
        ``local_weights`` the mean weight of the scan-matched edges of its old neighbours
        (``idx`` from :meth:`neighbours`), ``gamma_match`` where it has none."""
        out = np.full(len(idx), self.gamma_match)
        if not self.cfg.local_weights:
            return out
        n = self.graph.n_nodes
        vals = np.where(idx < n, self._node_match[np.minimum(idx, n - 1)], np.nan)
        has = np.isfinite(vals).any(axis=1)
        out[has] = np.nanmean(vals[has], axis=1)
        return out

    def loop_weight(self, node: int) -> float:
        """The predicted weight of a full-overlap closure with ``node``: ``gamma_loop``, or with
        ``local_weights`` the mean weight of the node's closures when it has any."""
        if self.cfg.local_weights and math.isfinite(w := float(self._node_loop[node])):
            return w
        return self.gamma_loop

    def expected_closures(self, pts: np.ndarray, heads: np.ndarray,
                          near: tuple[np.ndarray, np.ndarray] | None = None) -> list[tuple[int, int, float]]:
        """``(chain_index, old_node, weight)`` of the expected loop closures of a chain
        (``near``: :meth:`neighbours` of ``pts`` when already known)."""
        n = self.graph.n_nodes
        dist, idx = near if near is not None else self.neighbours(pts)
        out: list[tuple[int, int, float]] = []
        poses = self.graph.poses
        for j in range(len(pts)):
            limit = self.travel + self.spacing * (j + 1) - self.exclude
            for d, i in zip(dist[j], idx[j], strict=True):
                if not math.isfinite(d) or i >= n:
                    break
                i = int(i)
                if self.node_travel[i] >= limit:
                    continue
                if not self.line_of_sight(pts[j], poses[i, :2]):
                    continue
                ov = self.overlap(i, pts[j], float(heads[j]))
                if ov >= self.cfg.min_overlap:
                    out.append((j, i, ov * self.loop_weight(i)))
                    break
        return out

    def candidate(self, path_xy: np.ndarray) -> Candidate:
        """The hypothetical chain and loop closures of following ``path_xy``."""
        pts, heads = resample_path(path_xy, self.spacing)
        f = self.known_fraction(pts)
        near = self.neighbours(pts)
        weights = self.gamma_odo + f * (self.match_weights(near[1]) - self.gamma_odo)
        weights = np.maximum(weights, 1e-12)
        return Candidate(self.graph.n_nodes - 1, tuple(float(w) for w in weights),
                         tuple(self.expected_closures(pts, heads, near)))

    # -------------------------------------------------------------------------- scoring
    def score(self, paths: Sequence[np.ndarray], kinds: Sequence[str] | None = None,
              goals: Sequence[tuple[float, float] | None] | None = None) -> list[ScoredCandidate]:
        """Score every path (one factorisation); the list is in input order."""
        if not paths:
            return []
        cands = [self.candidate(p) for p in paths]
        u = evaluate_candidates(self.graph, cands)
        lengths = [max(float(np.hypot(*np.diff(np.asarray(p).reshape(-1, 2), axis=0).T).sum()), self.spacing)
                   for p in paths]
        out = []
        for k, (p, c, uk, L) in enumerate(zip(paths, cands, u, lengths, strict=True)):
            out.append(ScoredCandidate(np.asarray(p), c, float(uk), self._rank_score(float(uk), L), L,
                                       kinds[k] if kinds else "frontier", goals[k] if goals else None))
        return out

    def _rank_score(self, u: float, length: float) -> float:
        if self.cfg.utility == "dopt":
            return u
        delta = math.log(u) - math.log(self.u_now)
        return delta / length if delta > 0 else delta * length


def rank(scored: Sequence[ScoredCandidate]) -> int:
    """Index of the best candidate: highest score, ties broken by the shorter path, then order."""
    if not scored:
        raise ConfigError("no candidates to rank")
    best = 0
    for k in range(1, len(scored)):
        a, b = scored[k], scored[best]
        if a.score > b.score or (a.score == b.score and a.length < b.length):
            best = k
    return best
