"""Benchmark of the bag reader; writes the "## Bag reading" section of docs/benchmarks.md.

    .venv/bin/python benchmarks/bench_bags.py --write docs/benchmarks.md

The Intel Research Lab log (``../shared/data/logs/intel.clf.bz2``: 13 631 scans of 180 beams)
is converted with :func:`slamstop.io.bagconvert.carmen_to_bag` (the converter of
``tests/io/test_bags_intel.py``) to a ROS 1 ``.bag`` and a ROS 2 ``.mcap`` (one LaserScan and one
Odometry per scan, and ``/tf_static``), and to both again ten times over (``repeat=10``).
Measured:

* **speed**: LaserScans decoded per second by :func:`slamstop.io.read_bag` on the 1x bags (the
  whole call: open, decode every scan and odometry message, interpolate, build the log), the
  best of ``--repeat`` runs in this process;
* **memory**: the peak resident memory of one ``read_bag`` in a fresh process (``ru_maxrss``),
  less the process's memory before the call (interpreter, numpy, rosbags imported), for the 1x and 10x
  bags, beside the size of what it returns (the log's arrays) and the size of the bag file.
  Streaming means the reader's memory grows with its output, not with the file: nothing of
  the file is held, only the decoded arrays.

* **the same SLAM run** (``--slam``): ``run_slam`` (default settings, a step every metre) over
  the CARMEN log and over each 1x bag, node count, loop closures and the RMSE / maximum of the
  per-scan trajectory against the CARMEN run's (no alignment: both start at the first node). A
  fourth run, the CARMEN log with every range multiplied by 1 + 1e-9, shows how much the SLAM
  itself moves under an input change that small (the front end's decisions are discrete), so the
  bags' numbers can be read against it.

Target (issue 11): >= 5000 LaserScans/s; memory flat on a bag ten times the Intel log; through
the SLAM, node count within 1 % and trajectory within 0.02 m RMSE of the CARMEN run's.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from slamstop.io import CarmenLog, read_bag, read_carmen
from slamstop.io.bagconvert import carmen_to_bag
from slamstop.slam import SlamConfig
from slamstop.slam.pipeline import run_slam

from _docs import cpu_name, publish  # benchmarks/ is on sys.path when run as a script

SECTION = "## Bag reading"
COMMAND = ".venv/bin/python benchmarks/bench_bags.py --slam --write docs/benchmarks.md"
INTEL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "logs" / "intel.clf.bz2"

#: run in a fresh interpreter: memory before and at the peak of one read_bag, and the output's size
_PROBE = r"""
import json, resource, sys, time
import numpy as np
import rosbags.highlevel, rosbags.rosbag1, rosbags.rosbag2, rosbags.serde  # imported before "before"
from rosbags.typesys import Stores, get_typestore
from slamstop.io import read_bag
get_typestore(Stores.ROS1_NOETIC), get_typestore(Stores.ROS2_HUMBLE)

def rss_kib():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0

before = rss_kib()
t0 = time.perf_counter()
log = read_bag(sys.argv[1])
seconds = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
arrays = [v for v in vars(log).values() if isinstance(v, np.ndarray)]
print(json.dumps({"scans": log.n_scans, "seconds": seconds, "before_kib": before, "peak_kib": peak,
                  "output_bytes": sum(a.nbytes for a in arrays)}))
