"""The command line: thin. Each sub-command parses, calls one library function, prints.

Library errors (:class:`slamstop.SlamstopError`) become a one-line message and exit code 2.
Sub-commands are added by ``_add_<name>(subparsers)`` functions listed in ``_COMMANDS``.
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, TypeAlias

from .errors import SlamstopError

if TYPE_CHECKING:
    from .bench.run import RunSummary
    from .config import RunConfig

EXIT_USAGE = 2

#: what add_subparsers() returns (generic only for type checkers, so a string here)
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


def _add_config_args(p: argparse.ArgumentParser, *, preset: bool = False) -> None:
    """``--config FILE`` (and ``--preset NAME``) and repeatable ``--set KEY=VALUE``."""
    p.add_argument("--config", metavar="FILE", default=None,
                   help="run configuration: a run folder's config.yaml or one from `slamstop config dump`")
    if preset:
        p.add_argument("--preset", default=None, metavar="NAME",
                       help="named configuration (`slamstop config dump --preset NAME` shows it)")
    p.add_argument("--set", dest="overrides", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                   help="override one key, e.g. --set slam.loop_min_score=0.6 (repeatable; values are YAML)")


def _config(args: argparse.Namespace, flags: dict[str, object] | None = None,
            preset: str | None = None) -> RunConfig:
    """The command's RunConfig: ``--config`` or ``--preset`` (else ``preset``, else the
    defaults), then the command's ``flags`` (``{"sim.world": value}``; None skipped), then ``--set``."""
    from .config import resolve_config

    given = getattr(args, "preset", None)  # '' is a preset name (unknown), not "no preset"
    return resolve_config(config_file=args.config, preset=given if given is not None else (
        None if args.config else preset), flags=flags, overrides=args.overrides)


def _add_overwrite(p: argparse.ArgumentParser) -> None:
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing non-empty --out folder (removed only once the new run is in place)")


def _json_safe(value: object) -> object:
    """NaN / inf as null, recursively (strict JSON)."""
    import math

    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def _add_dopt(sub: Subparsers) -> None:
    p = sub.add_parser("dopt", help="graph D-optimality of a pose graph file (g2o / TORO)")
    p.add_argument("file", nargs="?", help="pose graph file (.g2o, TORO .graph)")
    p.add_argument("--example", action="store_true", help="use the built-in example graph")
    p.add_argument("--exact", action="store_true", help="also compute the exact FIM D-optimality")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_run_dopt)


def _run_dopt(args: argparse.Namespace) -> int:
    import json

    from .graph.report import example_graph, format_report, optimality_report

    if (args.file is None) == (not args.example):
        raise SlamstopError("give a pose graph FILE or --example (not both)")
    report = optimality_report(example_graph() if args.example else args.file, exact=args.exact)
    if args.json:
        print(json.dumps(report))
    else:
        print(format_report(report))
    return 0


def _add_replay(sub: Subparsers) -> None:
    p = sub.add_parser("replay", help="replay stopping criteria on a steps.jsonl log",
                       description="Print when each stopping criterion fires on a recorded run "
                       "(the steps.jsonl of `slamstop explore` or `slamstop slam`).")
    p.add_argument("steps", help="step log (JSON Lines, one step record per line)")
    p.add_argument("--criterion", "-c", dest="criteria", action="extend", nargs="+",
                   metavar="SPEC", help="criterion spec, e.g. gamma:threshold=2,window=3 "
                   "(repeatable; default: the config's stopping criteria, else gamma)")
    p.add_argument("--json", action="store_true",
                   help='print a JSON list of {"criterion", "step", "time_s"} (null: never fired)')
    _add_config_args(p)
    p.set_defaults(func=_run_replay)


def _run_replay(args: argparse.Namespace) -> int:
    import json

    from .io.steplog import read_steps
    from .stopping import Monitor, OrderedRecords, replay

    cfg = _config(args)
    specs = [s.strip() for s in (args.criteria or cfg.stopping.monitored() or ["gamma"])]
    Monitor(specs)  # parse and check every spec before reading the log
    records = read_steps(args.steps, OrderedRecords())
    triggers = replay(records, specs)
    if args.json:
        print(json.dumps([{"criterion": t.criterion, "step": t.step, "time_s": t.time_s}
                          for t in triggers]))
        return 0
    width = max(len(t.criterion) for t in triggers)
    for t in triggers:
        if t.fired:
            print(f"{t.criterion:<{width}}  step {t.step} at {t.time_s:.1f} s: {t.reason}")
        else:
            last = f"last step {records[-1].step} at {records[-1].time_s:.1f} s" if records else "empty log"
            print(f"{t.criterion:<{width}}  never fired ({len(records)} records, {last})")
    return 0


