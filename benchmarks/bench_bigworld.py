"""Benchmark of the explorer's cost per step on a big world; writes the "## Big worlds"
section of docs/benchmarks.md:

    .venv/bin/python benchmarks/bench_bigworld.py --write docs/benchmarks.md
    .venv/bin/python benchmarks/bench_bigworld.py --quick          # 600 s / 300 s, a smoke test
    .venv/bin/python benchmarks/bench_bigworld.py --set explore.plan_horizon=15 --big-world MAP.yaml

One exploration of a 54 x 59 m office floor (``--big-time``, default 3600 s simulated) and one
of the AWS bookstore (``--small-time``, default 1200 s; its whole exploration), side by side in
one run, each in its own child process after a 30 s warm-up run in the ``room`` world (numba
caches; one core, SLAM included; peak memory = the child's maximum resident set). With
``--baseline SRC`` the same two runs are made with the package in ``SRC`` (another checkout's
``src/``), for the stage times before and after and a check that the step records are
identical. With ``--repeat N`` every run is made N times, in rounds, and the fastest (least CPU
time) is reported: on a shared machine the host's load only adds time (in one round on this
2-CPU machine with a load of 9, the same SLAM code took 1.4x the CPU time of another round).
``--big-world`` takes any world (a generator spec or a map_server YAML), ``--set`` the explorer's
settings of the runs (not of the baseline's). The office floor is ``office:size=54x59,seed=0`` when the world
generator knows that spec, else the floor this script draws (rooms of 3.5-6 m on both sides
of four 2 m corridors and a spine, 0.9 m doors, boxes as clutter; nothing is written to disk).

The time of every stage is the CPU time (``time.process_time``) spent in the functions of that
stage, summed over the run (the functions are wrapped by this script; none of them calls
another wrapped one): per step = stage time / steps, per node = stage time / nodes. The real-time
factor is simulated time / the child's CPU time.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import platform
import resource
import shlex
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from slamstop.bench.run import run_exploration
from slamstop.errors import ConfigError
from slamstop.sim import World, load_world

from _docs import cpu_name, git_commit, publish  # benchmarks/ is on sys.path when run as a script

SECTION = "## Big worlds"
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "maps"
SMALL = DATA / "aws_bookstore" / "map.yaml"


def office_floor(width: float = 54.0, height: float = 59.0, seed: int = 0, res: float = 0.05) -> World:
    """A closed office floor: four 2 m corridors across, a 2 m spine along, rooms of 3.5-6 m
    on both sides of every corridor with one 0.9 m door each, and 1-3 boxes per room."""
    rng = np.random.default_rng(seed)
    nx, ny = int(round(width / res)), int(round(height / res))
    occ = np.ones((ny, nx), dtype=bool)

    def carve(x0: float, y0: float, x1: float, y1: float, value: bool = False) -> None:
        occ[int(round(y0 / res)):int(round(y1 / res)), int(round(x0 / res)):int(round(x1 / res))] = value

    wall = 0.15
    corridors = [6.0, 20.0, 34.0, 48.0]
    for y in corridors:
        carve(1.0, y, width - 1.0, y + 2.0)
    carve(26.0, 1.0, 28.0, height - 1.0)
    for y in corridors:
        for below in (True, False):
            ry0, ry1 = (y - 5.0, y - wall) if below else (y + 2.0 + wall, y + 7.0)
            ry0, ry1 = max(ry0, 1.0), min(ry1, height - 1.0)
            x = 1.0
            while x < width - 2.0:
                x1 = min(x + float(rng.uniform(3.5, 6.0)), width - 1.0)
                if x < 28.0 and x1 > 26.0:  # the spine
                    x = 28.0 + wall
                    continue
                carve(x, ry0, x1 - wall, ry1)
                dx = x + float(rng.uniform(0.5, max(0.6, x1 - x - 1.6)))
                if below:
                    carve(dx, ry1 - 0.01, dx + 0.9, y + 0.01)
                else:
                    carve(dx, y + 1.99, dx + 0.9, ry0 + 0.01)
                for _ in range(int(rng.integers(1, 4))):
                    bx = float(rng.uniform(x + 0.3, max(x + 0.4, x1 - 1.0)))
                    by = float(rng.uniform(ry0 + 0.3, max(ry0 + 0.4, ry1 - 1.0)))
                    bw, bh = float(rng.uniform(0.4, 1.0)), float(rng.uniform(0.4, 1.0))
                    if abs(bx - dx) > 1.2 or (by > ry0 + 1.5 and by + bh < ry1 - 1.5):  # not in a doorway
                        carve(bx, by, min(bx + bw, x1 - wall - 0.6), min(by + bh, ry1 - 0.6), True)
                x = x1
    return World(np.pad(occ, 1, constant_values=True), res, (-res, -res), (27.0, 30.0, 0.0), name="office")


def big_world(seed: int = 0, spec: str | None = None) -> tuple[World, str]:
    """The big world and how it was made: ``spec`` (a world name, generator spec or map YAML),
    or the 54 x 59 m office floor."""
    if spec:
        return load_world(spec, seed), f"`{spec}`"
    spec = f"office:size=54x59,seed={seed}"
    try:
        return load_world(spec, seed), f"`{spec}` (the world generator)"
    except ConfigError:
        return office_floor(seed=seed), f"this script's office floor (seed {seed})"


# the stages: (stage, module, attribute); a module attribute is replaced by a timed wrapper
STAGES: dict[str, list[tuple[str, str]]] = {
    "SLAM front end": [("slamstop.slam.frontend", "GraphSlam.add_scan")],
    "grid upkeep (integrate, rebuild)": [("slamstop.slam.mapkeeper", "MapKeeper.update")],
    "map view": [("slamstop.explore.mapper", "Mapper.view")],
    "costmap": [("slamstop.explore.planner", "costmap"), ("slamstop.explore.driver", "costmap")],
    "Dijkstra / A*": [("slamstop.explore.planner", "dijkstra"), ("slamstop.explore.driver", "reachable"),
                      ("slamstop.explore.driver", "astar"), ("slamstop.explore.recovery", "dijkstra"),
                      ("slamstop.explore.driver", "dijkstra?")],  # (a baseline's: the driver's fallback before)
    "frontiers (clusters, goals, count)": [("slamstop.explore.planner", "find_frontiers"),
                                           ("slamstop.explore.emitter", "count_frontiers")],
    "frontier seen? (per node)": [("slamstop.explore.driver", "frontier_near")],
    "path blocked? (per node)": [("slamstop.explore.driver", "Driver._blocked_ahead")],
    "paths + utility (choose)": [("slamstop.explore.planner", "Planner.choose")],
    "step record": [("slamstop.explore.emitter", "step_record")],
}
MAP_PLAN = ("grid upkeep (integrate, rebuild)", "map view", "costmap", "Dijkstra / A*",
            "frontiers (clusters, goals, count)", "frontier seen? (per node)", "path blocked? (per node)")


def stage_targets(strict: bool = True) -> list[tuple[str, Any, str]]:
    """``(stage, owner, name)`` of every wrapped function (an owner is a module or a class). A
    name ending in ``?`` is optional (a baseline's function, gone from this package), and so is
    every name with ``strict=False`` (a baseline package may lack this package's)."""
    import importlib

    out = []
    for stage, targets in STAGES.items():
        for module, attr in targets:
            optional = attr.endswith("?") or not strict
            owner: Any = importlib.import_module(module)
            *path, name = attr.rstrip("?").split(".")
            for p in path:
                owner = getattr(owner, p)
            if name not in owner.__dict__:
                if optional:
                    continue
                raise AttributeError(f"{module}.{attr} does not exist (the stage {stage!r} is out of date)")
            out.append((stage, owner, name))
    return out


def _instrument(spent: dict[str, float]) -> None:

    def timed(stage: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[stage] += time.process_time() - t
        return wrapper

    for stage in STAGES:
        spent[stage] = 0.0
    for stage, owner, name in stage_targets(strict=False):
        raw = owner.__dict__[name]
        if isinstance(raw, classmethod):
            setattr(owner, name, classmethod(timed(stage, raw.__func__)))
        elif isinstance(raw, property):
            setattr(owner, name, property(timed(stage, raw.fget)))
        else:
            setattr(owner, name, timed(stage, raw))


def _config(redraw: str | None, overrides: list[str] | None = None) -> Any:
    """The explorer's settings: the defaults (``None``), or the defaults with ``map_redraw=redraw``
    and the ``explore.KEY=VALUE`` ``overrides``."""
    if redraw is None and not overrides:
        return None  # (a baseline package may not know map_redraw)
    from slamstop.config import RunConfig, apply_overrides

    cfg = apply_overrides(RunConfig(), list(overrides or [])).explore
    return cfg if redraw is None else dataclasses.replace(cfg, map_redraw=redraw)


def one(which: str, max_time: float, seed: int, redraw: str | None = None,
        overrides: list[str] | None = None, world_spec: str | None = None) -> dict[str, Any]:
    """One timed exploration (in a child process: the peak memory is the process's)."""
    spent: dict[str, float] = {}
    _instrument(spent)
    run_exploration("room", seed=0, max_time=30.0, truth_every_step=False)  # numba: compile / load caches
    spent.update(dict.fromkeys(spent, 0.0))
    if which == "big":
        world, made = big_world(seed, world_spec)
    else:
        world, made = load_world(SMALL, seed), "AWS bookstore"
    trace: list[tuple[float, float]] = []  # (time, map/plan CPU so far) after every step

    def on_step(_res: Any, rec: Any) -> None:
        trace.append((rec.time_s, sum(spent[st] for st in MAP_PLAN)))

    c0 = time.process_time()
    res = run_exploration(world, seed=seed, max_time=max_time, config=_config(redraw, overrides),
                          truth_every_step=False, on_step=on_step)
    cpu = time.process_time() - c0
    truth = res.truth()
    agent = res.agent
    layers = getattr(agent.mapper, "layers", None)  # (None in a baseline without the layer cache)
    return {"which": which, "made": made, "world": world.name, "size": list(world.size), "sim": res.sim_time_s,
            "cpu": cpu, "steps": len(res.records), "nodes": agent.slam.n_nodes,
            "coverage": truth["coverage"], "grid": list(agent.grid.shape), "rebuilds": agent.mapper.keeper.n_rebuilds,
            "redrawn": getattr(agent.mapper.keeper, "n_redrawn", None),
            "windows": None if layers is None else layers.n_window, "full": None if layers is None else layers.n_full,
            "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, "spent": spent,
            "thirds": _thirds(trace, max_time),
            "steps_sha": hashlib.sha256("".join(json.dumps(r.to_dict(), sort_keys=True)
                                                for r in res.records).encode()).hexdigest()[:12]}


def _thirds(trace: list[tuple[float, float]], max_time: float) -> list[float | None]:
    """The map/plan stages' ms per step of the steps that ended in each third of the run
    (``None`` for a third without a step): a cost per step that grows with the explored area
    rises from third to third."""
    out: list[float | None] = []
    prev, k = 0.0, 0
    for i in range(3):
        end = max_time * (i + 1) / 3
        n, spent0 = 0, prev
        while k < len(trace) and (trace[k][0] <= end or i == 2):
            prev = trace[k][1]
            k += 1
            n += 1
        out.append(1000 * (prev - spent0) / n if n else None)
    return out


def redraw_events(max_time: float, seed: int, redraw: str = "partial",
                  overrides: list[str] | None = None, world_spec: str | None = None) -> dict[str, Any]:
    """The big-world run with ``map_redraw=redraw`` (``partial`` or ``move``), where every
    partial redraw or move of the grid (``MapKeeper._redraw_moved``) is timed next to a whole
    rebuild of the same state (every node at its current estimate, into a scratch grid of the
    same kind: what a rebuild does), and checked bit for bit against a rebuild at the drawn
    poses in the grid's own frame."""
    from slamstop.slam import OccupancyGrid
    from slamstop.slam.mapkeeper import MapKeeper

    events: list[dict[str, Any]] = []
    raw = MapKeeper._redraw_moved

    def timed(self: MapKeeper) -> None:
        n, before = len(self.built), self.n_redrawn
        t = time.process_time()
        raw(self)
        partial = time.process_time() - t
        r, h = self._scans(0, n)
        summed = getattr(self.grid, "summed", False)
        t = time.process_time()
        OccupancyGrid(resolution=self.grid.resolution, summed=summed).rebuild(self.slam.graph.poses[:n], r,
                                                                              self.angles, h)
        whole = time.process_time() - t
        ref = OccupancyGrid(resolution=self.grid.resolution, summed=summed)
        ref.origin, ref.log_odds = self.grid.origin.copy(), np.zeros_like(self.grid.log_odds)
        if summed:
            ref.sums = np.zeros_like(self.grid.sums)
        ref.integrate_many(self.built, r, self.angles, h)
        events.append({"nodes": n, "redrawn": self.n_redrawn - before, "partial": partial, "whole": whole,
                       "exact": bool(np.array_equal(ref.log_odds, self.grid.log_odds))})

    MapKeeper._redraw_moved = timed  # type: ignore[method-assign]
    run_exploration("room", seed=0, max_time=30.0, truth_every_step=False)
    events.clear()
    world, _ = big_world(seed, world_spec)
    run_exploration(world, seed=seed, max_time=max_time, config=_config(redraw, overrides), truth_every_step=False)
    return {"events": events}


def redraw_rows(events: list[dict[str, Any]]) -> list[str]:
    """The side-by-side table of :func:`redraw_events`."""
    n = sum(e["nodes"] for e in events)
    again = sum(e["redrawn"] for e in events)
    part, whole = sum(e["partial"] for e in events), sum(e["whole"] for e in events)
    exact = sum(e["exact"] for e in events)
    return ["| redraw events | nodes drawn by whole rebuilds | nodes drawn again | whole rebuilds, CPU (s) "
            "| partial redraws or moves, CPU (s) | speed-up | equal to a rebuild at the drawn poses |",
            "|---|---|---|---|---|---|---|",
            f"| {len(events)} | {n} | {again} ({100 * again / max(n, 1):.0f} %) | {whole:.2f} | {part:.2f} | "
            f"{whole / part if part > 0 else math.nan:.2f}x | {exact} of {len(events)} |"]


def run_child(which: str, max_time: float, seed: int, src: Path | None = None,
              redraw: str | None = None, overrides: list[str] | None = None,
              world_spec: str | None = None) -> dict[str, Any]:
    """:func:`one` in a fresh interpreter (with ``src`` first on its path: a baseline checkout)."""
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(src), env.get("PYTHONPATH", "")])
    p = subprocess.run([sys.executable, __file__, "--child", which, str(max_time), str(seed), redraw or "default",
                        "--child-set", json.dumps(overrides or []), "--child-world", world_spec or ""],
                       env=env,
                       capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"the {which} run failed:\n{p.stderr}")
    out: dict[str, Any] = json.loads(p.stdout.strip().splitlines()[-1])
    return out


def fastest_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The run with the least CPU time of repeats of one job (deterministic: the step records
    must agree), with the slowest CPU time as ``cpu_max``."""
    for r in runs[1:]:
        if r["steps_sha"] != runs[0]["steps_sha"]:
            raise SystemExit(f"repeated {r['which']} runs differ: not deterministic")
    best = dict(min(runs, key=lambda r: r["cpu"]))
    best["cpu_max"] = max(r["cpu"] for r in runs)
    return best


def _thirds_text(r: dict[str, Any]) -> str:
    return " / ".join("-" if v is None else f"{v:.1f}" for v in r.get("thirds") or [None] * 3)


def _spread(r: dict[str, Any]) -> str:
    return f" (max {r['cpu_max']:.1f})" if r.get("cpu_max", r["cpu"]) > r["cpu"] else ""


def _map_plan_per_step(run: dict[str, Any]) -> float:
    """The map/plan stages' CPU time per step of one run (ms)."""
    return 1000 * sum(run["spent"][st] for st in MAP_PLAN) / run["steps"]


def _stage_rows(runs: dict[str, dict[str, Any]]) -> tuple[list[str], dict[str, float], dict[str, float]]:
    """The table by stage (ms per step and per node) and the map/plan total per step and per
    node of each run."""
    keys = list(runs)
    head = "| stage | " + " | ".join(f"{k}: ms per step" for k in keys) + " | ratio big / small |" + \
        " | ".join(f" {k}: ms per node" for k in keys) + " |"
    rows = [head, "|---|" + "---|" * (2 * len(keys) + 1)]
    total = {k: 0.0 for k in keys}
    total_node = {k: 0.0 for k in keys}
    for stage in [*STAGES, "MAP/PLAN"]:
        if stage == "MAP/PLAN":
            spent = {k: sum(runs[k]["spent"][st] for st in MAP_PLAN) for k in keys}
            name = "**map/plan stages together**"
        else:
            spent = {k: runs[k]["spent"][stage] for k in keys}
            name = stage
        per_step = {k: 1000 * spent[k] / runs[k]["steps"] for k in keys}
        per_node = {k: 1000 * spent[k] / runs[k]["nodes"] for k in keys}
        if stage == "MAP/PLAN":
            total, total_node = per_step, per_node
        ratio = per_step["big"] / per_step["small"] if per_step["small"] > 0 else math.nan
        rows.append(f"| {name} | " + " | ".join(f"{per_step[k]:.1f}" for k in keys) + f" | {ratio:.2f} | "
                    + " | ".join(f"{per_node[k]:.2f}" for k in keys) + " |")
    return rows, total, total_node


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, help="markdown file whose big-world section to (re)write")
    ap.add_argument("--quick", action="store_true", help="600 s on the big world, 300 s on the small one")
    ap.add_argument("--big-time", type=float, default=3600.0)
    ap.add_argument("--small-time", type=float, default=1200.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=1,
                    help="make every run this many times, in rounds, and report the fastest of each (CPU time; "
                         "on a shared machine the host's load only adds time); the repeats must agree bit for bit")
    ap.add_argument("--baseline", type=Path, metavar="SRC",
                    help="also run the same two explorations with the package in SRC (the src/ folder of "
                         "another checkout, e.g. `git worktree add /tmp/base main`): stage times before/after")
    ap.add_argument("--map-redraw", choices=("rebuild", "partial", "move"),
                    help="explore.map_redraw of the runs (not of the baseline's; default: the package's default)")
    ap.add_argument("--set", dest="overrides", nargs="+", default=[], metavar="explore.KEY=VALUE",
                    help="explorer settings of the runs (not of the baseline's), e.g. explore.plan_horizon=15")
    ap.add_argument("--child", nargs=4, metavar=("WHICH", "TIME", "SEED", "REDRAW"), help=argparse.SUPPRESS)
    ap.add_argument("--big-world", metavar="SPEC_OR_YAML",
                    help="the big world: a generator spec or a map_server YAML (default: office:size=54x59,seed=SEED)")
    ap.add_argument("--child-set", default="[]", help=argparse.SUPPRESS)
    ap.add_argument("--child-world", default="", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        which, t_child, seed_child = args.child[0], float(args.child[1]), int(args.child[2])
        redraw = None if args.child[3] == "default" else args.child[3]
        sets, spec = json.loads(args.child_set), args.child_world or None
        print(json.dumps(redraw_events(t_child, seed_child, redraw, sets, spec) if which == "redraw"
                         else one(which, t_child, seed_child, redraw, sets, spec)))
        return 0
    if args.big_world:
        try:
            big_world(args.seed, args.big_world)
        except ConfigError as e:
            ap.error(f"--big-world: {e}")
    bad = [o for o in args.overrides if not o.startswith("explore.") or "=" not in o]
    if bad:
        ap.error(f"--set takes explore.KEY=VALUE settings only, got {bad}")
    try:
        _config(None, args.overrides)
    except ConfigError as e:
        ap.error(str(e))
    if args.quick:
        args.big_time, args.small_time = 600.0, 300.0
    if not (args.big_time > 0 and args.small_time > 0):
        ap.error("--big-time and --small-time must be > 0 s")
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    if args.baseline is not None and not (args.baseline / "slamstop").is_dir():
        ap.error(f"--baseline {args.baseline}: no slamstop package there")
    if not SMALL.exists():
        print(f"skip: {SMALL} not found (the AWS bookstore is the small-map reference)", file=sys.stderr)
        return 0
    jobs = [("big", args.big_time, None), ("small", args.small_time, None)]
    if args.baseline is not None:
        jobs += [("big", args.big_time, args.baseline), ("small", args.small_time, args.baseline)]
    done: dict[tuple[str, Path | None], list[dict[str, Any]]] = {(w, src): [] for w, _, src in jobs}
    for _ in range(args.repeat):  # in rounds: repeats minutes apart see different states of a shared host
        for which, max_time, src in jobs:
            redraw = args.map_redraw if src is None else None
            done[(which, src)].append(run_child(which, max_time, args.seed, src, redraw,
                                                None if src is not None else args.overrides, args.big_world))
    fastest = {key: fastest_of(group) for key, group in done.items()}
    runs = {"big": fastest[("big", None)], "small": fastest[("small", None)]}
    base: dict[str, dict[str, Any]] = {}
    if args.baseline is not None:
        base = {"big": fastest[("big", args.baseline)], "small": fastest[("small", args.baseline)]}
    rows, total, total_node = _stage_rows(runs)
    # the ratio of each round's pair (big and small run one after the other): the fastest-of rows
    # above may pair runs of different rounds, and a round's host speed moves both of its runs
    paired = sorted(_map_plan_per_step(b) / _map_plan_per_step(s)
                    for b, s in zip(done[("big", None)], done[("small", None)], strict=True))
    median = float(np.median(paired))
    events = run_child("redraw", args.big_time, args.seed,
                       redraw="move" if args.map_redraw in (None, "rebuild") else args.map_redraw,
                       overrides=args.overrides, world_spec=args.big_world)["events"]
    table = ["| run | world | simulated (s) | CPU (s) | CPU RTF | steps | nodes | coverage | grid cells | "
             "grid redraws (nodes drawn again) | clearance windows / whole | peak RSS (MB) | "
             "map/plan ms per step, by third of the run |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, group in (("", runs), ("baseline ", base)):
        for r in group.values():
            lay = "-" if r["windows"] is None else f"{r['windows']} / {r['full']}"
            redrawn = "" if r.get("redrawn") is None else f" ({r['redrawn']})"
            table.append(f"| {label}{r['which']} | {r['made']}, {r['size'][0]:.0f} x {r['size'][1]:.0f} m | "
                         f"{r['sim']:.0f} | {r['cpu']:.1f}{_spread(r)} | {r['sim'] / r['cpu']:.1f} | {r['steps']} | "
                         f"{r['nodes']} | "
                         f"{100 * r['coverage']:.1f} % | {r['grid'][0]} x {r['grid'][1]} | {r['rebuilds']}{redrawn} | "
                         f"{lay} | {r['rss_mb']:.0f} | {_thirds_text(r)} |")
    rtf_b, rtf_s = runs["big"]["sim"] / runs["big"]["cpu"], runs["small"]["sim"] / runs["small"]["cpu"]
    peak = max(r["rss_mb"] for r in runs.values())
    ratio = total["big"] / total["small"]
    verdict = [
        f"RTF >= 50 on the big world: {'met' if rtf_b >= 50 else 'missed'} ({rtf_b:.1f}); within 1.5x of the "
        f"small map's: {'met' if rtf_s / rtf_b <= 1.5 else 'missed'} (small / big = {rtf_s / rtf_b:.2f}); "
        f"peak memory <= 1 GB: {'met' if peak <= 1024 else 'missed'} ({peak:.0f} MB); "
        f"map/plan stages per step within 2x: {'met' if median <= 2 else 'missed'} (the rounds' pairs: "
        f"{', '.join(f'{r:.2f}x' for r in paired)}, median {median:.2f}x; the fastest runs above: {ratio:.2f}x; "
        f"per node {total_node['big'] / total_node['small']:.2f}x, with "
        f"{runs['big']['nodes'] / runs['big']['steps']:.1f} against "
        f"{runs['small']['nodes'] / runs['small']['steps']:.1f} nodes per step)."]
    before: list[str] = []
    if base:
        same = all(base[k]["steps_sha"] == runs[k]["steps_sha"] for k in runs)
        brows, btotal, _ = _stage_rows(base)
        before = ["", f"Baseline (`--baseline {args.baseline}`, the same runs with that package): step records "
                  f"{'identical' if same else 'DIFFERENT'} (sha256 of the records), map/plan stages per step "
                  f"{btotal['big']:.1f} / {btotal['small']:.1f} ms (big / small, ratio "
                  f"{btotal['big'] / btotal['small']:.2f}); now {total['big']:.1f} / {total['small']:.1f} ms "
                  f"({btotal['big'] / total['big']:.2f}x / {btotal['small'] / total['small']:.2f}x faster).", "",
                  *brows]
    body = "\n".join([
        f"Command: `.venv/bin/python benchmarks/bench_bigworld.py {shlex.join(sys.argv[1:])}` "
        f"(commit {git_commit()}, {cpu_name()}, Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}; "
        f"each run in its own process, one after the other, {args.repeat} round(s), the fastest of each "
        f"reported (its CPU time; the slowest in brackets); seed {args.seed}, default settings"
        f"{'' if args.map_redraw is None else f', explore.map_redraw={args.map_redraw} (not the baseline)'}"
        f"{''.join(f', {o}' for o in args.overrides)}{' (not the baseline)' if args.overrides and base else ''}).",
        "",
        "Targets (issue 15): CPU real-time factor >= 50 on a ~54 x 59 m map over 3600 s and within 1.5x of "
        "the small map's; peak memory <= 1 GB; the map/plan stages' time per step within 2x of the same "
        "stages on the AWS bookstore.", "",
        *table, "", *rows, "", *verdict, *before, "",
        f"The grid's {'partial redraws' if args.map_redraw == 'partial' else 'moves'} of the big run, each timed next "
        "to a whole rebuild of the same state "
        "(the keeper's way before; one more run of the big world, same seed), and compared with a rebuild at "
        "the drawn poses:", "", *redraw_rows(events), "",
        "Stage times are CPU times of the stage's functions summed over the run (wrapped by the script), "
        "divided by the run's steps (and nodes); \"map/plan stages\" = grid upkeep, map view, costmap, "
        "Dijkstra / A*, frontiers and the two per-node checks (not SLAM, not the candidates' utility, "
        "whose cost grows with the graph, not the map). Peak RSS = the child process's maximum resident set.",
    ])
    publish(body, args.write, SECTION)
    return 0


if __name__ == "__main__":
    sys.exit(main())
