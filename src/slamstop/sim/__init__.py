"""slamstop.sim: the only place that knows the truth (see DESIGN.md and docs/simulator.md).

* :class:`World`: a ground-truth occupancy grid (``World.from_map_yaml`` for ROS map_server
  maps, :func:`make_world` / :data:`PRESETS` for the procedural ``bookstore``, ``house`` and
  ``room``), with truth queries (reachable and observable area, closedness).
* :class:`Laser`: exact grid raycasting, ``laser.scan(world, pose, rng=None)``.
* :class:`DiffDriveRobot` (unicycle, speed limits, disk collisions), :class:`OdometryNoise`
  (the alpha1..alpha4 odometry model) and :func:`unicycle` (exact motion).
* :class:`Simulation`: a robot with a laser in a world, ``step(v, w) -> Step(odometry,
  collided)``, ``scan()``, ``scan_due``.
* :func:`generate_world` / :data:`GENERATORS`: seeded office floors of any size named by a spec
  such as ``office:size=40x30,seed=5`` (:mod:`slamstop.sim.generators`).
* :func:`load_world`: a preset name, a generator spec or a map_server YAML path.
"""

from .generators import GENERATORS, generate_world
from .laser import Laser
from .presets import PRESETS, WorldPreset, load_world, make_world
from .robot import DiffDriveRobot, OdometryNoise, unicycle
from .simulation import Simulation, Step
from .world import World, close_obstacles

__all__ = [
    "World", "close_obstacles", "Laser", "PRESETS", "WorldPreset", "make_world", "load_world",
    "GENERATORS", "generate_world",
    "DiffDriveRobot", "OdometryNoise", "unicycle", "Simulation", "Step",
]
