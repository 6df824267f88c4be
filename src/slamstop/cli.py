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


_COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [_add_dopt, _add_replay]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="slamstop", description=__doc__.splitlines()[0])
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
