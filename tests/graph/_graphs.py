"""Random small multigraphs and dense reference computations for the graph tests."""

from __future__ import annotations

import itertools

import numpy as np

from slamstop.graph import PoseGraph


def random_info(rng: np.random.Generator) -> np.ndarray:
    a = rng.normal(size=(3, 3))
    return a @ a.T + np.diag(rng.uniform(0.5, 5.0, 3))


def random_connected(n: int, extra: int, rng: np.random.Generator, *, repeats: bool = True) -> PoseGraph:
    """A random connected graph: a random tree plus ``extra`` random edges (repeats allowed)."""
    g = PoseGraph()
    for _ in range(n):
        g.add_node(rng.normal(size=3))
    for v in range(1, n):
        g.add_edge(int(rng.integers(0, v)), v, rng.normal(size=3), random_info(rng))
    pairs = set()
    for _ in range(extra):
        i, j = rng.choice(n, size=2, replace=False)
        if not repeats and (min(i, j), max(i, j)) in pairs:
            continue
        pairs.add((min(i, j), max(i, j)))
        g.add_edge(int(i), int(j), rng.normal(size=3), random_info(rng))
    return g


def dense_laplacian(n: int, ei, ej, w) -> np.ndarray:
    lap = np.zeros((n, n))
    for a, b, x in zip(ei, ej, w, strict=True):
        lap[a, a] += x
        lap[b, b] += x
        lap[a, b] -= x
        lap[b, a] -= x
    return lap


def dense_log_t(n: int, ei, ej, w) -> float:
    sign, logdet = np.linalg.slogdet(dense_laplacian(n, ei, ej, w)[1:, 1:])
    assert sign > 0
    return float(logdet)


def _find(parent: list[int], x: int) -> int:
    """Union-find root of x (with path halving)."""
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


def brute_force_t(n: int, ei, ej, w) -> float:
    """Kirchhoff by enumeration: sum over all spanning trees of the product of edge weights."""
    total = 0.0
    m = len(ei)
    for subset in itertools.combinations(range(m), n - 1):
        parent = list(range(n))
        ok = True
        for e in subset:
            ra, rb = _find(parent, ei[e]), _find(parent, ej[e])
            if ra == rb:
                ok = False
                break
            parent[ra] = rb
        if ok:
            total += float(np.prod([w[e] for e in subset]))
    return total
