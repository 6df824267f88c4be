"""Generated worlds: seeded office floors of any size, named by a spec string.

A spec names a generated world anywhere a world is accepted (``--world``, ``sim.world``,
``bench.worlds``, ``slamstop world show``)::

    spec  := NAME [":" param ("," param)*]       NAME: a generator (``office``)
    param := KEY "=" VALUE                        whitespace around tokens is ignored

e.g. ``office:size=40x30,seed=5``. Keys left out take their defaults. The world's layout is
a function of the spec alone (its ``seed`` key), drawn only from a ``numpy.random.Generator``
and integer cell arithmetic, so the same spec gives the same grid bit for bit on any machine.
The *run* seed (``sim.seed``, ``load_world(spec, seed)``) picks the start pose among points
on the corridors' centre lines (and, as for presets, seeds the simulation's noise); the grid
does not depend on it. The world's ``name`` is the canonical spec (:func:`canonical_spec`:
``size`` and ``seed`` always written, other keys only when not at their default), so a run's
``config.yaml`` and ``run.json`` name a world that rebuilds identically.

The ``office`` generator (all lengths in metres, laid out on the cell grid):

* closed outer walls (0.2 m), inner walls 0.1 m; the long side runs along x internally and the
  grid is transposed when ``size``'s height exceeds its width;
* ``n`` straight corridors (``corridor`` wide) along the long side, each with a row of rooms on
  both sides (rooms about ``room`` deep, at least 2 m), and cross corridors every ~5 rooms
  (at least one when there are two corridors or more) joining them;
* rows cut into rooms about ``room`` wide (at least ``door`` + 0.4 m), a few merged into open
  plan rooms; every room has a door (``door`` wide) to its corridor, some a second one to the
  next room;
* clutter (desks, shelves, meeting tables, square and round columns), about ``clutter`` items
  per 6 m^2 of room: only inside rooms, never in a keep-out square of ``door`` in front of a
  door (both sides), never spanning a room; between any two items, and between an item and a
  wall it does not touch, at least ``door`` of free space. So no passage is narrower than a
  door and a robot that passes the doors reaches every free region it fits in (tests flood
  fill the robot's footprint).
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields

import numpy as np

from ..errors import ConfigError
from .world import World

__all__ = ["GENERATORS", "WorldGenerator", "GeneratorParam", "OfficeSpec", "OfficeLayout", "office", "office_layout",
           "is_world_spec",
           "parse_world_spec", "canonical_spec", "generate_world", "describe_generators"]

#: Longest spec accepted (characters).
MAX_SPEC_LENGTH = 1000
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_NAME = re.compile(r"\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?::|\Z)")


@dataclass(frozen=True)
class GeneratorParam:
    """One key of a generator's spec: its default (as written in a spec) and what it means."""

    key: str
    default: str
    doc: str


def _shown(text: str, limit: int = 80) -> str:
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f"… ({len(text)} characters)"


def _number(key: str, text: str, lo: float, hi: float, unit: str = " m") -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{key} must be a number, got {text!r}") from None
    if not math.isfinite(value) or not lo <= value <= hi:
        raise ConfigError(f"{key} must be in [{lo:g}, {hi:g}]{unit}, got {text!r}")
    return value


def _fmt(value: float) -> str:
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


#: sides of ``size`` (m) and the largest grid side (cells)
SIZE_RANGE = (8.0, 200.0)
MAX_CELLS = 4000


