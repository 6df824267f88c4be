"""benchmarks/bench_explore.py: bad options, and the fastest-of-N reduction."""

from __future__ import annotations

import subprocess
import sys

import pytest
from _scripts import load, script

SCRIPT = script("bench_explore")


@pytest.mark.parametrize("opt", [["--repeat", "0"], ["--jobs", "0"]])
def test_bad_counts_exit_2_with_one_line(opt: list[str]) -> None:
    p = subprocess.run([sys.executable, str(SCRIPT), *opt], capture_output=True, text=True)
    assert p.returncode == 2
    last = p.stderr.strip().splitlines()[-1]
    assert last == "bench_explore.py: error: --repeat and --jobs must be >= 1"



def test_best_of_keeps_the_fastest_run_and_the_slowest_time() -> None:
    be = load("bench_explore")
    run = {"name": "house", "seed": 0, "coverage": 0.98, "ate": 0.04, "collisions": 0, "t85": "500",
           "nodes": 900, "closures": 700, "false": 1, "sim": 1200.0, "wall": 20.0, "slam": 12.0, "load": 1.0,
           "steal": 0.0}
    runs = [dict(run, cpu=c) for c in (21.0, 17.5, 25.0)]
    best = be.best_of(runs)
    assert best["cpu"] == 17.5 and best["cpu_max"] == 25.0
    assert "(max 25.0)" in be.row(best) and "| 700 | 1 | 0.040 |" in be.row(best)
    with pytest.raises(SystemExit, match="differ: not deterministic"):
        be.best_of([dict(run, cpu=20.0), dict(run, cpu=19.0, nodes=901)])
    with pytest.raises(SystemExit, match="differ: not deterministic"):
        be.best_of([dict(run, cpu=20.0), dict(run, cpu=19.0, false=2)])


@pytest.mark.parametrize("setting, message", [
    ("sim.seed=3", "--set takes slam.KEY=VALUE and explore.KEY=VALUE settings only"),
    ("explore.utility=dopt", "(the utility: --utility), not explore.utility=dopt"),
    ("explore.map_redraw=tiles", "explore.map_redraw must be one of 'rebuild', 'partial', 'move', got 'tiles'"),
])
def test_bad_settings_exit_2_with_one_line(setting: str, message: str) -> None:
    p = subprocess.run([sys.executable, str(SCRIPT), "--set", setting], capture_output=True, text=True)
    assert p.returncode == 2
    assert message in p.stderr.strip().splitlines()[-1]


def test_one_run_passes_explorer_and_slam_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    be = load("bench_explore")
    seen = {}

    class Stop(Exception):
        pass

    def fake(world, **kw):
        seen.update(kw)
        raise Stop

    monkeypatch.setattr(be, "run_exploration", fake)
    monkeypatch.setattr(be, "_WARM", [True])  # warmed up: the first call is the timed run
    with pytest.raises(Stop):
        be.one("bookstore", 0, "dopt", 60.0, ("explore.map_redraw=partial", "slam.local_map_nodes=9"))
    assert seen["config"].map_redraw == "partial" and seen["config"].utility == "dopt"
    assert seen["slam_config"].local_map_nodes == 9


def test_the_warm_up_runs_once_per_process(monkeypatch) -> None:
    be = load("bench_explore")
    calls = []
    monkeypatch.setattr(be, "run_exploration", lambda *a, **k: calls.append((a, k)))
    monkeypatch.setattr(be, "_WARM", [])
    be.warm_up()
    be.warm_up()
    assert len(calls) == 1 and calls[0][0] == ("room",) and calls[0][1]["max_time"] == 30.0
