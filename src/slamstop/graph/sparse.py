"""Sparse building blocks: the anchored weighted Laplacian, connectivity, sparse Cholesky.

The factorisations come from pip wheels: QDLDL (Apache-2.0, AMD ordering, simplicial LDL^T),
SuiteSparse CHOLMOD (supernodal LL^T, AMD or a given ordering; the ``cvxopt`` wheel, extra
``slamstop[sparse]``) and SciPy's SuperLU with COLAMD as a fallback. By default a large matrix of
a well-connected graph goes to CHOLMOD when it is installed and everything else to QDLDL (less
overhead; the results of small and chain-like graphs stay those of earlier releases bit for
bit), see :func:`default_backend`. Nothing here forms a dense determinant.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.util import find_spec
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import GraphError
from .reduce import count_components

__all__ = [
    "reduced_laplacian", "check_connected", "Cholesky", "available_backends", "default_backend", "amd_ordering",
    "CHOLMOD_MIN_ORDER", "CHOLMOD_MIN_DEGREE", "laplacian_factor",
]

try:  # pragma: no cover - exercised implicitly when the wheel is present
    import qdldl as _qdldl
except ImportError:  # pragma: no cover
    _qdldl = None

#: whether the cvxopt wheel (CHOLMOD, AMD; the optional extra slamstop[sparse]) is installed; it is
#: imported on first use only (~10 ms)
_HAVE_CHOLMOD = find_spec("cvxopt") is not None


def _cvx() -> tuple[Any, Any, Any]:
    """The modules cvxopt, cvxopt.cholmod and cvxopt.amd."""
    import cvxopt
    import cvxopt.amd
    import cvxopt.cholmod

    return cvxopt, cvxopt.cholmod, cvxopt.amd

#: The default backend is CHOLMOD (when installed) for matrices of at least this order whose
#: graph has a mean degree of at least :data:`CHOLMOD_MIN_DEGREE`: there its supernodal
#: factorisation wins; below, QDLDL's lower overhead does (crossover in docs/benchmarks.md).
CHOLMOD_MIN_ORDER = 4000
CHOLMOD_MIN_DEGREE = 4.0


def available_backends() -> list[str]:
    """Names accepted by :class:`Cholesky` (``backend=``) on this installation."""
    return (["qdldl"] if _qdldl is not None else []) + (["cholmod"] if _HAVE_CHOLMOD else []) + ["splu"]


def default_backend(n: int, nnz_upper: int) -> str:
    """The backend :class:`Cholesky` uses for an order-``n`` matrix with ``nnz_upper`` stored
    entries in its upper triangle (diagonal included) when none is named."""
    degree = 2.0 * (nnz_upper - n) / max(n, 1)
    if _HAVE_CHOLMOD and (_qdldl is None or (n >= CHOLMOD_MIN_ORDER and degree >= CHOLMOD_MIN_DEGREE)):
        return "cholmod"
    return "qdldl" if _qdldl is not None else "splu"


def _cvxopt_upper(upper: sp.csc_matrix) -> Any:
    """The upper triangle (CSC) as a cvxopt sparse matrix (what CHOLMOD and AMD read)."""
    cvx = _cvx()[0]
    n = upper.shape[0]
    cols = np.repeat(np.arange(n, dtype=np.int64), np.diff(upper.indptr))
    return cvx.spmatrix(
        cvx.matrix(upper.data.astype(float)), cvx.matrix(upper.indices.astype(np.int64)),
        cvx.matrix(cols), (n, n),
    )


def _cvxopt_laplacian_upper(n: int, edge_i: np.ndarray, edge_j: np.ndarray, weights: np.ndarray,
                            anchor: int = 0) -> Any:
    """The upper triangle of :func:`reduced_laplacian` as a cvxopt sparse matrix, built from the
    edge triplets directly (cvxopt sums repeated entries while it compresses the columns): no
    SciPy COO -> CSC conversion and no second copy. The same matrix up to the order in which
    repeated edges are added (rounding)."""
    cvx = _cvx()[0]
    lo, hi, w_off, diag = _laplacian_triplets(n, edge_i, edge_j, weights, anchor)
    d_idx = np.arange(n - 1, dtype=np.int64)
    rows = np.concatenate([lo, d_idx])
    cols = np.concatenate([hi, d_idx])
    vals = np.concatenate([-w_off, diag])
    return cvx.spmatrix(cvx.matrix(vals), cvx.matrix(rows), cvx.matrix(cols), (n - 1, n - 1))


def _scipy_upper(mat: Any) -> sp.csc_matrix:
    """A cvxopt sparse matrix as a SciPy CSC matrix (for error messages)."""
    colptr, rowind, vals = (np.array(x).ravel() for x in mat.CCS)
    return sp.csc_matrix((vals.astype(float), rowind, colptr), shape=mat.size)


def amd_ordering(A: Any, upper: bool = True) -> np.ndarray:
    """SuiteSparse AMD fill-reducing ordering of a symmetric matrix (needs the cvxopt wheel):
    row ``p[k]`` of ``A`` is eliminated k-th. ``A`` is its upper triangle or the full matrix
    (SciPy), or the upper triangle as a cvxopt sparse matrix."""
    if not _HAVE_CHOLMOD:
        raise GraphError("the AMD ordering needs the cvxopt wheel (pip install 'slamstop[sparse]')")
    if not isinstance(A, sp.spmatrix | sp.sparray):
        mat = A
    else:
        tri = sp.csc_matrix(A) if upper else sp.csc_matrix(sp.triu(A))
        mat = _cvxopt_upper(tri) if tri.shape[0] else None
    if mat is None or mat.size[0] == 0:
        return np.zeros(0, dtype=np.int64)
    return np.array(_cvx()[2].order(mat, uplo="U"), dtype=np.int64).ravel()


def _laplacian_triplets(n: int, edge_i: np.ndarray, edge_j: np.ndarray, weights: np.ndarray, anchor: int
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The reduced Laplacian's entries: (row, column) of each off-diagonal edge entry in the
    upper triangle (reduced indices), its weight, and the diagonal (weighted degrees)."""
    ei = np.asarray(edge_i, dtype=np.int64)
    ej = np.asarray(edge_j, dtype=np.int64)
    w = np.asarray(weights, dtype=float)
    ri = ei - (ei > anchor)
    rj = ej - (ej > anchor)
    keep_i = ei != anchor
    keep_j = ej != anchor
    off = keep_i & keep_j
    diag = np.bincount(ri[keep_i], weights=w[keep_i], minlength=n - 1) + np.bincount(
        rj[keep_j], weights=w[keep_j], minlength=n - 1
    )
    return np.minimum(ri[off], rj[off]), np.maximum(ri[off], rj[off]), w[off], diag