@dataclass(frozen=True)
class OfficeSpec:
    """The parameters of an ``office`` world (see the module); checked on construction.

    Raises:
        ConfigError: a value out of its range (the message names the key).
    """

    width: float = 30.0
    height: float = 20.0
    seed: int = 0
    corridor: float = 2.0
    room: float = 4.5
    door: float = 1.0
    clutter: float = 0.5
    res: float = 0.05

    def __post_init__(self) -> None:
        lo, hi = SIZE_RANGE
        for side in (self.width, self.height):
            if not (isinstance(side, (int, float)) and math.isfinite(side) and lo <= side <= hi):
                raise ConfigError(f"size: each side must be in [{lo:g}, {hi:g}] m, got "
                                  f"{_fmt(self.width)}x{_fmt(self.height)}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or not 0 <= self.seed < 2**63:
            raise ConfigError(f"seed must be an integer in [0, 2^63), got {self.seed!r}")
        for key, (a, b) in _RANGES.items():
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and a <= v <= b):
                raise ConfigError(f"{key} must be in [{a:g}, {b:g}], got {v!r}")
        cells = max(self.width, self.height) / self.res
        if cells > MAX_CELLS + 1e-9:
            raise ConfigError(f"size {_fmt(self.width)}x{_fmt(self.height)} at res={_fmt(self.res)} is "
                              f"{math.ceil(cells)} cells across: beyond the limit of {MAX_CELLS}")

    @classmethod
    def from_params(cls, raw: Mapping[str, str]) -> OfficeSpec:
        """From a spec's text values (keys of :data:`OFFICE_PARAMS`)."""
        values: dict[str, float | int] = {}
        for key, text in raw.items():
            if key == "size":
                m = re.fullmatch(r"\s*([^xX]+)[xX]([^xX]+)\s*", text)
                if not m:
                    raise ConfigError(f"size must be WIDTHxHEIGHT in metres, e.g. 40x30, got {text!r}")
                try:
                    values["width"] = _number("size", m.group(1), *SIZE_RANGE)
                    values["height"] = _number("size", m.group(2), *SIZE_RANGE)
                except ConfigError:
                    raise ConfigError(f"size: each side must be a number in [{SIZE_RANGE[0]:g}, "
                                      f"{SIZE_RANGE[1]:g}] m, got {text!r}") from None
            elif key == "seed":
                if not re.fullmatch(r"\s*[0-9]+\s*", text):
                    raise ConfigError(f"seed must be an integer >= 0, got {text!r}")
                values["seed"] = int(text)
            else:
                values[key] = _number(key, text, *_RANGES[key], unit=" m" if key not in ("clutter",) else "")
        return cls(**values)  # type: ignore[arg-type]  # keys are the fields

    @property
    def canonical(self) -> str:
        """The canonical spec: ``size`` and ``seed`` always, other keys when not default."""
        parts = [f"size={_fmt(self.width)}x{_fmt(self.height)}", f"seed={self.seed}"]
        default = OfficeSpec()
        for f in fields(self):
            if f.name in ("width", "height", "seed"):
                continue
            if getattr(self, f.name) != getattr(default, f.name):
                parts.append(f"{f.name}={_fmt(getattr(self, f.name))}")
        return "office:" + ",".join(parts)

    def world(self, start_seed: int = 0) -> World:
        """The world, its start pose picked by ``start_seed`` (see the module)."""
        return office(self, start_seed)


#: allowed range of each numeric knob other than size and seed
_RANGES: dict[str, tuple[float, float]] = {
    "corridor": (1.5, 5.0), "room": (2.5, 15.0), "door": (0.9, 2.0), "clutter": (0.0, 1.0),
    "res": (0.02, 0.2)}

OFFICE_PARAMS: tuple[GeneratorParam, ...] = (
    GeneratorParam("size", "30x20", f"floor W x H in metres, each side in [{SIZE_RANGE[0]:g}, {SIZE_RANGE[1]:g}]"),
    GeneratorParam("seed", "0", "layout seed (integer >= 0); the run seed moves only the start pose and noise"),
    GeneratorParam("corridor", "2", "corridor width (m), in [1.5, 5]"),
    GeneratorParam("room", "4.5", "typical room width and depth (m), in [2.5, 15]"),
    GeneratorParam("door", "1", "door width and narrowest passage between clutter (m), in [0.9, 2]"),
    GeneratorParam("clutter", "0.5", "clutter density, in [0, 1] (0: empty rooms; 1: one item per 6 m^2)"),
    GeneratorParam("res", "0.05", "metres per cell, in [0.02, 0.2]"),
)


@dataclass(frozen=True)
class WorldGenerator:
    """A named generator: ``parse(params) -> spec object``, ``build(spec, start_seed) -> World``."""

    name: str
    description: str
    params: tuple[GeneratorParam, ...]
    parse: Callable[[Mapping[str, str]], OfficeSpec]
    build: Callable[[OfficeSpec, int], World]


GENERATORS: dict[str, WorldGenerator] = {
    "office": WorldGenerator("office", "office floor: rooms along corridors, doors, desks, shelves, "
                             "tables and columns; any size", OFFICE_PARAMS, OfficeSpec.from_params,
                             lambda spec, seed: office(spec, seed)),
}