"""


def probe(path: Path) -> dict[str, float]:
    out = subprocess.run([sys.executable, "-c", _PROBE, str(path)], capture_output=True, text=True, check=True)
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def slam_rows(log: CarmenLog, bags: dict[str, Path]) -> list[str]:
    """The same SLAM run from the CARMEN log, each bag and a 1e-9 perturbation of the log."""
    runs: dict[str, CarmenLog] = {"CARMEN log": log}
    runs.update({label: read_bag(path) for label, path in bags.items()})
    runs["CARMEN log, ranges x (1 + 1e-9) (the SLAM's own sensitivity)"] = dataclasses.replace(
        log, ranges=log.ranges * (1 + 1e-9))
    rows = ["### The same SLAM run from the bags (the whole log)\n",
            "`run_slam(log, SlamConfig(), step_distance=1.0)`; trajectory: every scan's corrected pose, "
            "compared with the CARMEN run's scan by scan, no alignment.\n",
            "| input | nodes | loop closures | trajectory RMSE vs CARMEN (m) | max (m) | wall (s) |",
            "|---|---|---|---|---|---|"]
    ref = None
    for label, data in runs.items():
        t0 = time.perf_counter()
        run = run_slam(data, SlamConfig(), step_distance=1.0)
        wall = time.perf_counter() - t0
        poses = run.trajectory()[1]
        if ref is None:
            ref, rmse, worst = poses, 0.0, 0.0
        else:
            e = np.hypot(poses[:, 0] - ref[:, 0], poses[:, 1] - ref[:, 1])
            rmse, worst = math.sqrt(float(np.mean(e**2))), float(e.max())
        print(f"bench_bags: SLAM over {label}: {run.graph.n_nodes} nodes, {wall:.0f} s", file=sys.stderr)
        rows.append(f"| {label} | {run.graph.n_nodes} | {run.graph.n_loop_closures} | {rmse:.4f} | "
                    f"{worst:.4f} | {wall:.0f} |")
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--write", type=Path, help="markdown file whose bag-reading section to (re)write")
    ap.add_argument("--repeat", type=int, default=5, help="timing runs of each 1x bag (the fastest is kept)")
    ap.add_argument("--times", type=int, default=10, help="the large bags hold the log this many times")
    ap.add_argument("--log", type=Path, default=INTEL, help="the CARMEN log (default: the Intel log)")
    ap.add_argument("--slam", action="store_true",
                    help="also run the SLAM over the log and the 1x bags and compare the trajectories (~5 min)")
    ap.add_argument("--workdir", type=Path, default=None,
                    help="folder for the bags (kept, and reused when present); default: a temporary folder")
    args = ap.parse_args()
    if not args.log.is_file():
        print(f"bench_bags: {args.log} not found (../shared/data/logs/, see DESIGN.md)", file=sys.stderr)
        return 2

    with tempfile.TemporaryDirectory() as tmp:
        work = args.workdir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        log = read_carmen(args.log)
        bags: dict[tuple[str, int], Path] = {}
        build: dict[tuple[str, int], float] = {}
        for kind, ext in (("ros1", "bag"), ("mcap", "mcap")):
            for times in (1, args.times):
                path = work / f"{args.log.name.split('.')[0]}-x{times}.{ext}"
                t0 = time.perf_counter()
                if not path.exists():
                    carmen_to_bag(log, path, kind, repeat=times)
                    build[kind, times] = time.perf_counter() - t0
                bags[kind, times] = path

        rates: dict[str, float] = {}
        for kind in ("ros1", "mcap"):
            read_bag(bags[kind, 1])  # warm-up (imports, typestore, page cache)
            best = float("inf")
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                n = read_bag(bags[kind, 1]).n_scans
                best = min(best, time.perf_counter() - t0)
            rates[kind] = n / best
        mem = {key: probe(path) for key, path in bags.items()}
        sizes = {key: path.stat().st_size for key, path in bags.items()}
        slam = slam_rows(log, {"ROS 1 `.bag`": bags["ros1", 1], "ROS 2 `.mcap`": bags["mcap", 1]}) if args.slam else []

    mib = 1024 * 1024
    rows = [
        f"Command: `{COMMAND}` ({cpu_name()}, Python {platform.python_version()}; "
        f"{time.strftime('%Y-%m-%d')}; the machine shared with other work, so rates are the fastest of "
        f"{args.repeat} runs). The Intel log ({log.n_scans} scans, {log.n_beams} beams) converted by "
        "`slamstop.io.bagconvert.carmen_to_bag`: one `sensor_msgs/LaserScan` and one `nav_msgs/Odometry` "
        "per scan, and `/tf_static`.\n",
        "### Speed (`read_bag`, the whole call, 1x bags)\n",
        "| bag | scans | LaserScans/s | µs/scan (with its Odometry) |",
        "|---|---|---|---|",
    ]
    for kind, label in (("ros1", "ROS 1 `.bag`"), ("mcap", "ROS 2 `.mcap`")):
        rows.append(f"| {label} | {log.n_scans} | {rates[kind]:,.0f} | {1e6 / rates[kind]:.0f} |")
    met = min(rates.values()) >= 5000
    rows.append(f"\nTarget >= 5000 LaserScans/s: {'met' if met else 'NOT met'}.\n")
    rows += [
        f"### Memory (one `read_bag` in a fresh process; 1x and {args.times}x the log)\n",
        "Peak: `ru_maxrss` less the resident memory before the call (interpreter, numpy, rosbags and its type "
        "stores imported). "
        "Output: the arrays of the returned log (ranges float64, hits, poses, stamps).\n",
        "| bag | scans | file (MiB) | output (MiB) | peak (MiB) | peak / output | beyond the output per scan "
        "(KiB) | scans/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for kind, label in (("ros1", "ROS 1 `.bag`"), ("mcap", "ROS 2 `.mcap`")):
        for times in (1, args.times):
            m = mem[kind, times]
            peak = (m["peak_kib"] - m["before_kib"]) * 1024
            rows.append(f"| {label} {times}x | {int(m['scans'])} | {sizes[kind, times] / mib:.1f} | "
                        f"{m['output_bytes'] / mib:.1f} | {peak / mib:.1f} | {peak / m['output_bytes']:.2f} | "
                        f"{(peak - m['output_bytes']) / m['scans'] / 1024:.2f} | {m['scans'] / m['seconds']:,.0f} |")

    def growth(kind: str) -> float:
        big, one = mem[kind, args.times], mem[kind, 1]
        peak = (big["peak_kib"] - big["before_kib"]) - (one["peak_kib"] - one["before_kib"])
        return peak * 1024 / (big["output_bytes"] - one["output_bytes"])

    rows.append(
        f"\nFrom 1x to {args.times}x the peak grows by {growth('ros1'):.2f} (ROS 1) and {growth('mcap'):.2f} "
        "(MCAP) times the growth of the output: the reader holds the arrays it returns and about nothing else "
        "per scan, nothing of the file (the rest of the 1x peak is a constant: first-call set-up and the "
        "allocator). Before the fix in `io.bags` (commit 1246528: rows kept as per-scan arrays, stacked, then "
        "reordered) the 10x peaks were 729 / 685 MiB, 3.3 / 3.1 times the output.")
    if build:
        made = ", ".join(f"{kind} {times}x {s:.0f} s" for (kind, times), s in sorted(build.items()))
        rows.append(f"\nWriting the bags (`carmen_to_bag`, this run): {made}.")
    rows += ["", *slam] if slam else []
    publish("\n".join(rows), args.write, SECTION)
    return 0


if __name__ == "__main__":
    sys.exit(main())
