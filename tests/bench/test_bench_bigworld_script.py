"""benchmarks/bench_bigworld.py: bad options, the stage table's targets, the office floor."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from _scripts import load, script

SCRIPT = script("bench_bigworld")



def test_a_bad_time_exits_2_with_one_line() -> None:
    p = subprocess.run([sys.executable, str(SCRIPT), "--small-time", "-5"], capture_output=True, text=True)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines()[-1] == "bench_bigworld.py: error: --big-time and --small-time must be > 0 s"


def test_every_stage_names_an_existing_function() -> None:
    bb = load("bench_bigworld")
    targets = bb.stage_targets()
    assert {stage for stage, _, _ in targets} == set(bb.STAGES)
    assert set(bb.MAP_PLAN) <= set(bb.STAGES)
    bb.STAGES["bogus"] = [("slamstop.explore.maps", "no_such_function")]
    try:
        with pytest.raises(AttributeError, match="no_such_function does not exist"):
            bb.stage_targets()
    finally:
        del bb.STAGES["bogus"]


def test_the_scripts_office_floor_is_closed_connected_and_seeded() -> None:
    bb = load("bench_bigworld")
    w = bb.office_floor(seed=3)
    assert w.size == pytest.approx((54.1, 59.1))
    assert w.is_closed()
    assert w.reachable_free_area(0.2) > 0.99 * w.free_area  # every room has a door the robot fits through
    assert np.array_equal(bb.office_floor(seed=3).occupied, w.occupied)
    assert not np.array_equal(bb.office_floor(seed=4).occupied, w.occupied)


def test_fastest_of_keeps_the_least_cpu_time_and_refuses_differing_repeats() -> None:
    bb = load("bench_bigworld")
    run = {"which": "big", "steps_sha": "abc", "spent": {}}
    best = bb.fastest_of([dict(run, cpu=c) for c in (30.0, 21.5, 25.0)])
    assert best["cpu"] == 21.5 and best["cpu_max"] == 30.0 and bb._spread(best) == " (max 30.0)"
    with pytest.raises(SystemExit, match="repeated big runs differ: not deterministic"):
        bb.fastest_of([dict(run, cpu=1.0), dict(run, cpu=2.0, steps_sha="abd")])


def test_the_redraw_table_sums_the_events() -> None:
    bb = load("bench_bigworld")
    events = [{"nodes": 100, "redrawn": 30, "partial": 0.01, "whole": 0.03, "exact": True},
              {"nodes": 300, "redrawn": 70, "partial": 0.03, "whole": 0.09, "exact": False}]
    row = bb.redraw_rows(events)[-1]
    assert row == "| 2 | 400 | 100 (25 %) | 0.12 | 0.04 | 3.00x | 1 of 2 |"


def test_a_bad_map_redraw_exits_2_with_one_line() -> None:
    p = subprocess.run([sys.executable, str(SCRIPT), "--map-redraw", "tiles"], capture_output=True, text=True)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines()[-1] == ("bench_bigworld.py: error: argument --map-redraw: invalid choice: "
                                                 "'tiles' (choose from 'rebuild', 'partial', 'move')")


def test_the_map_plan_time_per_step_sums_the_map_plan_stages_only() -> None:
    bb = load("bench_bigworld")
    spent = dict.fromkeys(bb.STAGES, 0.0)
    spent.update({"SLAM front end": 5.0, "costmap": 0.3, "Dijkstra / A*": 0.5, "grid upkeep (integrate, rebuild)": 0.2})
    assert bb._map_plan_per_step({"spent": spent, "steps": 10}) == pytest.approx(100.0)  # (0.3 + 0.5 + 0.2) s / 10


def test_the_thirds_split_the_map_plan_time_by_the_steps_end() -> None:
    bb = load("bench_bigworld")
    # (step end time, map/plan CPU so far): 2 steps in the first third, none in the second, 1 after
    trace = [(10.0, 0.002), (30.0, 0.006), (95.0, 0.016)]
    assert bb._thirds(trace, 90.0) == pytest.approx([3.0, None, 10.0])  # type: ignore[list-item]
    assert bb._thirds_text({"thirds": [3.0, None, 10.0]}) == "3.0 / - / 10.0"


@pytest.mark.parametrize("arg, match", [
    ("slam.local_map_nodes=20", "--set takes explore.KEY=VALUE settings only"),
    ("explore.plan_horizon=-1", "plan_horizon"),
])
def test_a_bad_setting_exits_2_with_one_line(arg: str, match: str) -> None:
    p = subprocess.run([sys.executable, str(SCRIPT), "--set", arg], capture_output=True, text=True)
    assert p.returncode == 2 and match in p.stderr.strip().splitlines()[-1]


def test_a_bad_big_world_exits_2_with_one_line() -> None:
    p = subprocess.run([sys.executable, str(SCRIPT), "--big-world", "nosuch:world"], capture_output=True, text=True)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines()[-1].startswith("bench_bigworld.py: error: --big-world: bad world spec")


def test_the_big_world_is_the_spec_given() -> None:
    bb = load("bench_bigworld")
    w, made = bb.big_world(0, "office:size=20x15,seed=2")
    assert made == "`office:size=20x15,seed=2`" and w.size == pytest.approx((20.1, 15.1), abs=0.2)
