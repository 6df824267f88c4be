"""Benchmark of the ROS 1 monitor node; writes the "## ROS 1 monitor node" section of docs/benchmarks.md.

    .venv/bin/python benchmarks/bench_ros1.py --write docs/benchmarks.md      # needs make ros1

The Intel Research Lab log (``../shared/data/logs/intel.clf.bz2``: 13 631 scans, 2 691 s) as
a bag (:func:`slamstop.io.bagconvert.carmen_to_bag`) is played ``--rate`` times faster than
real time (default 10x), with ``/clock``, into ``slamstop ros1 monitor`` (default settings,
``/use_sim_time``) by the ROS 1 integration test's player (``tests/ros/_ros1_player.py``),
with their own roscore in a private network namespace (``tests/ros/_harness.py``). Measured:

* whether every scan was processed: scans published, received and processed by the node (its
  final ``no_scans`` status, after the playback), and the node's step records against those of
  ``slamstop slam`` on the same bag (field by field);
* the lag: for each step, from the player publishing the scan that ended it to the player
  receiving that step's status (one clock, one process); steps are where the node does the
  most (a record, the grid brought up to date), so this bounds the per-scan lag from above.

Target (issue 12): at 10x the node processes every scan.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from slamstop.io import read_bag, read_carmen
from slamstop.io.bagconvert import carmen_to_bag
from slamstop.slam import run_slam
from slamstop.stopping import StepRecord, replay

from _docs import cpu_name, max_rel_diff, publish  # benchmarks/ is on sys.path when run as a script

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "ros"))
from _harness import Netns, ros_env  # noqa: E402  (the integration test's namespace helpers)
from _ros1_data import write_messages  # noqa: E402

SECTION = "## ROS 1 monitor node"
COMMAND = ".venv/bin/python benchmarks/bench_ros1.py --write docs/benchmarks.md"
INTEL = ROOT.parent / "shared" / "data" / "logs" / "intel.clf.bz2"
PY = ROOT / ".venv-ros1" / "bin" / "python"
STOP = "gamma:threshold=2,window=3"
DURATION_S = 2691.0


def run(rate: float, work: Path) -> dict:
    bag = carmen_to_bag(read_carmen(INTEL), work / "intel.mcap", "mcap")
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        want = [r.to_dict() for r in run_slam(read_bag(bag), step_distance=5.0).steps]
    offline_s = time.perf_counter() - t0
    trigger = replay([StepRecord(**d) for d in want], [STOP])[0]
    links = write_messages(bag, work / "messages.npz")
    cfg = {"messages": str(work / "messages.npz"), "tf_static": links, "rate": rate, "out": str(work / "out.json"),
           "ready": str(work / "ready"), "settle_s": 5.0, "wait_s": 120.0, "drain_s": 600.0}
    (work / "player.json").write_text(json.dumps(cfg))
    env = ros_env(work, ROS_MASTER_URI="http://127.0.0.1:11311", ROS_IP="127.0.0.1")
    load = os.getloadavg()[0]
    node_python = subprocess.run([str(PY), "-c", "import sys; print(sys.version.split()[0])"], capture_output=True,
                                 text=True, check=True).stdout.strip()
    with Netns(work) as ns:
        ns.spawn(["roscore", "-p", "11311"], env, "roscore")
        player = ns.spawn([str(PY), str(ROOT / "tests" / "ros" / "_ros1_player.py"), str(work / "player.json")],
                          env, "player")
        while not (work / "ready").exists() and player.poll() is None:
            time.sleep(0.1)
        node = ns.spawn([str(PY), "-m", "slamstop", "ros1", "monitor", "--scan-timeout-s", "2"], env, "node")
        rc = player.wait(timeout=DURATION_S / rate + 900)
        ns.stop(node)
        result = json.loads((work / "out.json").read_text()) if (work / "out.json").exists() else {}
        if rc != 0 or "error" in result or not result:
            raise SystemExit(f"player failed ({rc}, {result.get('error')}):\n{ns.log('player')}\n{ns.log('node')}")
    events = result["received"]
    statuses = [(e, json.loads(e["data"])) for e in events if e["topic"] == "status"]
    steps = [(e, s) for e, s in statuses if s["event"] == "step"]
    final = [s for _e, s in statuses if s["event"] == "no_scans"]
    pub = np.array(result["info"]["published"], dtype=float)   # (stamp ns, publish time)
    pub = pub[np.argsort(pub[:, 0])]
    stamps = np.array([round(s["stamp"] * 1e9) for _e, s in steps], dtype=float)
    k = np.clip(np.searchsorted(pub[:, 0], stamps), 1, len(pub) - 1)
    k = np.where(np.abs(pub[k - 1, 0] - stamps) < np.abs(pub[k, 0] - stamps), k - 1, k)  # the nearest stamp
    assert np.all(np.abs(pub[k, 0] - stamps) < 1e3), "a step's stamp is no published scan's"
    lags = np.array([e["t"] for e, _s in steps]) - pub[k, 1]
    counts = final[-1]["counts"] if final else steps[-1][1]["counts"]
    got = [s["record"] for _e, s in steps]
    return {
        "rate": rate, "scans": result["info"]["scans"], "received": counts.get("scans", 0),
        "processed": counts.get("processed", 0),
        "dropped": {k: v for k, v in counts.items() if k.startswith("dropped") or k == "errors"},
        "steps": len(got), "steps_offline": len(want),
        "max_rel": max_rel_diff(got, want) if len(got) == len(want) else float("inf"),
        "lag_p50": float(np.percentile(lags, 50)), "lag_p95": float(np.percentile(lags, 95)),
        "lag_max": float(lags.max()), "play_s": result["info"]["played_s"], "offline_s": offline_s,
        "stop_node": next((s["step"] for _e, s in steps if s["stopped"]), None), "stop_replay": trigger.step,
        "stop_msgs": sum(e["topic"] == "stop" for e in events), "final_status": bool(final), "load": load,
        "node_python": node_python,
    }


def table(r: dict) -> str:
    equal = "equal (max rel. diff {:.1e})".format(r["max_rel"]) if np.isfinite(r["max_rel"]) else "DIFFER"
    dropped = ", ".join(f"{k} {v}" for k, v in r["dropped"].items()) or "none"
    return "\n".join([
        f"Command: `{COMMAND}` ({cpu_name()}; the node and the player on Python {r['node_python']} (ROS 1's), the "
        f"offline SLAM on {sys.version.split()[0]}; "
        f"{time.strftime('%Y-%m-%d')}; load average {r['load']:.1f} at the start, the machine's 2 cores shared with "
        "other work). The Intel log (13 631 scans, 180 beams, 2 691 s) as a bag (`carmen_to_bag`: one LaserScan "
        f"and one Odometry per scan) played at {r['rate']:g}x real time with `/clock` by `tests/ros/_ros1_player.py` "
        "into `slamstop ros1 monitor` (defaults: 5 m steps, stop `gamma:threshold=2,window=3`; `/use_sim_time`), "
        "with their own roscore in a private network namespace (TCPROS over loopback).",
        "",
        "| playback | scans published | received | processed | dropped | steps (node / `slamstop slam`) | "
        "step records | lag p50 (s) | lag p95 (s) | lag max (s) | stop step (node / replay) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        f"| {r['rate']:g}x, {r['play_s']:.0f} s | {r['scans']} | {r['received']} | {r['processed']} | {dropped} | "
        f"{r['steps']} / {r['steps_offline']} | {equal} | {r['lag_p50']:.3f} | {r['lag_p95']:.3f} | "
        f"{r['lag_max']:.3f} | {r['stop_node']} / {r['stop_replay']} |",
        "",
        f"Lag: from the player publishing the scan that ends a step to the player receiving that step's "
        f"`slamstop/status` (one clock, one process), at each of the {r['steps']} steps (where the node does "
        "the most: the scan, the record, the grid brought up to date; scans between steps are not timed). Received "
        "and processed: the node's own counts in its last status "
        + ("(a `no_scans` event after the playback). " if r["final_status"] else "(its last step). ")
        + f"`slamstop slam` on the same bag took {r['offline_s']:.1f} s in one process before the playback (the "
        f"log's {DURATION_S / r['offline_s']:.0f}x real time).",
    ])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=10.0, help="playback speed (x real time)")
    ap.add_argument("--write", type=Path, default=None, help="rewrite the section in this file")
    a = ap.parse_args()
    if not INTEL.exists():
        raise SystemExit(f"no {INTEL}: the Intel log is needed")
    if not PY.exists():
        raise SystemExit(f"no {PY}: make ros1 builds it")
    with tempfile.TemporaryDirectory() as tmp:
        result = run(a.rate, Path(tmp))
    print(json.dumps(result), file=sys.stderr)
    publish(table(result), a.write, SECTION)


def _from_json(text: str, write: Path | None) -> None:
    """Write the section from a run's result (the JSON line the benchmark prints on stderr)."""
    publish(table(json.loads(text)), write, SECTION)


if __name__ == "__main__":
    main()
