"""Sparse building blocks: the anchored weighted Laplacian, connectivity, sparse Cholesky.

The factorisation comes from a pip wheel: QDLDL (Apache-2.0, AMD ordering, LDL^T) by default,
SciPy's SuperLU with COLAMD as a fallback. Nothing here forms a dense determinant.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import GraphError
from .reduce import count_components

__all__ = ["reduced_laplacian", "check_connected", "Cholesky", "available_backends"]

try:  # pragma: no cover - exercised implicitly when the wheel is present
    import qdldl as _qdldl
except ImportError:  # pragma: no cover
    _qdldl = None


def available_backends() -> list[str]:
    """Names accepted by :class:`Cholesky` (``backend=``) on this installation."""
    return (["qdldl"] if _qdldl is not None else []) + ["splu"]


def reduced_laplacian(
    n: int, edge_i: np.ndarray, edge_j: np.ndarray, weights: np.ndarray, anchor: int = 0, upper: bool = True
) -> sp.csc_matrix:
    """The weighted Laplacian of an n-node multigraph with the anchor's row and column removed.

    Repeated edges add. With ``upper=True`` only the upper triangle is stored (what QDLDL
    reads). Reduced index of node v is ``v`` for v < anchor and ``v - 1`` above it.
    """
    ei = np.asarray(edge_i, dtype=np.int64)
    ej = np.asarray(edge_j, dtype=np.int64)
    w = np.asarray(weights, dtype=float)
    ri = ei - (ei > anchor)
    rj = ej - (ej > anchor)
    keep_i = ei != anchor
    keep_j = ej != anchor
    off = keep_i & keep_j
    lo = np.minimum(ri[off], rj[off])
    hi = np.maximum(ri[off], rj[off])
    diag = np.bincount(ri[keep_i], weights=w[keep_i], minlength=n - 1) + np.bincount(
        rj[keep_j], weights=w[keep_j], minlength=n - 1
    )
    d_idx = np.arange(n - 1)
    if upper:
        rows = np.concatenate([lo, d_idx])
        cols = np.concatenate([hi, d_idx])
        vals = np.concatenate([-w[off], diag])
    else:
        rows = np.concatenate([lo, hi, d_idx])
        cols = np.concatenate([hi, lo, d_idx])
        vals = np.concatenate([-w[off], -w[off], diag])
    return sp.csc_matrix((vals, (rows, cols)), shape=(n - 1, n - 1))


def _ranges(nodes: np.ndarray, limit: int = 6) -> str:
    """Compact text for a sorted id list: '3-7, 9, 12-15, ...'."""
    parts: list[str] = []
    start = prev = int(nodes[0])
    for v in nodes[1:]:
        v = int(v)
        if v == prev + 1:
            prev = v
            continue
        parts.append(f"{start}-{prev}" if prev > start else f"{start}")
        start = prev = v
    parts.append(f"{start}-{prev}" if prev > start else f"{start}")
    more = len(parts) - limit
    return ", ".join(parts[:limit]) + (f", ... ({more} more ranges)" if more > 0 else "")


def check_connected(n: int, edge_i: np.ndarray, edge_j: np.ndarray) -> None:
    """Raise :class:`GraphError` naming the components when the graph is not connected."""
    if n == 0:
        raise GraphError("the graph has no nodes")
    if count_components(n, edge_i, edge_j) == 1:  # fast path; the details only on failure
        return
    adj = sp.coo_matrix((np.ones(len(edge_i)), (edge_i, edge_j)), shape=(n, n))
    count, labels = connected_components(adj, directed=False)
    if count == 1:
        return
    sizes = np.bincount(labels)
    order = np.argsort(-sizes, kind="stable")
    desc = []
    for c in order[:3]:
        members = np.flatnonzero(labels == c)
        desc.append(f"[{_ranges(members)}] ({sizes[c]} nodes)")
    extra = f"; and {count - 3} more" if count > 3 else ""
    raise GraphError(f"the graph is disconnected: {count} components: " + "; ".join(desc) + extra)


#: Beyond this ratio of the largest to the smallest diagonal entry a symmetric matrix is
#: numerically singular in double precision (1 / machine epsilon).
_CONDITION_LIMIT = 1.0 / np.finfo(float).eps


def _not_positive_definite(A: sp.spmatrix) -> GraphError:
    """The error for a factorisation that failed, saying why it most likely did."""
    data = sp.csc_matrix(A).data
    if not np.all(np.isfinite(data)):
        return GraphError("matrix has infinite or NaN entries: the information (edge weights) overflows "
                          f"double precision (the sums must stay below {np.finfo(float).max:.3g}); "
                          "rescale the information")
    diag = np.abs(sp.csc_matrix(A).diagonal())
    if diag.size and diag.min() > 0 and diag.max() / diag.min() > _CONDITION_LIMIT:
        return GraphError(
            f"matrix is numerically singular: its diagonal spans {diag.min():.3g} to {diag.max():.3g} "
            f"(a ratio of {diag.max() / diag.min():.3g}, beyond the {_CONDITION_LIMIT:.3g} double precision "
            "resolves): the information spans too many orders of magnitude; rescale it")
    return GraphError("matrix is not positive definite (is the graph connected? is the information "
                      "positive definite and within double precision?)")


class Cholesky:
    """A sparse LDL^T / LU factorisation of an SPD matrix with log-determinant and solves.

    ``backend`` is ``"qdldl"`` (default when installed) or ``"splu"`` (SciPy SuperLU, COLAMD).
    ``A`` is the upper triangle (``upper=True``) or the full symmetric matrix.
    """

    def __init__(self, A: sp.spmatrix, upper: bool = True, backend: str | None = None):
        backend = backend or ("qdldl" if _qdldl is not None else "splu")
        if backend not in available_backends():
            raise GraphError(f"unknown or unavailable Cholesky backend {backend!r} (have {available_backends()})")
        self.backend = backend
        self.n = A.shape[0]
        A = sp.csc_matrix(A)
        if self.n == 0:
            self.logdet = 0.0
            return
        if not np.all(np.isfinite(A.data)):
            raise _not_positive_definite(A)
        if backend == "qdldl":
            try:
                self._solver = _qdldl.Solver(A, upper=upper)
            except RuntimeError:  # "not quasi-definite": a zero or negative pivot
                raise _not_positive_definite(A) from None
            d = self._solver.factors()[1]
            if np.any(d <= 0) or not np.all(np.isfinite(d)):
                raise _not_positive_definite(A)
            self.logdet = float(np.log(d).sum())
        else:
            from scipy.sparse.linalg import splu

            full = A + sp.triu(A, k=1).T if upper else A
            try:
                self._lu = splu(sp.csc_matrix(full), permc_spec="COLAMD", diag_pivot_thresh=0.0)
            except RuntimeError:  # "Factor is exactly singular"
                raise _not_positive_definite(A) from None
            u = self._lu.U.diagonal()
            if np.any(u <= 0) or not np.all(np.isfinite(u)):
                raise _not_positive_definite(A)
            self.logdet = float(np.log(u).sum())

    def solve(self, b: np.ndarray) -> np.ndarray:
        """x = A^-1 b for a vector (or the columns of a 2-D array)."""
        b = np.asarray(b, dtype=float)
        x: np.ndarray
        if self.n == 0:
            x = b.copy()
        elif self.backend == "splu":
            x = self._lu.solve(b)
        elif b.ndim == 1:
            x = self._solver.solve(b)
        else:
            x = np.column_stack([self._solver.solve(np.ascontiguousarray(b[:, k])) for k in range(b.shape[1])])
        return x