def reduced_laplacian(
    n: int, edge_i: np.ndarray, edge_j: np.ndarray, weights: np.ndarray, anchor: int = 0, upper: bool = True
) -> sp.csc_matrix:
    """The weighted Laplacian of an n-node multigraph with the anchor's row and column removed.

    Repeated edges add. With ``upper=True`` only the upper triangle is stored (what QDLDL
    reads). Reduced index of node v is ``v`` for v < anchor and ``v - 1`` above it.
    """
    lo, hi, w_off, diag = _laplacian_triplets(n, edge_i, edge_j, weights, anchor)
    d_idx = np.arange(n - 1)
    if upper:
        rows = np.concatenate([lo, d_idx])
        cols = np.concatenate([hi, d_idx])
        vals = np.concatenate([-w_off, diag])
    else:
        rows = np.concatenate([lo, hi, d_idx])
        cols = np.concatenate([hi, lo, d_idx])
        vals = np.concatenate([-w_off, -w_off, diag])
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


def _pivots_resolved(pivots: np.ndarray, diagonal: np.ndarray, pivot_diagonal: Callable[[], np.ndarray]) -> bool:
    """Whether every pivot of a factorisation is positive and above the bound of its rounding
    error, ``n eps A_kk``, where ``A_kk`` is the diagonal entry of the matrix in the pivot order
    (``pivot_diagonal()``, asked for only when a pivot is that small against the largest entry
    of ``diagonal``). A pivot at or below the bound is not known to be positive: the matrix is
    singular to working precision (a Laplacian without its anchor node factorises with a last
    pivot of about 1e-15 of either sign, as the rounding falls)."""
    if pivots.size == 0:
        return True
    if not np.all(np.isfinite(pivots)) or np.any(pivots <= 0):
        return False
    tol = pivots.size * np.finfo(float).eps
    if pivots.min() > tol * float(np.max(np.abs(diagonal))):
        return True
    return bool(np.all(pivots > tol * np.abs(pivot_diagonal())))


