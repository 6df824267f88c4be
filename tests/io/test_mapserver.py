"""map_server YAML + PGM/PNG: pixel interpretation, field errors, writing, real maps."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from slamstop import ConfigError, FormatError
from slamstop.io import MapServerMap, read_map_yaml, write_map_yaml

# one row of grey levels, left to right: black .. white
LEVELS = np.array([0, 50, 89, 90, 100, 150, 204, 205, 230, 254, 255], dtype=np.uint8)


def _expected(levels, occ=0.65, free=0.196, negate=False, mode="trinary"):
    """map_server's rule, pixel by pixel, written out independently."""
    out = []
    for v in levels:
        c = 255 - int(v) if negate else int(v)
        if mode == "raw":
            out.append(c if c <= 100 else -1)
            continue
        p = (255 - c) / 255
        if p > occ:
            out.append(100)
        elif p < free:
            out.append(0)
        elif mode == "trinary":
            out.append(-1)
        else:
            out.append(int(round(1 + 98 * (p - free) / (occ - free))))
    return np.array(out)


def _yaml(tmp_path, image="m.pgm", name="m.yaml", **fields):
    doc = {"image": image, "resolution": 0.05, "origin": [1.0, -2.0, 0.0], "negate": 0,
           "occupied_thresh": 0.65, "free_thresh": 0.196}
    doc.update(fields)
    lines = []
    for k, v in doc.items():
        if v is _DROP:
            continue
        lines.append(f"{k}: {v}")
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


_DROP = object()


def _pgm(tmp_path, pixels, name="m.pgm"):
    Image.fromarray(np.asarray(pixels, dtype=np.uint8), "L").save(tmp_path / name)
    return tmp_path / name


@pytest.mark.parametrize("negate", [0, 1])
@pytest.mark.parametrize("mode", ["trinary", "scale", "raw"])
def test_pixel_rules_negate_and_modes(tmp_path, negate, mode):
    _pgm(tmp_path, LEVELS[None, :])
    m = read_map_yaml(_yaml(tmp_path, negate=negate, mode=mode))
    assert m.grid.dtype == np.int8 and m.grid.shape == (1, len(LEVELS))
    np.testing.assert_array_equal(m.grid[0], _expected(LEVELS, negate=bool(negate), mode=mode))
    assert m.mode == mode and m.negate == bool(negate)


def test_mode_is_trinary_by_default_and_case_insensitive(tmp_path):
    _pgm(tmp_path, LEVELS[None, :])
    m = read_map_yaml(_yaml(tmp_path))
    assert m.mode == "trinary"
    assert read_map_yaml(_yaml(tmp_path, mode="Scale")).mode == "scale"


def test_thresholds_move_the_class_boundaries(tmp_path):
    _pgm(tmp_path, LEVELS[None, :])
    m = read_map_yaml(_yaml(tmp_path, occupied_thresh=0.4, free_thresh=0.25))
    np.testing.assert_array_equal(m.grid[0], _expected(LEVELS, occ=0.4, free=0.25))
    # 205 (p = 0.196) reads as free once free_thresh is 0.25 (the turtlebot3_house caveat)
    assert m.grid[0, list(LEVELS).index(205)] == 0
    # the comparisons are strict: p == occupied_thresh or free_thresh is neither class
    _pgm(tmp_path, np.array([[153, 204, 152, 205]]))
    m = read_map_yaml(_yaml(tmp_path, occupied_thresh=0.4, free_thresh=0.2))
    np.testing.assert_array_equal(m.grid[0], [-1, -1, 100, 0])


def test_rows_are_flipped_so_row_zero_is_the_bottom(tmp_path):
    px = np.full((3, 4), 254, dtype=np.uint8)
    px[0, 1] = 0  # top row of the image
    _pgm(tmp_path, px)
    m = read_map_yaml(_yaml(tmp_path))
    assert m.grid[2, 1] == 100 and m.grid[0, 1] == 0
    assert m.origin == (1.0, -2.0, 0.0) and m.resolution == 0.05
    assert m.occupied.sum() == 1 and m.free.sum() == 11 and m.unknown.sum() == 0


