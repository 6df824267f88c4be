"""How fragile a real log's map is: the same SLAM on the log with a small random part of its
returns dropped, run after run, and the wall directions of the map's parts each time
(docs/slam.md, "Sixteenth round").

    .venv/bin/python benchmarks/bench_perturb.py LOG [--runs 9] [--first 1] [--drop 0.01] [--turn 0]
        [--max-range 40] [--split-x X ...] [--split-y Y ...] [--set KEY=VALUE ...] [--jobs 1]
        [--broken 1.0] [--reference TRAJ.tum] [--out DIR]

Run k (k = first .. first + runs - 1; ``--first`` draws other runs than the last call's) drops
each return with probability ``--drop`` (seeded by k; a dropped beam becomes a max-range
reading), runs ``slamstop slam``'s pipeline (the ``logs`` preset and ``--set``) and measures
the dominant wall direction of each part of the map (:func:`slamstop.slam.wall_directions`, cut
at ``--split-x`` / ``--split-y``); run 0 is the log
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

``--turn DEG`` adds drift: each odometry step's heading gets ``DEG`` degrees per metre driven
more (run k: to the left for odd k, to the right for even k), so the odometry reaches a place
it revisits metres off, as a worse robot's would; "odometry off by" is the largest distance
between the drifted odometry and the logged one. (The drift has no random part: without
``--drop``, runs k and k + 2 are the same run.) Each perturbed run is also held against run 0
by relations in the manner of Kümmerle et al. 2009 (:func:`slamstop.io.relations.relation_error`)
taken from run 0's trajectory: one from every 10th scan to the scan 10 later (local), and up to
1000 loop relations between scans with at least 10 m of driving between them whose run-0
positions are within 3 m of each other (a random choice, seeded); their mean and largest
translational error are printed.
A revisit that the drift keeps from being closed shows as a loop relation metres off.

The last line counts the broken runs: those with a loop relation more than ``--broken`` m off
run 0's (a doubled or bent map; fr079's outcome is a draw, so a change is judged by the broken
fraction over many runs, docs/slam.md "Nineteenth round"). ``--reference TRAJ.tum`` takes the
relations from that trajectory instead of run 0's, and holds run 0 against it too: variants of
the code are then judged against one map (e.g. the default code's as-logged run, ``slamstop
slam LOG --out DIR --max-range 40``), not each against its own run 0.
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
from slamstop.errors import SlamstopError
from slamstop.graph.se2 import between, wrap_angle
from slamstop.io.carmen import CarmenLog, read_carmen
from slamstop.io.mapserver import read_map_yaml
from slamstop.io.relations import RelationError, Relations, relation_error
from slamstop.io.tum import read_tum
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


def drifted(log: CarmenLog, turn_deg_per_m: float) -> CarmenLog:
    """``log`` with ``turn_deg_per_m`` degrees of heading added to each odometry step per metre
    it drives (negative: to the right); the first pose is kept."""
    if turn_deg_per_m == 0:
        return log
    o = log.odometry
    step = between(o[:-1], o[1:])  # each step in the frame of the pose before it
    dtheta = step[:, 2] + np.radians(turn_deg_per_m) * np.hypot(step[:, 0], step[:, 1])
    theta = o[0, 2] + np.concatenate([[0.0], np.cumsum(dtheta)])
    c, s = np.cos(theta[:-1]), np.sin(theta[:-1])
    moves = np.column_stack([c * step[:, 0] - s * step[:, 1], s * step[:, 0] + c * step[:, 1]])
    xy = o[0, :2] + np.vstack([np.zeros((1, 2)), np.cumsum(moves, axis=0)])
    return dataclasses.replace(log, odometry=np.column_stack([xy, wrap_angle(theta)]))


def reference_relations(t: np.ndarray, poses: np.ndarray, *, local_step: int = 10, loop_driven: float = 10.0,
                        loop_radius: float = 3.0, max_loop: int = 1000, seed: int = 0) -> tuple[Relations, int]:
    """Relations taken from a reference trajectory (see the module docstring): the local ones
    first, then the loop ones; returns them and how many are local."""
    i = np.arange(0, len(t) - local_step, local_step)
    j = i + local_step
    every = np.arange(0, len(t), max(1, -(-len(t) // 3000)))  # the loop pairs among <= 3000 scans
    a, b = (every[k] for k in np.triu_indices(len(every), k=1))
    driven = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))])
    near = (driven[b] - driven[a] >= loop_driven) & (np.hypot(*(poses[b, :2] - poses[a, :2]).T) <= loop_radius)
    loops = np.column_stack([a[near], b[near]])
    if len(loops) > max_loop:
        loops = loops[np.sort(np.random.default_rng(seed).choice(len(loops), max_loop, replace=False))]
    first = np.concatenate([i, loops[:, 0]])
    second = np.concatenate([j, loops[:, 1]])
    return Relations(t[first], t[second], between(poses[first], poses[second])), len(i)


def turn_from(parts: list[WallDirection], reference: list[WallDirection]) -> float | None:
    """The largest :func:`direction_gap` between a part and the same part of ``reference``
    (parts in the same order, the same cuts); None when no part has a direction in both."""
    if len(parts) != len(reference):
        raise ValueError(f"{len(parts)} parts against {len(reference)} in the reference")
    gaps = [direction_gap(a.direction_deg, b.direction_deg) for a, b in zip(parts, reference, strict=True)
            if a.direction_deg is not None and b.direction_deg is not None]
    return max(gaps) if gaps else None


_LOGS: dict[tuple[str, float], CarmenLog] = {}


@dataclasses.dataclass(frozen=True)
class Run:
    """One run's numbers (k = 0: the log as it is)."""

    k: int
    closures: int
    parts: list[WallDirection]
    area: float  # known (free or occupied) area, m²
    odometry_off: float  # largest distance between the drifted odometry and the logged one, m
    folder: str
    seconds: float


