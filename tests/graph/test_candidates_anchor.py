"""evaluate_candidates for candidates attached to the anchor (node 0), incl. a one-node graph."""

from __future__ import annotations

import numpy as np
import pytest

from slamstop.graph import Candidate, PoseGraph, evaluate_candidates


def _dense_u(n: int, edges: list[tuple[int, int, float]]) -> float:
    lap = np.zeros((n, n))
    for i, j, w in edges:
        lap[i, i] += w
        lap[j, j] += w
        lap[i, j] -= w
        lap[j, i] -= w
    sign, logdet = np.linalg.slogdet(lap[1:, 1:]) if n > 1 else (1.0, 0.0)
    assert sign > 0
    return float(np.exp((np.log(n) + logdet) / n))


@pytest.mark.parametrize("n", [1, 2, 4])
def test_candidate_attached_to_node_zero_matches_dense(n: int) -> None:
    g = PoseGraph()
    edges = []
    for k in range(n):
        g.add_node((float(k), 0.0, 0.0))
    for k in range(n - 1):
        w = 10.0 + k
        g.add_edge(k, k + 1, (1.0, 0.0, 0.0), np.eye(3) * w)
        edges.append((k, k + 1, w))
    closures = [(1, n - 1, 3.0)] if n > 1 else []
    cand = Candidate(0, [5.0, 7.0], closures)
    ext = edges + [(0, n, 5.0), (n, n + 1, 7.0)] + [(n + 1, t, w) for _, t, w in closures]
    got = evaluate_candidates(g, [cand, Candidate(0, [2.0])])
    assert got[0] == pytest.approx(_dense_u(n + 2, ext), rel=1e-10)
    assert got[1] == pytest.approx(_dense_u(n + 1, [*edges, (0, n, 2.0)]), rel=1e-10)