def test_png_rgb_and_alpha(tmp_path):
    rgb = np.zeros((1, 4, 3), dtype=np.uint8)
    rgb[0, 0] = (0, 0, 0)
    rgb[0, 1] = (255, 255, 255)
    rgb[0, 2] = (255, 0, 0)  # mean 85: p = 0.667 -> occupied
    rgb[0, 3] = (205, 205, 205)
    Image.fromarray(rgb, "RGB").save(tmp_path / "c.png")
    m = read_map_yaml(_yaml(tmp_path, image="c.png"))
    np.testing.assert_array_equal(m.grid[0], [100, 0, 100, -1])
    rgba = np.zeros((1, 3, 4), dtype=np.uint8)
    rgba[0, 0] = (120, 120, 120, 255)  # p = 0.53: scaled
    rgba[0, 1] = (120, 120, 120, 0)  # transparent: unknown in scale mode
    rgba[0, 2] = (255, 255, 255, 0)  # white stays free
    Image.fromarray(rgba, "RGBA").save(tmp_path / "a.png")
    m = read_map_yaml(_yaml(tmp_path, image="a.png", mode="scale"))
    want = int(round(1 + 98 * ((255 - 120) / 255 - 0.196) / (0.65 - 0.196)))
    np.testing.assert_array_equal(m.grid[0], [want, -1, 0])
    grey = np.array([[0, 255], [205, 254]], dtype=np.uint8)
    Image.fromarray(grey, "L").save(tmp_path / "g.png")
    np.testing.assert_array_equal(read_map_yaml(_yaml(tmp_path, image="g.png")).grid,
                                  [[-1, 0], [100, 0]])


def test_ascii_pgm_and_absolute_image_path(tmp_path):
    (tmp_path / "sub").mkdir()
    img = tmp_path / "sub" / "a.pgm"
    img.write_text("P2\n# comment\n3 2\n255\n0 254 205\n254 254 0\n")
    m = read_map_yaml(_yaml(tmp_path, image=str(img)))
    np.testing.assert_array_equal(m.grid, [[0, 0, 100], [100, 0, -1]])
    assert m.image_path == img


@pytest.mark.parametrize(
    "fields, match, line",
    [
        ({"image": _DROP}, "missing required field 'image'", None),
        ({"resolution": _DROP}, "missing required field 'resolution'", None),
        ({"origin": _DROP}, "missing required field 'origin'", None),
        ({"resolution": -0.05}, "field 'resolution' must be > 0", 2),
        ({"resolution": "fine"}, "field 'resolution' must be a number", 2),
        ({"resolution": "true"}, "field 'resolution' must be a number", 2),
        ({"origin": "[1.0, 2.0]"}, "field 'origin' must be a list", 3),
        ({"origin": "[1.0, 2.0, x]"}, "field 'origin' must be a list", 3),
        ({"negate": 2}, "field 'negate' must be 0 or 1", 4),
        ({"occupied_thresh": 1.5}, r"field 'occupied_thresh' must be in \[0, 1\]", 5),
        ({"free_thresh": -0.1}, r"field 'free_thresh' must be in \[0, 1\]", 6),
        ({"free_thresh": 0.7}, "field 'free_thresh' .* must be smaller than 'occupied_thresh'",
         6),
        ({"occupied_thresh": ".nan"}, "field 'occupied_thresh' must be finite", 5),
        ({"mode": "fancy"}, "field 'mode' must be one of trinary, scale, raw", 7),
        ({"image": "[a, b]"}, "field 'image' must be a file name", 1),
        ({"image": "nope.pgm"}, "field 'image': image file not found", 1),
    ],
)
def test_bad_fields_name_the_field_and_line(tmp_path, fields, match, line):
    _pgm(tmp_path, LEVELS[None, :])
    if "mode" not in fields:
        fields = {**fields, "mode": "trinary"}
    path = _yaml(tmp_path, **fields)
    with pytest.raises(FormatError, match=match) as info:
        read_map_yaml(path)
    assert info.value.path == str(path)
    if line is not None:
        assert info.value.line == line
        assert f"m.yaml:{line}: " in str(info.value)


