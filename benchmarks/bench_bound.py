"""Benchmark of the loop search's uncertainty bound (``EdgeCovariances.translation_bound``):
its shortest paths by the compiled Dijkstra (``slamstop.slam.loops._dijkstra``, the default)
against ``scipy.sparse.csgraph.dijkstra`` on the same CSR graph (the code before session 17),
side by side, alternating call by call so that a busy host slows both alike. The results are
checked: distances bit-equal; predecessors equal, or where they differ an exact tie (the other
predecessor reaches the node at the same distance, bit for bit). Prints a markdown table
(docs/benchmarks.md, "The bound's Dijkstra").

    .venv/bin/python benchmarks/bench_bound.py [--sizes 500 1000 2000 4000] [--calls 200]

Graphs: a chain of n nodes 0.3 m apart on a random walk, plus 0.7 n loop edges between random
pairs (as many as a simulator exploration's closures per node), the bound taken from the last
node.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from slamstop.slam.loops import EdgeCovariances


def _graph(n: int, rng: np.random.Generator) -> tuple[EdgeCovariances, np.ndarray]:
    P = np.cumsum(rng.normal(size=(n, 3)) * [0.3, 0.3, 0.1], axis=0)
    store = EdgeCovariances(0.002, 1e-4)
    info = np.linalg.inv(np.diag([1e-4, 1e-4, 1e-5]))
    for a in range(n - 1):
        store.add(a, a + 1, np.array([0.3, 0.0, 0.0]), info)
    for _ in range(int(0.7 * n)):
        a, b = sorted(int(x) for x in rng.integers(0, n, 2))
        if b > a + 1:
            store.add(a, b, np.array([0.3, 0.0, 0.0]), info)
    return store, P


def _scipy_bound(store: EdgeCovariances, source: int, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bound as computed before session 17 (the same weights; scipy's csgraph)."""
    n = len(P)
    a, b = store._ab[: store._n, 0], store._ab[: store._n, 1]
    lam, vth, cross = store._scal[: store._n].T
    d = np.hypot(P[b, 0] - P[source, 0], P[b, 1] - P[source, 1])
    w = lam + 2.0 * d * cross + d * d * vth + 1e-15
    G = csr_matrix((w, (a, b)), shape=(n, n))
    dist, pred = dijkstra(G, directed=False, indices=np.array([source], np.int64), return_predecessors=True)
    return np.asarray(dist[0], float), np.asarray(pred[0], np.int64)


def _reaches(store: EdgeCovariances, source: int, P: np.ndarray, dist: np.ndarray, p: int, v: int) -> bool:
    """Whether predecessor p gives node v its distance exactly: dist[p] + w(p, v) == dist[v]."""
    e = store._index[(min(p, v), max(p, v))]
    lam, vth, cross = store._scal[e]
    b = store._ab[e, 1]
    d = float(np.hypot(P[b, 0] - P[source, 0], P[b, 1] - P[source, 1]))
    return bool(dist[p] + (lam + 2.0 * d * cross + d * d * vth + 1e-15) == dist[v])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 1000, 2000, 4000])
    ap.add_argument("--calls", type=int, default=200)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print("| nodes | edges | compiled (ms) | scipy csgraph (ms) | ratio | distances equal "
          "| predecessors differing (all exact ties) |")
    print("|---|---|---|---|---|---|---|")
    for n in args.sizes:
        store, P = _graph(n, rng)
        src = n - 1
        got, want = store.translation_bound(src, P), _scipy_bound(store, src, P)   # (also compiles)
        differ = np.flatnonzero(got[1] != want[1])
        dist_equal = np.array_equal(got[0], want[0])
        ties = all(_reaches(store, src, P, got[0], int(p), int(v)) for v in differ for p in (got[1][v], want[1][v]))
        t_new = t_old = 0.0
        for _ in range(args.calls):
            t0 = time.perf_counter()
            store.translation_bound(src, P)
            t1 = time.perf_counter()
            _scipy_bound(store, src, P)
            t2 = time.perf_counter()
            t_new += t1 - t0
            t_old += t2 - t1
        a, b = 1e3 * t_new / args.calls, 1e3 * t_old / args.calls
        print(f"| {n} | {store.n_edges} | {a:.3f} | {b:.3f} | {b / a:.1f}x | {'yes' if dist_equal else 'NO'} "
              f"| {len(differ)} ({'yes' if ties else 'NO'}) |")


if __name__ == "__main__":
    main()
