"""Procedural worlds, so the default run needs no data: ``bookstore``, ``house``, ``room``.

Each preset is a function of a seed: the seed moves furniture by a few decimetres (and
changes small sizes), never the layout, so every variation has the same rooms, doors and
roughly the same free area. The worlds are closed (everything outside the building is an
obstacle) and every free region large enough for the robot is connected to the start.

* ``bookstore``: ~15.5 x 15 m shop modelled on the AWS RoboMaker bookstore used in the paper:
  an open room with rows of shelves, wall shelves, an L-shaped counter, round display
  tables, a closed storage room and an entrance vestibule; ~155 m^2 free.
* ``house``: ~19 x 11 m L-shaped house modelled on the AWS small house: living room,
  L-shaped kitchen/dining, study, hallway, three bedrooms and a bathroom joined by 0.9 m doors,
  with furniture; ~158 m^2 free.
* ``room``: a 4 x 3 m room with one box, for tests.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .generators import GENERATORS, generate_world, is_world_spec
from .world import World

__all__ = ["WorldPreset", "PRESETS", "make_world", "load_world", "describe_presets", "bookstore",
           "house", "room"]


class _Canvas:
    """Rasterises axis-aligned rectangles and disks (in metres) into an occupancy grid.

    A cell belongs to a shape when its centre lies inside it (half-open on the max side).
    """

    def __init__(self, xmin: float, ymin: float, xmax: float, ymax: float,
                 resolution: float, margin_cells: int = 2) -> None:
        self.res = resolution
        self.ox = xmin - margin_cells * resolution
        self.oy = ymin - margin_cells * resolution
        nx = int(round((xmax - xmin) / resolution)) + 2 * margin_cells
        ny = int(round((ymax - ymin) / resolution)) + 2 * margin_cells
        self.occ = np.ones((ny, nx), dtype=bool)

    def _span(self, lo: float, hi: float, origin: float, n: int) -> slice:
        a = math.ceil((lo - origin) / self.res - 0.5 - 1e-9)
        b = math.ceil((hi - origin) / self.res - 0.5 - 1e-9)
        return slice(max(a, 0), min(max(b, 0), n))

    def _rect(self, x0: float, y0: float, x1: float, y1: float, value: bool) -> None:
        ny, nx = self.occ.shape
        xs = self._span(min(x0, x1), max(x0, x1), self.ox, nx)
        ys = self._span(min(y0, y1), max(y0, y1), self.oy, ny)
        self.occ[ys, xs] = value

    def carve(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """Make a rectangle free."""
        self._rect(x0, y0, x1, y1, False)

    def block(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """Make a rectangle an obstacle."""
        self._rect(x0, y0, x1, y1, True)

    def box(self, cx: float, cy: float, w: float, h: float) -> None:
        """An obstacle rectangle of size w x h centred at (cx, cy)."""
        self.block(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)

    def disk(self, cx: float, cy: float, r: float) -> None:
        """An obstacle disk."""
        ny, nx = self.occ.shape
        cols = np.arange(nx)
        rows = np.arange(ny)
        x = self.ox + (cols + 0.5) * self.res
        y = self.oy + (rows + 0.5) * self.res
        inside = (x[None, :] - cx) ** 2 + (y[:, None] - cy) ** 2 < r * r
        self.occ |= inside

    def hwall(self, y: float, x0: float, x1: float, t: float, doors: list[tuple[float, float]]
              ) -> None:
        """A horizontal wall of thickness t at height y from x0 to x1 with door openings
        ``(centre_x, width)``."""
        self.block(x0, y - t / 2, x1, y + t / 2)
        for cx, w in doors:
            self.carve(cx - w / 2, y - t / 2, cx + w / 2, y + t / 2)

    def vwall(self, x: float, y0: float, y1: float, t: float, doors: list[tuple[float, float]]
              ) -> None:
        """A vertical wall of thickness t at x from y0 to y1 with door openings
        ``(centre_y, width)``."""
        self.block(x - t / 2, y0, x + t / 2, y1)
        for cy, w in doors:
            self.carve(x - t / 2, cy - w / 2, x + t / 2, cy + w / 2)

    def world(self, start: tuple[float, float, float], name: str) -> World:
        return World(self.occ, self.res, (self.ox, self.oy), start, name=name)


def _u(rng: np.random.Generator, half: float) -> float:
    return float(rng.uniform(-half, half))


def bookstore(seed: int = 0, resolution: float = 0.05) -> World:
    """The bookstore preset (see the module). Start pose (0.5, 1.0, 0)."""
    rng = np.random.default_rng(seed)
    c = _Canvas(-8.0, -7.5, 7.5, 7.5, resolution)
    wall = 0.15
    c.carve(-8.0 + wall, -7.5 + wall, 7.5 - wall, 7.5 - wall)
    # closed storage room (top right) and entrance vestibule (bottom left): solid blocks
    c.block(1.9 + _u(rng, 0.2), 3.0 + _u(rng, 0.2), 7.5, 7.5)
    c.block(-8.0, -7.5, -5.0 + _u(rng, 0.2), -5.2 + _u(rng, 0.2))
    # wall shelves: left wall and top wall (0.45 m deep)
    c.block(-8.0, -4.6, -7.4, 6.4 + _u(rng, 0.3))
    c.block(-6.6 + _u(rng, 0.3), 6.9, 1.6, 7.5)
    # free-standing shelf rows: two columns of five shelves, aisles ~1.8 m
    for col_x in (-5.55, -2.2):
        for row_y in (-4.6, -2.3, 0.0, 2.3, 4.6):
            length = 2.4 + _u(rng, 0.2)
            c.box(col_x + _u(rng, 0.15), row_y + _u(rng, 0.12), length, 0.6)
    # L-shaped counter near the shop window (bottom right) with the till
    cx = 4.4 + _u(rng, 0.3)
    c.block(cx - 1.4, -4.3, cx + 1.6, -3.4)
    c.block(cx + 0.8, -4.3, cx + 1.6, -1.6 + _u(rng, 0.2))
    # round display tables
    for tx, ty in ((3.6, 1.6), (5.8, 1.2), (3.2, -1.3)):
        c.disk(tx + _u(rng, 0.25), ty + _u(rng, 0.25), 0.55 + _u(rng, 0.05))
    # reading corner sofa (bottom middle) and two pillars
    sofa_x = 0.6 + _u(rng, 0.3)
    c.block(sofa_x - 1.2, -7.5, sofa_x + 1.2, -6.35)
    c.box(0.9, 4.9, 0.5, 0.5)
    c.box(0.9, -3.0, 0.5, 0.5)
    # shelf along the bottom wall, right of the sofa
    c.block(2.6 + _u(rng, 0.2), -7.5, 7.5, -6.85)
    # magazine rack on the right wall between counter and storage
    c.block(6.85, -0.6 + _u(rng, 0.2), 7.5, 2.6)
    return c.world((0.5, 1.0, 0.0), "bookstore")


def house(seed: int = 0, resolution: float = 0.05) -> World:
    """The house preset (see the module). Start pose in the living room, (-5.0, -2.0, 0)."""
    rng = np.random.default_rng(seed)
    c = _Canvas(-9.5, -5.5, 9.5, 5.5, resolution)
    ow, iw, dw = 0.15, 0.1, 0.9  # outer wall, inner wall, door width
    c.carve(-9.5 + ow, -5.5 + ow, 9.5 - ow, 5.5 - ow)
    # the L: a garden / garage corner outside the house (bottom right)
    c.block(7.5, -5.5, 9.5, -1.2)
    c.block(7.5 - ow / 2, -5.5, 7.5 + ow / 2, -1.2 + ow / 2)
    c.block(5.0, -1.2 - ow / 2, 9.5, -1.2 + ow / 2)
    # hallway y in [1.0, 2.5]; rooms below and above
    c.hwall(1.0, -9.5, 9.5, iw, [(-4.0 + _u(rng, 0.5), dw), (2.5 + _u(rng, 0.5), dw),
                                 (7.0 + _u(rng, 0.4), dw)])
    c.hwall(2.5, -9.5, 9.5, iw, [(-6.8 + _u(rng, 0.4), dw), (-1.6 + _u(rng, 0.4), dw),
                                 (2.4 + _u(rng, 0.2), dw), (6.8 + _u(rng, 0.4), dw)])
    # bottom: living | kitchen (2 m wide arch) | study
    c.vwall(-1.0, -5.5, 1.0, iw, [(-2.6 + _u(rng, 0.4), 2.0)])
    c.vwall(5.0, -1.2, 1.0, iw, [])
    # top: bedroom 1 | bedroom 2 | bathroom | bedroom 3
    c.vwall(-4.0, 2.5, 5.5, iw, [])
    c.vwall(1.0, 2.5, 5.5, iw, [])
    c.vwall(3.8, 2.5, 5.5, iw, [])
    # living room: sofa, coffee table, TV stand, armchair, bookcase
    sofa_x = -6.0 + _u(rng, 0.3)
    c.block(sofa_x - 1.2, -5.5, sofa_x + 1.2, -4.45)
    c.box(-6.0 + _u(rng, 0.3), -3.0 + _u(rng, 0.15), 1.2, 0.6)
    c.block(-7.2 + _u(rng, 0.3), 0.45, -4.8, 0.95)
    # kitchen / dining: counters along the bottom and right walls, dining table
    c.block(-0.95, -5.5, 7.5, -4.75)
    c.block(6.85, -5.5, 7.5, -2.0 + _u(rng, 0.3))
    c.box(2.0 + _u(rng, 0.3), -2.2 + _u(rng, 0.25), 1.8, 1.0)
    c.block(-0.95, 0.35, 1.0 + _u(rng, 0.2), 0.95)
    # study (right of the kitchen): desk and a bookcase
    c.block(8.3, -1.15, 9.35, 0.4 + _u(rng, 0.2))
    c.block(5.05, -1.15, 6.3 + _u(rng, 0.2), -0.75)
    # bedrooms: beds against the top wall, wardrobes
    c.box(-6.8 + _u(rng, 0.4), 4.45, 1.6, 2.0)
    c.block(-9.35, 2.55, -8.75, 4.0 + _u(rng, 0.2))
    c.box(-1.5 + _u(rng, 0.4), 4.45, 1.6, 2.0)
    c.block(-3.95, 2.55, -3.35, 3.9 + _u(rng, 0.2))
    c.box(6.8 + _u(rng, 0.4), 4.45, 1.8, 2.0)
    c.block(8.75, 2.55, 9.35, 4.0 + _u(rng, 0.2))
    # bathroom: bathtub and a washbasin unit
    c.block(1.05, 4.6, 3.75, 5.35)
    c.block(3.15, 2.55, 3.75, 3.3 + _u(rng, 0.1))
    return c.world((-5.0, -2.0, 0.0), "house")


def room(seed: int = 0, resolution: float = 0.05) -> World:
    """A small 4 x 3 m room with one 0.6 x 0.6 m box, for tests. Start (-1.0, 0.0, 0)."""
    rng = np.random.default_rng(seed)
    c = _Canvas(-2.0, -1.5, 2.0, 1.5, resolution)
    c.carve(-1.9, -1.4, 1.9, 1.4)
    c.box(0.8 + _u(rng, 0.2), 0.3 + _u(rng, 0.2), 0.6, 0.6)
    return c.world((-1.0, 0.0, 0.0), "room")


@dataclass(frozen=True)
class WorldPreset:
    """A named procedural world: ``build(seed)`` makes it."""

    name: str
    description: str
    build: Callable[..., World]


PRESETS: dict[str, WorldPreset] = {
    "bookstore": WorldPreset("bookstore", "open shop with shelf rows and a counter "
                             "(~15.5 x 15 m, ~155 m^2 free), like AWS bookstore", bookstore),
    "house": WorldPreset("house", "rooms joined by doors, furniture (~19 x 11 m, ~158 m^2 "
                         "free), like AWS small house", house),
    "room": WorldPreset("room", "4 x 3 m room with one box, for tests", room),
}


def make_world(name: str, seed: int = 0) -> World:
    """Build the preset ``name`` with ``seed``.

    Raises:
        ConfigError: unknown preset name or bad seed.
    """
    if name not in PRESETS:
        raise ConfigError(f"unknown world preset {name!r} (known: {', '.join(PRESETS)})")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"world seed must be an integer >= 0, got {seed!r}")
    return PRESETS[name].build(int(seed))


def load_world(spec: str | os.PathLike[str], seed: int = 0, *, close_gaps: float = 0.5,
               border: int = 1) -> World:
    """A world from a preset name (built with ``seed``), a generated world's spec such as
    ``office:size=40x30,seed=5`` (:mod:`slamstop.sim.generators`; ``seed`` picks its start
    pose) or a map_server YAML path.

    For a YAML map, ``close_gaps`` and ``border`` are passed to :meth:`World.from_map_yaml`
    (the default 0.5 m closes the AWS bookstore's wall gaps); presets and generators ignore them.

    Raises:
        ConfigError: neither a preset, nor a valid generator spec, nor an existing
            ``.yaml``/``.yml`` file; ``close_gaps`` not a finite distance >= 0 (for any world).
        FormatError: the map files are invalid.
    """
    text = os.fspath(spec)
    if not (isinstance(close_gaps, (int, float)) and math.isfinite(close_gaps) and close_gaps >= 0):
        raise ConfigError(f"close_gaps must be a distance >= 0 in metres, got {close_gaps!r}")  # for any world
    if text in PRESETS:
        return make_world(text, seed)
    if is_world_spec(text):
        return generate_world(text, seed)
    path = Path(text)
    if path.suffix.lower() in (".yaml", ".yml"):
        if not path.exists():
            raise ConfigError(f"map YAML file not found: {path}")
        return World.from_map_yaml(path, close_gaps=close_gaps, border=border)
    raise ConfigError(f"unknown world {text!r}: give a preset ({', '.join(PRESETS)}), a generated "
                      f"world ({', '.join(f'{g}:size=WxH,seed=N' for g in GENERATORS)}) or a map_server .yaml file")


def describe_presets(seed: int = 0, robot_radius: float = 0.2) -> list[dict[str, object]]:
    """One row per preset (``kind`` "preset"): name, description, inside size (the free space's bounding box, m),
    free and reachable (for ``robot_radius``) area (m^2), start pose."""
    rows: list[dict[str, object]] = []
    for name, preset in PRESETS.items():
        w = make_world(name, seed)
        r, c = np.nonzero(w.free)
        rows.append({
            "kind": "preset",
            "name": name,
            "description": preset.description,
            # extent of the free space (the building's inside)
            "width_m": round(float((c.max() - c.min() + 1) * w.resolution), 2),
            "height_m": round(float((r.max() - r.min() + 1) * w.resolution), 2),
            "free_m2": round(w.free_area, 2),
            "reachable_m2": round(w.reachable_free_area(robot_radius), 2),
            "start": [float(v) for v in w.start],
        })
    return rows