def one_run(log_path: str, max_range: float, overrides: list[str], drop: float, turn: float, k: int, out: str,
            split_x: list[float], split_y: list[float]) -> Run:
    """Run k (k = 0: the log as it is; else ``drop`` with seed k and ``turn`` to the left for
    odd k, to the right for even k). The log is read once per process."""
    t0 = time.perf_counter()
    cfg = resolve_config(config_file=None, preset="logs", flags={"slam.max_range": max_range}, overrides=overrides)
    key = (log_path, cfg.slam.max_range)
    if key not in _LOGS:
        _LOGS[key] = read_carmen(log_path, max_range=cfg.slam.max_range)
    log = _LOGS[key]
    changed = drifted(perturbed(log, drop, k), turn if k % 2 else -turn) if k else log
    result, _ = slam_to_dir(changed, Path(out), cfg.slam, step_distance=cfg.stopping.step_distance)
    m = read_map_yaml(Path(out) / "map.yaml")
    parts = wall_directions(m.occupied, m.resolution, m.origin, x_cuts=split_x, y_cuts=split_y)
    area = float(np.count_nonzero(~m.unknown)) * m.resolution**2
    off = float(np.max(np.hypot(*(changed.odometry[:, :2] - log.odometry[:, :2]).T)))
    return Run(k, result.loop_closures, parts, area, off, out, time.perf_counter() - t0)


def against_run_0(run: Run, relations: tuple[Relations, int]) -> tuple[RelationError | None, RelationError | None]:
    """The errors of ``run``'s trajectory on run 0's local and loop relations (None: there are none)."""
    rel, n_local = relations
    t, poses = read_tum(Path(run.folder) / "trajectory.tum")
    out: list[RelationError | None] = []
    for part in (slice(0, n_local), slice(n_local, None)):
        some = Relations(rel.t1[part], rel.t2[part], rel.motion[part])
        out.append(relation_error(t, poses, some) if len(some.t1) else None)
    return out[0], out[1]


def _text(e: RelationError | None) -> str:
    return "-" if e is None else f"{e.trans_mean:.3f} / {e.trans_max:.2f}"


