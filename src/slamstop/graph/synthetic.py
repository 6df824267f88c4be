"""Synthetic pose graphs of any size, for tests and benchmarks.

:func:`manhattan_graph` follows the recipe of Olson's Manhattan world (the M3500 data set): a
robot walks on a unit grid, turning at random, and closes a loop with earlier poses at the same
grid point with some probability. Measurements are noisy, information matrices are the inverse
of the noise covariance.
"""

from __future__ import annotations

import numpy as np

from .posegraph import PoseGraph
from .se2 import between, compose

__all__ = ["manhattan_graph"]


def manhattan_graph(
    n: int,
    seed: int | np.random.Generator = 0,
    *,
    loop_probability: float = 0.15,
    max_loops_per_node: int = 2,
    turn_probability: float = 0.3,
    world_size: int | None = None,
    sigma_xy: float = 0.05,
    sigma_theta: float = 0.01,
) -> PoseGraph:
    """A Manhattan-world pose graph with ``n`` nodes.

    Each step moves one grid unit forward (turning left/right with ``turn_probability``,
    staying inside a square of ``world_size`` units, default ~sqrt(n)). Each earlier visit of
    the current grid point is a loop-closure candidate, accepted with ``loop_probability``
    (at most ``max_loops_per_node`` per node). Node poses are the odometry-composed estimate,
    so they drift as a real initial guess does.
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    rng = np.random.default_rng(seed)
    size = world_size or max(4, int(np.sqrt(n)))
    cov = np.diag([sigma_xy**2, sigma_xy**2, sigma_theta**2])
    info = np.linalg.inv(cov)
    chol = np.linalg.cholesky(cov)

    headings = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]])
    cell = np.zeros(2, dtype=np.int64)
    heading = 0
    truth = np.zeros((n, 3))
    visits: dict[tuple[int, int], list[int]] = {(0, 0): [0]}
    for k in range(1, n):
        if rng.random() < turn_probability:
            heading = (heading + (1 if rng.random() < 0.5 else -1)) % 4
        nxt = cell + headings[heading]
        while np.any(nxt < 0) or np.any(nxt >= size):  # bounce off the border
            heading = (heading + 1) % 4
            nxt = cell + headings[heading]
        cell = nxt
        truth[k] = (cell[0], cell[1], heading * np.pi / 2)
        visits.setdefault((int(cell[0]), int(cell[1])), []).append(k)

    ei: list[int] = []
    ej: list[int] = []
    for k in range(1, n):  # edges in arrival order: odometry into k, then k's loop closures
        ei.append(k - 1)
        ej.append(k)
        earlier = [m for m in visits[(int(truth[k, 0]), int(truth[k, 1]))] if m < k - 1]
        chosen = [m for m in earlier if rng.random() < loop_probability][:max_loops_per_node]
        for m in chosen:
            ei.append(m)
            ej.append(k)
    ei_a, ej_a = np.array(ei, dtype=np.int64), np.array(ej, dtype=np.int64)
    noise = rng.standard_normal((len(ei_a), 3)) @ chol.T
    meas = between(truth[ei_a], truth[ej_a]) + noise

    poses = np.zeros((n, 3))
    odometry = np.flatnonzero(ej_a - ei_a == 1)
    for k, e in zip(range(1, n), odometry, strict=True):  # odometry dead reckoning: the drifting initial guess
        poses[k] = compose(poses[k - 1], meas[e])
    infos = np.broadcast_to(info, (len(ei_a), 3, 3))
    return PoseGraph.from_arrays(poses, ei_a, ej_a, meas, infos)
