"""Exact elimination of leaves and series chains before a sparse factorisation.

Pose graphs are mostly odometry chains: most nodes have two edges. Eliminating a node of the
weighted Laplacian is a Schur complement, and for low-degree nodes it has a closed form:

* a leaf v with edge weight w: ``t(G) = w · t(G - v)``;
* a node with two parallel edges (w1, w2) to one neighbour: a leaf of weight ``w1 + w2``;
* a node between two distinct neighbours a, b (weights w1, w2): ``t(G) = (w1 + w2) · t(G')``,
  where G' replaces the two edges by one edge a-b of weight ``w1·w2 / (w1 + w2)`` (series
  resistances add).

The anchor (node 0) is never eliminated. The result is exact; only the graph's "core" of
loop-closure junctions remains to be factorised.
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

__all__ = ["contract_low_degree"]


@numba.njit(cache=True)
def _contract(
    n: int, ei: np.ndarray, ej: np.ndarray, w: np.ndarray, keep: np.ndarray
) -> tuple[float, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    m = ei.shape[0]
    a = ei.copy()
    b = ej.copy()
    wt = w.copy()
    alive = np.ones(m, dtype=np.bool_)
    deg = np.zeros(n, dtype=np.int64)
    for e in range(m):
        deg[a[e]] += 1
        deg[b[e]] += 1
    ptr = np.zeros(n + 1, dtype=np.int64)
    for v in range(n):
        ptr[v + 1] = ptr[v] + deg[v]
    fill = ptr[:-1].copy()
    inc = np.empty(2 * m, dtype=np.int64)
    for e in range(m):
        inc[fill[a[e]]] = e
        fill[a[e]] += 1
        inc[fill[b[e]]] = e
        fill[b[e]] += 1

    removed = np.zeros(n, dtype=np.bool_)
    stack = np.empty(n + 2 * m, dtype=np.int64)
    top = 0
    for v in range(n - 1, 0, -1):
        if deg[v] <= 2 and not keep[v]:
            stack[top] = v
            top += 1
    offset = 0.0
    while top > 0:
        top -= 1
        v = stack[top]
        if removed[v] or deg[v] > 2 or deg[v] == 0:
            continue
        e1 = -1
        e2 = -1
        for s in range(ptr[v], ptr[v + 1]):
            e = inc[s]
            if alive[e]:
                if e1 < 0:
                    e1 = e
                else:
                    e2 = e
        u1 = b[e1] if a[e1] == v else a[e1]
        u2 = -1 if e2 < 0 else (b[e2] if a[e2] == v else a[e2])
        if e2 < 0 or u1 == u2:  # a leaf (one edge, or two parallel edges: weight w1 + w2)
            offset += np.log(wt[e1] if e2 < 0 else wt[e1] + wt[e2])
            alive[e1] = False
            deg[u1] -= 1
            if e2 >= 0:
                alive[e2] = False
                deg[u1] -= 1
            deg[v] = 0
            removed[v] = True
            if u1 != 0 and deg[u1] <= 2 and not keep[u1]:
                stack[top] = u1
                top += 1
            continue
        s_w = wt[e1] + wt[e2]
        offset += np.log(s_w)
        # series: e1 becomes u1-u2 with the series weight, e2 dies
        wt[e1] = wt[e1] * wt[e2] / s_w
        if a[e1] == v:
            a[e1] = u2
        else:
            b[e1] = u2
        alive[e2] = False
        for s in range(ptr[u2], ptr[u2 + 1]):
            if inc[s] == e2:
                inc[s] = e1
                break
        deg[v] = 0
        removed[v] = True

    new_id = np.full(n, -1, dtype=np.int64)
    k = 0
    for v in range(n):
        if not removed[v]:
            new_id[v] = k
            k += 1
    m2 = 0
    for e in range(m):
        if alive[e]:
            m2 += 1
    oi = np.empty(m2, dtype=np.int64)
    oj = np.empty(m2, dtype=np.int64)
    ow = np.empty(m2, dtype=np.float64)
    q = 0
    for e in range(m):
        if alive[e]:
            oi[q] = new_id[a[e]]
            oj[q] = new_id[b[e]]
            ow[q] = wt[e]
            q += 1
    return offset, k, oi, oj, ow, new_id


def contract_low_degree(
    n: int,
    edge_i: np.ndarray,
    edge_j: np.ndarray,
    weights: np.ndarray,
    keep: npt.ArrayLike | None = None,
) -> tuple[float, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eliminate leaves and degree-2 nodes exactly, never node 0 nor the ``keep`` nodes.

    Returns ``(log_factor, n_core, core_i, core_j, core_w, core_id)`` with
    ``log t(G) = log_factor + log t(core)``; ``core_id[v]`` is node v's index in the core (-1
    if eliminated) and node 0 stays node 0. Because eliminations are Schur complements, the
    core also preserves effective resistances and the inverse Laplacian among kept nodes.
    The graph must be connected (check first).
    """
    keep_mask = np.zeros(int(n), dtype=np.bool_)
    if keep is not None:
        keep_mask[np.asarray(keep, dtype=np.int64)] = True
    return _contract(
        int(n),
        np.ascontiguousarray(edge_i, dtype=np.int64),
        np.ascontiguousarray(edge_j, dtype=np.int64),
        np.ascontiguousarray(weights, dtype=np.float64),
        keep_mask,
    )


@numba.njit(cache=True)
def _count_components(n: int, ei: np.ndarray, ej: np.ndarray) -> int:  # pragma: no cover - compiled
    parent = np.arange(n)
    count = n
    for e in range(ei.shape[0]):
        a = ei[e]
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        b = ej[e]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a != b:
            parent[a] = b
            count -= 1
    return count


def count_components(n: int, edge_i: np.ndarray, edge_j: np.ndarray) -> int:
    """Number of connected components (union-find)."""
    return int(
        _count_components(
            int(n), np.ascontiguousarray(edge_i, dtype=np.int64), np.ascontiguousarray(edge_j, dtype=np.int64)
        )
    )
