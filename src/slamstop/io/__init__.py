"""slamstop.io: file formats (see DESIGN.md). Submodules: steplog (JSON Lines step logs), ..."""
from .mapserver import MapServerMap, read_map_yaml, write_map_yaml
from .carmen import CarmenLog, read_carmen
from .relations import RelationError, Relations, evaluate_relations, read_relations, relation_error
from .tum import read_tum, write_tum