def _add_slam(sub: Subparsers) -> None:
    p = sub.add_parser("slam", help="graph SLAM over a CARMEN log or a ROS bag; writes map, graph, trajectory, steps",
                       description="Graph SLAM over a CARMEN log or a ROS bag (ROS 1 .bag, ROS 2 bag folder with "
                       "sqlite3 or MCAP storage, bare .mcap): LaserScan + Odometry or /tf (docs/bags.md). "
                       "Settings: --preset NAME (default logs: the adaptive loop search) or --config FILE, "
                       "then --set KEY=VALUE.")
    p.add_argument("log", help="CARMEN log (.clf, .clf.bz2) or bag (.bag, ROS 2 bag folder, .mcap, .db3)")
    p.add_argument("--out", required=True, help="output folder (written whole; see --overwrite)")
    _add_overwrite(p)
    p.add_argument("--max-range", type=float, default=None,
                   help="laser range limit in m; readings beyond are max-range (default: the log's; slam.max_range)")
    p.add_argument("--fov", type=float, default=None, metavar="DEG",
                   help="CARMEN FLASER logs: the laser's field of view in degrees (default 180, the SICK of "
                   "CARMEN's logs; ROBOTLASER1 and RAWLASER1 lines state their own geometry)")
    b = p.add_argument_group("bags", "where a bag's scans and odometry are (topics found by type when unique)")
    b.add_argument("--scan-topic", default=None, metavar="TOPIC", help="the sensor_msgs/LaserScan topic")
    b.add_argument("--odom-topic", default=None, metavar="TOPIC",
                   help="the nav_msgs/Odometry topic, or /tf for the tf chain (default: the only Odometry, else /tf)")
    b.add_argument("--laser-frame", default=None, metavar="FRAME", help="the laser's tf frame (default: the scans')")
    b.add_argument("--base-frame", default=None, metavar="FRAME",
                   help="the frame the odometry moves (default: the Odometry's child_frame_id, base_link for /tf)")
    b.add_argument("--odom-frame", default=None, metavar="FRAME", help="the tf chain's fixed frame (default odom)")
    b.add_argument("--laser-mount", default=None, metavar="X,Y,YAW",
                   help="the laser's pose in the base frame (m, m, rad) instead of /tf_static")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    _add_config_args(p, preset=True)
    p.set_defaults(func=_run_slam)


