"""Modern optimality criteria of SPD matrices (Pukelsheim), computed in log space.

* D-optimality ``det(M)^(1/d) = exp(mean(log eig M))``
* A-optimality ``(trace(M^-1) / d)^-1``
* E-optimality ``min eig M``

All three are "bigger is better" and have the units of the matrix entries, so they compare
matrices of different size. Batched: a stack of matrices (..., d, d) gives an array (...).
"""

from __future__ import annotations

import numpy as np

from ..errors import GraphError

__all__ = ["d_optimality", "a_optimality", "e_optimality", "log_d_optimality", "check_spd"]


def _as_stack(m: np.ndarray) -> np.ndarray:
    m = np.asarray(m, dtype=float)
    if m.ndim < 2 or m.shape[-1] != m.shape[-2] or m.shape[-1] == 0:
        raise GraphError(f"expected a square matrix (or a stack of them), got shape {m.shape}")
    return m


def check_spd(m: np.ndarray, what: str = "matrix", rtol: float = 1e-9) -> np.ndarray:
    """Return the eigenvalues of a stack of matrices after checking they are finite, symmetric
    and positive definite; raise :class:`GraphError` otherwise."""
    m = _as_stack(m)
    if not np.all(np.isfinite(m)):
        raise GraphError(f"{what} has non-finite entries")
    scale = np.max(np.abs(m), axis=(-1, -2), keepdims=True)
    if np.any(np.abs(m - np.swapaxes(m, -1, -2)) > rtol * scale):
        raise GraphError(f"{what} is not symmetric")
    eig = np.linalg.eigvalsh(m)
    if np.any(eig[..., 0] <= 0.0):
        raise GraphError(f"{what} is not positive definite (smallest eigenvalue {np.min(eig[..., 0]):.3g})")
    return eig


def log_d_optimality(m: np.ndarray) -> np.ndarray | float:
    """log of the D-optimality: ``logdet(M) / d`` (via Cholesky, never det())."""
    m = _as_stack(m)
    try:
        chol = np.linalg.cholesky(m)
    except np.linalg.LinAlgError:
        raise GraphError("matrix is not positive definite") from None
    diag = np.diagonal(chol, axis1=-2, axis2=-1)
    out = 2.0 * np.log(diag).sum(axis=-1) / m.shape[-1]
    return float(out) if np.ndim(out) == 0 else out


def d_optimality(m: np.ndarray) -> np.ndarray | float:
    """Modern D-optimality ``det(M)^(1/d)`` of an SPD matrix (or a stack), in log space."""
    return np.exp(log_d_optimality(m))


def a_optimality(m: np.ndarray) -> np.ndarray | float:
    """Modern A-optimality ``d / trace(M^-1)`` of an SPD matrix (or a stack)."""
    eig = check_spd(m)
    out = eig.shape[-1] / np.sum(1.0 / eig, axis=-1)
    return float(out) if np.ndim(out) == 0 else out


def e_optimality(m: np.ndarray) -> np.ndarray | float:
    """E-optimality: the smallest eigenvalue of an SPD matrix (or a stack)."""
    eig = check_spd(m)
    out = eig[..., 0]
    return float(out) if np.ndim(out) == 0 else out
