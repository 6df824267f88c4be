"""Generated office worlds (slamstop.sim.generators): determinism, size, closedness,
connectivity for the robot's footprint, doors, clutter rules, start pose, spec errors."""

from __future__ import annotations

import hashlib
import math
from collections import deque
from dataclasses import replace

import numpy as np
import pytest
from scipy import ndimage

from slamstop import ConfigError
from slamstop.bench.sweep import world_label
from slamstop.sim import load_world
from slamstop.sim.generators import (
    GENERATORS,
    OfficeSpec,
    canonical_spec,
    describe_generators,
    generate_world,
    is_world_spec,
    office_layout,
    parse_world_spec,
)

SPECS = ["office:size=10x10,seed=0", "office:size=20x15,seed=1", "office:size=12x30,seed=2,clutter=1",
         "office:size=40x30,seed=5", "office:size=25x22,seed=3,door=0.9,corridor=1.5,room=2.5,clutter=1",
         "office:size=30x18,seed=4,room=12,clutter=1", "office:size=16x14,seed=6,res=0.1,clutter=1"]


def _clearance(occ: np.ndarray, radius: float, res: float) -> np.ndarray:
    """Cells whose centre can hold a disk of ``radius``: no obstacle cell's square comes nearer
    than the radius (brute force over offsets; everything outside the grid is an obstacle)."""
    m = math.ceil(radius / res) + 1
    big = np.pad(occ, m, constant_values=True)
    ny, nx = occ.shape
    hit = np.zeros_like(occ)
    for dy in range(-m, m + 1):
        for dx in range(-m, m + 1):
            gx, gy = max(abs(dx) - 0.5, 0.0) * res, max(abs(dy) - 0.5, 0.0) * res
            if gx * gx + gy * gy < radius * radius:
                hit |= big[m + dy:m + dy + ny, m + dx:m + dx + nx]
    return ~hit


def _flood(mask: np.ndarray, row: int, col: int) -> np.ndarray:
    """4-connected flood fill of ``mask`` from (row, col), breadth first."""
    seen = np.zeros_like(mask)
    if not mask[row, col]:
        return seen
    seen[row, col] = True
    todo = deque([(row, col)])
    ny, nx = mask.shape
    while todo:
        r, c = todo.popleft()
        for rr, cc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if 0 <= rr < ny and 0 <= cc < nx and mask[rr, cc] and not seen[rr, cc]:
                seen[rr, cc] = True
                todo.append((rr, cc))
    return seen


def _start_cell(world) -> tuple[int, int]:
    r, c = world.cell_of(world.start[0], world.start[1])
    return int(r), int(c)


# ------------------------------------------------------------------------------ determinism
def test_the_same_spec_gives_the_same_world_bit_for_bit():
    a = generate_world("office:size=40x30,seed=5")
    b = generate_world(" office : seed = 5 , size = 40x30 ")
    assert a.name == b.name == "office:size=40x30,seed=5"
    np.testing.assert_array_equal(a.occupied, b.occupied)
    np.testing.assert_array_equal(a.start, b.start)
    # another layout seed, another floor
    assert not np.array_equal(a.occupied, generate_world("office:size=40x30,seed=6").occupied)


def test_the_grid_is_pinned_across_machines():
    # integer cell arithmetic and numpy Generator draws only: this digest must hold on any machine
    w = generate_world("office:size=12x10,seed=3,clutter=1")
    digest = hashlib.sha256(np.packbits(w.occupied).tobytes()).hexdigest()
    assert digest == PINNED_DIGEST
    assert w.start.tolist() == pytest.approx(PINNED_START)


PINNED_DIGEST = "8431df306da5138cc0b40b0400c1ef8c5241c883ad314632e2fa27a80617ed6a"
PINNED_START = [4.85, 6.225, math.pi / 2]


def test_the_run_seed_moves_only_the_start():
    spec = "office:size=30x20,seed=2"
    worlds = [load_world(spec, seed) for seed in range(6)]
    for w in worlds[1:]:
        np.testing.assert_array_equal(w.occupied, worlds[0].occupied)
    assert len({tuple(w.start) for w in worlds}) >= 4
    np.testing.assert_array_equal(load_world(spec, 3).start, worlds[3].start)


# ------------------------------------------------------------------------------ geometry
@pytest.mark.parametrize("spec, width, height, res", [
    ("office:size=10x10", 10, 10, 0.05), ("office:size=40x30,seed=1", 40, 30, 0.05),
    ("office:size=12x30", 12, 30, 0.05), ("office:size=54x59", 54, 59, 0.05),
    ("office:size=25.5x20,res=0.1", 25.5, 20, 0.1), ("office:size=100x100,res=0.1", 100, 100, 0.1)])
