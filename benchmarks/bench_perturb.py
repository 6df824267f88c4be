"""How fragile a real log's map is: the same SLAM on the log with a small random part of its
returns dropped, run after run, and the wall directions of the map's parts each time
(docs/slam.md, "Sixteenth round").

    .venv/bin/python benchmarks/bench_perturb.py LOG [--runs 9] [--drop 0.01] [--max-range 40]
        [--split-x X ...] [--split-y Y ...] [--set KEY=VALUE ...] [--jobs 1] [--out DIR]

Run k (k = 1 .. runs) drops each return with probability ``--drop`` (seeded by k; a dropped
beam becomes a max-range reading), runs ``slamstop slam``'s pipeline (the ``logs`` preset and
``--set``) and measures the dominant wall direction of each part of the map
(:func:`slamstop.slam.wall_directions`, cut at ``--split-x`` / ``--split-y``); run 0 is the log
as it is. Prints one row per run (closures, the largest gap between parts, each part's
direction) as a markdown table; ``--out`` keeps each run's folder. A map that is consistent
only for some draws shows here as a gap that comes and goes (fr079's east wing: 12 degrees in
2 of 9 runs with 1 % dropped, session 20).

The gap alone can miss a broken map: when a rotated copy of the building dominates every part
(a doubled map, fr079 in session 21), the parts agree with each other. So each perturbed run is
also compared with run 0: the largest turn of a part against the same part of run 0, and the
known (free or occupied) area against run 0's. A doubled map shows as a turn of tens of degrees
and a larger area. (A dropped return is a max-range reading, which clears the cells behind the
wall it missed: on fr079 a perturbed map is about 11 % larger than run 0 by itself, on
mit-csail 1 %.)
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import tempfile
import time
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from slamstop.config import resolve_config
from slamstop.io.carmen import CarmenLog, read_carmen
from slamstop.io.mapserver import read_map_yaml
from slamstop.slam import WallDirection, direction_gap, largest_gap, wall_directions
from slamstop.slam.pipeline import slam_to_dir


def perturbed(log: CarmenLog, drop: float, seed: int) -> CarmenLog:
    """``log`` with each return dropped with probability ``drop`` (a max-range reading)."""
    if drop <= 0:
        return log
    lost = (np.random.default_rng(seed).random(log.hits.shape) < drop) & log.hits
    ranges = log.ranges.copy()
    ranges[lost] = log.max_range
    return dataclasses.replace(log, ranges=ranges, hits=log.hits & ~lost)


def turn_from(parts: list[WallDirection], reference: list[WallDirection]) -> float | None:
    """The largest :func:`direction_gap` between a part and the same part of ``reference``
    (parts in the same order, the same cuts); None when no part has a direction in both."""
    if len(parts) != len(reference):
        raise ValueError(f"{len(parts)} parts against {len(reference)} in the reference")
    gaps = [direction_gap(a.direction_deg, b.direction_deg) for a, b in zip(parts, reference, strict=True)
            if a.direction_deg is not None and b.direction_deg is not None]
    return max(gaps) if gaps else None


_LOGS: dict[tuple[str, float], CarmenLog] = {}


def one_run(log_path: str, max_range: float, overrides: list[str], drop: float, k: int, out: str,
            split_x: list[float], split_y: list[float]) -> tuple[int, int, list[WallDirection], float, float]:
    """Run k (k = 0: the log as it is): ``(k, closures, parts, known area m², seconds)``. The log
    is read once per process."""
    t0 = time.perf_counter()
    cfg = resolve_config(config_file=None, preset="logs", flags={"slam.max_range": max_range}, overrides=overrides)
    key = (log_path, cfg.slam.max_range)
    if key not in _LOGS:
        _LOGS[key] = read_carmen(log_path, max_range=cfg.slam.max_range)
    result, _ = slam_to_dir(perturbed(_LOGS[key], drop if k else 0.0, k), Path(out), cfg.slam,
                            step_distance=cfg.stopping.step_distance)
    m = read_map_yaml(Path(out) / "map.yaml")
    parts = wall_directions(m.occupied, m.resolution, m.origin, x_cuts=split_x, y_cuts=split_y)
    area = float(np.count_nonzero(~m.unknown)) * m.resolution**2
    return k, result.loop_closures, parts, area, time.perf_counter() - t0


def row(k: int, closures: int, parts: list[WallDirection], area: float, seconds: float,
        ref: list[WallDirection], ref_area: float) -> str:
    """One markdown row of the table (``ref``, ``ref_area``: run 0's)."""
    gap, turn = largest_gap(parts), turn_from(parts, ref)
    dirs = ", ".join("-" if q.direction_deg is None else f"{q.direction_deg:.1f}" for q in parts)
    return (f"| {k if k else '0 (as logged)'} | {closures} | {'-' if gap is None else f'{gap:.1f}'} | {dirs} | "
            f"{'-' if turn is None else f'{turn:.1f}'} | {area:.0f} ({area / ref_area:.2f}) | {seconds:.0f} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("log", help="CARMEN log (e.g. ../shared/data/logs/fr079.clf.bz2)")
    p.add_argument("--runs", type=int, default=9, help="perturbed runs (besides the log as it is)")
    p.add_argument("--drop", type=float, default=0.01, help="probability that a return is dropped")
    p.add_argument("--max-range", type=float, default=40.0)
    p.add_argument("--split-x", type=float, nargs="*", default=[])
    p.add_argument("--split-y", type=float, nargs="*", default=[])
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--jobs", type=int, default=1, help="runs side by side (processes; the times are then not alone)")
    p.add_argument("--out", help="keep each run's folder here (default: a temporary folder)")
    args = p.parse_args()
    if not 0 <= args.drop < 1 or args.runs < 0 or args.jobs < 1:
        p.error("--drop must be in [0, 1), --runs >= 0 and --jobs >= 1")
    if not Path(args.log).is_file():
        p.error(f"no such log: {args.log}")
    # the settings are checked here, before any run (a bad --set: one error, not one per run)
    resolve_config(config_file=None, preset="logs", flags={"slam.max_range": args.max_range}, overrides=args.overrides)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out or tmp)
        print(f"{Path(args.log).name}, {args.drop:.1%} of the returns dropped, cuts x {args.split_x} y {args.split_y}"
              f"{', ' + ' '.join(args.overrides) if args.overrides else ''}\n")
        print("| run | closures | largest gap (deg) | part directions (deg mod 90) | turn from run 0 (deg) "
              "| known area (m², vs run 0) | s |")
        print("|---|---|---|---|---|---|---|", flush=True)
        jobs = [(str(args.log), args.max_range, args.overrides, args.drop, k, str(root / f"run_{k}"),
                 args.split_x, args.split_y) for k in range(args.runs + 1)]
        if args.jobs == 1:
            results: Iterable[tuple[int, int, list[WallDirection], float, float]] = (one_run(*j) for j in jobs)
            _print_rows(results)
            return
        with ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            _print_rows(pool.map(one_run, *zip(*jobs, strict=True)))


def _print_rows(results: Iterable[tuple[int, int, list[WallDirection], float, float]]) -> None:
    """The rows in run order (run 0 first: the reference of the others)."""
    ref: list[WallDirection] = []
    ref_area = 0.0
    for k, closures, parts, area, seconds in results:
        if k == 0:
            ref, ref_area = parts, area
        print(row(k, closures, parts, area, seconds, ref, ref_area), flush=True)


if __name__ == "__main__":
    main()
