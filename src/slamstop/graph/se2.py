"""SE(2) pose algebra on (x, y, theta) arrays, vectorised over leading axes."""

from __future__ import annotations

import numpy as np

__all__ = ["wrap_angle", "compose", "between", "inverse", "adjoint"]


def wrap_angle(theta: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a ⊕ b: the pose b, given in the frame of a, expressed in the world frame."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    out[..., 1] = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    out[..., 2] = wrap_angle(a[..., 2] + b[..., 2])
    return out


def inverse(a: np.ndarray) -> np.ndarray:
    """⊖a, so that a ⊕ (⊖a) = identity."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(a.shape)
    out[..., 0] = -c * a[..., 0] - s * a[..., 1]
    out[..., 1] = s * a[..., 0] - c * a[..., 1]
    out[..., 2] = wrap_angle(-a[..., 2])
    return out


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(⊖a) ⊕ b: the pose b seen from a (what an edge a -> b measures)."""
    return compose(inverse(a), b)


def adjoint(a: np.ndarray) -> np.ndarray:
    """Adjoint matrix of SE(2) poses, shape (..., 3, 3), tangent order (x, y, theta).

    Maps a right (body) perturbation to a left one: a ⊕ exp(xi) = exp(Ad_a xi) ⊕ a.
    """
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.zeros(a.shape[:-1] + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 0, 2] = a[..., 1]
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 1, 2] = -a[..., 0]
    out[..., 2, 2] = 1.0
    return out
