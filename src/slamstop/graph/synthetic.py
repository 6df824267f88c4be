"""Synthetic pose graphs of any size, for tests and benchmarks.

:func:`manhattan_graph` follows the recipe of Olson's Manhattan world (the M3500 data set): a
robot walks on a unit grid, turning at random, and closes a loop with earlier poses at the same
grid point with some probability. :func:`revisit_graph` is the exploitation phase of a long
exploration: a random walk in a square box that closes loops with older poses nearby, so its
average degree (about 5.5 at 10 000 nodes) is twice that of a Manhattan graph. Measurements are
noisy, information matrices are the inverse of the noise covariance.
"""

from __future__ import annotations

import numpy as np

from .posegraph import PoseGraph
from .se2 import between, compose

__all__ = ["manhattan_graph", "revisit_graph"]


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


def _graph_from_truth(
    truth: np.ndarray, ei: list[int], ej: list[int], rng: np.random.Generator, sigma_xy: float, sigma_theta: float
) -> PoseGraph:
    """The pose graph of true poses and edges (odometry edges k-1 -> k among them, in order):
    noisy measurements, information = inverse noise covariance, dead-reckoned initial poses."""
    n = len(truth)
    cov = np.diag([sigma_xy**2, sigma_xy**2, sigma_theta**2])
    info = np.linalg.inv(cov)
    chol = np.linalg.cholesky(cov)
    ei_a, ej_a = np.array(ei, dtype=np.int64), np.array(ej, dtype=np.int64)
    noise = rng.standard_normal((len(ei_a), 3)) @ chol.T
    meas = between(truth[ei_a], truth[ej_a]) + noise
    poses = np.zeros((n, 3))
    poses[0] = truth[0]
    odometry = np.flatnonzero(ej_a - ei_a == 1)
    for k, e in zip(range(1, n), odometry, strict=True):
        poses[k] = compose(poses[k - 1], meas[e])
    infos = np.broadcast_to(info, (len(ei_a), 3, 3))
    return PoseGraph.from_arrays(poses, ei_a, ej_a, meas, infos)


def revisit_graph(
    n: int,
    seed: int | np.random.Generator = 0,
    *,
    box: float = 24.0,
    step: float = 0.5,
    turn_sigma: float = 0.4,
    radius: float = 0.6,
    max_loops_per_node: int = 2,
    min_gap: int = 10,
    sigma_xy: float = 0.05,
    sigma_theta: float = 0.01,
) -> PoseGraph:
    """A revisit-heavy pose graph with ``n`` nodes (the exploitation phase of a long run).

    The robot starts at the centre of a ``box`` x ``box`` m square and walks ``step`` m per
    node, its heading changing by a normal draw of ``turn_sigma`` rad (reflected at the walls).
    Each node closes loops with up to ``max_loops_per_node`` older nodes, drawn at random
    among those within ``radius`` m that are at least ``min_gap`` nodes older. Edges come in
    arrival order (odometry into k, then k's loop closures); node poses are the drifting
    odometry estimate.
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    if not (box > 0 and step > 0 and radius > 0 and max_loops_per_node >= 0 and min_gap >= 1):
        raise ValueError("box, step and radius must be > 0, max_loops_per_node >= 0 and min_gap >= 1")
    rng = np.random.default_rng(seed)
    truth = np.zeros((n, 3))
    truth[0] = (box / 2, box / 2, 0.0)
    cells: dict[tuple[int, int], list[int]] = {}

    def cell_of(k: int) -> tuple[int, int]:
        return int(truth[k, 0] // radius), int(truth[k, 1] // radius)

    ei: list[int] = []
    ej: list[int] = []
    for k in range(1, n):
        x, y, th = truth[k - 1]
        th += turn_sigma * rng.standard_normal()
        x, y = x + step * np.cos(th), y + step * np.sin(th)
        if not 0.0 <= x <= box:  # reflect at the walls
            x, th = (-x if x < 0 else 2 * box - x), np.pi - th
        if not 0.0 <= y <= box:
            y, th = (-y if y < 0 else 2 * box - y), -th
        truth[k] = (x, y, np.arctan2(np.sin(th), np.cos(th)))
        ei.append(k - 1)
        ej.append(k)
        if k - min_gap >= 0:  # node k - min_gap becomes eligible for loop closures
            cells.setdefault(cell_of(k - min_gap), []).append(k - min_gap)
        cx, cy = cell_of(k)
        near = [
            m
            for dx in (-1, 0, 1)
            for dy in (-1, 0, 1)
            for m in cells.get((cx + dx, cy + dy), ())
            if (truth[m, 0] - x) ** 2 + (truth[m, 1] - y) ** 2 <= radius**2
        ]
        if near:
            count = min(max_loops_per_node, len(near))
            for m in sorted(int(v) for v in rng.choice(near, size=count, replace=False)):
                ei.append(m)
                ej.append(k)
    return _graph_from_truth(truth, ei, ej, rng, sigma_xy, sigma_theta)
