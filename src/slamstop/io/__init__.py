"""slamstop.io: file formats (see DESIGN.md). Submodules: steplog (JSON Lines step logs), ..."""
