"""Fast updates of log t(G): an incremental tracker and batched candidate evaluation.

Both rest on two facts about the anchored Laplacian L (node 0 grounded):

* Kron reduction: eliminating every node outside a set A (a Schur complement) leaves a small
  matrix M_A with ``M_A^-1 = (L^-1)_AA``, and ``det L = det(L_UU) · det(M_A)``. So after a
  factorisation of an old Laplacian L0, a graph grown by new nodes N and new edges Δ touching
  the old nodes T has ``log t = log t0 + logdet(inv(X_TT) + Δ) + logdet(X_TT)``, with
  ``X = L0^-1`` (one solve per touched old node) and the small matrix taken over T ∪ N.
* Rank-one updates: a leaf of weight w multiplies t(G) by w; an edge (i, j) of weight w by
  ``1 + w·R_ij`` with R_ij the effective resistance ``(e_i - e_j)^T L^-1 (e_i - e_j)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import ThreadpoolController  # type: ignore[import-untyped]  # no types shipped

from ..errors import GraphError
from .criteria import log_d_optimality
from .posegraph import PoseGraph, _Growable
from .reduce import contract_low_degree
from .spanning import log_graph_d_optimality, log_t_from_edges
from .sparse import Cholesky, amd_ordering, check_connected, laplacian_factor

__all__ = ["SpanningTreeTracker", "Candidate", "evaluate_candidates", "log_t_candidates"]

#: the BLAS/LAPACK thread pools of the process, found once (the candidates' dense algebra runs
#: on one thread, see :func:`log_t_candidates`)
_BLAS: ThreadpoolController | None = None


def _blas() -> ThreadpoolController:
    global _BLAS
    if _BLAS is None:
        _BLAS = ThreadpoolController()
    return _BLAS


def _weight(weight_or_information: object) -> float:
    a = np.asarray(weight_or_information, dtype=float)
    if a.shape == (3, 3):
        return float(np.exp(log_d_optimality(a)))
    if a.ndim == 0 and math.isfinite(float(a)) and float(a) > 0:
        return float(a)
    raise GraphError(f"an edge weight is a positive number or a 3x3 information matrix, got {weight_or_information!r}")


class SpanningTreeTracker:
    """log t(G) of a growing graph, updated in O(1) for leaves and cheaply for loop closures.

    Nodes are numbered as in the pose graph; node 0 exists from the start and is the anchor.
    ``add_node(parent, w)`` attaches a new node by one edge (exact: ``+ log w``);
    ``add_edge(i, j, w)`` adds an edge between existing nodes (``+ log1p(w·R_ij)``, R_ij from a
    cached sparse factor and a small dense matrix over the nodes touched since). Every
    ``refactor_every`` new nodes, or when the touched set grows past ``max_active``, the
    factor is rebuilt from all edges. When that factor is CHOLMOD's (large well-connected
    graphs, see :func:`~slamstop.graph.sparse.default_backend`) its fill-reducing ordering is
    reused: computed by AMD once, extended by the nodes added since (eliminated last), and
    recomputed once more than ``reorder_after`` nodes were appended to it. Weights may be
    given as numbers (γ) or 3x3 information matrices.

    >>> t = SpanningTreeTracker()
    >>> t.add_node(0, 2.0)
    1
    >>> round(math.exp(t.log_t), 6)
    2.0
    """

    def __init__(
        self, *, refactor_every: int = 256, max_active: int = 80, backend: str | None = None, reorder_after: int = 64
    ):
        if refactor_every < 1 or max_active < 2 or reorder_after < 0:
            raise GraphError("refactor_every must be >= 1, max_active >= 2 and reorder_after >= 0")
        self.refactor_every = refactor_every
        self.max_active = max_active
        self.backend = backend
        self.reorder_after = reorder_after
        #: fill-reducing ordering of the reduced Laplacian (CHOLMOD refactorisations), and how
        #: many AMD orderings were computed
        self._ordering: np.ndarray | None = None
        self._ordered = 0
        self.orderings = 0
        self._ei = _Growable((), np.int64)
        self._ej = _Growable((), np.int64)
        self._w = _Growable((), float)
        self._n = 1
        self.log_t = 0.0
        self.refactorizations = 0
        self._reset_cache(n_old=1, factor=None)

    # --- construction from a graph -------------------------------------------------------
    @classmethod
    def from_graph(cls, graph: PoseGraph, **kwargs: object) -> SpanningTreeTracker:
        """A tracker holding ``graph`` (which must be connected), factorised once."""
        check_connected(graph.n_nodes, graph.edge_i, graph.edge_j)
        t = cls(**kwargs)  # type: ignore[arg-type]
        t._n = graph.n_nodes
        t._ei.extend(graph.edge_i)
        t._ej.extend(graph.edge_j)
        t._w.extend(graph.weights)
        t.refactor()
        return t

    # --- properties ------------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return self._n

    @property
    def n_edges(self) -> int:
        return self._ei.size

    @property
    def log_d_opt(self) -> float:
        """log U = (log n + log t) / n."""
        return log_graph_d_optimality(self._n, self.log_t)

    @property
    def d_opt(self) -> float:
        """The graph D-optimality U."""
        return math.exp(self.log_d_opt)

    # --- updates ---------------------------------------------------------------------------
    def add_node(self, parent: int, weight: object) -> int:
        """Attach a new node to ``parent`` by an edge of weight γ (or information matrix)."""
        w = _weight(weight)
        self._check_node(parent)
        v = self._n
        self._n += 1
        self._ei.append(parent)
        self._ej.append(v)
        self._w.append(w)
        self.log_t += math.log(w)
        if self._n - self._n_old > self.refactor_every:
            self.refactor()
            return v
        # the new node's column of L^-1 over the active set: a leaf's potential is its parent's
        p = self._activate(parent) if parent != 0 else -1
        k = self._grow_active(v)
        if p >= 0:
            self._minv[:k, k] = self._minv[:k, p]
            self._minv[k, :k] = self._minv[p, :k]
            self._minv[k, k] = self._minv[p, p] + 1.0 / w
        else:
            self._minv[:k, k] = 0.0
            self._minv[k, :k] = 0.0
            self._minv[k, k] = 1.0 / w
        self._delta_add(p, k, w)
        return v

    def add_edge(self, i: int, j: int, weight: object) -> None:
        """Add an edge between two existing nodes (repeated edges allowed)."""
        w = _weight(weight)
        self._check_node(i)
        self._check_node(j)
        if i == j:
            raise GraphError(f"edge {i}->{j} joins a node to itself")
        self._ei.append(i)
        self._ej.append(j)
        self._w.append(w)
        if len(self._active) + 2 > self.max_active:
            self.refactor()
            return
        pi = self._activate(i) if i != 0 else -1
        pj = self._activate(j) if j != 0 else -1
        k = len(self._active)
        u = np.zeros(k)
        if pi >= 0:
            u += self._minv[:k, pi]
        if pj >= 0:
            u -= self._minv[:k, pj]
        r = (u[pi] if pi >= 0 else 0.0) - (u[pj] if pj >= 0 else 0.0)
        self.log_t += math.log1p(w * r)
        self._minv[:k, :k] -= (w / (1.0 + w * r)) * np.outer(u, u)
        self._delta_add(pi, pj, w)

    def refactor(self) -> None:
        """Rebuild the sparse factor (and log t) from all edges seen so far."""
        ei, ej, w = self._ei.view, self._ej.view, self._w.view
        if self._n > 1:
            check_connected(self._n, ei, ej)
            factor = laplacian_factor(self._n, ei, ej, w, backend=self.backend, ordering=self._extended_ordering)
            self.log_t = factor.logdet
        else:
            factor = None
            self.log_t = 0.0
        self.refactorizations += 1
        self._reset_cache(self._n, factor)

    def full_log_t(self) -> float:
        """log t(G) recomputed from scratch (for checks)."""
        if self._n == 1:
            return 0.0
        return log_t_from_edges(self._n, self._ei.view, self._ej.view, np.log(self._w.view), backend=self.backend)

    # --- internals -------------------------------------------------------------------------
    def _extended_ordering(self, lap: object) -> np.ndarray:
        """The cached ordering extended by the rows added since (last), or a fresh AMD one of
        ``lap``, the reduced Laplacian of all nodes (for CHOLMOD refactorisations)."""
        m = self._n - 1
        p = self._ordering
        if p is None or m - self._ordered > self.reorder_after:
            p = amd_ordering(lap)
            self._ordered = m  # the order of the matrix this ordering was computed for
            self.orderings += 1
        elif m > len(p):
            p = np.concatenate([p, np.arange(len(p), m, dtype=np.int64)])
        self._ordering = p
        return p

    def _check_node(self, v: int) -> None:
        if not (0 <= int(v) < self._n):
            raise GraphError(f"node {v} does not exist (tracker has {self._n} nodes)")

    def _reset_cache(self, n_old: int, factor: Cholesky | None) -> None:
        self._n_old = n_old
        self._factor = factor
        self._active: list[int] = []  # node ids of the active set, in order
        self._pos: dict[int, int] = {}  # node id -> index in the active set
        self._old_cols: dict[int, np.ndarray] = {}  # old node -> its column of L0^-1 (QDLDL, SuperLU)
        self._old: list[int] = []  # the old nodes of the active set, in the order they joined it
        self._y: np.ndarray | None = None  # their whitened unit vectors L^-1 P e_u (CHOLMOD), by row
        self._x_oo = np.zeros((self.max_active + 2, self.max_active + 2))  # L0^-1 among them
        cap = self.max_active + 2
        self._minv = np.zeros((cap, cap))
        self._delta = np.zeros((cap, cap))  # Laplacian of post-factor edges over the active set

    def _grow_active(self, v: int) -> int:
        k = len(self._active)
        if k >= self._minv.shape[0]:
            cap = 2 * k
            for name in ("_minv", "_delta"):
                old = getattr(self, name)
                new = np.zeros((cap, cap))
                new[:k, :k] = old[:k, :k]
                setattr(self, name, new)
        self._active.append(v)
        self._pos[v] = k
        return k

    def _delta_add(self, p: int, q: int, w: float) -> None:
        if p >= 0:
            self._delta[p, p] += w
        if q >= 0:
            self._delta[q, q] += w
        if p >= 0 and q >= 0:
            self._delta[p, q] -= w
            self._delta[q, p] -= w

    def _activate(self, v: int) -> int:
        """Index of node v (not the anchor) in the active set, adding an old node if needed."""
        k = self._pos.get(v)
        if k is not None:
            return k
        assert self._factor is not None and v < self._n_old
        q = len(self._old)  # v's index among the old active nodes
        if q >= self._x_oo.shape[0]:
            grown = np.zeros((2 * q, 2 * q))
            grown[:q, :q] = self._x_oo[:q, :q]
            self._x_oo = grown
        e = np.zeros(self._n_old - 1)
        e[v - 1] = 1.0
        if self._factor.can_whiten:  # X[u, v] = y_u . y_v with y = L^-1 P e (half a solve)
            y = self._factor.whiten(e)
            if self._y is None or q >= self._y.shape[0]:
                grown = np.empty((max(2 * q, self.max_active + 2), self._n_old - 1))
                if self._y is not None:
                    grown[:q] = self._y[:q]
                self._y = grown
            self._y[q] = y
            nz = np.flatnonzero(y)  # y is zero off v's path to the root of the elimination tree
            col = self._y[: q + 1, nz] @ y[nz]
            self._x_oo[q, : q + 1] = col
            self._x_oo[: q + 1, q] = col
        else:  # X[., v] = L0^-1 e_v, and X[v, u] from the columns cached before
            x = self._factor.solve(e)
            self._old_cols[v] = x
            rows = np.array([*self._old, v]) - 1
            self._x_oo[q, : q + 1] = x[rows]
            self._x_oo[:q, q] = [self._old_cols[u][v - 1] for u in self._old]
        self._old.append(v)
        k = self._grow_active(v)
        # rebuild M^-1 over the active set: M = inv(X_oo) (padded) + Delta
        oi = np.array([self._pos[u] for u in self._old])
        x_oo = self._x_oo[: q + 1, : q + 1]
        m = self._delta[: k + 1, : k + 1].copy()
        m[np.ix_(oi, oi)] += np.linalg.inv(0.5 * (x_oo + x_oo.T))
        self._minv[: k + 1, : k + 1] = np.linalg.inv(m)
        return k


@dataclass(frozen=True)
class Candidate:
    """A hypothetical action: a chain of new nodes plus loop closures to existing nodes.

    * ``attach``: the existing node the chain starts from (usually the current pose);
    * ``weights``: γ of the chain's edges: attach -> c0, c0 -> c1, ... (one new node each);
    * ``loop_closures``: ``(chain_index, existing_node, weight)`` triples.
    """

    attach: int
    weights: Sequence[float]
    loop_closures: Sequence[tuple[int, int, float]] = field(default_factory=tuple)

    @property
    def n_new(self) -> int:
        return len(self.weights)


def _validate(c: Candidate, n: int) -> None:
    if not 0 <= c.attach < n:
        raise GraphError(f"candidate attaches to node {c.attach}, which does not exist (graph has {n} nodes)")
    w = np.asarray(c.weights, dtype=float)
    if w.ndim != 1 or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise GraphError("candidate chain weights must be positive finite numbers")
    for k, target, wl in c.loop_closures:
        if not 0 <= k < len(w):
            raise GraphError(f"loop closure from chain node {k}, but the chain has {len(w)} nodes")
        if not 0 <= target < n:
            raise GraphError(f"loop closure to node {target}, which does not exist (graph has {n} nodes)")
        if not (math.isfinite(wl) and wl > 0):
            raise GraphError("loop-closure weights must be positive finite numbers")


def _stamp(m: np.ndarray, p: int, q: int, w: float) -> None:
    """Add an edge p-q of weight w to the Laplacian block m (an index < 0 is outside it)."""
    if p >= 0:
        m[p, p] += w
    if q >= 0:
        m[q, q] += w
    if p >= 0 and q >= 0:
        m[p, q] -= w
        m[q, p] -= w


def log_t_candidates(
    n: int,
    edge_i: np.ndarray,
    edge_j: np.ndarray,
    weights: np.ndarray,
    candidates: Sequence[Candidate],
    backend: str | None = None,
) -> tuple[float, np.ndarray]:
    """log t(G) of the current graph and of the graph extended by each candidate.

    One factorisation: the graph is contracted exactly onto its core keeping every node a
    candidate touches, the core is factorised, and each candidate costs one solve per touched
    node (shared between candidates) and a dense log-determinant of size |touched| + chain.
    """
    check_connected(n, edge_i, edge_j)
    for c in candidates:
        _validate(c, n)
    touched = sorted(({c.attach for c in candidates} | {t for c in candidates for _, t, _ in c.loop_closures}) - {0})
    offset, n_core, ci, cj, cw, core_id = contract_low_degree(n, edge_i, edge_j, weights, keep=touched)
    if n_core > 1:
        factor = laplacian_factor(n_core, ci, cj, cw, backend=backend)
        log_t = offset + factor.logdet
    else:
        factor, log_t = None, offset
    block = np.zeros((0, 0))
    pos = {v: k for k, v in enumerate(touched)}
    if touched:  # the core's L^-1 among the touched nodes, one batched solve
        assert factor is not None  # touched nodes are kept, so the core has node 0 and them
        block = factor.inverse_block(core_id[np.array(touched)] - 1)

    # The per-candidate matrices are small (tens to a few hundred rows): on one thread.
    # OpenBLAS factorises a matrix of 128 rows or more on all cores, which on the small
    # matrices of long candidate paths (big worlds) costs several times the one-thread time,
    # CPU and wall, more on a loaded machine.
    with _blas().limit(limits=1, user_api="blas"):
        out = _candidate_log_ts(log_t, block, pos, candidates)
    return log_t, out


def _candidate_log_ts(log_t: float, block: np.ndarray, pos: dict[int, int],
                      candidates: Sequence[Candidate]) -> np.ndarray:
    """log t of each candidate from the core's log t and L^-1 block among the touched nodes."""
    out = np.empty(len(candidates))
    for idx, c in enumerate(candidates):
        olds = sorted(({c.attach} | {t for _, t, _ in c.loop_closures}) - {0})
        t_pos = {v: k for k, v in enumerate(olds)}
        n_t, n_c = len(olds), c.n_new
        size = n_t + n_c
        m = np.zeros((size, size))
        log_x = 0.0
        if n_t:
            at = np.array([pos[v] for v in olds])
            x = block[np.ix_(at, at)].T  # x[a, b] = (L^-1 e_olds[a])[olds[b]]
            x = 0.5 * (x + x.T)
            cx = np.linalg.cholesky(x)
            log_x = 2.0 * float(np.log(np.diag(cx)).sum())
            m[:n_t, :n_t] = np.linalg.inv(x)

        prev = t_pos.get(c.attach, -1)
        for k, w in enumerate(c.weights):
            _stamp(m, prev, n_t + k, float(w))
            prev = n_t + k
        for k, target, w in c.loop_closures:
            _stamp(m, n_t + k, t_pos.get(target, -1), float(w))
        cm = np.linalg.cholesky(m)
        out[idx] = log_t + 2.0 * float(np.log(np.diag(cm)).sum()) + log_x
    return out


def evaluate_candidates(graph: PoseGraph, candidates: Sequence[Candidate], *, backend: str | None = None) -> np.ndarray:
    """U = (n' · t(G'))^(1/n') of the graph extended by each candidate (one factorisation)."""
    _, log_ts = log_t_candidates(
        graph.n_nodes, graph.edge_i, graph.edge_j, graph.weights, candidates, backend=backend
    )
    sizes = np.array([graph.n_nodes + c.n_new for c in candidates], dtype=float)
    u: np.ndarray = np.exp((np.log(sizes) + log_ts) / sizes)
    return u