def _run_slam(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from tqdm import tqdm

    from .config import dump_config
    from .io.atomic import has_steps, mark_run_json, preload_plotting, staged_dir
    from .io.bags import is_bag, read_bag
    from .io.carmen import read_carmen
    from .slam.pipeline import slam_to_dir

    cfg = _config(args, {"slam.max_range": args.max_range}, preset="logs")
    bag_options = {"scan_topic": args.scan_topic, "odom_topic": args.odom_topic, "laser_frame": args.laser_frame,
                   "base_frame": args.base_frame, "odom_frame": args.odom_frame}
    mount = None if args.laser_mount is None else _floats(args.laser_mount, 3, "--laser-mount X,Y,YAW")
    if args.fov is not None and not 0 < args.fov <= 360:
        raise SlamstopError(f"--fov must be in (0, 360] degrees, got {args.fov:g}")
    if is_bag(args.log):
        if args.fov is not None:
            raise SlamstopError(f"--fov: for CARMEN FLASER logs only ({args.log} is read as a bag, whose scans "
                                "state their angles)")
        log = read_bag(args.log, max_range=cfg.slam.max_range, laser_mount=mount, **bag_options)
    else:
        given = [f"--{k.replace('_', '-')}" for k, v in bag_options.items() if v is not None]
        if mount is not None:
            given.append("--laser-mount")
        if given:
            raise SlamstopError(f"{', '.join(given)}: for bags only ({args.log} is read as a CARMEN log)")
        log = read_carmen(args.log, max_range=cfg.slam.max_range, fov_deg=180.0 if args.fov is None else args.fov)
        if args.fov is not None and log.scan_type != "FLASER":
            raise SlamstopError(f"--fov: for FLASER lines only; {args.log}'s {log.scan_type} lines state their own "
                                "geometry")
    preload_plotting()
    # the run folder is whole or absent (docs/reliability.md): staged, renamed into place at the end
    with (staged_dir(args.out, overwrite=args.overwrite, keep_partial=has_steps) as stage,
          tqdm(total=log.n_scans, unit="scan", desc="slam", disable=not sys.stderr.isatty()) as bar):
        result, paths = slam_to_dir(log, stage, cfg.slam, step_distance=cfg.stopping.step_distance,
                                    config_yaml=dump_config(cfg), progress=bar.update)  # type: ignore[arg-type]
        mark_run_json(stage, True)
    final = Path(args.out)
    summary = {**result.to_dict(), "outputs": {k: str(final / Path(v).relative_to(stage)) for k, v in paths.items()}}
    if args.json:
        print(json.dumps(_json_safe(summary)))
    else:
        print(" ".join(f"{k}={v}" for k, v in summary.items() if k != "outputs"))
        print(f"wrote {', '.join(sorted(summary['outputs']))} to {args.out}")
    return 0


def _floats(text: str, n: int, what: str) -> list[float]:
    """``"1,2,3"`` as n finite floats, else a one-line error naming ``what``."""
    import math

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n or not all(map(math.isfinite, values)):
        raise SlamstopError(f"{what}: expected {n} numbers separated by commas, got {text!r}")
    return values


def _add_evaluate(sub: Subparsers) -> None:
    p = sub.add_parser("evaluate", help="evaluate a trajectory or a map")
    what = p.add_subparsers(dest="metric", required=True)
    r = what.add_parser("relations", help="relation error of Kuemmerle et al. 2009 (mean/std, m and deg)")
    r.add_argument("trajectory", help="TUM trajectory (t x y z qx qy qz qw)")
    r.add_argument("relations", help="relations file (t1 t2 x y z roll pitch yaw)")
    r.add_argument("--tolerance", type=float, default=0.01, help="timestamp matching tolerance in s")
    r.add_argument("--worst", type=int, default=0, metavar="N",
                   help="also list the N relations with the largest translational error (where a map fails)")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=_run_evaluate_relations)
    w = what.add_parser("walls", help="dominant wall direction (mod 90 deg) of each part of a map: is it rectilinear?")
    w.add_argument("map", help="map_server YAML (e.g. DIR/map.yaml of slamstop slam)")
    w.add_argument("--split-x", type=float, nargs="+", default=[], metavar="X",
                   help="cut the map at these x (m, map frame) into parts")
    w.add_argument("--split-y", type=float, nargs="+", default=[], metavar="Y",
                   help="cut the map at these y (m, map frame) into parts")
    w.add_argument("--max-gap", type=float, default=None, metavar="DEG",
                   help="exit 1 if two parts' directions differ by more than this (deg)")
    w.add_argument("--json", action="store_true", help="print one JSON object")
    w.set_defaults(func=_run_evaluate_walls)


def _run_evaluate_relations(args: argparse.Namespace) -> int:
    import json

    from .io.relations import evaluate_relation_residuals

    if args.worst < 0:
        raise SlamstopError(f"--worst must be >= 0, got {args.worst}")
    residuals = evaluate_relation_residuals(args.trajectory, args.relations, args.tolerance)
    res = residuals.summary()
    worst = residuals.worst(args.worst)
    if args.json:
        print(json.dumps({**res.as_dict(), **({"worst": worst} if args.worst else {})}))
        return 0
    print(f"relations: {res.n_relations} (skipped {res.n_skipped})")
    print(f"translational error: {res.trans_mean:.4f} +/- {res.trans_std:.4f} m (max {res.trans_max:.4f})")
    print(f"rotational error:    {res.rot_mean_deg:.4f} +/- {res.rot_std_deg:.4f} deg (max {res.rot_max_deg:.4f})")
    if worst:
        print(f"the {len(worst)} largest (t1 t2: translational m, rotational deg):")
        for w in worst:
            print(f"  {w['t1']:.6f} {w['t2']:.6f}: {w['trans']:.4f} m, {w['rot_deg']:.3f} deg")
    return 0


def _run_evaluate_walls(args: argparse.Namespace) -> int:
    import json
    import math

    from .io.mapserver import read_map_yaml
    from .slam.walls import largest_gap, wall_directions

    if args.max_gap is not None and not (math.isfinite(args.max_gap) and args.max_gap >= 0):
        raise SlamstopError(f"--max-gap must be a number >= 0, got {args.max_gap}")
    m = read_map_yaml(args.map)
    parts = wall_directions(m.occupied, m.resolution, m.origin, x_cuts=args.split_x, y_cuts=args.split_y)
    gap = largest_gap(parts)
    if args.json:
        print(json.dumps({"parts": [p.as_dict() for p in parts], "largest_gap_deg": gap}))
    else:
        for p in parts:
            box = f"x [{p.x_min:g}, {p.x_max:g}) y [{p.y_min:g}, {p.y_max:g})"
            if p.direction_deg is None:
                print(f"{box}: {p.cells} occupied cells, {p.lines} on walls: too few for a direction")
            else:
                print(f"{box}: {p.cells} occupied cells, {p.lines} on walls, direction "
                      f"{p.direction_deg:.2f} deg mod 90 (spread {p.spread_deg:.2f})")
        print("largest difference between parts: " + ("-" if gap is None else f"{gap:.2f} deg"))
    if args.max_gap is not None and gap is not None and gap > args.max_gap:
        print(f"error: the parts' wall directions differ by {gap:.2f} deg > {args.max_gap:g}", file=sys.stderr)
        return 1
    return 0


