"""slamstop: when should an exploring robot stop? (Placed & Castellanos, IAV 2022)."""

from .errors import ConfigError, FormatError, GraphError, SlamstopError
from .graph import PoseGraph, a_optimality, d_optimality, e_optimality

__version__ = "0.1.0"

__all__ = [
    "SlamstopError", "FormatError", "GraphError", "ConfigError",
    "PoseGraph", "d_optimality", "a_optimality", "e_optimality",
]
