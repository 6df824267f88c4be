"""A multi-process sweep killed at random moments (issue 14; docs/reliability.md, the run-folder contract).

``slamstop bench --jobs 2`` over three short runs (so one run waits in the queue) is started in
a session of its own and signalled at seeded random moments of its run: SIGINT to the whole
process group (a terminal's Ctrl-C), SIGTERM to the sweep process only (``kill``), SIGKILL to
the sweep process only (the OOM killer; its workers must not outlive it). Each time:

* every run folder is absent, complete (byte-equal to the uninterrupted sweep's) or partial
  (``run.json`` ``"complete": false`` with a reason, ``steps.jsonl`` a clean prefix of the
  uninterrupted run's); every file of the sweep folder parses (PNG, SVG, CSV, Markdown, TeX,
  JSON, YAML, g2o, TUM, steps); no hidden file or folder but what SIGKILL leaves (hidden
  siblings, atomic writers' temporary files);
* no process of the sweep's process group is left once the sweep process has exited;
* the same command again completes the sweep: ``results.csv``, ``table.md``, ``table.tex``,
  every run folder and ``bench.json`` (but its wall-clock fields) equal the uninterrupted
  sweep's, and nothing hidden is left anywhere.

``SLAMSTOP_SWEEP_KILLS=N`` adds N more seeded moments per signal (a longer campaign).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from _outputs import check_parses, files  # tests/ is on sys.path (rootdir conftest)

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table in /proc")]

ARGS = ["bench", "--preset", "smoke", "--seeds", "3", "--jobs", "2", "--max-time", "8",
        "--criteria", "temporal:limit_s=4"]
RUN_FILES = {"config.yaml", "steps.jsonl", "graph.g2o", "map.yaml", "map.pgm", "trajectory.tum", "truth.tum",
             "run.json", "figures/map_graph.png", "figures/utility_area.png", "triggers/temporal_limit_s=4.png"}
TABLES = ("results.csv", "table.md", "table.tex")
WALL_CLOCK = ("wall_time_s", "real_time_factor", "out_dir")
EXTRA = int(os.environ.get("SLAMSTOP_SWEEP_KILLS", "0"))


def _cmd(out: Path) -> list[str]:
    return [sys.executable, "-c", "from slamstop.cli import run; run()", *ARGS, "--out", str(out)]


def _hidden(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob(".*"))


def _group_left(pgid: int) -> list[str]:
    """The processes (not zombies) of process group ``pgid``."""
    left = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[2]) == pgid and fields[0] != "Z":
            left.append(f"{d.name} {fields[0]} {stat[:stat.rindex(')') + 1]}")
    return left


def _wait_group_gone(pgid: int, timeout: float = 10.0) -> list[str]:
    end = time.monotonic() + timeout
    while (left := _group_left(pgid)) and time.monotonic() < end:
        time.sleep(0.05)
    return left


def _start(out: Path) -> subprocess.Popen[bytes]:
    """The sweep in a session of its own; stderr goes to a file beside ``out`` (a pipe would
    stay open as long as an orphan worker lives)."""
    with open(out.parent / f"{out.name}.stderr", "ab") as err:
        return subprocess.Popen(_cmd(out), stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)


def _finish(out: Path, proc: subprocess.Popen[bytes]) -> tuple[int, bytes, list[str]]:
    """Wait for the sweep process; its exit code, stderr, and what is left of its process group
    (killed then, so that nothing outlives the test)."""
    rc = proc.wait(timeout=300)
    left = _wait_group_gone(proc.pid)
    if left:
        os.killpg(proc.pid, signal.SIGKILL)
    return rc, (out.parent / f"{out.name}.stderr").read_bytes(), left


def _wait_runs_started(out: Path, proc: subprocess.Popen[bytes]) -> float:
    """Seconds until the first run's hidden folder appears (or the sweep ends)."""
    t0 = time.monotonic()
    while proc.poll() is None and not list((out / "room").glob(".seed_*.stage-*")):
        time.sleep(0.005)
    return time.monotonic() - t0


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float, float]:
    """The uninterrupted sweep, the time its first run folder appeared and the time it ended."""
    out = tmp_path_factory.mktemp("ref") / "bench"
    t0 = time.monotonic()
    proc = _start(out)
    appeared = _wait_runs_started(out, proc)
    rc, err, left = _finish(out, proc)
    total = time.monotonic() - t0
    assert rc == 0 and not left, (err.decode()[-2000:], left)
    assert json.loads((out / "bench.json").read_text())["complete"] is True
    for k in range(3):
        assert files(out / "room" / f"seed_{k}") == RUN_FILES
    assert _hidden(out) == [] and sorted(p.name for p in out.parent.iterdir()) == ["bench", "bench.stderr"]
    return out, appeared, total


def _bench_doc(out: Path) -> dict[str, object]:
    doc = json.loads((out / "bench.json").read_text())
    doc["runs"] = [{k: v for k, v in r.items() if k not in WALL_CLOCK} for r in doc["runs"]]
    return doc


def _validate_run(folder: Path, ref: Path) -> str:
    """A run folder's state ('absent', 'complete', 'partial'), asserting the contract."""
    if not folder.exists():
        return "absent"
    for rel in files(folder):
        assert not Path(rel).name.startswith("."), f"temporary file in a run folder: {folder / rel}"
        check_parses(folder / rel)
    run = json.loads((folder / "run.json").read_text())
    steps = (folder / "steps.jsonl").read_bytes()
    ref_steps = (ref / "steps.jsonl").read_bytes()
    if run.get("complete") is True:
        assert files(folder) == RUN_FILES
        for name in ("steps.jsonl", "graph.g2o", "trajectory.tum", "truth.tum", "map.pgm", "config.yaml"):
            assert (folder / name).read_bytes() == (ref / name).read_bytes(), folder / name
        return "complete"
    assert run["complete"] is False and run["reason"], run
    assert steps and steps.endswith(b"\n") and ref_steps.startswith(steps), f"{folder}: not a clean prefix"
    assert files(folder) <= RUN_FILES
    return "partial"


