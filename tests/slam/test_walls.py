"""Wall directions of a map (slam/walls.py): rasterised rooms drawn at known angles."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from slamstop.cli import main
from slamstop.errors import SlamstopError
from slamstop.io.mapserver import write_map_yaml
from slamstop.slam.walls import direction_gap, largest_gap, wall_directions

RES = 0.05


def _room(occ: np.ndarray, centre: tuple[float, float], size: tuple[float, float], deg: float) -> None:
    """Draw the outline of a ``size`` rectangle turned by ``deg`` about ``centre`` (m) into the
    cells of ``occ`` (row 0 at the bottom, cell (0, 0) at the origin), densely sampled."""
    a = math.radians(deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    w, h = size
    corners = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
    for p, q in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        t = np.linspace(0.0, 1.0, int(np.hypot(*(q - p)) / 0.005))[:, None]
        pts = (p + t * (q - p)) @ rot.T + np.asarray(centre)
        occ[(pts[:, 1] / RES).astype(int), (pts[:, 0] / RES).astype(int)] = True


@pytest.mark.parametrize("deg", [0.0, 3.0, 12.5, 37.0, 44.0, 61.0, 89.0])
def test_a_turned_room_has_its_turn_as_direction(deg: float) -> None:
    occ = np.zeros((240, 240), dtype=bool)
    _room(occ, (6.0, 6.0), (7.0, 4.5), deg)
    (part,) = wall_directions(occ, RES, (0.0, 0.0))
    assert part.direction_deg is not None and part.spread_deg is not None
    assert direction_gap(part.direction_deg, deg % 90.0) < 0.5
    assert part.lines > 0.8 * part.cells and part.cells == int(occ.sum())


def test_two_wings_turned_apart_are_told_apart() -> None:
    occ = np.zeros((200, 400), dtype=bool)
    _room(occ, (5.0, 5.0), (6.0, 5.0), 2.0)
    _room(occ, (15.0, 5.0), (6.0, 5.0), 14.0)
    west, east = wall_directions(occ, RES, (0.0, 0.0), x_cuts=[10.0])
    assert west.x_max == 10.0 and east.x_min == 10.0
    assert west.direction_deg is not None and east.direction_deg is not None
    assert abs(west.direction_deg - 2.0) < 0.5 and abs(east.direction_deg - 14.0) < 0.5
    gap = largest_gap([west, east])
    assert gap is not None and abs(gap - 12.0) < 0.7
    (whole,) = wall_directions(occ, RES, (0.0, 0.0))         # together: one of the two wins
    assert whole.direction_deg is not None
    assert min(abs(whole.direction_deg - 2.0), abs(whole.direction_deg - 14.0)) < 0.5


def test_the_origin_places_and_turns_the_cells() -> None:
    occ = np.zeros((240, 240), dtype=bool)
    _room(occ, (6.0, 6.0), (7.0, 4.5), 5.0)
    # the map's cell frame turned by 20 degrees: walls at 25 degrees in the map frame
    (part,) = wall_directions(occ, RES, (-3.0, 2.0, math.radians(20.0)))
    assert part.direction_deg is not None and abs(part.direction_deg - 25.0) < 0.5
    # cut at y = 2 + 0.5 m: below it only a corner of the room, in the map frame
    low, high = wall_directions(occ, RES, (-3.0, 2.0, 0.0), y_cuts=[2.0 + 2.0])
    assert low.cells + high.cells == int(occ.sum()) and low.cells < high.cells


def test_parts_without_walls_and_the_gaps() -> None:
    occ = np.zeros((100, 200), dtype=bool)
    _room(occ, (2.5, 2.5), (3.0, 3.0), 10.0)
    left, right = wall_directions(occ, RES, (0.0, 0.0), x_cuts=[5.0])
    assert right.cells == 0 and right.lines == 0 and right.direction_deg is None and right.spread_deg is None
    assert left.direction_deg is not None and largest_gap([left, right]) is None
    assert wall_directions(np.zeros((5, 5), dtype=bool), RES, (0.0, 0.0))[0].direction_deg is None
    assert direction_gap(1.0, 89.0) == pytest.approx(2.0)
    assert direction_gap(0.0, 45.0) == pytest.approx(45.0)
    assert direction_gap(10.0, 100.0) == pytest.approx(0.0)
    assert direction_gap(30.0, 20.0) == pytest.approx(10.0)


@pytest.mark.parametrize("kwargs, match", [
    ({"occupied": np.zeros(5, dtype=bool)}, "2D mask"),
    ({"resolution": 0.0}, "resolution must be"),
    ({"resolution": math.nan}, "resolution must be"),
    ({"origin": (0.0,)}, "origin must be"),
    ({"origin": (0.0, math.inf)}, "origin must be"),
    ({"neighbours": 3}, "neighbours must be"),
    ({"x_cuts": [1.0, math.nan]}, "cuts must be finite"),
    ({"y_cuts": [math.inf]}, "cuts must be finite"),
])
def test_bad_settings_are_refused(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {"occupied": np.zeros((5, 5), dtype=bool), "resolution": RES, "origin": (0.0, 0.0)}
    args.update(kwargs)
    with pytest.raises(SlamstopError, match=match):
        wall_directions(**args)  # type: ignore[arg-type]


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    occ = np.zeros((200, 400), dtype=bool)
    _room(occ, (5.0, 5.0), (6.0, 5.0), 2.0)
    _room(occ, (15.0, 5.0), (6.0, 5.0), 14.0)
    grid = np.where(occ, 100, 0).astype(np.int8)
    path = write_map_yaml(tmp_path / "map.yaml", grid, RES, (-10.0, 0.0))
    assert main(["evaluate", "walls", str(path), "--split-x", "0"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("x [-inf, 0) y [-inf, inf): ") and out[1].startswith("x [0, inf) y [-inf, inf): ")
    west, east = (float(line.split("direction ")[1].split(" deg")[0]) for line in out[:2])
    assert abs(west - 2.0) < 0.5 and abs(east - 14.0) < 0.5
    assert out[2].startswith("largest difference between parts: 1")
    assert main(["evaluate", "walls", str(path), "--split-x", "0", "--max-gap", "5"]) == 1
    assert "differ by 1" in capsys.readouterr().err
    assert main(["evaluate", "walls", str(path), "--split-x", "0", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["parts"]) == 2 and 11.3 < doc["largest_gap_deg"] < 12.7
    assert main(["evaluate", "walls", str(path), "--max-gap", "-1"]) == 2
    assert "--max-gap must be" in capsys.readouterr().err
    assert main(["evaluate", "walls", str(path), "--split-x", "nan"]) == 2
    err = capsys.readouterr().err
    assert "cuts must be finite" in err and len(err.strip().splitlines()) == 1
    assert main(["evaluate", "walls", str(tmp_path / "none.yaml")]) == 2
    assert "error: " in capsys.readouterr().err
