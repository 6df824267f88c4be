"""slamstop.sim (see DESIGN.md)."""
