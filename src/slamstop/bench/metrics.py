"""Ground-truth metrics of an exploration (bench/ is where sim truth meets the estimate).

Frames: the SLAM map frame is the robot's start frame (the first node is the origin), so a
world point ``p`` is ``start⁻¹ ⊕ p`` in the map frame. No alignment is fitted.

* :func:`coverage`: fraction of the world's *observable* cells (``World.observable_mask`` for
  the laser's range and the robot's radius) whose centre falls, mapped into the SLAM frame, in
  a known cell of the estimated grid.
* :func:`ate_rmse`: root mean square of the translational errors between estimated poses and
  the true poses expressed in the start frame (same timestamps), and their maximum.
* :func:`map_error`: for every estimated *occupied* cell, the distance from its centre (mapped
  into the world) to the centre of the nearest true obstacle cell; RMSE and maximum (m).
* :func:`false_closures`: the accepted loop-closure edges whose measured relative pose differs
  from the truth's relative pose of their two nodes by more than 0.2 m or 3 degrees.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import ndimage

from ..errors import ConfigError
from ..graph.se2 import between, compose, wrap_angle

__all__ = ["coverage", "ate_rmse", "map_error", "to_start_frame", "false_closures", "closure_errors",
           "FALSE_CLOSURE_XY", "FALSE_CLOSURE_THETA"]

#: a loop closure is false when its relative pose errs by more than this (m) or this (rad)
FALSE_CLOSURE_XY = 0.2
FALSE_CLOSURE_THETA = math.radians(3.0)


def to_start_frame(start: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """World poses ``(k, 3)`` in the frame of the start pose."""
    P = np.asarray(poses, dtype=float).reshape(-1, 3)
    return between(np.broadcast_to(np.asarray(start, float), P.shape), P)


def coverage(world: Any, grid: Any, start: np.ndarray, *, max_range: float, robot_radius: float,
             observable: np.ndarray | None = None) -> float:
    """Fraction in [0, 1] of the observable cells known in ``grid`` (see the module)."""
    obs = world.observable_mask(max_range, robot_radius) if observable is None else observable
    rows, cols = np.nonzero(obs)
    if len(rows) == 0:
        raise ConfigError("the world has no observable cell")
    if grid.log_odds.size == 0:
        return 0.0
    x, y = world.cell_center(rows, cols)
    pts = np.column_stack([x, y, np.zeros(len(x))])
    local = to_start_frame(start, pts)
    rc = grid.world_to_cell(local[:, :2])
    ny, nx = grid.shape
    ok = (rc[:, 0] >= 0) & (rc[:, 0] < ny) & (rc[:, 1] >= 0) & (rc[:, 1] < nx)
    known = np.zeros(len(rows), dtype=bool)
    known[ok] = grid.known[rc[ok, 0], rc[ok, 1]]
    return float(np.count_nonzero(known)) / len(rows)


def ate_rmse(estimate: np.ndarray, truth_in_start: np.ndarray) -> tuple[float, float]:
    """RMSE and maximum (m) of the translational error of ``estimate`` vs ``truth_in_start``."""
    E = np.asarray(estimate, dtype=float).reshape(-1, 3)
    T = np.asarray(truth_in_start, dtype=float).reshape(-1, 3)
    if E.shape != T.shape:
        raise ConfigError(f"estimate has {len(E)} poses, truth {len(T)}")
    if len(E) == 0:
        return 0.0, 0.0
    e = np.hypot(E[:, 0] - T[:, 0], E[:, 1] - T[:, 1])
    return float(math.sqrt(np.mean(e**2))), float(e.max())


def map_error(world: Any, grid: Any, start: np.ndarray) -> tuple[float, float, int]:
    """RMSE and maximum distance (m) of estimated occupied cells to the nearest true obstacle
    cell, and the number of estimated occupied cells (0 cells: ``(0, 0, 0)``)."""
    occ = grid.occupied
    rows, cols = np.nonzero(occ)
    if len(rows) == 0:
        return 0.0, 0.0, 0
    res = grid.resolution
    xs = grid.origin[0] + (cols + 0.5) * res
    ys = grid.origin[1] + (rows + 0.5) * res
    local = np.column_stack([xs, ys, np.zeros(len(xs))])
    w = compose(np.broadcast_to(np.asarray(start, float), local.shape), local)
    dist = ndimage.distance_transform_edt(~world.occupied) * world.resolution
    wr, wc = world.cell_of(w[:, 0], w[:, 1])
    ny, nx = world.shape
    inside = (wr >= 0) & (wr < ny) & (wc >= 0) & (wc < nx)
    d = np.zeros(len(rows))  # outside the world grid is obstacle: distance 0
    d[inside] = dist[wr[inside], wc[inside]]
    return float(math.sqrt(np.mean(d**2))), float(d.max()), int(len(rows))


def closure_errors(graph: Any, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every loop-closure edge of ``graph`` (``i -> j`` with ``|i - j| != 1``) against the truth:
    its index in the graph's edge list, and the translational (m) and rotational (rad, absolute)
    error of the measured relative pose ``z`` against the true one, ``T_i⁻¹ ⊕ T_j``, i.e. of
    ``z⁻¹ ⊕ (T_i⁻¹ ⊕ T_j)``. ``truth``: the true poses ``(n, 3)`` of the graph's nodes (any
    common frame: the relative poses do not depend on it)."""
    T = np.asarray(truth, dtype=float).reshape(-1, 3)
    if len(T) < graph.n_nodes:
        raise ConfigError(f"the graph has {graph.n_nodes} nodes, the truth {len(T)} poses")
    idx = np.flatnonzero(graph.is_loop_closure)
    if len(idx) == 0:
        return idx, np.zeros(0), np.zeros(0)
    i, j = graph.edge_i[idx], graph.edge_j[idx]
    rel = between(T[i], T[j])
    err = between(np.asarray(graph.measurements, dtype=float)[idx], rel)
    return idx, np.hypot(err[:, 0], err[:, 1]), np.abs(wrap_angle(err[:, 2]))


def false_closures(graph: Any, truth: np.ndarray, *, max_xy: float = FALSE_CLOSURE_XY,
                   max_theta: float = FALSE_CLOSURE_THETA) -> int:
    """How many loop closures of ``graph`` are false against ``truth`` (see
    :func:`closure_errors`): translational error above ``max_xy`` (m) or rotational error above
    ``max_theta`` (rad)."""
    _, e_xy, e_th = closure_errors(graph, truth)
    return int(np.count_nonzero((e_xy > max_xy) | (e_th > max_theta)))
