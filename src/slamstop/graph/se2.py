"""SE(2) pose algebra on (x, y, theta) arrays, vectorised over leading axes."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["wrap_angle", "compose", "between", "inverse", "adjoint", "log_map", "right_jacobian",
           "compose_one", "between_one"]


def wrap_angle(theta: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    out: np.ndarray = (np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi
    return out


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
    out = np.zeros((*a.shape[:-1], 3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 0, 2] = a[..., 1]
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 1, 2] = -a[..., 0]
    out[..., 2, 2] = 1.0
    return out


def log_map(a: np.ndarray) -> np.ndarray:
    """Logarithm of SE(2) poses: the tangent vectors (v_x, v_y, omega) with exp(xi) = a."""
    a = np.asarray(a, dtype=float)
    w = wrap_angle(a[..., 2])
    half = 0.5 * w
    small = np.abs(w) < 1e-8
    # V^-1 = [[A, B], [-B, A]] with A = (w/2) cot(w/2), B = w/2
    a_coef = np.where(small, 1.0 - w * w / 12.0, half / np.tan(np.where(small, 1.0, half)))
    out = np.empty(a.shape)
    out[..., 0] = a_coef * a[..., 0] + half * a[..., 1]
    out[..., 1] = -half * a[..., 0] + a_coef * a[..., 1]
    out[..., 2] = w
    return out


def right_jacobian(xi: np.ndarray) -> np.ndarray:
    """Right Jacobian of the SE(2) exponential: exp(xi + d) ≈ exp(xi) exp(Jr(xi) d)."""
    xi = np.asarray(xi, dtype=float)
    r1, r2, t = xi[..., 0], xi[..., 1], xi[..., 2]
    small = np.abs(t) < 1e-4  # Taylor series below, truncation error O(t^3) relative
    ts = np.where(small, 1.0, t)
    s, c = np.sin(ts), np.cos(ts)
    t2 = t * t
    out = np.zeros((*xi.shape[:-1], 3, 3))
    out[..., 0, 0] = np.where(small, 1.0 - t2 / 6.0, s / ts)
    out[..., 0, 1] = np.where(small, t / 2.0 - t * t2 / 24.0, (1.0 - c) / ts)
    out[..., 1, 0] = -out[..., 0, 1]
    out[..., 1, 1] = out[..., 0, 0]
    out[..., 0, 2] = np.where(
        small, -r2 / 2.0 + t * r1 / 6.0 + t2 * r2 / 24.0, (t * r1 - r2 + r2 * c - r1 * s) / ts**2
    )
    out[..., 1, 2] = np.where(
        small, r1 / 2.0 + t * r2 / 6.0 - t2 * r1 / 24.0, (r1 + t * r2 - r1 * c - r2 * s) / ts**2
    )
    out[..., 2, 2] = 1.0
    return out


def compose_one(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a ⊕ b for two single poses with scalar math (for per-control-step loops)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    th = (a[2] + b[2] + math.pi) % (2.0 * math.pi) - math.pi
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], th])


def between_one(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(⊖a) ⊕ b for two single poses with scalar math."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    th = (b[2] - a[2] + math.pi) % (2.0 * math.pi) - math.pi
    return np.array([c * dx + s * dy, -s * dx + c * dy, th])