def _add_worlds(sub: Subparsers) -> None:
    p = sub.add_parser("worlds", help="list the procedural world presets and world generators of the simulator")
    p.add_argument("--seed", type=int, default=0, help="preset seed (default 0)")
    p.add_argument("--json", action="store_true", help="print a JSON list (presets, then generators)")
    p.set_defaults(func=_run_worlds)


def _run_worlds(args: argparse.Namespace) -> int:
    import json

    from .sim.generators import describe_generators
    from .sim.presets import describe_presets

    rows = describe_presets(args.seed)
    gens = describe_generators()
    if args.json:
        print(json.dumps(rows + gens))
        return 0
    for r in rows:
        print(f"{r['name']:<10} {r['width_m']:5.1f} x {r['height_m']:4.1f} m  free "
              f"{r['free_m2']:6.1f} m2  reachable {r['reachable_m2']:6.1f} m2  "
              f"{r['description']}")
    for g in gens:
        print(f"{g['name']:<10} generated: {g['spec']}  {g['description']}")
        for prm in g["params"]:  # type: ignore[attr-defined]  # a list of dicts
            print(f"{'':<12}{prm['key'] + '=' + prm['default']:<16} {prm['doc']}")
    return 0


def _add_world(sub: Subparsers) -> None:
    p = sub.add_parser("world", help="look at a simulator world (a preset or a map_server YAML)")
    what = p.add_subparsers(dest="world_command", required=True)
    s = what.add_parser("show", help="draw the world, the start pose and one laser scan")
    s.add_argument("world", metavar="WORLD_OR_YAML", help="preset name or generator spec such as "
                   "office:size=40x30,seed=5 (see `slamstop worlds`) "
                   "or map_server .yaml file")
    s.add_argument("--out", required=True, help="picture to write (.png, .pdf, .svg)")
    s.add_argument("--seed", type=int, default=0, help="preset seed (a generated world's start pose) and "
                   "scan-noise seed")
    s.add_argument("--close-gaps", type=float, default=0.5, metavar="M",
                   help="for a YAML map: close wall gaps up to M metres (default 0.5)")
    s.add_argument("--noiseless", action="store_true", help="draw the exact scan")
    s.set_defaults(func=_run_world_show)


def _run_world_show(args: argparse.Namespace) -> int:
    import numpy as np

    from .sim.plot import save_world_figure
    from .sim.presets import load_world

    world = load_world(args.world, args.seed, close_gaps=args.close_gaps)
    rng = None if args.noiseless else np.random.default_rng(args.seed)
    out = save_world_figure(world, args.out, rng=rng)
    print(f"wrote {out}: {world!r}")
    return 0


def _add_explore(sub: Subparsers) -> None:
    p = sub.add_parser("explore", help="one simulated active graph-SLAM exploration; writes steps, "
                       "graph, map, trajectories, run.json and figures",
                       description="Explore a simulated world with the D-optimality frontier explorer "
                       "(docs/explore.md). Settings: --config FILE, then the flags, then --set.")
    p.add_argument("--world", default=None, metavar="WORLD_OR_YAML",
                   help="preset (bookstore, house, room), generated world (office:size=40x30,seed=5; "
                   "`slamstop worlds`) or map_server .yaml (sim.world; default bookstore)")
    p.add_argument("--seed", type=int, default=None, help="world layout and noise seed (sim.seed; default 0)")
    p.add_argument("--max-time", type=float, default=None, metavar="S",
                   help="simulated seconds to explore (sim.max_time; default 1200)")
    p.add_argument("--utility", choices=("per_metre", "dopt"), default=None,
                   help="candidate ranking (explore.utility; default per_metre; dopt = argmax U)")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder to write (whole; see --overwrite)")
    _add_overwrite(p)
    p.add_argument("--stop", metavar="SPEC", default=None,
                   help="end the run when this criterion fires, e.g. gamma:threshold=2,window=3 (stopping.stop)")
    p.add_argument("--criteria", action="extend", nargs="+", metavar="SPEC", default=None,
                   help="criteria recorded during the run by the Monitor (triggers in run.json; repeatable)")
    p.add_argument("--json", action="store_true",
                   help="print the run's summary and triggers as one JSON object (the human summary goes to stderr)")
    p.add_argument("--bag", metavar="FILE.mcap", default=None,
                   help="record /scan, /odom, /tf, /tf_static and /truth as a ROS 2 MCAP bag (Foxglove, "
                   "ros2 bag, slamstop slam; docs/bags.md)")
    _add_config_args(p)
    p.set_defaults(func=_run_explore)


