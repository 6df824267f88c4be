"""Benchmark of the active graph-SLAM explorer; writes the "## Exploration" section of
docs/benchmarks.md:

    .venv/bin/python benchmarks/bench_explore.py --repeat 3 --write docs/benchmarks.md

Each run explores one world for ``--max-time`` simulated seconds (one process, one core, SLAM
included) and reports the ground-truth coverage of the observable area at the end, the
collisions, the simulated and wall times and the real-time factor. Ground truth is computed
once at the end, and the per-step coverage check behind "time to 85 %" is timed and
subtracted, so the wall time is the exploration's own. The process's CPU time
(``time.process_time``, user + system) is measured the same way: on a shared machine it is the
fairer measure of speed, and "CPU RTF" = simulated time / CPU time. With ``--repeat N`` every
run is made N times, in rounds, and the fastest is reported (the runs are deterministic and
must agree bit for bit): on a shared virtual machine the host's load only ever adds time.
``--jobs N`` runs in parallel, for quality sweeps over many seeds (the times are then not the
code's alone). Every process makes a 30 s warm-up run in the ``room`` world before its first
timed run, so that the numba kernels' compilation (once per checkout: the cache is on disk)
is not timed.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import platform
import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from slamstop.bench.run import run_exploration
from slamstop.config import RunConfig, apply_overrides
from slamstop.errors import ConfigError
from slamstop.sim import load_world

from _docs import git_commit, publish  # benchmarks/ is on sys.path when run as a script

SECTION = "## Exploration"
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "maps"
WORLDS = {
    "bookstore": "bookstore",
    "house": "house",
    "aws_bookstore": str(DATA / "aws_bookstore" / "map.yaml"),
    "aws_small_house": str(DATA / "aws_small_house" / "map.yaml"),
}


def _steal_s() -> float:
    """CPU time (s, all CPUs) the hypervisor gave to other guests so far (0 if unknown)."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


_WARM: list[bool] = []  # this process has made its warm-up run


def warm_up() -> None:
    """A 30 s exploration of the ``room`` world, once per process: compiles (or loads from the
    on-disk cache) every numba kernel outside the timed runs."""
    if not _WARM:
        run_exploration("room", seed=0, max_time=30.0, truth_every_step=False)
        _WARM.append(True)


def one(name: str, seed: int, utility: str, max_time: float, overrides: tuple[str, ...] = ()) -> dict:
    """One timed exploration; the table row's numbers (``overrides``: ``slam.KEY=VALUE`` and
    ``explore.KEY=VALUE`` settings)."""
    warm_up()
    world = load_world(WORLDS[name], seed)
    world.observable_mask(5.0, 0.2)  # truth cache outside the timed run
    t85: list[float] = []
    spent = [0.0, 0.0]

    def on_step(res, rec, t85=t85, spent=spent) -> None:
        # coverage after every step for the time to 85 %; its cost is subtracted below
        t, c = time.perf_counter(), time.process_time()
        if not t85 and res.truth()["coverage"] >= 0.85:
            t85.append(rec.time_s)
        spent[0] += time.perf_counter() - t
        spent[1] += time.process_time() - c

    c0, s0, w0 = time.process_time(), _steal_s(), time.perf_counter()
    cfg = apply_overrides(RunConfig(), list(overrides))
    res = run_exploration(world, seed=seed, max_time=max_time, config=replace(cfg.explore, utility=utility),
                          slam_config=cfg.slam, truth_every_step=False, on_step=on_step)
    cpu = time.process_time() - c0 - spent[1]
    steal = (_steal_s() - s0) / ((time.perf_counter() - w0) * (os.cpu_count() or 1))
    wall = res.wall_time_s - spent[0]
    truth = res.truth()
    g = res.agent.slam.graph
    return {"name": name, "seed": seed, "coverage": truth["coverage"], "ate": truth["ate_rmse_m"],
            "collisions": res.sim.collisions, "t85": f"{t85[0]:.0f}" if t85 else "never",
            "nodes": g.n_nodes, "closures": g.n_loop_closures, "false": truth["false_closures"],
            "sim": res.sim_time_s, "wall": wall,
            "cpu": cpu, "slam": res.agent.slam_seconds, "load": os.getloadavg()[0], "steal": steal}