def test_size_orientation_and_closed_outer_wall(spec, width, height, res):
    w = generate_world(spec)
    assert w.shape == (round(height / res), round(width / res))
    assert w.origin == (0.0, 0.0) and w.resolution == res
    assert w.size == pytest.approx((width, height))
    wall = round(0.2 / res)
    occ = w.occupied
    assert occ[:wall].all() and occ[-wall:].all() and occ[:, :wall].all() and occ[:, -wall:].all()
    assert w.is_closed()
    # an office, not a box: most of the floor is free, walls and clutter take 5-25 %
    assert 0.75 < w.free_area / (width * height) < 0.95


@pytest.mark.parametrize("spec", SPECS)
@pytest.mark.parametrize("radius", [0.2, 0.4])
def test_every_region_the_robot_fits_in_is_reachable_from_the_start(spec, radius):
    w = generate_world(spec)
    clear = _clearance(w.occupied, radius, w.resolution)
    np.testing.assert_array_equal(clear, w.clearance_mask(radius))  # the world's own dilation agrees
    row, col = _start_cell(w)
    reached = _flood(clear, row, col)
    assert reached[row, col]
    np.testing.assert_array_equal(reached, clear)  # nothing the robot fits in is left out
    lay = office_layout(parse_world_spec(spec)[1])
    for x0, y0, x1, y1 in lay.doors:  # every door's middle is a reachable robot position
        assert reached[(y0 + y1) // 2, (x0 + x1) // 2]


def test_a_robot_wider_than_the_doors_stays_in_the_corridors():
    # the same check fails where it should: a 1.1 m robot does not pass 1 m doors
    spec = "office:size=20x15,seed=1"
    w = generate_world(spec)
    lay = office_layout(parse_world_spec(spec)[1])
    corridor = np.zeros(w.shape, dtype=bool)
    for x0, y0, x1, y1 in lay.corridors:
        corridor[y0:y1, x0:x1] = True
    row, col = _start_cell(w)
    reached = _flood(_clearance(w.occupied, 0.55, w.resolution), row, col)
    assert reached.any() and not (reached & ~corridor).any()
    assert w.reachable_free_area(0.55) < 0.4 * w.free_area


@pytest.mark.parametrize("spec", ["office:size=40x30,seed=5", "office:size=12x30,seed=2",
                                  "office:size=30x18,seed=4,room=12", "office:size=25x22,seed=3,door=0.9,room=2.5"])
def test_clutter_stays_in_rooms_out_of_corridors_and_doorways(spec):
    base = parse_world_spec(spec)[1]
    empty = office_layout(replace(base, clutter=0.0))
    full = office_layout(replace(base, clutter=1.0))
    assert empty.doors == full.doors and empty.corridors == full.corridors and empty.rooms == full.rooms
    items = full.occupied & ~empty.occupied
    assert not (empty.occupied & ~full.occupied).any()  # walls are the same, clutter only adds
    assert items.sum() * base.res**2 > 0.02 * sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in full.rooms) * base.res**2
    in_rooms = np.zeros_like(items)
    for x0, y0, x1, y1 in full.rooms:
        in_rooms[y0:y1, x0:x1] = True
    assert not (items & ~in_rooms).any()
    for x0, y0, x1, y1 in full.corridors:
        assert not full.occupied[y0:y1, x0:x1].any()
    dw = round(base.door / base.res)
    for x0, y0, x1, y1 in full.doors:
        # the opening and a door-wide square on both sides of it are free
        if x1 - x0 == dw:   # in a horizontal wall
            assert not full.occupied[max(y0 - dw, 0):y1 + dw, x0:x1].any()
        else:
            assert y1 - y0 == dw
            assert not full.occupied[y0:y1, max(x0 - dw, 0):x1 + dw].any()


def test_no_two_clutter_items_closer_than_a_door():
    spec = parse_world_spec("office:size=40x30,seed=8,clutter=1")[1]
    full = office_layout(spec)
    empty = office_layout(replace(spec, clutter=0.0))
    labels, n = ndimage.label(full.occupied & ~empty.occupied, structure=np.ones((3, 3), dtype=bool))
    assert n > 20
    dw = round(spec.door / spec.res)
    # cells of different items: nearest pair at least a door apart (index difference >= dw + 1),
    # unless a wall stands between them (flush against the two sides of a partition)
    boxes = ndimage.find_objects(labels)
    close = 0
    for i in range(n):
        for j in range(i + 1, n):
            (ra, ca), (rb, cb) = boxes[i], boxes[j]
            gy = max(0, ra.start - rb.stop + 1, rb.start - ra.stop + 1)
            gx = max(0, ca.start - cb.stop + 1, cb.start - ca.stop + 1)
            if gx * gx + gy * gy >= (dw + 1) ** 2:
                continue
            a, b = np.argwhere(labels == i + 1), np.argwhere(labels == j + 1)
            d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)).min()
            if d < dw + 1 - 1e-9:
                close += 1
                assert _wall_between(empty.occupied, a, b)
    assert close < n  # most items are far from every other