def row(run: Run, ref: Run, errors: tuple[RelationError | None, RelationError | None] | None) -> str:
    """One markdown row of the table (``ref``: run 0; ``errors``: :func:`against_run_0`, None for run 0)."""
    gap, turn = largest_gap(run.parts), turn_from(run.parts, ref.parts)
    dirs = ", ".join("-" if q.direction_deg is None else f"{q.direction_deg:.1f}" for q in run.parts)
    local, loops = ("-", "-") if errors is None else (_text(errors[0]), _text(errors[1]))
    return (f"| {run.k if run.k else '0 (as logged)'} | {run.closures} | {'-' if gap is None else f'{gap:.1f}'} | "
            f"{dirs} | {'-' if turn is None else f'{turn:.1f}'} | {run.area:.0f} ({run.area / ref.area:.2f}) | "
            f"{run.odometry_off:.1f} | {local} | {loops} | {run.seconds:.0f} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("log", help="CARMEN log (e.g. ../shared/data/logs/fr079.clf.bz2)")
    p.add_argument("--runs", type=int, default=9, help="perturbed runs (besides the log as it is)")
    p.add_argument("--first", type=int, default=1, help="the first perturbed run's number (its seed)")
    p.add_argument("--drop", type=float, default=0.01, help="probability that a return is dropped")
    p.add_argument("--turn", type=float, default=0.0, metavar="DEG",
                   help="odometry drift: degrees of heading added per metre driven (alternating sides)")
    p.add_argument("--max-range", type=float, default=40.0)
    p.add_argument("--split-x", type=float, nargs="*", default=[])
    p.add_argument("--split-y", type=float, nargs="*", default=[])
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--jobs", type=int, default=1, help="runs side by side (processes; the times are then not alone)")
    p.add_argument("--broken", type=float, default=1.0, metavar="M",
                   help="a run is broken when a loop relation is more than M metres off run 0's")
    p.add_argument("--reference", help="TUM trajectory to take the relations from (default: run 0's)")
    p.add_argument("--out", help="keep each run's folder here (default: a temporary folder)")
    args = p.parse_args()
    if not 0 <= args.drop < 1 or args.runs < 0 or args.jobs < 1 or not np.isfinite(args.turn):
        p.error("--drop must be in [0, 1), --runs >= 0, --jobs >= 1 and --turn finite")
    if args.first < 1 or not (np.isfinite(args.broken) and args.broken >= 0):
        p.error("--first must be >= 1 and --broken a finite number >= 0")
    if not Path(args.log).is_file():
        p.error(f"no such log: {args.log}")
    reference = None
    if args.reference is not None:
        try:
            reference = reference_relations(*read_tum(args.reference))
        except (OSError, SlamstopError) as e:
            p.error(f"--reference {args.reference}: {e}")
    # the settings are checked here, before any run (a bad --set: one error, not one per run)
    resolve_config(config_file=None, preset="logs", flags={"slam.max_range": args.max_range}, overrides=args.overrides)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out or tmp)
        print(f"{Path(args.log).name}, {args.drop:.1%} of the returns dropped, odometry drift {args.turn:g} deg/m, "
              f"cuts x {args.split_x} y {args.split_y}{', ' + ' '.join(args.overrides) if args.overrides else ''}\n")
        print("| run | closures | largest gap (deg) | part directions (deg mod 90) | turn from run 0 (deg) "
              "| known area (m², vs run 0) | odometry off by (m) | local relations vs run 0 (mean / max m) "
              "| loop relations vs run 0 (mean / max m) | s |")
        print("|---|---|---|---|---|---|---|---|---|---|", flush=True)
        jobs = [(str(args.log), args.max_range, args.overrides, args.drop, args.turn, k, str(root / f"run_{k}"),
                 args.split_x, args.split_y) for k in [0, *range(args.first, args.first + args.runs)]]
        if args.jobs == 1:
            _print_rows((one_run(*j) for j in jobs), args.broken, reference)
            return
        with ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            _print_rows(pool.map(one_run, *zip(*jobs, strict=True)), args.broken, reference)


def _print_rows(results: Iterable[Run], broken: float, reference: tuple[Relations, int] | None = None) -> None:
    """The rows in run order (run 0 first: the reference of the others unless ``reference``
    relations are given), then the count of the runs with a loop relation more than
    ``broken`` m off."""
    ref: Run | None = None
    relations = reference
    bad: list[int] = []
    n = 0
    for run in results:
        if ref is None:
            ref = run
            if reference is None:
                print(row(run, ref, None), flush=True)
                relations = reference_relations(*read_tum(Path(run.folder) / "trajectory.tum"))
                continue
        assert relations is not None
        errors = against_run_0(run, relations)
        n += 1
        if errors[1] is not None and errors[1].trans_max > broken:
            bad.append(run.k)
        print(row(run, ref, errors), flush=True)
    whose = "run 0's" if reference is None else "the reference's"
    print(f"\nbroken (a loop relation more than {broken:g} m off {whose}): {len(bad)} of {n} runs"
          + (f" ({', '.join(map(str, bad))})" if bad else ""))


if __name__ == "__main__":
    main()
