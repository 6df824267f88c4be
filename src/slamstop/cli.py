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
    raise SlamstopError("not implemented yet")


_COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [_add_dopt]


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
