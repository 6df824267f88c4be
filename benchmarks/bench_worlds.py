"""Benchmark of the generated worlds; writes the "## Generated worlds" section of docs/benchmarks.md.

    .venv/bin/python benchmarks/bench_worlds.py --write docs/benchmarks.md

For office floors from 10 x 10 m to 200 x 200 m at 0.05 m/cell, side by side in one process:
the layout alone (``office_layout``: walls, doors, clutter on the cell grid) and the whole
``generate_world`` (the layout plus the ``World`` built from it, whose raycasting distance
transform is most of the cost), best of several runs; with the floor's contents (rooms, doors,
free area, share of the free area a 0.2 m robot covers). Target (issue 15, item 4): well under a
second for 54 x 59 m.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

from slamstop.sim import World
from slamstop.sim.generators import generate_world, office_layout, parse_world_spec

from _docs import cpu_name, publish  # benchmarks/ is on sys.path when run as a script

SECTION = "## Generated worlds"
COMMAND = ".venv/bin/python benchmarks/bench_worlds.py --write docs/benchmarks.md"
SIZES = ("10x10", "20x15", "40x30", "54x59", "100x100", "200x200")


def best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, help="markdown file whose generated-worlds section to (re)write")
    ap.add_argument("--repeats", type=int, default=5, help="runs per size (the best is reported)")
    args = ap.parse_args(argv)

    rows = []
    for size in SIZES:
        spec_text = f"office:size={size},seed=0"
        spec = parse_world_spec(spec_text)[1]
        repeats = args.repeats if spec.width * spec.height <= 60 * 60 else max(1, args.repeats // 2)
        t_layout = best_of(lambda spec=spec: office_layout(spec), repeats)
        t_world = best_of(lambda s=spec_text: generate_world(s), repeats)
        w = generate_world(spec_text)
        lay = office_layout(spec)
        t_init = best_of(lambda lay=lay, w=w: World(lay.occupied, w.resolution, w.origin, w.start), repeats)
        covered = w.reachable_free_area(0.2) / w.free_area
        rows.append((size, w.shape, len(lay.rooms), len(lay.doors), w.free_area, covered, t_layout, t_init, t_world))

    lines = [
        f"Command: `{COMMAND}` ({cpu_name()}, one thread, Python {platform.python_version()}, numpy "
        f"{np.__version__}; {time.strftime('%Y-%m-%d')}). `office:size=WxH,seed=0` at 0.05 m/cell, other keys at "
        f"their defaults; times are the best of {args.repeats} runs ({max(1, args.repeats // 2)} for the two "
        "largest), measured side by "
        "side in one process. *layout*: `office_layout` (walls, doors, clutter on the cell grid); "
        "*World()*: building a `World` from that grid alone (its raycasting distance transform; the same "
        "for any map of that size, e.g. a map_server YAML); *generate_world*: both, what `--world SPEC` "
        "costs. *covered*: share of the free area a 0.2 m robot's body reaches from the start (the rest: "
        "corners and slots narrower than the robot). The host is shared, so times move by tens of percent "
        "from run to run.",
        "",
        "| size (m) | cells | rooms | doors | free (m²) | covered | layout (s) | World() (s) | generate_world (s) "
        "| layout / generate_world |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for size, shape, rooms, doors, free, covered, tl, ti, tw in rows:
        lines.append(f"| {size} | {shape[1]} x {shape[0]} | {rooms} | {doors} | {free:,.0f} | {100 * covered:.1f} % "
                     f"| {tl:.3f} | {ti:.3f} | {tw:.3f} | {tl / tw:.2f} |")
    t54 = next(r for r in rows if r[0] == "54x59")
    lines += ["", f"Target: 54 x 59 m well under a second: layout {t54[6]:.3f} s, whole `generate_world` "
              f"{t54[8]:.2f} s ({'met' if t54[8] < 1.0 else 'NOT met'}; the layout is "
              f"{100 * t54[6] / t54[8]:.0f} % of it)."]
    publish("\n".join(lines), args.write, SECTION)
    return 0


if __name__ == "__main__":
    sys.exit(main())
