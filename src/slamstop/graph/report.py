"""A summary of a pose graph's optimality (what ``slamstop dopt`` prints)."""

from __future__ import annotations

import math
import os
from typing import Any

from ..errors import GraphError
from .files import read_graph
from .fim import fim_d_optimality
from .posegraph import PoseGraph
from .spanning import log_graph_d_optimality, log_spanning_trees
from .synthetic import manhattan_graph

__all__ = ["example_graph", "optimality_report", "format_report"]


def example_graph() -> PoseGraph:
    """The built-in example: a 500-node Manhattan-world graph (seed 0)."""
    return manhattan_graph(500, seed=0)


def optimality_report(source: PoseGraph | str | os.PathLike[str], exact: bool = False) -> dict[str, Any]:
    """nodes, edges, loop closures, log t(G), U and (``exact``) the FIM D-optimality.

    ``source`` is a graph or a file path; errors about a file's graph name the file.
    """
    name = None
    if isinstance(source, PoseGraph):
        graph = source
    else:
        name = str(source)
        graph = read_graph(source)
    try:
        log_t = log_spanning_trees(graph)
        out: dict[str, Any] = {
            "file": name,
            "nodes": graph.n_nodes,
            "edges": graph.n_edges,
            "loop_closures": graph.n_loop_closures,
            "log_spanning_trees": log_t,
            "d_opt_graph": math.exp(log_graph_d_optimality(graph.n_nodes, log_t)),
        }
        if exact:
            out["d_opt_fim"] = fim_d_optimality(graph)
            out["ratio"] = out["d_opt_graph"] / out["d_opt_fim"]
    except GraphError as exc:
        if name is None:
            raise
        raise GraphError(f"{name}: {exc}") from None
    return out


def format_report(report: dict[str, Any]) -> str:
    """Human-readable lines of :func:`optimality_report`."""
    lines = [
        f"graph          {report['file'] or 'built-in example (Manhattan world, 500 nodes)'}",
        f"nodes          {report['nodes']}",
        f"edges          {report['edges']}",
        f"loop closures  {report['loop_closures']}",
        f"log t(G)       {report['log_spanning_trees']:.6f}",
        f"U = (n t)^1/n  {report['d_opt_graph']:.6g}   (graph D-optimality)",
    ]
    if "d_opt_fim" in report:
        lines.append(f"D-opt(FIM)     {report['d_opt_fim']:.6g}   (exact, anchored at node 0)")
        lines.append(f"U / D-opt(FIM) {report['ratio']:.4f}")
    return "\n".join(lines)
