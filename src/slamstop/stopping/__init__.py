"""slamstop.stopping (see DESIGN.md)."""