def _one(args: tuple) -> dict:
    return one(*args)


_QUALITY = ("coverage", "ate", "collisions", "t85", "nodes", "closures", "false", "sim")


def best_of(runs: list[dict]) -> dict:
    """The fastest (least CPU time) of repeated runs of one job, with the spread of the CPU
    times; the runs are deterministic, so everything but the times must agree."""
    for r in runs[1:]:
        if any(r[k] != runs[0][k] for k in _QUALITY):
            raise SystemExit(f"repeated runs of {r['name']} seed {r['seed']} differ: not deterministic")
    best = dict(min(runs, key=lambda r: r["cpu"]))
    best["cpu_max"] = max(r["cpu"] for r in runs)
    return best


def _spread(r: dict) -> str:
    return f" (max {r['cpu_max']:.1f})" if r.get("cpu_max", r["cpu"]) > r["cpu"] else ""


def row(r: dict) -> str:
    return (f"| {r['name']} | {r['seed']} | {100 * r['coverage']:.1f} % | {r['t85']} | {r['collisions']} | "
            f"{r['nodes']} | {r['closures']} | {r['false']} | {r['ate']:.3f} | {r['sim']:.0f} | {r['wall']:.1f} | "
            f"{r['sim'] / r['wall']:.1f} | {r['cpu']:.1f}{_spread(r)} | {r['sim'] / r['cpu']:.1f} | "
            f"{100 * r['slam'] / r['wall']:.0f} % | {r['sim'] / max(r['wall'] - r['slam'], 1e-9):.0f} | "
            f"{r['load']:.1f} | "
            f"{100 * r['steal']:.0f} % |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, help="markdown file whose exploration section to (re)write")
    ap.add_argument("--section", default=SECTION, help=f"the section heading to write (default {SECTION!r})")
    ap.add_argument("--worlds", nargs="+", default=list(WORLDS), choices=list(WORLDS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--max-time", type=float, default=1200.0)
    ap.add_argument("--utility", default="per_metre", choices=("per_metre", "dopt"))
    ap.add_argument("--repeat", type=int, default=1,
                    help="run all jobs this many rounds and report each job's fastest run (timeit-style: "
                         "on a shared machine noise only adds time); the runs must agree bit for bit")
    ap.add_argument("--jobs", type=int, default=1,
                    help="runs in parallel (quality sweeps; the times are then those of a shared machine)")
    ap.add_argument("--set", nargs="+", default=[], metavar="slam.KEY=VALUE", dest="overrides",
                    help="SLAM or explorer settings of every run, e.g. slam.loop_search=adaptive "
                         "slam.local_map_nodes=20 explore.map_redraw=partial (the utility: --utility)")
    ap.add_argument("--no-compare", action="store_true",
                    help="skip the comparison with the paper's argmax-U ranking (seed 0 of each world)")
    args = ap.parse_args()
    if args.repeat < 1 or args.jobs < 1:
        ap.error("--repeat and --jobs must be >= 1")
    rows = ["| world | seed | coverage at end | time to 85 % (s) | collisions | nodes | loop closures "
            "| false closures | ATE (m) "
            "| sim time (s) | wall time (s) | RTF | CPU time (s) | CPU RTF | SLAM share of wall | RTF without SLAM "
            "| load | steal |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    names = []
    for name in args.worlds:
        spec = WORLDS[name]
        if spec.endswith(".yaml") and not Path(spec).exists():
            print(f"skip {name}: {spec} not found", file=sys.stderr)
            continue
        names.append(name)
    bad = [o for o in args.overrides if not o.startswith(("slam.", "explore.")) or o.startswith("explore.utility=")]
    if bad:
        ap.error(f"--set takes slam.KEY=VALUE and explore.KEY=VALUE settings only (the utility: --utility), "
                 f"not {', '.join(bad)}")
    try:
        apply_overrides(RunConfig(), args.overrides)
    except ConfigError as exc:
        ap.error(str(exc))
    jobs = [(name, seed, args.utility, args.max_time, tuple(args.overrides)) for name in names for seed in args.seeds]
    n_jobs = len(jobs)
    jobs = jobs * args.repeat  # in rounds: repeats minutes apart see different states of a shared host
    results = []
    if args.jobs > 1:
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            runs = list(pool.imap(_one, jobs))
    else:
        runs = []
        for job in jobs:
            runs.append(one(*job))
            print(row(runs[-1]), flush=True)
    for k in range(n_jobs):
        results.append(best_of(runs[k::n_jobs]))
        rows.append(row(results[-1]))
    compare = []
    if not args.no_compare and args.utility != "dopt":
        compare = ["", "The paper's ranking (argmax U, `--utility dopt`) on seed 0, same code:", "",
                   "| world | coverage at end | time to 85 % (s) | collisions |", "|---|---|---|---|"]
        for name in names:
            r = one(name, 0, "dopt", args.max_time, tuple(args.overrides))
            compare.append(f"| {name} | {100 * r['coverage']:.1f} % | {r['t85']} | {r['collisions']} |")
            print(compare[-1], flush=True)
    cov = np.array([r["coverage"] for r in results])
    rtf = np.array([r["sim"] / r["wall"] for r in results])
    cpu_rtf = np.array([r["sim"] / r["cpu"] for r in results])
    ate = np.array([r["ate"] for r in results])
    coll = sum(r["collisions"] for r in results)
    false = sum(r["false"] for r in results)
    head = [
        f"Command: `.venv/bin/python benchmarks/bench_explore.py {shlex.join(sys.argv[1:])}` "
        f"({platform.machine()}, Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}; "
        f"utility `{args.utility}`, {args.max_time:.0f} s simulated per run, "
        f"{'one process' if args.jobs == 1 else f'{args.jobs} processes in parallel'}).\n",
        "Targets (issue 5): coverage of the observable area >= 85 % within 1200 s, no collisions, "
        "real-time factor >= 50 for the whole exploration, SLAM included.\n",
    ]
    if len(results):
        head.append(f"Summary: coverage min {100 * cov.min():.1f} % / mean {100 * cov.mean():.1f} % "
                    f"({int(np.sum(cov >= 0.85))}/{len(cov)} runs >= 85 %), {coll} collisions in total, "
                    f"{false} false loop closures in total, "
                    f"ATE max {ate.max():.3f} m, wall RTF min {rtf.min():.1f} / mean {rtf.mean():.1f}, "
                    f"CPU RTF min {cpu_rtf.min():.1f} / mean {cpu_rtf.mean():.1f} (target 50 on one core, judged "
                    f"by CPU time: {'met' if cpu_rtf.min() >= 50 else f'missed by a factor {50 / cpu_rtf.min():.1f}'};"
                    f" by wall time: {'met' if rtf.min() >= 50 else f'missed by a factor {50 / rtf.min():.1f}'}).\n")
    head.append(
        "Columns: coverage = fraction of the world's observable cells known in the SLAM map "
        "(`slamstop.bench.metrics.coverage`); wall time = the exploration's own (the per-step coverage "
        "checks are timed and subtracted); CPU time = the process's user + system time, measured the same way; "
        "false closures = accepted loop closures whose relative pose errs by more than 0.2 m or 3° against "
        "the truth (`slamstop.bench.metrics.false_closures`); ATE = RMS "
        "error of the node positions vs truth at the end (start frame, no alignment); SLAM share = time in "
        "`GraphSlam.add_scan` (sequential and "
        "loop-closure scan matching, ISAM2); RTF without SLAM = simulated time / (wall time − SLAM time), "
        "i.e. simulator + mapping + explorer; with `--repeat N` all jobs run in N rounds and every row is "
        "the fastest of a job's N identical runs (the slowest CPU time in brackets); load = the machine's "
        "1-minute load average at the end of the "
        "run; steal = share of the machine's CPU time the hypervisor gave to other guests during the run "
        "(`/proc/stat`). The machine is a 2-CPU virtual machine on a shared host: a second busy process, "
        "or busy neighbours on the host (which need not show as steal), make the same run's CPU time "
        f"up to about 1.8x longer, so compare runs measured together. Code: commit {git_commit()}.\n")
    body = "\n".join(head + rows + compare)
    publish(body, args.write, args.section)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
