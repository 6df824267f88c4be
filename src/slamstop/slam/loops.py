"""Uncertainty-sized loop-closure search and its verification (``loop_search="adaptive"``).

Three pieces, each usable on its own (the front end, :class:`slamstop.slam.GraphSlam`,
combines them; docs/slam.md states the algorithm and what it over- and under-estimates):

* :class:`EdgeCovariances` keeps the covariance of every graph edge (the inverse of its
  information, in the tangent space of its end node, plus an unmodelled-drift floor per metre)
  and gives, for a source node s,

  - :meth:`~EdgeCovariances.translation_bound`: for every node i, an upper bound on the
    largest eigenvalue of the translational covariance of s relative to i, along the best
    single path of the graph (a Dijkstra over a scalar, source-dependent edge weight; cheap
    for all nodes at once), and the shortest-path tree;
  - :meth:`~EdgeCovariances.path_covariance`: the full 3x3 linearised covariance of the
    relative pose along one path (first-order propagation with SE(2) adjoints).

* :func:`innovation_chi2`: the normalised innovation squared of a match against the
  predicted relative pose, for the gate ``chi2 <= chi2_quantile(confidence, 3)``.
* :func:`pair_chi2` and :func:`max_consistent_set`: pairwise consistency of two closures
  (the cycle closure 1, path between the new nodes, closure 2 reversed, path between the old
  nodes must be the identity; Mangelson et al. 2018, "PCM") and the largest mutually
  consistent set (a maximum clique of the consistency graph); :func:`n_independent`: how
  many independent pieces of evidence such a set holds (closures of overlapping scans against
  one place share their aliasing and count once); :func:`share_fate`: the closures that fall
  with one the optimiser rejects (the rest of its piece of evidence).

Conventions: poses are (x, y, theta); a relative pose T_ab = x_a⁻¹ ⊕ x_b; its covariance is
in the tangent space of b (right perturbation, T_ab ⊕ Exp(ξ)), the frame of GTSAM's
``BetweenFactorPose2`` and g2o's ``EDGE_SE2`` information.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba as nb
import numpy as np
from scipy.stats import chi2 as _chi2

from ..errors import SlamstopError
from ..graph import PoseGraph
from ..graph.fim import fisher_information
from ..graph.se2 import adjoint, between, between_one, compose_one, log_map, wrap_angle
from ..graph.sparse import Cholesky

__all__ = [
    "EdgeCovariances", "innovation_chi2", "pair_chi2", "max_consistent_set", "n_independent", "share_fate",
    "far_from_a_near_fit", "corrects", "pair_agrees", "relative_covariance", "information_factor",
    "chi2_quantile", "propagate", "invert_covariance_frame",
]


def chi2_quantile(confidence: float, dof: int = 3) -> float:
    """The chi-square quantile: P(chi2_dof <= q) = confidence (e.g. 0.99, 3 dof: 11.34)."""
    if not (0.0 < confidence < 1.0) or dof < 1:
        raise SlamstopError(f"confidence must be in (0, 1) and dof >= 1, got {confidence!r}, {dof!r}")
    return float(_chi2.ppf(confidence, dof))


def _adj(t: np.ndarray) -> np.ndarray:
    """SE(2) adjoint of one pose (scalar math: these run for every closure pair)."""
    c, s = math.cos(float(t[2])), math.sin(float(t[2]))
    return np.array([[c, -s, float(t[1])], [s, c, -float(t[0])], [0.0, 0.0, 1.0]])


def _inv(t: np.ndarray) -> np.ndarray:
    c, s = math.cos(float(t[2])), math.sin(float(t[2]))
    x, y = float(t[0]), float(t[1])
    return np.array([-c * x - s * y, s * x - c * y, -float(t[2])])


def propagate(cov_ab: np.ndarray, t_bc: np.ndarray, cov_bc: np.ndarray) -> np.ndarray:
    """Covariance of T_ac = T_ab ⊕ T_bc (independent parts), tangent space of c:
    ``Ad(T_bc⁻¹) Σ_ab Ad(T_bc⁻¹)ᵀ + Σ_bc``."""
    A = _adj(_inv(np.asarray(t_bc, float)))
    out: np.ndarray = A @ cov_ab @ A.T + cov_bc
    return out


def invert_covariance_frame(t_ab: np.ndarray, cov_ab: np.ndarray) -> np.ndarray:
    """Covariance of T_ba = T_ab⁻¹ (tangent space of a) from that of T_ab:
    ``Ad(T_ab) Σ Ad(T_ab)ᵀ`` (since (T Exp(ξ))⁻¹ = T⁻¹ Exp(-Ad(T) ξ))."""
    A = _adj(np.asarray(t_ab, float))
    out: np.ndarray = A @ cov_ab @ A.T
    return out


def innovation_chi2(predicted: np.ndarray, measured: np.ndarray, covariance: np.ndarray) -> float:
    """Normalised innovation squared ``νᵀ S⁻¹ ν`` of a measured relative pose against the
    predicted one, ν = Log(predicted⁻¹ ⊕ measured), S = ``covariance`` (prediction plus
    measurement, tangent space of the end pose)."""
    nu = log_map(between_one(np.asarray(predicted, float), np.asarray(measured, float)))
    return float(nu @ np.linalg.solve(np.asarray(covariance, float), nu))


def pair_chi2(
    meas1: np.ndarray, cov1: np.ndarray, meas2: np.ndarray, cov2: np.ndarray,
    t_new: np.ndarray, cov_new: np.ndarray, t_old: np.ndarray, cov_old: np.ndarray,
) -> float:
    """Pairwise consistency of two loop closures i1 -> k1 and i2 -> k2.

    ``meas1`` = T_{i1 k1}, ``meas2`` = T_{i2 k2} (the matches, covariances in the tangent space
    of k1, k2); ``t_new`` = T_{k1 k2} and ``t_old`` = T_{i1 i2`} from the graph (covariances
    along a path, tangent spaces of k2 and i2). The pose of k2 in the frame of i1 computed two
    ways, A = meas1 ⊕ t_new and B = t_old ⊕ meas2, must agree: returns
    ``eᵀ (Σ_A + Σ_B)⁻¹ e`` with e = Log(A⁻¹ ⊕ B) (chi-square with 3 dof when consistent).
    """
    A = compose_one(np.asarray(meas1, float), np.asarray(t_new, float))
    B = compose_one(np.asarray(t_old, float), np.asarray(meas2, float))
    SA = propagate(cov1, t_new, cov_new)
    SB = propagate(cov_old, meas2, cov2)
    return innovation_chi2(A, B, SA + SB)


def pair_agrees(meas1: np.ndarray, meas2: np.ndarray, t_new: np.ndarray, t_old: np.ndarray,
                max_xy: float, max_theta: float) -> bool:
    """The fixed search's confirmation of two loop closures i1 -> k1 and i2 -> k2 (arguments as
    in :func:`pair_chi2`): the pose of k2 in the frame of i1, A = meas1 ⊕ t_new and B = t_old ⊕
    meas2, must agree to ``max_xy`` (m) and ``max_theta`` (rad) (:func:`corrects`), i.e. the
    two closures imply the same correction of the estimate. A fixed tolerance, not a
    chi-square: the graph's covariances between nearby nodes come from a loose odometry model
    (along a corridor the scan match leaves the travel to it), and a test at their size lets
    closures 0.5 m apart agree."""
    A = compose_one(np.asarray(meas1, float), np.asarray(t_new, float))
    B = compose_one(np.asarray(t_old, float), np.asarray(meas2, float))
    return not corrects(A, B, max_xy, max_theta)


def n_independent(new_distance: Sequence[float] | np.ndarray, separation: float,
                  old_distance: Sequence[float] | np.ndarray | None = None) -> int:
    """How many independent pieces of evidence a set of closures i -> k holds.

    Two closures whose new nodes are less than ``separation`` of travel apart
    (``new_distance``: the odometry path length at each closure's new node) match overlapping
    scans of one place: they share that place's aliasing, whichever old nodes they were
    matched against (two old passes of an aliased place agree with each other and are aliased
    alike), so they are not independent. Returns the size of the largest subset whose members
    are pairwise at least ``separation`` apart (exact: a maximum clique; ``separation`` 0:
    every closure counts). With ``old_distance`` (the path length at each closure's old node)
    two closures are also one piece when their old nodes are less than ``separation`` apart: a
    drive matched against one old node (an aisle seen from its end) is one view of the old
    place, however far the robot drove (the fixed search's confirmation of corrections as
    large as an alias)."""
    dn = np.asarray(new_distance, float).reshape(-1)
    if len(dn) == 0:
        return 0
    near = np.abs(dn[:, None] - dn[None, :]) < separation
    if old_distance is not None:
        do = np.asarray(old_distance, float).reshape(-1)
        if len(do) != len(dn):
            raise ValueError(f"{len(dn)} new distances, {len(do)} old")
        near |= np.abs(do[:, None] - do[None, :]) < separation
    return len(max_consistent_set(~near))


def share_fate(new_distance: Sequence[float] | np.ndarray, failed: Sequence[bool] | np.ndarray,
               separation: float) -> np.ndarray:
    """Which closures of a just-accepted batch fall with the ones that ``failed`` (the residual
    gate after the optimisation): the failed ones and every closure whose new node is less
    than ``separation`` of travel from a failed one's (``new_distance``: the odometry path
    length at each closure's new node). Such closures match overlapping scans of one place,
    one piece of evidence (:func:`n_independent`): when the optimiser rejects part of it, the
    rest is suspect too. Returns a boolean mask over the batch."""
    dn = np.asarray(new_distance, float).reshape(-1)
    bad = np.asarray(failed, bool).reshape(-1)
    if len(dn) != len(bad):
        raise ValueError(f"{len(dn)} distances, {len(bad)} flags")
    out: np.ndarray = bad.copy()
    if bad.any():
        out |= np.any(np.abs(dn[:, None] - dn[None, bad]) < separation, axis=1)
    return out


def corrects(predicted: np.ndarray, measured: np.ndarray, max_xy: float, max_theta: float) -> bool:
    """Whether a loop closure would correct the estimate by more than ``max_xy`` (m) or
    ``max_theta`` (rad): its measured relative pose T_ik against the estimate's, ``predicted``
    (both in the frame of i), differ by ``between_one(predicted, measured)`` = (dx, dy, dθ), and it
    corrects when |(dx, dy)| > max_xy or |dθ| > max_theta. A closure that agrees with the
    estimate can move the map by little whether it is right or wrong; one that corrects it
    needs confirmation (the fixed search's ``loop_confirm``)."""
    d = between_one(np.asarray(predicted, float), np.asarray(measured, float))
    return bool(math.hypot(float(d[0]), float(d[1])) > max_xy or abs(wrap_angle(float(d[2]))) > max_theta)


def far_from_a_near_fit(near_score: float, near_pose: np.ndarray, score: float, pose: np.ndarray,
                        ratio: float, radius: float) -> bool:
    """Whether a match from the uncertainty-sized window (response ``score`` at ``pose``) is
    aliased because the near window around the prediction fits nearly as well elsewhere: its
    best pose (``near_score`` at ``near_pose``; below the minimum response, or on the window's
    border, else it would have been the match) scores at least ``ratio`` times as well and lies
    at least ``radius`` away along x or y (closer, it is the flank of the same peak). Where the
    prediction itself fits nearly as well, a far optimum is a repeat of the place (the next
    shelf, one period on), not drift. ``ratio`` 1: never."""
    if ratio >= 1.0:
        return False
    d = np.abs(np.asarray(near_pose, float)[:2] - np.asarray(pose, float)[:2])
    return bool(near_score >= ratio * score and d.max() >= radius)


def relative_covariance(graph: PoseGraph, i: int, k: int, factor: Cholesky | None = None) -> np.ndarray:
    """Covariance (tangent space of k) of the relative pose ``T_i⁻¹ T_k`` of two nodes of
    ``graph``: the joint marginal of ``(x_i, x_k)`` from the inverse of the graph's anchored
    Fisher information at its current estimates (:func:`~slamstop.graph.fim.fisher_information`;
    node 0 fixed), mapped by ``δ = ξ_k − Ad(T_ik⁻¹) ξ_i`` (body perturbations). One sparse
    factorisation, or none with ``factor`` (:func:`information_factor` of the same graph and
    estimates: one factorisation for all the pairs of a node)."""
    if not 0 <= i < k < graph.n_nodes:
        raise SlamstopError(f"relative_covariance needs nodes 0 <= i < k < {graph.n_nodes}, got {i}, {k}")
    if factor is None:
        factor = information_factor(graph)
    blocks = [v for v in (i, k) if v != 0]
    idx = np.concatenate([3 * (v - 1) + np.arange(3) for v in blocks])
    joint = factor.inverse_block(idx)
    t_ik = between_one(graph.poses[i], graph.poses[k])
    J = np.hstack([-_adj(_inv(t_ik)), np.eye(3)]) if i != 0 else np.eye(3)
    out: np.ndarray = J @ joint @ J.T
    sym: np.ndarray = 0.5 * (out + out.T)
    return sym


def information_factor(graph: PoseGraph) -> Cholesky:
    """The Cholesky factor of ``graph``'s anchored Fisher information at its current estimates
    (node 0 fixed), as :func:`relative_covariance` uses it."""
    return Cholesky(fisher_information(graph, upper=True), upper=True)


def max_consistent_set(consistent: np.ndarray) -> list[int]:
    """A maximum clique of the (symmetric, boolean) consistency matrix: the largest set of
    hypotheses that are pairwise consistent (Bron-Kerbosch with pivoting; exact, for the few
    hypotheses of a sliding window). Ties: the clique found first (lowest indices first)."""
    C = np.asarray(consistent, dtype=bool)
    n = C.shape[0]
    nbr = [set(np.flatnonzero(C[v]).tolist()) - {v} for v in range(n)]
    best: list[int] = []

    def expand(r: list[int], p: set[int], x: set[int]) -> None:
        nonlocal best
        if not p and not x:
            if len(r) > len(best):
                best = sorted(r)
            return
        if len(r) + len(p) <= len(best):
            return
        pivot = max(p | x, key=lambda u: len(nbr[u] & p))
        for v in sorted(p - nbr[pivot]):
            expand([*r, v], p & nbr[v], x & nbr[v])
            p = p - {v}
            x = x | {v}

    expand([], set(range(n)), set())
    return best


@nb.njit(cache=True)
def _dijkstra(n: int, a: np.ndarray, b: np.ndarray, w: np.ndarray, source: int) -> tuple[np.ndarray, np.ndarray]:
    """Shortest paths from ``source`` over the undirected graph of edges ``a[e] - b[e]`` with
    weights ``w[e] > 0`` (one edge per pair): ``(dist, pred)`` as
    ``scipy.sparse.csgraph.dijkstra(..., directed=False, return_predecessors=True)`` gives
    them (inf and -9999 where unreachable, -9999 at the source; a node's distance is
    replaced only by a strictly shorter one). The distances are the same bit for bit; at an
    exact tie of two shortest paths the predecessor may be the other one. A binary heap with lazy deletion over an
    adjacency built by counting sort: O(E log E), without scipy's sparse-matrix set-up."""
    m = len(a)
    ptr = np.zeros(n + 1, np.int64)
    for e in range(m):
        ptr[a[e] + 1] += 1
        ptr[b[e] + 1] += 1
    for i in range(n):
        ptr[i + 1] += ptr[i]
    fill = ptr[:n].copy()
    nbr = np.empty(2 * m, np.int64)
    wt = np.empty(2 * m)
    for e in range(m):
        u, v = a[e], b[e]
        nbr[fill[u]] = v
        wt[fill[u]] = w[e]
        fill[u] += 1
        nbr[fill[v]] = u
        wt[fill[v]] = w[e]
        fill[v] += 1
    dist = np.full(n, np.inf)
    pred = np.full(n, -9999, np.int64)
    done = np.zeros(n, np.bool_)
    hd = np.empty(2 * m + 1)
    hn = np.empty(2 * m + 1, np.int64)
    size = 1
    hd[0] = 0.0
    hn[0] = source
    dist[source] = 0.0
    while size > 0:
        du, u = hd[0], hn[0]
        size -= 1
        if size > 0:            # the last entry to the root, sifted down
            xd, xn = hd[size], hn[size]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= size:
                    break
                if c + 1 < size and hd[c + 1] < hd[c]:
                    c += 1
                if hd[c] < xd:
                    hd[i], hn[i] = hd[c], hn[c]
                    i = c
                else:
                    break
            hd[i], hn[i] = xd, xn
        if done[u]:
            continue
        done[u] = True
        for t in range(ptr[u], ptr[u + 1]):
            v = nbr[t]
            if done[v]:
                continue
            nd = du + wt[t]
            if nd < dist[v]:
                dist[v] = nd
                pred[v] = u
                i = size            # pushed, sifted up
                size += 1
                while i > 0:
                    p = (i - 1) // 2
                    if hd[p] > nd:
                        hd[i], hn[i] = hd[p], hn[p]
                        i = p
                    else:
                        break
                hd[i], hn[i] = nd, v
    return dist, pred


class EdgeCovariances:
    """Covariances of the graph's edges, for relative-pose uncertainty between nodes.

    Args:
        drift_xy: unmodelled translational variance added per metre of an edge (m²/m).
        drift_theta: unmodelled heading variance added per metre of an edge (rad²/m).

    Each edge a -> b stores ``inv(information) + diag(drift_xy, drift_xy, drift_theta) * |t_ab|``
    (tangent space of b). Parallel edges between two nodes keep the more certain one.
    """

    def __init__(self, drift_xy: float = 0.0, drift_theta: float = 0.0) -> None:
        if not (drift_xy >= 0 and drift_theta >= 0):
            raise SlamstopError(f"drift_xy and drift_theta must be >= 0, got {drift_xy!r}, {drift_theta!r}")
        self.drift_xy = float(drift_xy)
        self.drift_theta = float(drift_theta)
        self._n = 0
        self._ab = np.zeros((64, 2), np.int64)
        self._cov = np.zeros((64, 3, 3))
        self._scal = np.zeros((64, 3))     # largest eigenvalue of Σ_tt, Σ_θθ, |Σ_tθ|
        self._index: dict[tuple[int, int], int] = {}

    @property
    def n_edges(self) -> int:
        return self._n

    def add(self, a: int, b: int, measurement: np.ndarray, information: np.ndarray) -> None:
        """Store edge a -> b (its measurement T_ab and information, tangent space of b)."""
        cov = np.linalg.inv(np.asarray(information, float))
        cov = 0.5 * (cov + cov.T)
        length = float(math.hypot(float(measurement[0]), float(measurement[1])))
        cov = cov + np.diag([self.drift_xy, self.drift_xy, self.drift_theta]) * length
        key = (min(a, b), max(a, b))
        e = self._index.get(key)
        if e is not None:
            if np.trace(cov) >= np.trace(self._cov[e]):
                return
        else:
            e = self._n
            if e == len(self._ab):
                self._ab = np.concatenate([self._ab, np.zeros_like(self._ab)])
                self._cov = np.concatenate([self._cov, np.zeros_like(self._cov)])
                self._scal = np.concatenate([self._scal, np.zeros_like(self._scal)])
            self._index[key] = e
            self._n += 1
        self._ab[e] = (a, b)
        self._cov[e] = cov
        lam = float(np.linalg.eigvalsh(cov[:2, :2])[-1])
        self._scal[e] = (max(lam, 0.0), max(float(cov[2, 2]), 0.0), math.hypot(cov[0, 2], cov[1, 2]))

    def translation_bound(self, source: int, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(var, pred)`` for every node i: ``var[i]`` bounds the largest eigenvalue of the
        translational covariance of ``source`` relative to i along the graph's best single
        path, ``pred[i]`` the next node from i on that path towards ``source`` (negative at
        the source and for unreachable nodes, whose ``var`` is inf).

        A perturbation (δt, δθ) of edge a -> b (tangent space of b) moves the source's
        position by ``R_b δt + δθ J (p_s - p_b)`` whichever way the path crosses the edge, so its
        variance in any direction is at most ``λ_max(Σ_tt) + 2 d |Σ_tθ| + d² Σ_θθ`` with
        d = |p_s - p_b| at the current estimate; independent edges add, and the largest
        eigenvalue of a sum is at most the sum of the largest eigenvalues.
        """
        P = np.asarray(poses, float)
        n = len(P)
        if self._n == 0:
            var = np.full(n, np.inf)
            var[source] = 0.0
            return var, np.full(n, -9999, np.int64)
        a, b = self._ab[: self._n, 0], self._ab[: self._n, 1]
        lam, vth, cross = self._scal[: self._n].T
        d = np.hypot(P[b, 0] - P[source, 0], P[b, 1] - P[source, 1])
        w = lam + 2.0 * d * cross + d * d * vth + 1e-15   # > 0 (as with scipy's csgraph, which drops zeros)
        return _dijkstra(n, a, b, w, source)

    def path_covariance(self, path: Sequence[int] | np.ndarray, poses: np.ndarray) -> np.ndarray:
        """3x3 covariance of T_{path[0] path[-1]} composed along ``path`` (consecutive nodes
        joined by stored edges), first order, edges independent, linearised at ``poses``;
        tangent space of the last node: ``Σ = Σ_e Ad(T_{n_e,last}⁻¹) Σ_e Ad(T_{n_e,last}⁻¹)ᵀ``
        with n_e the node where edge e arrives on the path and Σ_e its covariance there."""
        P = np.asarray(poses, float)
        nodes = np.asarray(path, np.int64).reshape(-1)
        if len(nodes) < 2:
            return np.zeros((3, 3))
        c, nxt = nodes[:-1], nodes[1:]
        e = np.empty(len(c), np.int64)
        for t, (u, v) in enumerate(zip(c.tolist(), nxt.tolist(), strict=True)):
            idx = self._index.get((min(u, v), max(u, v)))
            if idx is None:
                raise SlamstopError(f"no edge between nodes {u} and {v}")
            e[t] = idx
        ce = self._cov[e].copy()
        rev = self._ab[e, 0] != c
        if np.any(rev):   # edge runs nxt -> c: its inverse, in the tangent space of nxt
            A = adjoint(between(P[nxt[rev]], P[c[rev]]))
            ce[rev] = A @ ce[rev] @ np.swapaxes(A, -1, -2)
        A = adjoint(between(P[nodes[-1]], P[nxt]))     # Ad(T_{n, last}⁻¹)
        cov = np.einsum("mij,mjk,mlk->il", A, ce, A)
        out: np.ndarray = 0.5 * (cov + cov.T)
        return out

    def relative(self, i: int, k: int, poses: np.ndarray,
                 pred: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(T_ik, Σ_ik)``: the estimated pose of k in the frame of i and its covariance along
        the best path (``pred``: the tree of :meth:`translation_bound` from source k, computed
        when not given)."""
        if pred is None:
            _, pred = self.translation_bound(k, poses)
        path = [int(i)]
        while path[-1] != k:
            nxt = int(pred[path[-1]])
            if nxt < 0 or len(path) > len(pred):
                raise SlamstopError(f"nodes {i} and {k} are not connected")
            path.append(nxt)
        P = np.asarray(poses, float)
        return between(P[i], P[k]), self.path_covariance(path, P)

    def tree_relative(self, a: int, b: int, poses: np.ndarray, pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(T_ab, Σ_ab)`` along the path between a and b in a shortest-path tree (``pred``
        of :meth:`translation_bound`): up from a and from b to their first common node."""
        up_a = [int(a)]
        while pred[up_a[-1]] >= 0:
            up_a.append(int(pred[up_a[-1]]))
        pos = {v: t for t, v in enumerate(up_a)}
        up_b = [int(b)]
        while up_b[-1] not in pos:
            nxt = int(pred[up_b[-1]])
            if nxt < 0:
                raise SlamstopError(f"nodes {a} and {b} are not connected")
            up_b.append(nxt)
        path = up_a[: pos[up_b[-1]] + 1] + up_b[-2::-1]
        P = np.asarray(poses, float)
        return between_one(P[a], P[b]), self.path_covariance(path, P)

    def chain_relative(self, a: int, b: int, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(T_ab, Σ_ab)`` along the sequential chain a, a±1, ..., b (every consecutive pair
        of nodes has an edge: the cheap path between nodes close in time)."""
        step = 1 if b >= a else -1
        P = np.asarray(poses, float)
        return between(P[a], P[b]), self.path_covariance(np.arange(a, b + step, step), P)
