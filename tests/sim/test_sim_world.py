"""Worlds: presets, truth queries against hand counts, gap closing, map_server worlds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from slamstop import ConfigError, FormatError
from slamstop.sim import PRESETS, World, close_obstacles, load_world, make_world

from _simgeom import box_world

RES = 0.05


# ----------------------------------------------------------------------------- presets

@pytest.mark.parametrize(
    "name, size, free",
    [("bookstore", (15.5, 15.0), 155.0), ("house", (19.0, 11.0), 158.0),
     ("room", (4.0, 3.0), None)],
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_presets_have_the_promised_size_and_free_area(name, size, free, seed):
    w = make_world(name, seed)
    assert w.name == name
    assert w.resolution == RES
    # building size: the bounding box of free space plus the walls, within 0.5 m
    rows, cols = np.nonzero(w.free)
    wx = (cols.max() - cols.min() + 1) * RES
    wy = (rows.max() - rows.min() + 1) * RES
    assert wx == pytest.approx(size[0], abs=0.5)
    assert wy == pytest.approx(size[1], abs=0.5)
    if free is not None:
        assert w.free_area == pytest.approx(free, rel=0.04)
    assert w.is_closed()
    # everything free is reachable by a 0.2 m robot's body, up to slivers
    assert w.reachable_free_area(0.2) >= 0.99 * w.free_area
    assert not w.disk_collides(w.start[0], w.start[1], 0.2)


def test_presets_are_seeded():
    for name in PRESETS:
        a, b, c = make_world(name, 4), make_world(name, 4), make_world(name, 5)
        assert np.array_equal(a.occupied, b.occupied)
        assert not np.array_equal(a.occupied, c.occupied)


def test_room_free_area_by_hand():
    # interior 3.8 x 2.8 m minus a 0.6 x 0.6 m box: (76 * 56 - 12 * 12) cells
    w = make_world("room", 0)
    assert w.free_area == pytest.approx((76 * 56 - 144) * RES**2)


@pytest.mark.parametrize("seed", [True, -1, 1.5])
def test_bad_preset_seed(seed):
    with pytest.raises(ConfigError, match="seed"):
        make_world("room", seed)


def test_unknown_preset_and_world_spec(tmp_path):
    with pytest.raises(ConfigError, match="unknown world preset 'castle'"):
        make_world("castle")
    with pytest.raises(ConfigError, match=r"unknown world 'castle'.*bookstore"):
        load_world("castle")
    with pytest.raises(ConfigError, match="map YAML file not found"):
        load_world(tmp_path / "nope.yaml")


# ----------------------------------------------------------------------------- construction

def test_world_validates_its_inputs():
    occ = np.zeros((4, 5), dtype=bool)
    with pytest.raises(ConfigError, match="2-D"):
        World(np.zeros(5, dtype=bool), 0.1)
    with pytest.raises(ConfigError, match="resolution"):
        World(occ, 0.0)
    with pytest.raises(ConfigError, match="origin"):
        World(occ, 0.1, (0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match="start pose"):
        World(occ, 0.1, (0, 0), (0.05, 0.05))
    occ[0, 0] = True
    with pytest.raises(ConfigError, match="not in a free cell"):
        World(occ, 0.1, (0, 0), (0.05, 0.05, 0.0))
    with pytest.raises(ConfigError, match="no free cell"):
        World(np.ones((3, 3), dtype=bool), 0.1)


def test_world_is_immutable_and_maps_cells():
    w = box_world(2.0, 1.0)
    with pytest.raises(ValueError):
        w.occupied[5, 5] = True
    row, col = w.cell_of(0.0, 0.0)
    assert (row, col) == (2, 2)  # two wall cells
    x, y = w.cell_center(2, 2)
    assert (x, y) == pytest.approx((0.025, 0.025))
    assert w.extent == pytest.approx((-0.1, 2.1, -0.1, 1.1))
    assert w.size == pytest.approx((2.2, 1.2))
    assert w.is_free(0.01, 0.01) and not w.is_free(-0.01, 0.5) and not w.is_free(9, 9)


def test_auto_start_is_the_most_open_cell():
    w = World(box_world(3.0, 1.0).occupied, RES, (-0.1, -0.1))
    # the free interior is [0, 3) x [0, 1): its most open cells are on the mid line y = 0.5
    assert w.start[1] == pytest.approx(0.475, abs=0.026)
    assert 0.45 <= w.start[0] <= 2.55


# ----------------------------------------------------------------------------- truth queries

@pytest.mark.parametrize("radius", [0.0, 0.17, 0.31])
def test_reachable_centres_in_an_empty_room_by_hand(radius):
    w, h = 3.0, 2.0
    world = box_world(w, h)
    mask = world.reachable_mask(radius)
    # a centre at cell centre (cx, cy) is fine iff radius <= cx <= w - radius (same in y)
    cx = (np.arange(int(w / RES)) + 0.5) * RES
    cy = (np.arange(int(h / RES)) + 0.5) * RES
    nx = np.count_nonzero((cx >= radius) & (cx <= w - radius))
    ny = np.count_nonzero((cy >= radius) & (cy <= h - radius))
    assert np.count_nonzero(mask) == nx * ny
    # the body sweeps the whole room except the corners the disk cannot reach
    swept = world.reachable_free_area(radius)
    corner_loss = 4 * (1 - math.pi / 4) * radius**2
    assert swept == pytest.approx(w * h - corner_loss, abs=0.02 + 2 * RES * radius * 4)
    assert swept <= w * h + 1e-12


def test_reachable_stops_at_gaps_narrower_than_the_robot():
    # two rooms side by side, joined by a 0.1 m gap in the wall between them
    occ = box_world(6.0, 2.0).occupied.copy()
    col = 2 + int(3.0 / RES)
    occ[:, col:col + 2] = True
    occ[2 + 20:2 + 22, col:col + 2] = False
    world = World(occ, RES, (-0.1, -0.1), (1.0, 1.0, 0.0))
    left = (col - 2) * 40 * RES**2
    right = (6.0 - 3.1) * 2.0
    assert world.reachable_free_area(0.0) == pytest.approx(left + right + 4 * RES**2)
    assert world.reachable_free_area(0.2) == pytest.approx(
        left - 4 * (1 - math.pi / 4) * 0.04, abs=0.03)
    # centres are cell centres: a 0.1 m gap of two cells admits radii below 0.025 m
    assert world.reachable_free_area(0.024) == pytest.approx(world.reachable_free_area(0.0),
                                                            abs=0.05)
    # through the gap the laser sees part of the right room, but not farther than its range
    vis = world.observable_mask(max_range=1.0, robot_radius=0.2, spacing=0.1)
    right_cols = np.nonzero(vis[:, col + 2:].any(axis=0))[0]
    assert len(right_cols) > 0
    # reachable centres have x <= 3.0 - 0.2: a ray enters cells within 1 m, i.e. x < 3.8
    assert (right_cols.max() + col + 2 - 2) * RES < 3.8
    assert np.count_nonzero(vis[:, col + 2:]) < 0.5 * right / RES**2


def test_observable_in_a_convex_room_is_free_plus_the_wall_face():
    world = box_world(3.0, 2.5)
    vis = world.observable_mask(max_range=5.0, robot_radius=0.2, spacing=0.5)
    free = world.free
    occ = world.occupied
    pad = np.pad(free, 1)
    face4 = occ & (pad[:-2, 1:-1] | pad[2:, 1:-1] | pad[1:-1, :-2] | pad[1:-1, 2:])
    face8 = occ & (np.lib.stride_tricks.sliding_window_view(pad, (3, 3)).any(axis=(2, 3)))
    assert np.all(vis[free])
    assert np.all(vis[face4])
    assert not np.any(vis & ~(free | face8))


def test_observable_excludes_a_closed_box_and_respects_range():
    world = box_world(4.0, 3.0, boxes=[(2.0, 1.0, 3.0, 2.0)], start=(0.7, 0.7, 0.0))
    # hollow out the box: its inside is free but closed
    occ = world.occupied.copy()
    occ[2 + 21:2 + 39, 2 + 41:2 + 59] = False
    world = World(occ, RES, world.origin, world.start)
    inside = np.zeros_like(occ)
    inside[2 + 21:2 + 39, 2 + 41:2 + 59] = True
    vis = world.observable_mask(max_range=5.0, spacing=0.25)
    assert not np.any(vis & inside)
    assert world.reachable_free_area(0.0) == pytest.approx(world.free_area - inside.sum()
                                                           * RES**2)
    # short range from a single point (spacing larger than the room): a disk of cells
    lone = world.observable_mask(max_range=0.5, robot_radius=0.0, spacing=100.0)
    rows, cols = np.indices(occ.shape)
    x, y = world.cell_center(rows, cols)
    dx = np.maximum(np.abs(x - world.start[0]) - RES / 2, 0.0)
    dy = np.maximum(np.abs(y - world.start[1]) - RES / 2, 0.0)
    nearest = np.hypot(dx, dy)  # distance from the start to each cell's square
    centre = np.hypot(x - world.start[0], y - world.start[1])
    assert not np.any(lone & (nearest >= 0.5))  # nothing beyond the range
    assert np.all(lone[centre < 0.5 - RES])  # every cell well inside the range is seen


def test_finer_lattice_sees_at_least_as_much():
    w = make_world("house", 0)
    coarse = w.observable_mask(5.0, 0.2, spacing=0.8)
    fine = w.observable_mask(5.0, 0.2, spacing=0.4)
    assert np.all(fine[coarse])
    assert w.observable_area(5.0, 0.2, 0.4) >= w.reachable_free_area(0.2)


def test_truth_query_errors():
    w = box_world(1.0, 1.0)
    with pytest.raises(ConfigError, match="robot_radius"):
        w.reachable_mask(-0.1)
    with pytest.raises(ConfigError, match="does not fit at the start"):
        w.reachable_mask(0.6)
    with pytest.raises(ConfigError, match="max_range"):
        w.observable_mask(max_range=0.0)
    with pytest.raises(ConfigError, match="spacing"):
        w.observable_mask(spacing=-1.0)


# ----------------------------------------------------------------------------- gap closing

@pytest.mark.parametrize("thickness", [1, 4])
@pytest.mark.parametrize("width_cells", [1, 2, 3, 5, 8, 9])
def test_gap_closing_threshold_is_exact_for_straight_gaps(thickness, width_cells):
    occ = np.zeros((60, 60), dtype=bool)
    occ[30:30 + thickness, :] = True
    occ[30:30 + thickness, 20:20 + width_cells] = False
    for close in (width_cells * RES, (width_cells - 1) * RES + 0.01):
        closed = close_obstacles(occ, close, RES)
        filled = closed & ~occ
        expect_closed = width_cells * RES <= close + 1e-12
        assert closed[30:30 + thickness, 20:20 + width_cells].all() == expect_closed
        if expect_closed:
            # nothing but the gap itself is filled (no free cell away from the wall)
            assert np.count_nonzero(filled) == thickness * width_cells
        else:
            assert np.count_nonzero(filled[30:30 + thickness, 20:20 + width_cells]) == 0


def test_gap_closing_spares_open_space():
    w = box_world(3.0, 2.0)
    closed = close_obstacles(w.occupied, 0.45, RES)
    lost = np.count_nonzero(closed & ~w.occupied)
    # only the tips of the 4 concave corners: triangles x + y < E / sqrt(2) cells, E = 10
    assert lost <= 4 * 30
    assert not closed[10:-10, 10:-10].any()


def _write_map(tmp_path, pixels, name="m", **fields):
    img = tmp_path / f"{name}.pgm"
    Image.fromarray(np.asarray(pixels, dtype=np.uint8), "L").save(img)
    doc = {"image": img.name, "resolution": RES, "origin": "[0.0, 0.0, 0.0]", "negate": 0,
           "occupied_thresh": 0.65, "free_thresh": 0.196}
    doc.update(fields)
    y = tmp_path / f"{name}.yaml"
    y.write_text("".join(f"{k}: {v}\n" for k, v in doc.items()))
    return y


def test_from_map_yaml_unknown_is_obstacle_border_and_closing(tmp_path):
    # a 20 x 30 px map: unknown outside, a wall ring with a 3-px gap, free inside
    px = np.full((20, 30), 205, dtype=np.uint8)
    px[2:18, 2:28] = 0
    px[3:17, 3:27] = 254
    px[2, 10:13] = 254  # gap in the top wall (image row 2 is near the top)
    y = _write_map(tmp_path, px)
    raw = World.from_map_yaml(y, border=0)
    assert raw.shape == (20, 30)
    assert raw.free_area == pytest.approx((14 * 24 + 3) * RES**2)
    assert np.array_equal(raw.unknown, np.flipud(px == 205))
    assert not raw.is_closed()  # the gap opens onto unknown space
    # image row 2 is grid row 17: the gap is at the top of the world
    assert raw.free[17, 10:13].all() and not raw.free[2, 10:13].any()
    shut = World.from_map_yaml(y, close_gaps=0.15, border=2)
    assert shut.is_closed()
    assert shut.shape == (24, 34)
    assert shut.origin == pytest.approx((-0.1, -0.1))
    assert shut.occupied[0].all() and shut.occupied[:, -1].all()
    assert shut.free_area <= raw.free_area - 3 * RES**2
    assert shut.name == "m"
    still_open = World.from_map_yaml(y, close_gaps=0.1)
    assert not still_open.is_closed()


def test_from_map_yaml_errors(tmp_path):
    y = _write_map(tmp_path, np.full((5, 5), 254), origin="[0.0, 0.0, 0.5]")
    with pytest.raises(FormatError, match="field 'origin': a rotated map"):
        World.from_map_yaml(y)
    y = _write_map(tmp_path, np.full((5, 5), 254), name="ok")
    with pytest.raises(ConfigError, match="close_gaps"):
        World.from_map_yaml(y, close_gaps=-1)
    with pytest.raises(ConfigError, match="border"):
        World.from_map_yaml(y, border=-1)
    with pytest.raises(FormatError, match="missing required field 'resolution'"):
        (tmp_path / "bad.yaml").write_text("image: ok.pgm\norigin: [0, 0, 0]\n")
        World.from_map_yaml(tmp_path / "bad.yaml")


def test_world_map_yaml_round_trip(tmp_path):
    w = make_world("room", 3)
    path = w.to_map_yaml(tmp_path / "room.yaml")
    back = World.from_map_yaml(path, border=0, start=w.start)
    assert np.array_equal(back.occupied, w.occupied)
    assert back.origin == pytest.approx(w.origin)
    assert back.resolution == w.resolution


# ----------------------------------------------------------------------------- real maps

@pytest.mark.parametrize("name, free_cells", [("aws_bookstore", 61884),
                                              ("aws_small_house", 63021)])
def test_aws_maps_load_and_are_closed_after_closing(data_file, name, free_cells):
    path = data_file("maps", name, "map.yaml")
    raw = World.from_map_yaml(path)
    # SOURCE.md: free pixel counts; unknown (205) and occupied (0) become obstacles
    assert np.count_nonzero(raw.free) == free_cells
    assert raw.name == name
    closed = World.from_map_yaml(path, close_gaps=0.5)
    assert closed.is_closed()
    # closing only takes a little free space (gaps and corner tips)
    assert 0.9 * raw.free_area < closed.free_area <= raw.free_area
    assert closed.reachable_free_area(0.2) > 140.0
    if name == "aws_bookstore":
        # SOURCE.md: 41 gaps of 5-45 cm in the outer wall leak into the outside
        assert not raw.is_closed()
        assert not World.from_map_yaml(path, close_gaps=0.2).is_closed()
    else:
        assert raw.is_closed()


def test_load_world_closes_a_yaml_map_by_default(data_file):
    path = data_file("maps", "aws_bookstore", "map.yaml")
    w = load_world(path)
    assert w.is_closed()
    # the automatic start is the most open free cell, so the robot fits there
    assert not w.disk_collides(w.start[0], w.start[1], 0.2)
    assert w.reachable_free_area(0.2) > 140.0
