"""slamstop.sim: the only place that knows the truth (see DESIGN.md and docs/simulator.md).

* :class:`World`: a ground-truth occupancy grid (``World.from_map_yaml`` for ROS map_server
  maps, :func:`make_world` / :data:`PRESETS` for the procedural ``bookstore``, ``house`` and
  ``room``), with truth queries (reachable and observable area, closedness).
* :class:`Laser`: exact grid raycasting, ``laser.scan(world, pose, rng=None)``.
"""

from .laser import Laser
from .presets import PRESETS, WorldPreset, make_world
from .world import World, close_obstacles

__all__ = ["World", "close_obstacles", "Laser", "PRESETS", "WorldPreset", "make_world"]
