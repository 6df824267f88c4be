"""The exact Fisher information matrix of an SE(2) pose graph and its D-optimality.

Each edge (i, j) with measurement z and information Φ has the residual
``e = Log(z^-1 T_i^-1 T_j)``; linearised at the current poses with right (body) perturbations
of each pose, as GTSAM's ``BetweenFactor<Pose2>`` does, its Jacobians are
``H_j = Jr^-1(e)`` and ``H_i = -Jr^-1(e) Ad((T_i^-1 T_j)^-1)`` (Jr the right Jacobian of the
SE(2) exponential; at a zero residual Jr = I). The FIM is ``Y = Σ H^T Φ H`` (3n x 3n); node 0 is
the anchor (its block removed), and ``D(Y) = exp(logdet(Y) / (3(n-1)))``.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from .posegraph import PoseGraph
from .se2 import adjoint, between, inverse, log_map, right_jacobian
from .sparse import Cholesky, check_connected

__all__ = ["fisher_information", "fim_log_det", "fim_d_optimality"]


def fisher_information(graph: PoseGraph, upper: bool = False) -> sp.csc_matrix:
    """The anchored FIM (3(n-1) x 3(n-1), node 0 removed) at the graph's current poses."""
    n = graph.n_nodes
    ei, ej = graph.edge_i, graph.edge_j
    poses = graph.poses
    rel = between(poses[ei], poses[ej])  # T_i^-1 T_j
    h_j = np.linalg.inv(right_jacobian(log_map(between(graph.measurements, rel))))
    info_j = np.einsum("mki,mkl,mlj->mij", h_j, graph.information, h_j)  # Hj^T Φ Hj
    # with Hi = -Hj Ad: ii = Ad^T (Hj^T Φ Hj) Ad, ij = Hi^T Φ Hj, jj = Hj^T Φ Hj
    ad = adjoint(inverse(rel))
    b_ij = -np.einsum("mki,mkl->mil", ad, info_j)
    b_ii = -np.einsum("mil,mlj->mij", b_ij, ad)
    b_jj = info_j

    def block_coo(rb: np.ndarray, cb: np.ndarray, blocks: np.ndarray) -> tuple[np.ndarray, ...]:
        r = (3 * (rb - 1))[:, None, None] + np.arange(3)[None, :, None]
        c = (3 * (cb - 1))[:, None, None] + np.arange(3)[None, None, :]
        r = np.broadcast_to(r, blocks.shape)
        c = np.broadcast_to(c, blocks.shape)
        keep = (rb != 0) & (cb != 0)
        return r[keep].ravel(), c[keep].ravel(), blocks[keep].ravel()

    parts = [block_coo(ei, ei, b_ii), block_coo(ej, ej, b_jj), block_coo(ei, ej, b_ij)]
    parts.append(block_coo(ej, ei, np.swapaxes(b_ij, 1, 2)))
    rows = np.concatenate([p[0] for p in parts])
    cols = np.concatenate([p[1] for p in parts])
    vals = np.concatenate([p[2] for p in parts])
    if upper:
        k = rows <= cols
        rows, cols, vals = rows[k], cols[k], vals[k]
    size = 3 * (n - 1)
    return sp.csc_matrix((vals, (rows, cols)), shape=(size, size))


def fim_log_det(graph: PoseGraph, *, backend: str | None = None) -> float:
    """logdet of the anchored FIM (sparse factorisation)."""
    check_connected(graph.n_nodes, graph.edge_i, graph.edge_j)
    if graph.n_nodes == 1:
        return 0.0
    return Cholesky(fisher_information(graph, upper=True), upper=True, backend=backend).logdet


def fim_d_optimality(graph: PoseGraph, *, backend: str | None = None) -> float:
    """Exact D-optimality of the anchored FIM: ``exp(logdet(Y) / (3(n-1)))``."""
    if graph.n_nodes == 1:
        return 1.0
    return math.exp(fim_log_det(graph, backend=backend) / (3 * (graph.n_nodes - 1)))
