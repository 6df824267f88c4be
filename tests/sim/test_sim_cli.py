"""slamstop worlds / slamstop world show."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from slamstop.cli import main
from slamstop.sim import GENERATORS, PRESETS, make_world


def test_worlds_lists_every_preset_with_its_areas(capsys):
    assert main(["worlds", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == list(PRESETS) + list(GENERATORS)
    assert [r["kind"] for r in rows] == ["preset"] * len(PRESETS) + ["generator"] * len(GENERATORS)
    for r in rows[:len(PRESETS)]:
        w = make_world(r["name"], 0)
        assert r["free_m2"] == pytest.approx(np.count_nonzero(w.free) * 0.05**2, abs=0.01)
        assert r["reachable_m2"] <= r["free_m2"]
    assert main(["worlds"]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[0].startswith("bookstore") and text[len(PRESETS)].startswith("office     generated: office:size=")
    params = GENERATORS["office"].params
    assert len(text) == len(PRESETS) + 1 + len(params)
    for line, p in zip(text[len(PRESETS) + 1:], params, strict=True):
        assert line.split()[0] == f"{p.key}={p.default}"


def test_world_show_writes_a_png(tmp_path, capsys):
    out = tmp_path / "room.png"
    assert main(["world", "show", "room", "--out", str(out), "--seed", "2"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "wrote" in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir()] == ["room.png"]  # no temporary left


def test_world_show_a_yaml_map(tmp_path, data_file):
    yaml_path = data_file("maps", "aws_small_house", "map.yaml")
    out = tmp_path / "house.svg"
    assert main(["world", "show", str(yaml_path), "--out", str(out), "--noiseless"]) == 0
    assert out.read_text().lstrip().startswith("<?xml")


@pytest.mark.parametrize(
    "argv, match",
    [(["world", "show", "castle", "--out", "{d}/x.png"], "unknown world 'castle'"),
     (["world", "show", "room", "--out", "{d}/x.jpg"], "output must end in"),
     (["world", "show", "room", "--out", "{d}/missing/x.png"], "output folder does not exist"),
     (["world", "show", "room", "--seed", "-1", "--out", "{d}/x.png"], "seed"),
     (["world", "show", "{d}/none.yaml", "--out", "{d}/x.png"], "map YAML file not found"),
     (["worlds", "--seed", "-3"], "seed"),
     (["world", "show", "office:sise=40x30", "--out", "{d}/x.png"], r"unknown key 'sise'; did you mean 'size'\?"),
     (["world", "show", "office:size=4x3", "--out", "{d}/x.png"], r"each side must be a number in \[8, 200\]"),
     (["world", "show", "office", "--seed", "-2", "--out", "{d}/x.png"], "world seed must be an integer"),
     (["explore", "--world", "ofice:size=20x15", "--out", "{d}/run"], r"unknown generator 'ofice'; did you mean"),
     (["bench", "--world", "office:door=3", "--out", "{d}/b"], r"door must be in \[0.9, 2\] m")],
)
def test_errors_are_one_line_with_exit_2_and_no_file(tmp_path, capsys, argv, match):
    argv = [a.replace("{d}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("slamstop ")
    assert re.search(match, err)
    assert list(tmp_path.iterdir()) == []


def test_plot_functions_draw_on_the_given_axes():
    from matplotlib.figure import Figure

    from slamstop.sim import Laser
    from slamstop.sim.plot import plot_scan, plot_world

    world = make_world("room", 0)
    laser = Laser(beams=360, max_range=2.0)
    ranges = laser.scan(world, world.start)
    ax = Figure().subplots()
    assert plot_world(ax, world) is None
    assert ax.images[0].get_extent() == pytest.approx(list(world.extent))
    assert plot_scan(ax, laser, world.start, ranges) is None
    hits = ax.lines[-1].get_xydata()
    assert len(hits) == np.count_nonzero(ranges < 2.0) > 0
    np.testing.assert_allclose(np.hypot(*(hits - world.start[:2]).T), ranges[ranges < 2.0])