def test_unreadable_files(tmp_path):
    with pytest.raises(FormatError, match="map YAML file not found"):
        read_map_yaml(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: m.pgm\nresolution: [0.05\n")
    with pytest.raises(FormatError, match="invalid YAML") as info:
        read_map_yaml(bad)
    assert info.value.line is not None
    bad.write_text("- image\n- m.pgm\n")
    with pytest.raises(FormatError, match="must be a mapping"):
        read_map_yaml(bad)
    (tmp_path / "m.pgm").write_bytes(b"this is no image")
    with pytest.raises(FormatError, match="field 'image': cannot read image"):
        read_map_yaml(_yaml(tmp_path))


@pytest.mark.parametrize("image", ["out.pgm", "out.png"])
def test_write_read_round_trip(tmp_path, image):
    rng = np.random.default_rng(0)
    grid = rng.choice(np.array([-1, 0, 10, 30, 50, 70, 100], dtype=np.int8), size=(13, 17))
    path = write_map_yaml(tmp_path / "out.yaml", grid, 0.1, (-1.5, 2.0), image=image)
    m = read_map_yaml(path)
    assert isinstance(m, MapServerMap)
    assert m.resolution == 0.1 and m.origin == (-1.5, 2.0, 0.0)
    # classes survive: free below 19.6, occupied above 65, unknown between and for -1
    want = np.where(grid < 0, -1, np.where(grid < 19.6, 0, np.where(grid > 65, 100, -1)))
    np.testing.assert_array_equal(m.grid, want)
    assert m.image_path.name == image
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["out.yaml", image])


def test_write_bool_grid_and_pgm_bytes(tmp_path):
    grid = np.zeros((2, 3), dtype=bool)
    grid[0, 0] = True  # bottom-left
    write_map_yaml(tmp_path / "b.yaml", grid, 0.05, (0.0, 0.0, 0.0))
    raw = (tmp_path / "b.pgm").read_bytes()
    assert raw.startswith(b"P5")
    px = np.asarray(Image.open(tmp_path / "b.pgm"))
    np.testing.assert_array_equal(px, [[254, 254, 254], [0, 254, 254]])


@pytest.mark.parametrize(
    "kwargs, match",
    [({"grid": np.zeros(3)}, "2-D"), ({"grid": np.full((2, 2), 101)}, "<= 100"),
     ({"grid": np.array([["a"]])}, "numeric"), ({"resolution": 0.0}, "resolution"),
     ({"origin": (1.0,)}, "origin"), ({"image": "../x.pgm"}, "plain file name"),
     ({"image": "x.jpg"}, "plain file name"), ({"free_thresh": 0.9}, "free_thresh")],
)
def test_write_errors_leave_no_file(tmp_path, kwargs, match):
    args = {"grid": np.zeros((2, 2)), "resolution": 0.05, "origin": (0.0, 0.0)}
    args.update(kwargs)
    with pytest.raises(ConfigError, match=match):
        write_map_yaml(tmp_path / "x.yaml", **args)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "folder, yaml_name, shape, free, occupied, unknown",
    [("aws_bookstore", "map.yaml", (384, 384), 61884, 4954, 80618),
     ("aws_small_house", "map.yaml", (500, 500), 63021, 3442, 183537),
     ("turtlebot3_house", "turtlebot3_house.yaml", (212, 301), 56165 + 5164, 2483, 0)],
)
def test_real_maps_match_their_source_notes(data_file, folder, yaml_name, shape, free,
                                            occupied, unknown):
    m = read_map_yaml(data_file("maps", folder, yaml_name))
    assert m.grid.shape == shape
    assert int((m.grid == 0).sum()) == free
    assert int((m.grid == 100).sum()) == occupied
    assert int((m.grid == -1).sum()) == unknown
    assert m.resolution == 0.05
