"""Hand-made line-segment worlds and an exact ray caster for the SLAM tests (independent of
slamstop.sim, so the scan matcher is checked against analytic geometry)."""

from __future__ import annotations

import numpy as np


def box(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float, float, float]]:
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


def corridor(length: float = 30.0, width: float = 2.0) -> np.ndarray:
    """Two long parallel walls along x: no structure along the corridor."""
    return np.array([
        (-length / 2, -width / 2, length / 2, -width / 2),
        (-length / 2, width / 2, length / 2, width / 2),
    ])


def corner_room() -> np.ndarray:
    """A 6 x 5 m room with a pillar and an alcove: structure in every direction."""
    segs = box(-3, -2.5, 3, 2.5) + box(0.8, 0.5, 1.4, 1.1) + [(-3, 1.0, -2.0, 1.0), (-2.0, 1.0, -2.0, 2.5)]
    return np.array(segs, dtype=float)


def loop_world() -> np.ndarray:
    """A ring corridor around a 10 x 8 m block with clutter, for loop-closure tests."""
    segs = box(-7, -6, 7, 6) + box(-4, -3, 4, 3)
    # clutter on the outer walls so the ring is not self-similar
    segs += box(-6.8, 4.0, -6.2, 4.6) + box(5.5, -5.8, 6.2, -5.2) + box(1.0, 5.3, 1.6, 5.8)
    segs += box(-2.0, -5.9, -1.4, -5.4) + box(6.2, 1.0, 6.8, 2.2) + box(-3.9, -1.0, -3.4, 0.2)
    segs += [(3.0, 3.0, 3.0, 3.6), (-6.0, -2.0, -6.0, -2.0 + 0.01), (4.0, -1.5, 4.6, -1.5)]
    return np.array(segs, dtype=float)


def raycast(segments: np.ndarray, pose, angles: np.ndarray, max_range: float) -> np.ndarray:
    """Exact ranges from ``pose`` along ``angles`` (laser frame); max_range where nothing is hit."""
    x, y, th = pose
    a = th + np.asarray(angles)
    dx, dy = np.cos(a)[:, None], np.sin(a)[:, None]
    s = np.asarray(segments, dtype=float)
    ex, ey = (s[:, 2] - s[:, 0])[None, :], (s[:, 3] - s[:, 1])[None, :]
    wx, wy = (s[:, 0] - x)[None, :], (s[:, 1] - y)[None, :]
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / den
        u = (wx * dy - wy * dx) / den
    ok = (np.abs(den) > 1e-12) & (t > 1e-9) & (u >= 0) & (u <= 1)
    t = np.where(ok, t, np.inf)
    r = t.min(axis=1)
    return np.minimum(r, max_range)
