"""A minimal valid step record (JSON object) shared by the bad-input and fuzz tests."""

from __future__ import annotations

from typing import Any

RECORD: dict[str, Any] = {
    "step": 0,
    "time_s": 0.0,
    "distance_m": 0.0,
    "nodes": 1,
    "edges": 0,
    "loop_closures": 0,
    "optimizations": 0,
    "log_spanning_trees": 0.0,
    "d_opt": 1.0,
    "known_area_m2": 1.0,
    "entropy": 1.0,
}
