"""slamstop.bench (see DESIGN.md)."""
