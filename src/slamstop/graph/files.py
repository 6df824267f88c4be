"""Read and write pose graphs (g2o and TORO 2D) as :class:`PoseGraph` objects."""

from __future__ import annotations

import os
from collections import deque
from pathlib import Path

import numpy as np

from ..errors import FormatError, GraphError
from ..io.posegraph import format_posegraph, parse_posegraph, write_text_atomic
from .posegraph import PoseGraph
from .se2 import compose, inverse

__all__ = ["read_graph", "write_graph", "initial_guess"]


def initial_guess(n: int, edge_i: np.ndarray, edge_j: np.ndarray, measurements: np.ndarray) -> np.ndarray:
    """Poses from composing edges outward from node 0, odometry edges (|i-j| = 1) first.

    A 0-1 breadth-first search: following odometry costs 0, a loop closure 1, so every node
    gets its pose through the fewest loop closures (plain dead reckoning along the chain).
    Nodes of other components start their own search at the origin.
    """
    adj: list[list[tuple[int, int, bool]]] = [[] for _ in range(n)]
    for k, (a, b) in enumerate(zip(np.asarray(edge_i).tolist(), np.asarray(edge_j).tolist(), strict=True)):
        adj[a].append((b, k, True))
        adj[b].append((a, k, False))
    poses = np.zeros((n, 3))
    unseen = n + 1
    cost = [unseen] * n
    queue: deque[int] = deque()
    for start in range(n):
        if cost[start] != unseen:
            continue
        cost[start] = 0
        queue.append(start)
        while queue:
            a = queue.popleft()
            for b, k, forward in adj[a]:
                step = 0 if abs(a - b) == 1 else 1
                if cost[a] + step < cost[b]:
                    cost[b] = cost[a] + step
                    z = measurements[k] if forward else inverse(measurements[k])
                    poses[b] = compose(poses[a], z)
                    if step == 0:
                        queue.appendleft(b)
                    else:
                        queue.append(b)
    return poses


def read_graph(path: str | os.PathLike[str]) -> PoseGraph:
    """Read a 2D pose graph file (g2o ``VERTEX_SE2``/``EDGE_SE2`` or TORO ``VERTEX2``/``EDGE2``).

    Node k of the result is the k-th smallest vertex id of the file. A file without vertices
    gets its initial guess by composing the odometry edges. Raises
    :class:`~slamstop.FormatError` naming file and line on malformed input.
    """
    data = parse_posegraph(path)
    n = len(data.ids)
    poses = data.poses
    if poses is None:
        poses = initial_guess(n, data.edge_i, data.edge_j, data.measurements)
    try:
        return PoseGraph.from_arrays(poses, data.edge_i, data.edge_j, data.measurements, data.information)
    except GraphError as exc:  # parse_posegraph validated already; keep the file in the message
        raise FormatError(str(exc), path) from None


def write_graph(graph: PoseGraph, path: str | os.PathLike[str], format: str | None = None) -> None:
    """Write ``graph`` as g2o (default, or a ``.g2o`` suffix) or TORO (``.graph``/``.toro``).

    The file is written atomically: it is complete or absent.
    """
    p = Path(path)
    fmt = format or ("toro" if p.suffix.lower() in (".graph", ".toro") else "g2o")
    if fmt not in ("g2o", "toro"):
        raise FormatError(f"unknown pose-graph format {fmt!r} (use 'g2o' or 'toro')", p)
    text = format_posegraph(graph.poses, graph.edge_i, graph.edge_j, graph.measurements, graph.information, fmt)
    write_text_atomic(p, text)
