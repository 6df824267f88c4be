"""Figures of what the robot believes: the occupancy grid with the pose graph on top.

:func:`plot_graph_map` draws on a matplotlib ``Axes``; :func:`save_graph_map` is the one
helper every run folder, trigger snapshot and log run uses to write that picture.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..graph import PoseGraph
from ..io.atomic import save_figure
from .grid import OccupancyGrid

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["plot_graph_map", "save_graph_map"]


def plot_graph_map(ax: Axes, grid: OccupancyGrid, graph: PoseGraph, *, node_size: float = 0.0) -> None:
    """Draw the occupancy grid and the graph on ``ax`` (odometry edges red, loop closures blue)."""
    from matplotlib.collections import LineCollection

    if grid.log_odds.size:
        img = np.full(grid.shape, 0.5)
        p = grid.probabilities()
        img[grid.known] = 1.0 - p[grid.known]
        ax.imshow(img, cmap="gray", origin="lower", extent=grid.extent(), vmin=0.0, vmax=1.0, interpolation="nearest")
    P = graph.poses
    seg = np.stack([P[graph.edge_i, :2], P[graph.edge_j, :2]], axis=1)
    lc = graph.is_loop_closure
    ax.add_collection(LineCollection(seg[~lc], colors="red", linewidths=0.6, label="odometry"))
    ax.add_collection(LineCollection(seg[lc], colors="blue", linewidths=0.5, alpha=0.8, label="loop closures"))
    if np.any(lc):  # closures between nearby poses are short: mark their ends too
        ends = np.unique(np.concatenate([graph.edge_i[lc], graph.edge_j[lc]]))
        ax.plot(P[ends, 0], P[ends, 1], ".", color="blue", ms=1.5, alpha=0.8)
    if node_size > 0:
        ax.plot(P[:, 0], P[:, 1], "k.", ms=node_size)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def graph_map_title(graph: PoseGraph, prefix: str = "") -> str:
    """``"<prefix>: N nodes, M odometry edges (red), K loop closures (blue)"``."""
    text = (f"{graph.n_nodes} nodes, {graph.n_edges - graph.n_loop_closures} odometry edges (red), "
            f"{graph.n_loop_closures} loop closures (blue)")
    return f"{prefix}: {text}" if prefix else text


def save_graph_map(path: str | os.PathLike[str], grid: OccupancyGrid, graph: PoseGraph, *,
                   title: str | None = None, size: float = 8.0, dpi: int = 110, node_size: float = 0.0,
                   formats: Sequence[str] | None = None, title_size: float = 9.0) -> list[Path]:
    """Write the map-and-graph picture (atomically; see :func:`slamstop.io.atomic.save_figure`).

    ``title`` defaults to :func:`graph_map_title`. Uses a bare ``Figure`` (no pyplot state),
    so it is safe in worker processes and headless machines.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size, size))
    ax = fig.subplots()
    plot_graph_map(ax, grid, graph, node_size=node_size)
    ax.set_title(graph_map_title(graph) if title is None else title, fontsize=title_size)
    return save_figure(fig, path, formats=formats, dpi=dpi)
