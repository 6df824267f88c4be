"""Benchmark of the active graph-SLAM explorer; writes the "## Exploration" section of
docs/benchmarks.md:

    .venv/bin/python benchmarks/bench_explore.py --write docs/benchmarks.md

Each run explores one world for ``--max-time`` simulated seconds (one process, one core, SLAM
included) and reports the ground-truth coverage of the observable area at the end, the
collisions, the simulated and wall times and the real-time factor. Ground truth is computed
once at the end, and the per-step coverage check behind "time to 85 %" is timed and
subtracted, so the wall time is the exploration's own.
"""

from __future__ import annotations

import argparse
import platform
import re
import sys
import time
from pathlib import Path

import numpy as np

from slamstop.bench.run import run_exploration
from slamstop.explore import ExploreConfig
from slamstop.sim import load_world

SECTION = "## Exploration"
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "maps"
WORLDS = {
    "bookstore": "bookstore",
    "house": "house",
    "aws_bookstore": str(DATA / "aws_bookstore" / "map.yaml"),
    "aws_small_house": str(DATA / "aws_small_house" / "map.yaml"),
}


def write_section(path: Path, body: str) -> None:
    text = path.read_text() if path.exists() else "# Benchmarks\n\nEvery table says the command that made it.\n"
    pattern = re.compile(rf"^{re.escape(SECTION)}\n.*?(?=^## |\Z)", re.S | re.M)
    block = f"{SECTION}\n\n{body.rstrip()}\n\n"
    text = pattern.sub(lambda _: block, text) if pattern.search(text) else text.rstrip() + "\n\n" + block
    path.write_text(text)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, help="markdown file whose exploration section to (re)write")
    ap.add_argument("--worlds", nargs="+", default=list(WORLDS), choices=list(WORLDS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--max-time", type=float, default=1200.0)
    ap.add_argument("--utility", default="per_metre", choices=("per_metre", "dopt"))
    args = ap.parse_args()
    cfg = ExploreConfig(utility=args.utility)
    rows = ["| world | seed | coverage at end | time to 85 % (s) | collisions | nodes | loop closures | sim time (s) | wall time (s) | RTF | SLAM share of wall | RTF without SLAM |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    results = []
    for name in args.worlds:
        spec = WORLDS[name]
        if spec.endswith(".yaml") and not Path(spec).exists():
            print(f"skip {name}: {spec} not found", file=sys.stderr)
            continue
        for seed in args.seeds:
            world = load_world(spec, seed)
            world.observable_mask(5.0, 0.2)  # truth cache outside the timed run
            t85: list[float] = []
            spent = [0.0]

            def on_step(res, rec, t85=t85, spent=spent) -> None:  # noqa: ANN001
                # coverage after every step for the time to 85 %; its cost is subtracted below
                t = time.perf_counter()
                if not t85 and res.truth()["coverage"] >= 0.85:
                    t85.append(rec.time_s)
                spent[0] += time.perf_counter() - t

            res = run_exploration(world, seed=seed, max_time=args.max_time, config=cfg,
                                  truth_every_step=False, on_step=on_step)
            truth = res.truth()
            wall = res.wall_time_s - spent[0]
            rtf = res.sim_time_s / wall
            results.append((name, seed, truth["coverage"], res.sim.collisions, res.sim_time_s, wall, rtf))
            reach = f"{t85[0]:.0f}" if t85 else "never"
            slam_s = res.agent.slam_seconds
            g = res.agent.slam.graph
            rows.append(f"| {name} | {seed} | {100 * truth['coverage']:.1f} % | {reach} | {res.sim.collisions} | "
                        f"{g.n_nodes} | {g.n_loop_closures} | {res.sim_time_s:.0f} | {wall:.1f} | {rtf:.1f} | "
                        f"{100 * slam_s / wall:.0f} % | {res.sim_time_s / max(wall - slam_s, 1e-9):.0f} |")
            print(rows[-1], flush=True)
    cov = np.array([r[2] for r in results])
    rtf = np.array([r[6] for r in results])
    coll = sum(r[3] for r in results)
    head = [
        "Command: `.venv/bin/python benchmarks/bench_explore.py --write docs/benchmarks.md` "
        f"({platform.machine()}, Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}; "
        f"utility `{args.utility}`, {args.max_time:.0f} s simulated per run, one process).\n",
        "Targets (issue 5): coverage of the observable area >= 85 % within 1200 s, no collisions, "
        "real-time factor >= 50 for the whole exploration, SLAM included.\n",
    ]
    if len(results):
        head.append(f"Summary: coverage min {100 * cov.min():.1f} % / mean {100 * cov.mean():.1f} % "
                    f"({int(np.sum(cov >= 0.85))}/{len(cov)} runs >= 85 %), {coll} collisions in total, "
                    f"RTF min {rtf.min():.1f} / mean {rtf.mean():.1f} (target 50: "
                    f"{'met' if rtf.min() >= 50 else f'missed by a factor {50 / rtf.min():.1f}'}).\n")
    body = "\n".join(head + rows)
    if args.write:
        write_section(args.write, body)
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