def _splu_pivot_diagonal(full: sp.csc_matrix, lu: Any) -> np.ndarray:
    """The diagonal of ``Pr A Pc``, the matrix SuperLU factorised (``Pr A Pc = L U``)."""
    n = full.shape[0]
    pr = sp.csc_matrix((np.ones(n), (lu.perm_r, np.arange(n))), shape=(n, n))
    pc = sp.csc_matrix((np.ones(n), (np.arange(n), lu.perm_c)), shape=(n, n))
    return np.asarray((pr @ full @ pc).diagonal())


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
    """A sparse Cholesky / LDL^T / LU factorisation of an SPD matrix with log-determinant and solves.

    ``backend`` is ``"qdldl"``, ``"cholmod"`` (SuiteSparse, supernodal) or ``"splu"`` (SciPy
    SuperLU, COLAMD); ``None`` picks :func:`default_backend` by the matrix order. ``A`` is the
    upper triangle (``upper=True``) or the full symmetric matrix. ``ordering`` (CHOLMOD only) is
    a fill-reducing permutation to use instead of AMD: row ``ordering[k]`` of ``A`` is the k-th
    row eliminated. The ordering changes the rounding, never the result beyond it.
    """

    def __init__(
        self, A: sp.spmatrix, upper: bool = True, backend: str | None = None, ordering: np.ndarray | None = None
    ):
        self.n = A.shape[0]
        A = sp.csc_matrix(A)
        if backend is None:
            nnz_upper = A.nnz if upper else (A.nnz + self.n) // 2
            backend = "cholmod" if ordering is not None and _HAVE_CHOLMOD else default_backend(self.n, nnz_upper)
        if backend not in available_backends():
            raise GraphError(f"unknown or unavailable Cholesky backend {backend!r} (have {available_backends()})")
        if ordering is not None and backend != "cholmod":
            raise GraphError(f"a given ordering needs the cholmod backend, not {backend!r}")
        self.backend = backend
        if self.n == 0:
            self.logdet = 0.0
            return
        if not np.all(np.isfinite(A.data)):
            raise _not_positive_definite(A)
        if backend == "cholmod":
            self._factor_cholmod(_cvxopt_upper(sp.triu(A, format="csc") if not upper else A), ordering)
        elif backend == "qdldl":
            try:
                self._solver = _qdldl.Solver(A, upper=upper)
            except RuntimeError:  # "not quasi-definite": a zero or negative pivot
                raise _not_positive_definite(A) from None
            _, d, p = self._solver.factors()
            diag = A.diagonal()
            if not _pivots_resolved(d, diag, lambda: diag[np.asarray(p)]):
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
            if not _pivots_resolved(u, full.diagonal(), lambda: _splu_pivot_diagonal(full, self._lu)):
                raise _not_positive_definite(A)
            self.logdet = float(np.log(u).sum())

    @classmethod
    def _of_cvxopt(cls, mat: Any, ordering: np.ndarray | None) -> Cholesky:
        """The CHOLMOD factor of an upper triangle given as a cvxopt sparse matrix."""
        self = cls.__new__(cls)
        self.n = mat.size[0]
        self.backend = "cholmod"
        if self.n == 0:
            self.logdet = 0.0
            return self
        if not np.all(np.isfinite(np.array(mat.V))):
            raise _not_positive_definite(_scipy_upper(mat))
        self._factor_cholmod(mat, ordering)
        return self

    def _factor_cholmod(self, mat: Any, ordering: np.ndarray | None) -> None:
        """Supernodal LL^T by CHOLMOD (AMD, or the given ordering taken as it is) of the upper
        triangle ``mat`` (a cvxopt sparse matrix)."""
        cvx, chm, _ = _cvx()
        perm = None
        if ordering is not None:
            p = np.asarray(ordering, dtype=np.int64)
            if p.shape != (self.n,) or not np.array_equal(np.sort(p), np.arange(self.n)):
                raise GraphError(f"the ordering must be a permutation of 0..{self.n - 1}")
            perm = cvx.matrix(p)
        # CHOLMOD's options are one global dict of the cvxopt module: set ours, restore the caller's
        saved = dict(chm.options)
        chm.options["supernodal"] = 2  # LL^T, so diag(L) gives the log-determinant
        # the given ordering as it is (no trials of AMD beside it), or CHOLMOD's default choice (AMD)
        chm.options["nmethods"] = 1 if perm is not None else 0
        try:
            self._F = chm.symbolic(mat, uplo="U") if perm is None else chm.symbolic(mat, p=perm, uplo="U")
            chm.numeric(mat, self._F)
        except ArithmeticError:  # "not positive definite" at some column
            raise _not_positive_definite(_scipy_upper(mat)) from None
        finally:
            chm.options.clear()
            chm.options.update(saved)
        d = np.array(chm.diag(self._F)).ravel()
        diag = np.array(cvx.matrix(mat[:: self.n + 1])).ravel()  # A's diagonal (column-major: every (n+1)-th)
        if not _pivots_resolved(d * d, diag, lambda: diag[self._cholmod_order()]):
            raise _not_positive_definite(_scipy_upper(mat))
        self.logdet = 2.0 * float(np.log(d).sum())

    def _cholmod_order(self) -> np.ndarray:
        """The CHOLMOD factor's elimination order: row ``order[k]`` of A is the k-th pivot."""
        cvx, chm, _ = _cvx()
        x = cvx.matrix(np.arange(self.n, dtype=float))
        chm.solve(self._F, x, sys=7)  # x = P b with b = 0..n-1: x[k] = order[k]
        order: np.ndarray = np.rint(np.asarray(x).ravel()).astype(np.int64)
        return order

    @property
    def can_whiten(self) -> bool:
        """Whether :meth:`whiten` is available (the CHOLMOD factor only)."""
        return self.backend == "cholmod" and self.n > 0

    def whiten(self, b: np.ndarray) -> np.ndarray:
        """y = L^-1 P b of the CHOLMOD factor P A P^T = L L^T, so that b^T A^-1 c = y(b)^T y(c):
        half the work of :meth:`solve` when only entries of A^-1 are wanted."""
        if not self.can_whiten:
            raise GraphError(f"whiten needs a non-empty cholmod factor, not {self.backend!r} of order {self.n}")
        cvx, chm, _ = _cvx()
        rhs = cvx.matrix(np.asfortranarray(np.asarray(b, dtype=float).reshape(self.n, -1)))
        chm.solve(self._F, rhs, sys=7)  # P' x = b: x = P b
        chm.solve(self._F, rhs, sys=4)  # L x = P b
        return np.asarray(rhs).reshape(np.shape(b), order="F")  # a view of cvxopt's (column-major) result

    def inverse_block(self, idx: np.ndarray) -> np.ndarray:
        """``B[a, b] = (A^-1)[idx[a], idx[b]]``, the principal block of the inverse over ``idx``.

        With CHOLMOD from whitened unit vectors (``Y^T Y``); otherwise from full solves,
        ``B[a, b] = (A^-1 e_idx[b])[idx[a]]`` (symmetric up to rounding)."""
        idx = np.asarray(idx, dtype=np.int64)
        e = np.zeros((self.n, len(idx)), order="F")
        e[idx, np.arange(len(idx))] = 1.0
        if self.can_whiten:
            y = self.whiten(e)
            # L^-1 P e_v is zero off the path from v to the root of the elimination tree: the
            # product over the rows where some column is non-zero (a few tenths of them)
            ys = y[np.flatnonzero(y.any(axis=1))]
            block: np.ndarray = ys.T @ ys
            return block
        return self.solve(e)[idx, :]

    def solve(self, b: np.ndarray) -> np.ndarray:
        """x = A^-1 b for a vector (or the columns of a 2-D array, solved together)."""
        b = np.asarray(b, dtype=float)
        x: np.ndarray
        if self.n == 0:
            x = b.copy()
        elif self.backend == "cholmod":
            cvx, chm, _ = _cvx()
            rhs = cvx.matrix(np.asfortranarray(b.reshape(self.n, -1)))
            chm.solve(self._F, rhs)
            x = np.array(rhs).reshape(b.shape)
        elif self.backend == "splu":
            x = self._lu.solve(b)
        elif b.ndim == 1:
            x = self._solver.solve(b)
        else:
            x = np.column_stack([self._solver.solve(np.ascontiguousarray(b[:, k])) for k in range(b.shape[1])])
        return x