def _run_explore(args: argparse.Namespace) -> int:
    import json

    from tqdm import tqdm

    from .bench.run import ExplorationResult, explore_to_dir
    from .stopping import StepRecord

    if args.seed is not None and args.seed < 0:
        raise SlamstopError(f"--seed must be >= 0, got {args.seed}")
    if args.max_time is not None and not 0 < args.max_time < float("inf"):
        raise SlamstopError(f"--max-time must be a positive number of seconds, got {args.max_time}")
    cfg = _config(args, {"sim.world": args.world, "sim.seed": args.seed, "sim.max_time": args.max_time,
                         "explore.utility": args.utility, "stopping.stop": args.stop,
                         "stopping.criteria": args.criteria})
    bar = tqdm(total=round(cfg.sim.max_time), unit="s", desc=f"explore {cfg.sim.world}",
               disable=not sys.stderr.isatty(), leave=False)

    def progress(result: ExplorationResult, record: StepRecord) -> None:
        bar.update(round(record.time_s) - bar.n)
        cov = record.truth.get("coverage") if record.truth else None
        bar.set_postfix(coverage=f"{100 * cov:.1f}%" if cov is not None else "-", nodes=record.nodes)

    try:
        result = explore_to_dir(cfg, args.out, progress=progress, bag=args.bag, overwrite=args.overwrite)
    finally:
        bar.close()
    s = result.summary(args.out)
    monitor = result.agent.monitor
    triggers = [] if monitor is None else monitor.triggers
    human = sys.stderr if args.json else sys.stdout
    cov = s.truth["coverage"] if s.truth else float("nan")
    print(f"{s.world} seed {s.seed}: {s.steps} steps, coverage {100 * cov:.1f} %, "
          f"{s.nodes} nodes, {s.loop_closures} loop closures, {s.collisions} collisions, "
          f"{s.sim_time_s:.0f} s simulated in {s.wall_time_s:.1f} s (x{s.real_time_factor:.1f})", file=human)
    for trig in triggers:
        when = f"step {trig.step} at {trig.time_s:.0f} s" if trig.fired else "never fired"
        print(f"  {trig.criterion}: {when}", file=human)
    print(f"wrote {args.out}" + (f" and {args.bag}" if args.bag else ""), file=human)
    if args.json:
        print(json.dumps(_json_safe({"summary": s.to_dict(), "triggers": [t.to_dict() for t in triggers]})))
    return 0


def _add_bench(sub: Subparsers) -> None:
    p = sub.add_parser("bench", help="the paper's experiment: explorations over worlds and seeds with all "
                       "criteria monitored; writes results.csv, table.md/.tex and figures",
                       description="Run explorations of every world with every seed in parallel, all "
                       "criteria monitored in the same run (docs/results.md). Settings: --preset NAME "
                       "(default paper) or --config FILE, then the flags, then --set.")
    p.add_argument("--world", action="extend", nargs="+", metavar="WORLD_OR_YAML", default=None,
                   help="worlds (bench.worlds; repeatable)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per world, seeds F..F+N-1 (bench.seeds)")
    p.add_argument("--first-seed", type=int, default=None, metavar="F",
                   help="the first seed (bench.first_seed; default 0)")
    p.add_argument("--criteria", action="extend", nargs="+", metavar="SPEC", default=None,
                   help="criteria (stopping.criteria; repeatable)")
    p.add_argument("--max-time", type=float, default=None, metavar="S", help="hard limit per run (sim.max_time)")
    p.add_argument("--jobs", type=int, default=None, help="parallel processes (bench.jobs)")
    _add_executor_args(p)
    p.add_argument("--utility", choices=("per_metre", "dopt"), default=None,
                   help="explorer candidate ranking (explore.utility)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder (resumable: the same command again keeps its complete runs)")
    _add_overwrite(p)
    p.add_argument("--json", action="store_true",
                   help="print the runs and result rows as one JSON object (the table goes to stderr)")
    _add_config_args(p, preset=True)
    p.set_defaults(func=_run_bench)