def is_world_spec(text: str) -> bool:
    """Whether ``text`` is meant as a generator spec: a generator name, alone or before ':', or
    any ``NAME:`` text that is not a ``.yaml``/``.yml`` path."""
    m = _NAME.match(text)
    if not m:
        return False
    if m.group(1) in GENERATORS:
        return True
    return ":" in text and not text.lower().rstrip().endswith((".yaml", ".yml"))


def parse_world_spec(text: str) -> tuple[WorldGenerator, OfficeSpec]:
    """The generator and the checked parameters of a spec such as ``office:size=40x30,seed=5``.

    Raises:
        ConfigError: one line naming the spec and the problem: unknown generator or key (with
            the nearest known one), a key given twice or without a value, a bad value.
    """
    if len(text) > MAX_SPEC_LENGTH:
        raise ConfigError(f"world spec of {len(text)} characters: beyond the limit of {MAX_SPEC_LENGTH}")

    def bad(what: str) -> ConfigError:
        return ConfigError(f"bad world spec {_shown(text)}: {what}")

    name, _, rest = text.partition(":")
    name = name.strip()
    gen = GENERATORS.get(name)
    if gen is None:
        near = difflib.get_close_matches(name, list(GENERATORS), n=1)
        hint = f"did you mean {near[0]!r}? " if near else ""
        raise bad(f"unknown generator {name!r}; {hint}(generators: {', '.join(GENERATORS)})")
    known = [p.key for p in gen.params]
    raw: dict[str, str] = {}
    if rest.strip() or text.rstrip().endswith(":"):
        for item in rest.split(","):
            key, eq, value = item.partition("=")
            key, value = key.strip(), value.strip()
            if not key:
                raise bad("empty parameter (a stray ',' or ':'?)")
            if not eq or not value:
                raise bad(f"parameter {key!r} has no value (write {key}=VALUE)")
            if not _KEY.match(key) or key not in known:
                near = difflib.get_close_matches(key, known, n=1)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                raise bad(f"unknown key {key!r}{hint} (keys: {', '.join(known)})")
            if key in raw:
                raise bad(f"key {key!r} given twice")
            raw[key] = value
    try:
        return gen, gen.parse(raw)
    except ConfigError as exc:
        raise bad(str(exc)) from None


def canonical_spec(text: str) -> str:
    """The canonical form of a spec (the generated world's ``name``)."""
    return parse_world_spec(text)[1].canonical


def generate_world(text: str, seed: int = 0) -> World:
    """The world of a spec; ``seed`` (the run seed) picks the start pose.

    Raises:
        ConfigError: a bad spec or seed, or a size too small for the corridor and rooms.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"world seed must be an integer >= 0, got {seed!r}")
    gen, spec = parse_world_spec(text)
    try:
        return gen.build(spec, int(seed))
    except ConfigError as exc:
        raise ConfigError(f"bad world spec {_shown(text)}: {exc}") from None


def describe_generators() -> list[dict[str, object]]:
    """One row per generator (``kind`` "generator"): name, description, spec template and
    parameters (key, default, meaning)."""
    return [{"kind": "generator", "name": g.name, "description": g.description,
             "spec": g.name + ":" + ",".join(f"{p.key}={p.default}" for p in g.params[:2]) + "[,key=value...]",
             "params": [{"key": p.key, "default": p.default, "doc": p.doc} for p in g.params]}
            for g in GENERATORS.values()]


# ---------------------------------------------------------------------------- office layout
#: a rectangle of cells ``(col0, row0, col1, row1)``, half-open: columns col0..col1-1
Rect = tuple[int, int, int, int]


@dataclass(frozen=True)
class OfficeLayout:
    """What :func:`office_layout` built, in the final grid's cells (for tests and pictures).

    ``corridors``: the corridors' free rectangles; ``doors``: the wall cells each door opens;
    ``rooms``: the rooms' interiors (before clutter); ``starts``: the candidate start poses
    ``(x, y, theta)`` on the corridors' centre lines (theta along the corridor).
    """

    occupied: np.ndarray
    resolution: float
    corridors: tuple[Rect, ...]
    doors: tuple[Rect, ...]
    rooms: tuple[Rect, ...]
    starts: tuple[tuple[float, float, float], ...]


@dataclass
class _Room:
    """A room's free interior ``[x0, x1) x [y0, y1)`` (cells) and its keep-out rectangles."""

    x0: int
    y0: int
    x1: int
    y1: int
    keep_out: list[Rect]


