"""The command line: thin. Each sub-command parses, calls one library function, prints.

Library errors (:class:`slamstop.SlamstopError`) become a one-line message and exit code 2.
Sub-commands are added by ``_add_<name>(subparsers)`` functions listed in ``_COMMANDS``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from .errors import SlamstopError

EXIT_USAGE = 2


def _add_dopt(sub: argparse._SubParsersAction) -> None:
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


def _add_replay(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="replay stopping criteria on a steps.jsonl log",
                       description="Print when each stopping criterion fires on a recorded run "
                       "(the steps.jsonl of `slamstop explore` or `slamstop slam`).")
    p.add_argument("steps", help="step log (JSON Lines, one step record per line)")
    p.add_argument("--criterion", "-c", dest="criteria", action="extend", nargs="+",
                   metavar="SPEC", help="criterion spec, e.g. gamma:threshold=2,window=3 "
                   "(repeatable; default: gamma)")
    p.add_argument("--json", action="store_true",
                   help='print a JSON list of {"criterion", "step", "time_s"} (null: never fired)')
    p.set_defaults(func=_run_replay)


def _run_replay(args: argparse.Namespace) -> int:
    import json

    from .io.steplog import read_steps
    from .stopping import Monitor, StepRecord, replay

    specs = [s.strip() for s in (args.criteria or ["gamma"])]
    Monitor(specs)  # parse and check every spec before reading the log
    records = read_steps(args.steps, StepRecord.from_dict)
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


def _add_slam(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("slam", help="graph SLAM over a CARMEN log; writes map, graph, trajectory, steps")
    p.add_argument("log", help="CARMEN log (.clf, .clf.bz2)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--max-range", type=float, default=None,
                   help="laser range limit in m; readings beyond are max-range (default: the log's 80 m)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=_run_slam)


def _run_slam(args: argparse.Namespace) -> int:
    import json

    from tqdm import tqdm

    from .io.carmen import read_carmen
    from .slam.pipeline import slam_to_dir

    log = read_carmen(args.log, max_range=args.max_range)
    with tqdm(total=log.n_scans, unit="scan", desc="slam", disable=not sys.stderr.isatty()) as bar:
        summary = slam_to_dir(log, args.out, progress=bar.update)
    if args.json:
        print(json.dumps(summary))
    else:
        print(" ".join(f"{k}={v}" for k, v in summary.items() if k != "outputs"))
        print(f"wrote {', '.join(sorted(summary['outputs']))} to {args.out}")
    return 0


def _add_evaluate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="evaluate a trajectory")
    what = p.add_subparsers(dest="metric", required=True)
    r = what.add_parser("relations", help="relation error of Kuemmerle et al. 2009 (mean/std, m and deg)")
    r.add_argument("trajectory", help="TUM trajectory (t x y z qx qy qz qw)")
    r.add_argument("relations", help="relations file (t1 t2 x y z roll pitch yaw)")
    r.add_argument("--tolerance", type=float, default=0.01, help="timestamp matching tolerance in s")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=_run_evaluate_relations)


def _run_evaluate_relations(args: argparse.Namespace) -> int:
    import json

    from .io.relations import evaluate_relations

    res = evaluate_relations(args.trajectory, args.relations, args.tolerance)
    if args.json:
        print(json.dumps(res.as_dict()))
    else:
        print(f"relations: {res.n_relations} (skipped {res.n_skipped})")
        print(f"translational error: {res.trans_mean:.4f} +/- {res.trans_std:.4f} m")
        print(f"rotational error:    {res.rot_mean_deg:.4f} +/- {res.rot_std_deg:.4f} deg")
    return 0


def _add_worlds(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("worlds", help="list the procedural world presets of the simulator")
    p.add_argument("--seed", type=int, default=0, help="preset seed (default 0)")
    p.add_argument("--json", action="store_true", help="print a JSON list")
    p.set_defaults(func=_run_worlds)


def _run_worlds(args: argparse.Namespace) -> int:
    import json

    from .sim.presets import describe_presets

    rows = describe_presets(args.seed)
    if args.json:
        print(json.dumps(rows))
        return 0
    for r in rows:
        print(f"{r['name']:<10} {r['width_m']:5.1f} x {r['height_m']:4.1f} m  free "
              f"{r['free_m2']:6.1f} m2  reachable {r['reachable_m2']:6.1f} m2  "
              f"{r['description']}")
    return 0


def _add_world(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("world", help="look at a simulator world (a preset or a map_server YAML)")
    what = p.add_subparsers(dest="world_command", required=True)
    s = what.add_parser("show", help="draw the world, the start pose and one laser scan")
    s.add_argument("world", metavar="WORLD_OR_YAML", help="preset name (see `slamstop worlds`) "
                   "or map_server .yaml file")
    s.add_argument("--out", required=True, help="picture to write (.png, .pdf, .svg)")
    s.add_argument("--seed", type=int, default=0, help="preset seed and scan-noise seed")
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


def _add_explore(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("explore", help="one simulated active graph-SLAM exploration; writes steps, "
                       "graph, map, trajectories, run.json and figures",
                       description="Explore a simulated world with the D-optimality frontier explorer "
                       "(docs/explore.md).")
    p.add_argument("--world", default="bookstore", metavar="WORLD_OR_YAML",
                   help="preset (bookstore, house, room) or map_server .yaml (default bookstore)")
    p.add_argument("--seed", type=int, default=0, help="world layout and noise seed (default 0)")
    p.add_argument("--max-time", type=float, default=1200.0, metavar="S",
                   help="simulated seconds to explore (default 1200)")
    p.add_argument("--utility", choices=("per_metre", "dopt"), default=None,
                   help="candidate ranking (default per_metre; dopt = argmax U)")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder to write")
    p.add_argument("--stop", metavar="SPEC", default=None,
                   help="end the run when this criterion fires, e.g. gamma:threshold=2,window=3")
    p.add_argument("--criteria", nargs="+", metavar="SPEC", default=None,
                   help="criteria recorded during the run by the Monitor (triggers in run.json)")
    p.set_defaults(func=_run_explore)


def _run_explore(args: argparse.Namespace) -> int:
    import dataclasses

    from tqdm import tqdm

    from .bench.run import explore_to_dir
    from .explore import ExploreConfig

    if args.seed < 0:
        raise SlamstopError(f"--seed must be >= 0, got {args.seed}")
    if not args.max_time > 0:
        raise SlamstopError(f"--max-time must be > 0, got {args.max_time}")
    cfg = ExploreConfig() if args.utility is None else dataclasses.replace(ExploreConfig(), utility=args.utility)
    bar = tqdm(total=round(args.max_time), unit="s", desc=f"explore {args.world}",
               disable=not sys.stderr.isatty(), leave=False)

    def progress(result, record) -> None:
        bar.update(round(record.time_s) - bar.n)
        cov = record.truth.get("coverage") if record.truth else None
        bar.set_postfix(coverage=f"{100 * cov:.1f}%" if cov is not None else "-", nodes=record.nodes)

    try:
        result = explore_to_dir(args.world, args.out, seed=args.seed, max_time=args.max_time,
                                config=cfg, progress=progress, criteria=args.criteria, stop=args.stop)
    finally:
        bar.close()
    s = result.summary()
    cov = s["truth"]["coverage"] if s["truth"] else float("nan")
    print(f"{s['world']} seed {s['seed']}: {s['steps']} steps, coverage {100 * cov:.1f} %, "
          f"{s['nodes']} nodes, {s['loop_closures']} loop closures, {s['collisions']} collisions, "
          f"{s['sim_time_s']:.0f} s simulated in {s['wall_time_s']:.1f} s (x{s['real_time_factor']:.1f})")
    monitor = result.agent.monitor
    for trig in monitor.triggers if monitor is not None else ():
        when = f"step {trig.step} at {trig.time_s:.0f} s" if trig.fired else "never fired"
        print(f"  {trig.criterion}: {when}")
    print(f"wrote {args.out}")
    return 0


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="the paper's experiment: explorations over worlds and seeds with all "
                       "criteria monitored; writes results.csv, table.md/.tex and figures",
                       description="Run explorations of every world with every seed in parallel, all "
                       "criteria monitored in the same run (docs/results.md).")
    p.add_argument("--preset", default="paper", help="named experiment (slamstop config dump --preset NAME; "
                   "default paper: both AWS worlds or both presets, temporal 600 s, coverage 90/99 %%, gamma)")
    p.add_argument("--world", nargs="+", metavar="WORLD_OR_YAML", default=None, help="worlds (override the preset)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per world (seeds 0..N-1)")
    p.add_argument("--criteria", nargs="+", metavar="SPEC", default=None, help="criteria (override the preset)")
    p.add_argument("--max-time", type=float, default=None, metavar="S", help="hard limit per run (s)")
    p.add_argument("--jobs", type=int, default=None, help="parallel processes")
    p.add_argument("--utility", choices=("per_metre", "dopt"), default=None, help="explorer candidate ranking")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_run_bench)


def _run_bench(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .bench.sweep import run_bench
    from .bench.table import aggregate, format_markdown
    from .config import get_preset

    cfg = get_preset(args.preset).with_(
        worlds=tuple(args.world) if args.world else None, seeds=args.seeds,
        criteria=tuple(args.criteria) if args.criteria else None, max_time=args.max_time, jobs=args.jobs,
        utility=args.utility)
    bar = tqdm(total=len(cfg.worlds) * cfg.seeds, unit="run", desc="bench", disable=not sys.stderr.isatty())

    def progress(summary: dict) -> None:
        bar.update(1)
        bar.set_postfix(last=f"{summary['world']}/{summary['seed']}")

    try:
        rows = run_bench(cfg, args.out, progress=progress)
    finally:
        bar.close()
    print(format_markdown(aggregate(rows)), end="")
    print(f"wrote {args.out}/results.csv, table.md, table.tex, figures/")
    return 0


def _add_config(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="print configurations")
    p.add_argument("action", choices=("dump",), help="dump: print a preset and the default sections as YAML")
    p.add_argument("--preset", default="paper", help="named experiment preset (default paper)")
    p.set_defaults(func=_run_config)


def _run_config(args: argparse.Namespace) -> int:
    from .config import dump_config

    print(dump_config(args.preset), end="")
    return 0


_COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    _add_dopt, _add_replay, _add_slam, _add_evaluate, _add_worlds, _add_world, _add_explore, _add_bench,
    _add_config,
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slamstop",
        description="slamstop: uncertainty-driven stopping criteria for active graph-SLAM "
        "(Placed & Castellanos, IAV 2022). See README.md and docs/.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for add in _COMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SlamstopError as exc:
        print(f"slamstop {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"slamstop {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