def _run_bench(args: argparse.Namespace) -> int:
    import json

    from .bench.sweep import run_bench
    from .bench.table import aggregate, format_markdown

    cfg = _config(args, {"bench.worlds": args.world, "bench.seeds": args.seeds, "bench.first_seed": args.first_seed,
                         "stopping.criteria": args.criteria,
                         "sim.max_time": args.max_time, "bench.jobs": args.jobs, "explore.utility": args.utility,
                         **_executor_flags(args)}, preset="paper")
    _note_look_alikes(args)
    summaries: list[RunSummary] = []
    with _RunsBar(cfg, "bench", summaries) as bar:
        rows = run_bench(cfg, args.out, progress=bar.progress, skipped=bar.skipped, overwrite=args.overwrite)
    human = sys.stderr if args.json else sys.stdout
    print(format_markdown(aggregate(rows)), end="", file=human)
    print(f"wrote {args.out}/results.csv, table.md, table.tex, figures/", file=human)
    if args.json:
        runs = [r.to_dict() for r in sorted(summaries, key=lambda r: (r.world, r.seed))]
        print(json.dumps(_json_safe({"out": args.out, "runs": runs, "rows": rows})))
    return 0


def _add_executor_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--executor", choices=("local", "ray"), default=None,
                   help="local: --jobs processes here (default); ray: one Ray task per run (bench.executor; "
                   "docs/cluster.md)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="with --executor ray: the Ray cluster's head HOST:PORT, auto or ray://HOST:10001 "
                   "(bench.address; default: a local Ray with --jobs CPUs)")


def _executor_flags(args: argparse.Namespace) -> dict[str, object]:
    return {"bench.executor": args.executor, "bench.address": args.address}


class _RunsBar:
    """A progress bar over the runs of an experiment: done / total and the ETA (on a terminal
    only, not in CI); the ``with`` value has the sweep's callbacks ``progress(summary)`` (a run
    finished) and ``skipped(summaries)`` (runs an earlier sweep completed), which also collect
    the summaries if given a list."""

    def __init__(self, cfg: RunConfig, desc: str, collect: list[RunSummary] | None = None) -> None:
        import os

        from tqdm import tqdm

        self._bar = tqdm(total=len(cfg.bench.worlds) * cfg.bench.seeds, unit="run", desc=desc,
                         disable=not sys.stderr.isatty() or bool(os.environ.get("CI")))
        self._collect = collect

    def progress(self, summary: RunSummary) -> None:
        if self._collect is not None:
            self._collect.append(summary)
        self._bar.update(1)
        self._bar.set_postfix(last=f"{summary.world}/{summary.seed}")

    def skipped(self, summaries: list[RunSummary]) -> None:
        if self._collect is not None:
            self._collect.extend(summaries)
        if summaries:  # already done: counted, but not in the rate (the ETA is of the runs to do)
            self._bar.reset(total=self._bar.total)
            self._bar.initial = self._bar.n = self._bar.last_print_n = len(summaries)
            self._bar.refresh()
            self._bar.set_postfix(kept=len(summaries))

    def __enter__(self) -> _RunsBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self._bar.close()


def _add_study(sub: Subparsers) -> None:
    p = sub.add_parser("study", help="which criterion, which threshold: explorations over worlds and seeds, "
                       "then the quality of every criterion's stop (stops.csv, study.md, figures)",
                       description="Run explorations as `bench` does (each to sim.max_time, every criterion "
                       "monitored), then judge each criterion's stop against the truth: coverage, waste after "
                       "95 %% of the final coverage, premature stops, with bootstrap intervals, and the "
                       "Γ_th x w sensitivity (docs/study.md). Settings: --preset NAME (default study) or "
                       "--config FILE, then the flags, then --set.")
    p.add_argument("--world", action="extend", nargs="+", metavar="WORLD_OR_YAML", default=None,
                   help="worlds (bench.worlds; repeatable)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per world, seeds F..F+N-1 (bench.seeds)")
    p.add_argument("--first-seed", type=int, default=None, metavar="F",
                   help="the first seed (bench.first_seed; default 0)")
    p.add_argument("--max-time", type=float, default=None, metavar="S", help="simulated time per run (sim.max_time)")
    p.add_argument("--criteria", action="extend", nargs="+", metavar="SPEC", default=None,
                   help="criteria to judge (stopping.criteria; repeatable)")
    p.add_argument("--jobs", type=int, default=None, help="parallel processes (bench.jobs)")
    _add_executor_args(p)
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder (resumable: the same command again keeps its complete runs)")
    _add_overwrite(p)
    _add_config_args(p, preset=True)
    p.set_defaults(func=_run_study)


