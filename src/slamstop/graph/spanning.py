"""Weighted number of spanning trees and the graph D-optimality.

By Kirchhoff's matrix-tree theorem the weighted number of spanning trees t(G) of a graph whose
edge j has weight γ_j = D-opt(Φ_j) is the determinant of its weighted Laplacian with one row
and column removed (the anchor, node 0). The graph D-optimality of Placed & Castellanos is
``U = (n · t(G))^(1/n)``; everything is computed in log space from a sparse factorisation.
"""

from __future__ import annotations

import math

import numpy as np

from .posegraph import PoseGraph
from .reduce import contract_low_degree
from .sparse import check_connected, laplacian_factor

__all__ = ["log_spanning_trees", "graph_d_optimality", "log_graph_d_optimality", "log_t_from_edges"]


def log_t_from_edges(
    n: int,
    edge_i: np.ndarray,
    edge_j: np.ndarray,
    log_weights: np.ndarray,
    *,
    reduce: bool = True,
    backend: str | None = None,
) -> float:
    """log t(G) of an n-node multigraph given by edge arrays and log-weights (anchor node 0).

    With ``reduce=True`` (default) leaves and series chains are first eliminated exactly
    (t(G) = w·t(G - leaf); a degree-2 node with weights w1, w2 multiplies t by w1 + w2 and
    leaves one edge of weight w1·w2/(w1 + w2)), so only the graph's core is factorised.
    """
    check_connected(n, edge_i, edge_j)
    if n == 1:
        return 0.0
    w = np.exp(np.asarray(log_weights, dtype=float))
    offset = 0.0
    if reduce:
        offset, n, edge_i, edge_j, w, _ = contract_low_degree(n, edge_i, edge_j, w)
        if n == 1:
            return offset
    return offset + laplacian_factor(n, edge_i, edge_j, w, backend=backend).logdet


def log_spanning_trees(graph: PoseGraph, *, reduce: bool = True, backend: str | None = None) -> float:
    """log t(G): log of the γ-weighted number of spanning trees (anchor node 0).

    Raises :class:`~slamstop.GraphError` naming the components if the graph is disconnected.
    """
    return log_t_from_edges(
        graph.n_nodes, graph.edge_i, graph.edge_j, graph.log_weights, reduce=reduce, backend=backend
    )


def log_graph_d_optimality(n: int, log_t: float) -> float:
    """log U = (log n + log t(G)) / n."""
    return (math.log(n) + log_t) / n


def graph_d_optimality(graph: PoseGraph, *, backend: str | None = None) -> float:
    """The graph D-optimality U = (n · t(G))^(1/n) of the pose graph."""
    return math.exp(log_graph_d_optimality(graph.n_nodes, log_spanning_trees(graph, backend=backend)))
