"""slamstop.slam (see DESIGN.md)."""
