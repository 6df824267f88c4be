"""The pose graph and its optimality (see DESIGN.md, "The math")."""

from .criteria import a_optimality, d_optimality, e_optimality, log_d_optimality
from .posegraph import Edge, PoseGraph

__all__ = ["PoseGraph", "Edge", "d_optimality", "a_optimality", "e_optimality", "log_d_optimality"]
