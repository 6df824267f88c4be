"""slamstop.io: file formats (see DESIGN.md). Submodules: steplog (JSON Lines step logs), bags (ROS 1/2 bags
and MCAP in), mcap_writer (ROS 2 MCAP out), ..."""
from .bags import bag_topics, is_bag, read_bag
from .carmen import CarmenLog, read_carmen
from .mapserver import MapServerMap, read_map_yaml, write_map_yaml
from .relations import (
                        RelationError,
                        RelationResiduals,
                        Relations,
                        evaluate_relation_residuals,
                        evaluate_relations,
                        read_relations,
                        relation_error,
                        relation_residuals,
)
from .tum import read_tum, write_tum

__all__ = [
    "MapServerMap", "read_map_yaml", "write_map_yaml",
    "CarmenLog", "read_carmen",
    "read_bag", "is_bag", "bag_topics",
    "RelationError", "RelationResiduals", "Relations", "evaluate_relations", "evaluate_relation_residuals",
    "read_relations", "relation_error", "relation_residuals",
    "read_tum", "write_tum",
]