def laplacian_factor(
    n: int,
    edge_i: np.ndarray,
    edge_j: np.ndarray,
    weights: np.ndarray,
    *,
    backend: str | None = None,
    ordering: np.ndarray | Callable[[Any], np.ndarray] | None = None,
) -> Cholesky:
    """The factor of the reduced weighted Laplacian (anchor node 0) of an n-node multigraph:
    ``Cholesky(reduced_laplacian(n, edge_i, edge_j, weights), backend=backend, ordering=...)``,
    except that CHOLMOD's matrix is built from the edges directly (no SciPy matrix in between).

    ``ordering`` is a permutation (it selects CHOLMOD, as in :class:`Cholesky`) or a function
    that is given the matrix (a form :func:`amd_ordering` accepts) and returns one; the function
    is called only when the backend is CHOLMOD, and its ordering is used as it is.
    """
    m = n - 1
    fixed = ordering if isinstance(ordering, np.ndarray) else None
    order_of = None if isinstance(ordering, np.ndarray) else ordering
    if _HAVE_CHOLMOD and m > 0 and (
        backend == "cholmod"
        or (backend is None and (fixed is not None or _qdldl is None or m >= CHOLMOD_MIN_ORDER))
    ):
        mat = _cvxopt_laplacian_upper(n, edge_i, edge_j, weights)
        chosen = backend or ("cholmod" if fixed is not None else default_backend(m, len(mat)))
        if chosen == "cholmod":
            return Cholesky._of_cvxopt(mat, order_of(mat) if order_of is not None else fixed)
    lap = reduced_laplacian(n, edge_i, edge_j, weights)
    if order_of is not None and (backend or default_backend(m, lap.nnz)) == "cholmod":
        fixed = order_of(lap)
    return Cholesky(lap, backend=backend, ordering=fixed)