def _note_look_alikes(args: argparse.Namespace) -> None:
    """A note on stderr when a preset's worlds (no ``--world``, no ``--config``) fall back to
    the look-alike presets because the AWS maps are not beside the checkout."""
    from .config import SHARED_MAPS, paper_worlds

    if args.world is None and args.config is None and paper_worlds() == ("bookstore", "house"):
        print(f"note: the AWS maps are not in {SHARED_MAPS}: the preset runs the look-alike worlds "
              "bookstore and house (give --world .../aws_bookstore/map.yaml .../aws_small_house/map.yaml "
              "for the paper's)", file=sys.stderr)


def _run_study(args: argparse.Namespace) -> int:

    from .bench.study import format_study_markdown, run_study

    cfg = _config(args, {"bench.worlds": args.world, "bench.seeds": args.seeds, "bench.first_seed": args.first_seed,
                         "sim.max_time": args.max_time,
                         "stopping.criteria": args.criteria, "bench.jobs": args.jobs, **_executor_flags(args)},
                  preset="study")
    _note_look_alikes(args)
    with _RunsBar(cfg, "study") as bar:
        aggs = run_study(cfg, args.out, progress=bar.progress, skipped=bar.skipped, overwrite=args.overwrite)
    print(format_study_markdown(aggs), end="")
    print(f"wrote {args.out}/stops.csv, study.md, figures/tradeoff.png")
    return 0


def _add_config(sub: Subparsers) -> None:
    p = sub.add_parser("config", help="print a complete, loadable run configuration (YAML)",
                       description="Print a run configuration with every key and its meaning: the "
                       "defaults, a preset, or a file with --set overrides applied.")
    p.add_argument("action", choices=("dump",), help="dump: print the configuration as YAML")
    _add_config_args(p, preset=True)
    p.set_defaults(func=_run_config)


def _run_config(args: argparse.Namespace) -> int:
    from .config import dump_config

    print(dump_config(_config(args)), end="")
    return 0


