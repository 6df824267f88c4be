"""slamstop.io: file formats (see DESIGN.md). Submodules: steplog (JSON Lines step logs), ..."""
from .mapserver import MapServerMap, read_map_yaml, write_map_yaml
