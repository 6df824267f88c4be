"""slamstop: when should an exploring robot stop? (Placed & Castellanos, IAV 2022)."""

from .errors import ConfigError, FormatError, GraphError, SlamstopError
from .graph import (
    Candidate,
    PoseGraph,
    SpanningTreeTracker,
    a_optimality,
    d_optimality,
    e_optimality,
    evaluate_candidates,
    fim_d_optimality,
    graph_d_optimality,
    log_spanning_trees,
    read_graph,
    write_graph,
)
from .stopping import Monitor, StepRecord, format_criterion, parse_criterion

__version__ = "0.1.0"

__all__ = [
    "SlamstopError", "FormatError", "GraphError", "ConfigError",
    "PoseGraph", "read_graph", "write_graph",
    "d_optimality", "a_optimality", "e_optimality",
    "log_spanning_trees", "graph_d_optimality", "fim_d_optimality",
    "SpanningTreeTracker", "Candidate", "evaluate_candidates",
    "StepRecord", "Monitor", "parse_criterion", "format_criterion",
]
