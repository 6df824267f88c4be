"""The pose graph and its optimality (see DESIGN.md, "The math")."""

from .criteria import a_optimality, d_optimality, e_optimality, log_d_optimality
from .files import read_graph, write_graph
from .fim import fim_d_optimality, fim_log_det, fisher_information
from .incremental import Candidate, SpanningTreeTracker, evaluate_candidates, log_t_candidates
from .posegraph import Edge, PoseGraph
from .spanning import graph_d_optimality, log_graph_d_optimality, log_spanning_trees, log_t_from_edges
from .synthetic import manhattan_graph, revisit_graph

__all__ = [
    "PoseGraph", "Edge", "read_graph", "write_graph",
    "d_optimality", "a_optimality", "e_optimality", "log_d_optimality",
    "log_spanning_trees", "log_t_from_edges", "graph_d_optimality", "log_graph_d_optimality",
    "fim_d_optimality", "fim_log_det", "fisher_information",
    "SpanningTreeTracker", "Candidate", "evaluate_candidates", "log_t_candidates",
    "manhattan_graph", "revisit_graph",
]