def _wall_between(walls: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Two items near each other but on the two sides of a wall (different rooms)."""
    pa, pb = a.mean(0), b.mean(0)
    steps = int(np.abs(pb - pa).max()) + 1
    line = np.round(pa + (pb - pa) * np.linspace(0, 1, steps * 2 + 1)[:, None]).astype(int)
    return bool(walls[line[:, 0], line[:, 1]].any())


@pytest.mark.parametrize("seed", range(5))
def test_the_start_pose_is_well_clear_of_obstacles(seed):
    w = load_world("office:size=40x30,seed=5", seed)
    rows, cols = np.nonzero(w.occupied)
    xs, ys = w.cell_center(rows, cols)
    clear = np.hypot(xs - w.start[0], ys - w.start[1]).min() - w.resolution / 2
    assert clear >= 2.0 / 2 - w.resolution  # on a 2 m corridor's centre line
    assert w.start[2] in (0.0, pytest.approx(math.pi / 2))


# ------------------------------------------------------------------------------ specs
def test_canonical_spec_label_and_recognition():
    assert canonical_spec("office") == "office:size=30x20,seed=0"
    assert canonical_spec("office:seed=5,size=40x30") == "office:size=40x30,seed=5"
    assert canonical_spec("office:size=40x30,door=1.2,seed=5,clutter=0.5") == "office:size=40x30,seed=5,door=1.2"
    assert world_label("office:seed=5,size=40x30") == "office_size=40x30_seed=5"
    assert world_label("office:size=40.5x30,room=6") == "office_size=40.5x30_seed=0_room=6"
    assert load_world("office:seed=5,size=40x30").name == "office:size=40x30,seed=5"
    assert is_world_spec("office") and is_world_spec("office:size=9x9") and is_world_spec("ofice:size=9x9")
    assert not is_world_spec("bookstore") and not is_world_spec("maps/a:b/map.yaml")
    assert not is_world_spec("C:/maps/map.yml") and not is_world_spec("/data/office:x/map.yaml")
    assert [g["name"] for g in describe_generators()] == list(GENERATORS)
    assert [p["key"] for p in describe_generators()[0]["params"]] == [p.key for p in GENERATORS["office"].params]
    # every documented default is the default
    defaults = parse_world_spec("office:" + ",".join(f"{p.key}={p.default}" for p in GENERATORS["office"].params))[1]
    assert defaults == OfficeSpec()


@pytest.mark.parametrize("spec, match", [
    ("ofice:size=40x30", r"unknown generator 'ofice'; did you mean 'office'\?"),
    ("office:sise=40x30", r"unknown key 'sise'; did you mean 'size'\? \(keys: size, seed,"),
    ("office:wallpaper=red", r"unknown key 'wallpaper' \(keys: size"),
    ("office:size=40", r"size must be WIDTHxHEIGHT in metres, e.g. 40x30, got '40'"),
    ("office:size=4x30", r"size: each side must be a number in \[8, 200\] m, got '4x30'"),
    ("office:size=40xabc", r"size: each side must be a number"),
    ("office:size=300x30", r"each side must be a number in \[8, 200\]"),
    ("office:seed=-1", r"seed must be an integer >= 0, got '-1'"),
    ("office:seed=1.5", r"seed must be an integer >= 0"),
    ("office:door=0.8", r"door must be in \[0.9, 2\] m, got '0.8'"),
    ("office:corridor=wide", r"corridor must be a number, got 'wide'"),
    ("office:clutter=nan", r"clutter must be in \[0, 1\], got 'nan'"),
    ("office:res=inf", r"res must be in"),
    ("office:size=40x30,size=3x3", r"key 'size' given twice"),
    ("office:size", r"parameter 'size' has no value"),
    ("office:size=", r"parameter 'size' has no value"),
    ("office:,seed=1", r"empty parameter"),
    ("office:", r"empty parameter"),
    ("office:size=200x20,res=0.02", r"10000 cells across: beyond the limit of 4000"),
    ("office:size=8x8,corridor=5", r"too small for corridor=5: the short side must be at least"),
    ("office:" + "x" * 2000, r"beyond the limit of 1000"),
])
def test_bad_specs_are_one_line_config_errors(spec, match):
    with pytest.raises(ConfigError, match=match) as info:
        load_world(spec)
    assert "\n" not in str(info.value)
    if len(spec) < 100 and "bad world spec" not in match:
        assert str(info.value).startswith(f"bad world spec {spec!r}: ")


def test_bad_run_seed_and_direct_construction():
    with pytest.raises(ConfigError, match="world seed must be an integer >= 0"):
        generate_world("office", -1)
    with pytest.raises(ConfigError, match=r"corridor must be in \[1.5, 5\]"):
        OfficeSpec(corridor=1.0)
    with pytest.raises(ConfigError, match="seed must be an integer"):
        OfficeSpec(seed=True)