def _split(rng: np.random.Generator, total: int, parts: int, minimum: int, jitter: int) -> list[int]:
    """``parts`` lengths summing to ``total``, each >= ``minimum``, moved by up to ``jitter``."""
    base, extra = divmod(total, parts)
    lengths = [base + (1 if i < extra else 0) for i in range(parts)]
    for k in range(parts - 1):
        j = max(0, min(jitter, (min(lengths[k], lengths[k + 1]) - minimum) // 2))
        if j:
            s = int(rng.integers(-j, j + 1))
            lengths[k] += s
            lengths[k + 1] -= s
    return lengths


def _gap_ok(lo_gap: int, hi_gap: int, gap: int) -> bool:
    """Along one axis: each side touches the wall (0) or leaves ``gap``; never both touch."""
    return (lo_gap == 0 or lo_gap >= gap) and (hi_gap == 0 or hi_gap >= gap) and lo_gap + hi_gap > 0


def _apart(a: Rect, b: Rect, gap: int) -> bool:
    dx = max(0, a[0] - b[2], b[0] - a[2])
    dy = max(0, a[1] - b[3], b[1] - a[3])
    return dx * dx + dy * dy >= gap * gap


def _overlaps(a: Rect, b: Rect) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _clutter(occ: np.ndarray, room: _Room, rng: np.random.Generator, density: float, gap: int,
             res: float) -> None:
    """Place clutter items in ``room`` (see the module for the rules)."""
    def c(m: float) -> int:
        return max(1, math.floor(m / res + 0.5))

    w, h = room.x1 - room.x0, room.y1 - room.y0
    area = w * h * res * res
    big = area >= 25.0
    n_items = int(density * area / 6.0 + rng.random())
    placed: list[Rect] = []
    for _ in range(n_items):
        for _attempt in range(30):
            kind = rng.choice(4, p=[0.4, 0.3, 0.15, 0.15] if big else [0.55, 0.45, 0.0, 0.0])
            if kind == 0:    # desk
                length, depth, flush = c(rng.uniform(1.2, 1.8)), c(rng.uniform(0.6, 0.8)), rng.random() < 0.7
            elif kind == 1:  # shelf or cabinet
                length, depth, flush = c(rng.uniform(0.8, 2.0)), c(rng.uniform(0.3, 0.5)), True
            elif kind == 2:  # meeting table
                length, depth, flush = c(rng.uniform(1.6, 3.0)), c(rng.uniform(0.9, 1.3)), False
            else:            # column
                length = depth = c(rng.uniform(0.3, 0.5))
                flush = False
            if flush:
                side = int(rng.integers(4))  # 0 bottom, 1 top, 2 left, 3 right
                along = w if side < 2 else h
                if length >= along:
                    continue
                a = int(rng.integers(0, along - length + 1))
                if a < gap:  # into the corner rather than a slot narrower than a door
                    a = 0
                elif along - length - a < gap:
                    a = along - length
                if side == 0:
                    box = (room.x0 + a, room.y0, room.x0 + a + length, room.y0 + depth)
                elif side == 1:
                    box = (room.x0 + a, room.y1 - depth, room.x0 + a + length, room.y1)
                elif side == 2:
                    box = (room.x0, room.y0 + a, room.x0 + depth, room.y0 + a + length)
                else:
                    box = (room.x1 - depth, room.y0 + a, room.x1, room.y0 + a + length)
            else:
                bw, bh = (length, depth) if rng.random() < 0.5 else (depth, length)
                if w - bw < 2 * gap or h - bh < 2 * gap:
                    continue
                x = room.x0 + gap + int(rng.integers(0, w - bw - 2 * gap + 1))
                y = room.y0 + gap + int(rng.integers(0, h - bh - 2 * gap + 1))
                box = (x, y, x + bw, y + bh)
            if not (_gap_ok(box[0] - room.x0, room.x1 - box[2], gap)
                    and _gap_ok(box[1] - room.y0, room.y1 - box[3], gap)):
                continue
            if any(_overlaps(box, k) for k in room.keep_out) or not all(_apart(box, p, gap) for p in placed):
                continue
            placed.append(box)
            if kind == 3 and rng.random() < 0.5:  # a round column inside its box
                _disk(occ, box)
            else:
                occ[box[1]:box[3], box[0]:box[2]] = True
            break


def _disk(occ: np.ndarray, box: Rect) -> None:
    """The disk inscribed in a square box of cells (cells whose centre lies inside)."""
    x0, y0, x1, y1 = box
    n = x1 - x0
    centres = np.arange(n) + 0.5 - n / 2
    inside = centres[None, :] ** 2 + centres[:, None] ** 2 < (n / 2) ** 2
    occ[y0:y1, x0:x1] |= inside


def office(spec: OfficeSpec, start_seed: int = 0) -> World:
    """Generate an ``office`` world (see the module); ``start_seed`` picks the start pose
    among the layout's candidates (uniformly, by ``numpy.random.default_rng(start_seed)``).

    Raises:
        ConfigError: the size is too small for one corridor with rooms on both sides.
    """
    lay = office_layout(spec)
    start = lay.starts[int(np.random.default_rng(start_seed).integers(len(lay.starts)))]
    return World(lay.occupied, spec.res, (0.0, 0.0), start, name=spec.canonical)


def office_layout(spec: OfficeSpec) -> OfficeLayout:
    """The grid of an ``office`` world and where its corridors, doors and rooms are.

    Raises:
        ConfigError: the size is too small for one corridor with rooms on both sides.
    """
    res = spec.res

    def c(m: float) -> int:
        return max(1, math.floor(m / res + 0.5))

    rng = np.random.default_rng(spec.seed)
    transpose = spec.height > spec.width
    long_m, short_m = (spec.height, spec.width) if transpose else (spec.width, spec.height)
    nx, ny = c(long_m), c(short_m)
    ow, iw, cw, dw = c(0.2), c(0.1), c(spec.corridor), c(spec.door)
    margin = c(0.2)
    depth_min = c(2.0)
    width_min = max(c(2.0), dw + 2 * margin)
    room_c = c(spec.room)
    occ = np.ones((ny, nx), dtype=bool)
    occ[ow:ny - ow, ow:nx - ow] = False

    # --- across the long side: modules "row | wall | corridor | wall | row", back to back
    inner_y = ny - 2 * ow
    n_corr = max(1, math.floor(short_m / (2 * spec.room + spec.corridor) + 0.5))

    def row_budget(n: int) -> int:
        return inner_y - n * cw - (3 * n - 1) * iw

    while n_corr > 1 and row_budget(n_corr) < 2 * n_corr * max(depth_min, c(0.6 * spec.room)):
        n_corr -= 1
    if row_budget(n_corr) < 2 * n_corr * depth_min:
        need = (2 * depth_min + cw + 2 * iw + 2 * ow) * res
        raise ConfigError(f"size {_fmt(spec.width)}x{_fmt(spec.height)} is too small for corridor="
                          f"{_fmt(spec.corridor)}: the short side must be at least {need:.2f} m "
                          f"(rooms >= 2 m deep on both sides)")
    depths = _split(rng, row_budget(n_corr), 2 * n_corr, depth_min, c(0.15 * spec.room))
    rows: list[tuple[int, int, int]] = []       # (y0, y1, +1: corridor above / -1: below)
    corridors_y: list[tuple[int, int]] = []
    y = ow
    for k in range(n_corr):
        rows.append((y, y + depths[2 * k], 1))
        y += depths[2 * k]
        occ[y:y + iw, ow:nx - ow] = True
        y += iw
        corridors_y.append((y, y + cw))
        y += cw
        occ[y:y + iw, ow:nx - ow] = True
        y += iw
        rows.append((y, y + depths[2 * k + 1], -1))
        y += depths[2 * k + 1]
        if k < n_corr - 1:
            occ[y:y + iw, ow:nx - ow] = True
            y += iw

    # --- along the long side: segments of rooms between cross corridors
    inner_x = nx - 2 * ow
    n_cross = math.floor(long_m / max(5 * spec.room, 15.0) + 0.5)
    if n_corr > 1:
        n_cross = max(n_cross, 1)
    while n_cross > 0 and inner_x - n_cross * (cw + 2 * iw) < (n_cross + 1) * width_min:
        n_cross -= 1
    if n_corr > 1 and n_cross == 0:
        raise ConfigError(f"size {_fmt(spec.width)}x{_fmt(spec.height)} is too small for a cross corridor")
    seg_len = _split(rng, inner_x - n_cross * (cw + 2 * iw), n_cross + 1, width_min, c(spec.room / 2))
    segments: list[tuple[int, int]] = []
    corridors_x: list[tuple[int, int]] = []
    x = ow
    for k, length in enumerate(seg_len):
        segments.append((x, x + length))
        x += length
        if k < n_cross:
            occ[ow:ny - ow, x:x + iw] = True
            occ[ow:ny - ow, x + iw + cw:x + 2 * iw + cw] = True
            corridors_x.append((x + iw, x + iw + cw))
            x += cw + 2 * iw
    for x0, x1 in corridors_x:
        occ[ow:ny - ow, x0:x1] = False
    for y0, y1 in corridors_y:
        occ[y0:y1, ow:nx - ow] = False

    # --- rooms: partitions, doors to the corridor and between rooms, open-plan merges
    rooms: list[_Room] = []
    doors: list[Rect] = []
    for y0, y1, side in rows:
        door_wall = (y1, y1 + iw) if side > 0 else (y0 - iw, y0)
        for sx0, sx1 in segments:
            n_rooms = max(1, math.floor((sx1 - sx0) / room_c + 0.5))
            while n_rooms > 1 and (sx1 - sx0) - (n_rooms - 1) * iw < n_rooms * width_min:
                n_rooms -= 1
            widths = _split(rng, (sx1 - sx0) - (n_rooms - 1) * iw, n_rooms, width_min, c(spec.room / 4))
            x = sx0
            current: _Room | None = None
            pending: list[Rect] = []  # keep-out of a door from the room before
            for k, width in enumerate(widths):
                if current is None:
                    current = _Room(x, y0, x + width, y1, pending)
                    pending = []
                else:  # open plan: the room before goes on
                    current.x1 = x + width
                a = int(rng.integers(x + margin, x + width - margin - dw + 1))
                occ[door_wall[0]:door_wall[1], a:a + dw] = False
                doors.append((a, door_wall[0], a + dw, door_wall[1]))
                ky = (y1 - dw, y1) if side > 0 else (y0, y0 + dw)
                current.keep_out.append((a - dw, ky[0], a + 2 * dw, ky[1]))
                x += width
                if k == n_rooms - 1:
                    rooms.append(current)
                    break
                if rng.random() < 0.15:  # no partition: open plan (its cells stay free)
                    x += iw
                    continue
                occ[y0:y1, x:x + iw] = True
                if rng.random() < 0.3 and y1 - y0 >= dw + 2 * margin:  # a door to the next room
                    b = int(rng.integers(y0 + margin, y1 - margin - dw + 1))
                    occ[b:b + dw, x:x + iw] = False
                    doors.append((x, b, x + iw, b + dw))
                    current.keep_out.append((x - dw, b - dw, x, b + 2 * dw))
                    pending = [(x + iw, b - dw, x + iw + dw, b + 2 * dw)]
                rooms.append(current)
                current = None
                x += iw
    for rm in rooms:
        _clutter(occ, rm, rng, spec.clutter, dw, res)

    # --- start poses: on the corridors' centre lines, one a metre
    step = c(1.0)
    starts: list[tuple[float, float, float]] = []
    for y0, y1 in corridors_y:
        starts += [((i + 0.5) * res, (y0 + y1) / 2 * res, 0.0) for i in range(ow + step, nx - ow - step, step)]
    for x0, x1 in corridors_x:
        starts += [((x0 + x1) / 2 * res, (i + 0.5) * res, math.pi / 2) for i in range(ow + step, ny - ow - step, step)]
    corridors = [(ow, y0, nx - ow, y1) for y0, y1 in corridors_y] + [(x0, ow, x1, ny - ow) for x0, x1 in corridors_x]
    room_rects = [(r.x0, r.y0, r.x1, r.y1) for r in rooms]
    if transpose:
        occ = np.ascontiguousarray(occ.T)
        starts = [(y, x, math.pi / 2 - th) for x, y, th in starts]
        corridors, doors, room_rects = ([(b[1], b[0], b[3], b[2]) for b in rects]
                                        for rects in (corridors, doors, room_rects))
    return OfficeLayout(occ, res, tuple(corridors), tuple(doors), tuple(room_rects), tuple(starts))