def _add_export(sub: Subparsers) -> None:
    p = sub.add_parser("export", help="a run folder as a Foxglove-ready ROS 2 MCAP file (map, graph markers, "
                       "trajectory, scans, status per step)",
                       description="Write a run folder of `slamstop explore` (or `slamstop slam`) as ROS 2 messages "
                       "on the run's clock: /map, /slamstop/graph, /slamstop/trajectory, /scan, /slamstop/status "
                       "(docs/bags.md). An exploration is re-run from its config.yaml for the per-step messages and "
                       "checked against its steps.jsonl.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="run folder of slamstop explore or slamstop slam")
    p.add_argument("--out", required=True, metavar="FILE.mcap", help="the MCAP file to write")
    p.add_argument("--no-rerun", dest="rerun", action="store_false",
                   help="do not re-run an exploration: the status of every step, and the final map, graph and "
                   "trajectory only (always so for slamstop slam folders)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=_run_export)


def _run_export(args: argparse.Namespace) -> int:
    import json

    from tqdm import tqdm

    from .bench.export import export_run
    from .stopping import StepRecord

    bar = tqdm(unit="step", desc="export", disable=not sys.stderr.isatty(), leave=False)

    def progress(record: StepRecord) -> None:
        bar.update(1)

    try:
        summary = export_run(args.run_dir, args.out, rerun=args.rerun, progress=progress)
    finally:
        bar.close()
    if args.json:
        print(json.dumps(summary.to_dict()))
        return 0
    how = "re-ran the exploration, every step as in steps.jsonl" if summary.rerun else "from the folder's files"
    print(f"wrote {summary.path}: {summary.steps} steps of a slamstop {summary.kind} run ({how})")
    for topic, n in summary.messages.items():
        print(f"  {topic}: {n}")
    return 0


def _add_ros2(sub: Subparsers) -> None:
    from .ros.args import add_monitor_arguments  # the flags only (standard library): the node loads at run

    p = sub.add_parser("ros2", help="ROS 2 nodes: the live stopping monitor (needs rclpy; docs/ros.md)",
                       description="ROS 2 nodes (rclpy: `make ros2` builds .venv-ros2, or a ROS 2 install).")
    nodes = p.add_subparsers(dest="ros2_command", required=True)
    m = nodes.add_parser("monitor", help="shadow graph SLAM on scan + odom; tells the explorer to stop",
                         description="Subscribe scan (sensor_msgs/LaserScan) and odom (nav_msgs/Odometry), run "
                         "slamstop's graph SLAM, publish slamstop/status per step and, when the stop criterion "
                         "fires, explore/resume False and slamstop/stop True (docs/ros.md). Every option is "
                         "also a ROS parameter of the same name (--ros-args -p step_distance:=2.0).")
    add_monitor_arguments(m)
    m.set_defaults(func=_run_ros2_monitor)


def _run_ros2_monitor(args: argparse.Namespace) -> int:
    from .ros import ros2  # lazily: rclpy is needed only here

    return ros2.run(args)


def _add_ros1(sub: Subparsers) -> None:
    from .ros.args import add_ros1_arguments  # the flags only (standard library): the node loads at run

    p = sub.add_parser("ros1", help="ROS 1 nodes: the live stopping monitor (needs rospy; docs/ros.md)",
                       description="ROS 1 nodes (rospy: `make ros1` installs Debian's and builds .venv-ros1).")
    nodes = p.add_subparsers(dest="ros1_command", required=True)
    m = nodes.add_parser("monitor", help="shadow graph SLAM on scan + odom; tells the explorer to stop",
                         description="Subscribe scan (sensor_msgs/LaserScan) and odom (nav_msgs/Odometry), run "
                         "slamstop's graph SLAM, publish slamstop/status per step and, when the stop criterion "
                         "fires, slamstop/stop True (latched), explore/resume False and, with --cancel-move-base, "
                         "cancel move_base's goals (docs/ros.md). Every option is also a private parameter of the "
                         "same name (_step_distance:=2.0), which wins over the flag.")
    add_ros1_arguments(m)
    m.set_defaults(func=_run_ros1_monitor)


def _run_ros1_monitor(args: argparse.Namespace) -> int:
    from .ros import ros1  # lazily: rospy is needed only here

    return ros1.run(args)


_COMMANDS: list[Callable[[Subparsers], None]] = [
    _add_dopt, _add_replay, _add_slam, _add_evaluate, _add_worlds, _add_world, _add_explore, _add_bench,
    _add_study, _add_config, _add_export,
    _add_ros2,
    _add_ros1,
]


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("slamstop")
    except PackageNotFoundError:  # running from a source tree
        from . import __version__

        return __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slamstop",
        description="slamstop: uncertainty-driven stopping criteria for active graph-SLAM "
        "(Placed & Castellanos, IAV 2022). See README.md and docs/.",
    )
    parser.add_argument("--version", action="version", version=f"slamstop {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in _COMMANDS:
        add(sub)
    return parser


def _one_line_warnings(command: str) -> Callable[..., None]:
    """``warnings.showwarning`` for the CLI: ``slamstop CMD: warning: TEXT`` (its first line),
    without Python's source line and file position."""

    def show(message: Warning | str, category: type[Warning], filename: str, lineno: int,
             file: object = None, line: str | None = None) -> None:
        text = str(message).strip().splitlines()
        print(f"slamstop {command}: warning: {text[0] if text else category.__name__}", file=sys.stderr)

    return show


def main(argv: Sequence[str] | None = None) -> int:
    import warnings

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warnings(args.command)
            return int(args.func(args) or 0)
    except SlamstopError as exc:
        print(f"slamstop {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"slamstop {args.command}: interrupted", file=sys.stderr)
        return 130


def run() -> None:
    """The ``slamstop`` program: :func:`main` on ``sys.argv``, then exit with its code.

    SIGTERM is a Ctrl-C (:func:`_terminated`). Once :func:`main` has returned, every output is
    written: a Ctrl-C or SIGTERM during the interpreter's shutdown has nothing left to stop, so
    it is ignored (else Python prints an "Exception ignored ... KeyboardInterrupt" traceback
    for a run that is complete).
    """
    from .io.atomic import outside_numba, redeliver_lost_interrupts

    redeliver_lost_interrupts()  # a Ctrl-C that lands in a weakref callback still stops the run
    # a Ctrl-C inside numba's own code (compiling, boxing a result) lands just after it
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # (not ignored, as by `cmd &`)
        signal.signal(signal.SIGINT, outside_numba(signal.default_int_handler))
    signal.signal(signal.SIGTERM, outside_numba(_terminated))
    code = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    sys.exit(code)


def _terminated(signum: int, frame: object) -> None:
    """SIGTERM (``kill``, a scheduler's stop) ends the command as a Ctrl-C does: the run folder
    is marked partial, worker processes are stopped, exit code 130."""
    raise KeyboardInterrupt


if __name__ == "__main__":
    run()
