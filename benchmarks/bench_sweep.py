"""The same sweep with the local and the Ray executor, side by side: same files? how long?

    python benchmarks/bench_sweep.py [--world room bookstore] [--seeds 2] [--max-time 60] [--jobs 2]
                                     [--write docs/benchmarks.md]

Runs ``run_bench`` into two folders, ``--executor local --jobs N`` and ``--executor ray`` on a
local Ray with N CPUs (its start-up timed apart), compares every file byte for byte (JSON
without the wall-clock fields; SVGs, which hold the date, by name only), then times a resume
of the complete sweep (every run kept, tables rebuilt). Needs ``pip install 'slamstop[ray]'``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from slamstop.bench.executors import LocalExecutor, RayExecutor
from slamstop.bench.sweep import run_bench
from slamstop.config import RunConfig

from _docs import cpu_name, git_commit, publish

SECTION = "## Sweeps: local and Ray executors"
CLOCK = {"wall_time_s", "real_time_factor", "out_dir", "executor", "address"}


def _strip(doc: object) -> object:
    if isinstance(doc, dict):
        return {k: _strip(v) for k, v in doc.items() if k not in CLOCK}
    if isinstance(doc, list):
        return [_strip(v) for v in doc]
    return doc


def _tree(out: Path) -> dict[str, object]:
    files: dict[str, object] = {}
    for p in sorted(out.rglob("*")):
        if p.is_file():
            rel = p.relative_to(out).as_posix()
            files[rel] = (_strip(json.loads(p.read_text())) if p.suffix == ".json" else
                          "svg" if p.suffix == ".svg" else p.read_bytes())
    return files


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--world", nargs="+", default=["room", "bookstore"])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--max-time", type=float, default=60.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--write", type=Path, default=None)
    args = ap.parse_args()

    import ray

    cfg = RunConfig().with_values({"bench.worlds": args.world, "bench.seeds": args.seeds, "bench.jobs": args.jobs,
                                   "sim.max_time": args.max_time,
                                   "stopping.criteria": ["temporal:limit_s=30", "frontiers", "gamma"]})
    with tempfile.TemporaryDirectory() as tmp:
        local, remote = Path(tmp) / "local", Path(tmp) / "ray"
        t0 = time.perf_counter()
        with LocalExecutor(args.jobs) as ex:
            run_bench(cfg, local, executor=ex)
        t_local = time.perf_counter() - t0

        t0 = time.perf_counter()
        ray.init(num_cpus=args.jobs, include_dashboard=False, log_to_driver=False)
        t_start = time.perf_counter() - t0
        try:
            t0 = time.perf_counter()
            with RayExecutor() as ex:
                run_bench(cfg.with_values({"bench.executor": "ray"}), remote, executor=ex)
            t_ray = time.perf_counter() - t0
        finally:
            ray.shutdown()

        a, b = _tree(local), _tree(remote)
        same = [k for k in a if a[k] == b.get(k)]
        differ = sorted(set(a) ^ set(b) | {k for k in a if a[k] != b.get(k)})
        csv_same = (local / "results.csv").read_bytes() == (remote / "results.csv").read_bytes()

        t0 = time.perf_counter()
        with LocalExecutor(args.jobs) as ex:
            run_bench(cfg, local, executor=ex)
        t_resume = time.perf_counter() - t0

    n = len(args.world) * args.seeds
    body = (
        f"`python benchmarks/bench_sweep.py --world {' '.join(args.world)} --seeds {args.seeds} --max-time "
        f"{args.max_time:g} --jobs {args.jobs}` (commit `{git_commit()}`, {cpu_name()}, {args.jobs} CPUs for both "
        f"executors, a local Ray; the machine was shared with other jobs). {n} runs, each {args.max_time:g} s "
        "simulated, criteria `temporal:limit_s=30`, `frontiers`, `gamma`.\n\n"
        "| | wall time (s) | ratio to local |\n|---|---|---|\n"
        f"| `--executor local --jobs {args.jobs}` | {t_local:.1f} | 1.00 |\n"
        f"| `--executor ray` (runs; Ray already started) | {t_ray:.1f} | {t_ray / t_local:.2f} |\n"
        f"| Ray start-up (`ray.init`) | {t_start:.1f} | {t_start / t_local:.2f} |\n"
        f"| resume of the complete sweep (runs kept, tables rebuilt) | {t_resume:.1f} | {t_resume / t_local:.2f} |\n\n"
        f"`results.csv` identical: **{'yes' if csv_same else 'NO'}**; files compared: {len(a)} "
        f"({len(same)} identical{'' if not differ else ', differing: ' + ', '.join(differ[:5])}; `run.json` and "
        "`bench.json` without their wall-clock fields, SVGs by name only: matplotlib writes the date into them).\n"
    )
    publish(body, args.write, SECTION)


if __name__ == "__main__":
    main()
