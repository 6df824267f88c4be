"""Run folders are whole or absent (issue 14, item 2; docs/reliability.md, the run-folder contract).

`slamstop explore` is started as a subprocess and killed (SIGINT, SIGKILL) at seeded random
moments; each time the folder must be absent, whole (the uninterrupted run's records), or
partial-marked (``run.json``: ``"complete": false``) with a replayable ``steps.jsonl`` that is a
clean prefix of the uninterrupted run's; every file parses (no truncated PNG, SVG, YAML, JSON,
PGM, g2o, TUM); after SIGKILL only the hidden sibling may remain, and the next run on the same
``--out`` removes it. Also: a non-empty ``--out`` is refused, a failed run leaves an older folder
intact, ``--overwrite`` replaces a folder whole (``slam`` into an explore folder keeps nothing of
explore's).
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
from slamstop.cli import main
from slamstop.io.atomic import staged_dir
from slamstop.io.steplog import read_steps
from slamstop.stopping import OrderedRecords

ARGS = ["explore", "--world", "room", "--seed", "1", "--max-time", "15"]
FINAL = {"config.yaml", "steps.jsonl", "graph.g2o", "map.yaml", "map.pgm", "trajectory.tum", "truth.tum",
         "run.json", "figures/map_graph.png", "figures/utility_area.png"}
MOMENTS = 3  # kills per signal (plus one during start-up)


def _cmd(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-c", "from slamstop.cli import run; run()",
            *ARGS, "--out", str(out), *extra]


RUN_SUFFIXES = {".png", ".pgm", ".svg", ".yaml", ".json", ".g2o", ".tum", ".jsonl"}


def _check_parses(folder: Path, *, killed: bool = False) -> None:
    """Every file of the folder is whole: it parses (the hidden sibling of a killed run may hold
    an atomic writer's temporary file too)."""
    for rel in files(folder):
        p = folder / rel
        if killed and p.name.startswith(".") and ".tmp" in p.name:
            continue
        assert not p.name.startswith("."), f"temporary file left: {rel}"
        assert p.suffix in RUN_SUFFIXES, f"unexpected file {rel}"
        check_parses(p)


def _validate(out: Path, reference: Path, *, killed: bool) -> str:
    """The folder's state ('absent', 'complete', 'partial'), asserting the contract."""
    siblings = [p.name for p in out.parent.iterdir() if p.name != out.name]
    if not killed:
        assert siblings == [], f"SIGINT or SIGTERM left {siblings}"
    else:
        assert all(s.startswith(f".{out.name}.stage-") or s.startswith(f".{out.name}.old-") for s in siblings)
        for s in siblings:  # what SIGKILL leaves is hidden and, since files are atomic, whole or a step prefix
            _check_parses(out.parent / s, killed=True)
    if not out.exists():
        return "absent"
    _check_parses(out)
    run = json.loads((out / "run.json").read_text())
    steps = (out / "steps.jsonl").read_bytes()
    ref = (reference / "steps.jsonl").read_bytes()
    if run.get("complete") is True:
        assert files(out) == FINAL
        assert steps == ref
        for name in ("graph.g2o", "trajectory.tum", "truth.tum", "map.pgm"):
            assert (out / name).read_bytes() == (reference / name).read_bytes(), name
        return "complete"
    assert run["complete"] is False and run["reason"], run
    assert steps and steps.endswith(b"\n") and ref.startswith(steps), "steps.jsonl is not a clean prefix"
    assert len(read_steps(out / "steps.jsonl", OrderedRecords())) >= 1
    assert files(out) <= FINAL
    return "partial"


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float, float]:
    """The uninterrupted run, the time its hidden folder appeared and the time it ended."""
    out = tmp_path_factory.mktemp("ref") / "run"
    t0 = time.monotonic()
    proc = subprocess.Popen(_cmd(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    appeared = _wait_stage(out, proc)
    assert proc.wait(60) == 0
    total = time.monotonic() - t0
    assert json.loads((out / "run.json").read_text())["complete"] is True and files(out) == FINAL
    return out, appeared, total


def _wait_stage(out: Path, proc: subprocess.Popen[bytes]) -> float:
    t0 = time.monotonic()
    while proc.poll() is None and not any(p.name.startswith(f".{out.name}.stage-") for p in out.parent.iterdir()):
        time.sleep(0.005)
    return time.monotonic() - t0


def _kill_run(out: Path, sig: int, delay: float, after_stage: bool) -> int:
    proc = subprocess.Popen(_cmd(out), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    if after_stage:
        _wait_stage(out, proc)
    time.sleep(delay)
    if proc.poll() is None:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert b"Traceback" not in err or not after_stage, err.decode()[-2000:]
    return proc.returncode


def test_killed_runs_leave_whole_or_partial_folders(tmp_path: Path, reference: tuple[Path, float, float]) -> None:
    ref, appeared, total = reference
    rng = np.random.default_rng(14)
    window = max(total - appeared, 0.2)
    # (signal, delay, after the hidden folder appeared): random moments over the run's writing
    # window (running, steps.jsonl growing, the final files and figures, the rename), one at start-up
    cases = [(sig, float(d), True) for sig in (signal.SIGINT, signal.SIGKILL)
             for d in rng.uniform(0.0, 1.05 * window, MOMENTS)]
    cases += [(sig, float(rng.uniform(0.0, appeared)), False) for sig in (signal.SIGINT, signal.SIGKILL)]
    # SIGTERM (`kill`) is a Ctrl-C for slamstop.cli.run: the same contract as SIGINT
    cases += [(signal.SIGTERM, float(rng.uniform(0.0, 1.05 * window)), True)]
    results: list[tuple[int, Path, int, int]] = []

    def work(k: int) -> None:
        sig, delay, after = cases[k]
        out = tmp_path / f"case{k}" / "run"
        out.parent.mkdir()
        results.append((k, out, sig, _kill_run(out, sig, delay, after)))

    for k in range(0, len(cases), 2):  # two at a time (keeps the file within a few tens of seconds)
        threads = [threading.Thread(target=work, args=(j,)) for j in range(k, min(k + 2, len(cases)))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    states = []
    for k, out, sig, rc in sorted(results, key=lambda r: r[0]):
        state = _validate(out, ref, killed=sig == signal.SIGKILL)
        states.append(state)
        if sig in (signal.SIGINT, signal.SIGTERM) and cases[k][2]:
            # -SIGINT: the signal came after main() had returned (the run was complete)
            assert rc in (0, 130) or (rc == -sig and state == "complete"), (k, rc, state)
        if sig == signal.SIGKILL:
            with staged_dir(out, overwrite=True):  # the next run on that --out removes what SIGKILL left
                pass
            assert [p.name for p in out.parent.iterdir()] == ["run"]
    assert len(states) == len(cases)
    print("states:", states)


def test_refused_failed_and_overwritten(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "run"
    assert main([*ARGS, "--out", str(out)]) == 0
    before = {rel: (out / rel).read_bytes() for rel in files(out)}
    capsys.readouterr()
    # a non-empty --out is refused: one line, exit 2, the folder untouched
    assert main([*ARGS, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"slamstop explore: error: {out} exists and is not empty; use --overwrite to replace it\n"
    # a run that fails before its first step record: --overwrite leaves the old folder intact
    import slamstop.bench.run as run_mod

    def boom(*args: object, **kwargs: object) -> None:
        from slamstop.errors import SlamstopError

        raise SlamstopError("the robot does not fit")

    monkeypatch.setattr(run_mod, "_explore_recorded", boom)
    assert main([*ARGS, "--out", str(out), "--overwrite"]) == 2
    assert {rel: (out / rel).read_bytes() for rel in files(out)} == before
    assert [p.name for p in tmp_path.iterdir()] == ["run"]
    monkeypatch.undo()
    # slam with --overwrite into the explore folder: slam's files only
    log = tmp_path / "a.clf"
    log.write_text("".join(f"FLASER 180 {' '.join(['1.0'] * 180)} {0.1 * k} 0 0 {0.1 * k} 0 0 {k} host {k}\n"
                           for k in range(30)))
    assert main(["slam", str(log), "--out", str(out)]) == 2
    assert "use --overwrite" in capsys.readouterr().err
    assert main(["slam", str(log), "--out", str(out), "--overwrite"]) == 0
    written = files(out)
    assert "truth.tum" not in written and "figures/map_graph.png" not in written and "steps.jsonl" in written
    assert json.loads((out / "run.json").read_text())["complete"] is True
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.clf", "run"]
    _check_parses(out)


def test_empty_out_folder_is_taken(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    os.chmod(out, 0o755)
    assert main([*ARGS[:-1], "5", "--out", str(out)]) == 0
    assert files(out) == FINAL


def test_the_plotting_modules_are_loaded_before_the_folder_is_staged(tmp_path: Path) -> None:
    """A signal that lands while one of matplotlib's pybind11 modules initialises comes out as
    ``ImportError: initialization failed`` (a traceback instead of a partial folder; seen once
    in `test_killed_runs_leave_whole_or_partial_folders`). So they are imported before the run
    folder is staged, by `explore` and by `slam`: checked in fresh interpreters, where nothing
    else has imported them."""
    code = (
        "import sys\n"
        "import slamstop.io.atomic as atomic\n"
        "raw = atomic.staged_dir\n"
        "def staged(*a, **k):\n"
        "    assert 'matplotlib._image' in sys.modules and 'matplotlib.backends._backend_agg' in sys.modules\n"
        "    print('loaded before staging')\n"
        "    return raw(*a, **k)\n"
        "atomic.staged_dir = staged\n"
        "from slamstop.bench.run import explore_to_dir\n"
        f"explore_to_dir('room', {str(tmp_path / 'run')!r}, seed=0, max_time=2.0)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "loaded before staging" in p.stdout and (tmp_path / "run" / "run.json").exists()
    # `slamstop slam` stages its folder in the CLI: the same there (a two-scan CARMEN log)
    beams = " ".join(["2.0"] * 181)
    log = tmp_path / "two.clf"
    log.write_text("".join(f"FLASER 181 {beams} {x} 0 0 {x} 0 0 {t} host {t}\n" for x, t in ((0.0, 1.0), (0.5, 2.0))))
    argv = ["slamstop", "slam", str(log), "--out", str(tmp_path / "slam")]
    head = code.split("from slamstop.bench.run")[0]
    code_slam = head + f"import slamstop.cli as cli\nsys.argv = {argv!r}\ncli.run()\n"
    p = subprocess.run([sys.executable, "-c", code_slam], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "loaded before staging" in p.stdout and (tmp_path / "slam" / "run.json").exists()