def _validate(out: Path, ref: Path, sig: int) -> list[str]:
    """The states of the sweep's run folders after ``sig``, asserting the contract."""
    if not out.exists():
        return ["absent"] * 3
    killed = sig == signal.SIGKILL
    for rel in _hidden(out):
        name = Path(rel).name
        # SIGKILL leaves a run being written in its hidden sibling, a file being written in its temporary file
        assert killed and (".stage-" in name or ".old-" in name or ".tmp" in name), f"{sig!r} left {rel}"
    for rel in files(out):
        if ".tmp" not in Path(rel).name:  # whole files (in a hidden sibling too), but a writer's temporary
            check_parses(out / rel)
    doc = json.loads((out / "bench.json").read_text())
    if killed:
        assert doc["complete"] is True or doc.get("reason") == "running", doc
    else:
        assert doc["complete"] is True or doc.get("reason") == "interrupted (KeyboardInterrupt)", doc
    if doc["complete"] is True:
        for name in TABLES:
            assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    states = [_validate_run(out / "room" / f"seed_{k}", ref / "room" / f"seed_{k}") for k in range(3)]
    for k, state in enumerate(states):  # a run folder in place has its figures (SVGs hold a date)
        if state == "complete":
            for kind in ("gamma", "trajectory", "triggers"):
                for ext in ("png", "svg"):
                    assert (out / f"figures/room_seed{k}_{kind}.{ext}").is_file(), (k, kind, ext)
    return states


def _kill(out: Path, sig: int, to_group: bool, delay: float) -> tuple[int, bytes, list[str]]:
    proc = _start(out)
    _wait_runs_started(out, proc)
    time.sleep(delay)
    if proc.poll() is None:
        if to_group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
    return _finish(out, proc)


def test_killed_sweeps_leave_whole_runs_and_resume_to_the_same_results(
        tmp_path: Path, reference: tuple[Path, float, float]) -> None:
    ref, appeared, total = reference
    rng = np.random.default_rng(1414)
    window = max(total - appeared, 0.5)
    # (signal, to the whole group, delay after the first run folder appeared)
    kinds = [(signal.SIGINT, True), (signal.SIGTERM, False), (signal.SIGKILL, False)]
    cases = [(sig, group, float(rng.uniform(0.1, 0.9) * window)) for sig, group in kinds]
    cases += [(sig, group, float(d)) for sig, group in kinds for d in rng.uniform(0.0, 1.05 * window, EXTRA)]
    results: dict[int, tuple[int, bytes, list[str], list[str]]] = {}
    failures: dict[int, BaseException] = {}

    def work(k: int) -> None:
        sig, group, delay = cases[k]
        out = tmp_path / f"case{k}" / "bench"
        out.parent.mkdir()
        try:
            rc, err, left = _kill(out, sig, group, delay)
            states = _validate(out, ref, sig) if not left else []
            # the same command again: the sweep completes, as if never interrupted
            (out.parent / "bench.stderr").unlink()
            again, again_err, again_left = _finish(out, _start(out))
        except BaseException as exc:  # re-raised below, in the test's thread
            failures[k] = exc
            return
        resumed = f"\nresumed rc {again}".encode()
        results[k] = (rc, err + b"\n--- resumed:\n" + again_err + resumed, left + again_left, states)

    for k in range(0, len(cases), 3):  # three sweeps at a time
        threads = [threading.Thread(target=work, args=(j,)) for j in range(k, min(k + 3, len(cases)))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    for k, exc in failures.items():
        raise AssertionError(f"case {k} {cases[k]}") from exc
    assert sorted(results) == list(range(len(cases)))
    for k, (rc, err, left, states) in sorted(results.items()):
        sig, group, delay = cases[k]
        where = f"case {k}: {signal.Signals(sig).name} to the {'group' if group else 'sweep'} after {delay:.2f} s"
        assert left == [], f"{where}: processes left behind: {left}"
        assert b"Traceback" not in err, f"{where}: {err.decode()[-3000:]}"
        assert err.rstrip().endswith(b"resumed rc 0"), f"{where}: {err.decode()[-3000:]}"
        if sig == signal.SIGKILL:
            assert rc == -signal.SIGKILL or rc == 0, (where, rc)
        else:
            assert rc in (0, 130), (where, rc)
        out = tmp_path / f"case{k}" / "bench"
        for name in TABLES:
            assert (out / name).read_bytes() == (ref / name).read_bytes(), f"{where}: {name} differs"
        assert _bench_doc(out) == _bench_doc(ref), where
        assert files(out) == files(ref), f"{where}: {files(out) ^ files(ref)}"
        for rel in files(ref):
            if rel.endswith((".yaml", ".g2o", ".tum", ".pgm", ".jsonl", ".csv", ".md", ".tex")):
                assert (out / rel).read_bytes() == (ref / rel).read_bytes(), f"{where}: {rel}"
        assert _hidden(out) == [] and sorted(p.name for p in out.parent.iterdir()) == ["bench", "bench.stderr"], where
        print(where, "->", states)
