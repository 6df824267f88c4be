"""slamstop.explore (see DESIGN.md)."""
