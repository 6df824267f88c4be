"""The step record of a graph-SLAM state: one function shared by the explorer and the log pipeline.

:func:`step_record` reads the graph's counts, factorises the graph's weighted Laplacian once
for log t(G), derives the graph D-optimality ``U = exp((log n + log t(G)) / n)`` from it
(exactly as :func:`slamstop.graph.graph_d_optimality` does, without a second factorisation),
and takes the known area and entropy of the occupancy grid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ..graph import log_graph_d_optimality, log_spanning_trees
from ..stopping import StepRecord
from .frontend import GraphSlam
from .grid import OccupancyGrid

__all__ = ["graph_optimality", "step_record"]


def graph_optimality(slam: GraphSlam) -> tuple[float, float]:
    """``(log t(G), U)`` of the SLAM graph from one factorisation; ``(0, 0)`` below 2 nodes."""
    g = slam.graph
    if g.n_nodes < 2:
        return 0.0, 0.0
    log_t = float(log_spanning_trees(g))
    return log_t, math.exp(log_graph_d_optimality(g.n_nodes, log_t))


def step_record(slam: GraphSlam, grid: OccupancyGrid, *, step: int, time_s: float,
                decimals: int | None = None, frontiers: int | None = None,
                best_utility: float | None = None,
                truth: Mapping[str, Any] | None = None) -> StepRecord:
    """The :class:`~slamstop.stopping.StepRecord` of the current SLAM state and grid.

    Args:
        slam: the front end (graph counts, optimisations, distance travelled).
        grid: the occupancy grid (known area, entropy); bring it up to date first.
        step: the record's index; time_s: its time (s since the start).
        decimals: round ``time_s`` and ``distance_m`` to this many decimals (the log
            pipeline's 6); ``None`` keeps them exact (the explorer).
        frontiers, best_utility, truth: the explorer's optional fields (``truth`` is copied).
    """
    g = slam.graph
    log_t, d_opt = graph_optimality(slam)
    distance = slam.distance
    if decimals is not None:
        time_s, distance = round(time_s, decimals), round(distance, decimals)
    return StepRecord(
        step=step, time_s=time_s, distance_m=distance, nodes=g.n_nodes, edges=g.n_edges,
        loop_closures=g.n_loop_closures, optimizations=slam.n_optimizations,
        log_spanning_trees=log_t, d_opt=d_opt, known_area_m2=grid.known_area, entropy=grid.entropy(),
        frontiers=frontiers, best_utility=best_utility, truth=None if truth is None else dict(truth),
    )
