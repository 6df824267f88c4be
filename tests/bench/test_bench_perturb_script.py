"""benchmarks/bench_perturb.py: the comparison with run 0, and a whole run on a simulated log."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _scripts import load, script

from slamstop.slam import WallDirection

SLAM_TESTS = Path(__file__).resolve().parents[1] / "slam"


def _part(direction: float | None) -> WallDirection:
    return WallDirection(0.0, 1.0, 0.0, 1.0, 100, 50, direction, None if direction is None else 1.0)


def test_the_turn_from_run_0_is_the_largest_turn_of_a_part_modulo_90() -> None:
    bp = load("bench_perturb")
    ref = [_part(86.7), _part(86.5), _part(88.6)]
    assert bp.turn_from(ref, ref) == 0.0
    # a doubled map: every part turned by about 23 degrees (the parts agree among themselves)
    doubled = [_part(63.9), _part(63.1), _part(63.3)]
    assert bp.turn_from(doubled, ref) == pytest.approx(25.3)
    assert bp.turn_from([_part(1.0), _part(None), _part(88.0)], ref) == pytest.approx(4.3)  # 1 vs 86.7: 4.3 mod 90
    assert bp.turn_from([_part(None)] * 3, ref) is None
    with pytest.raises(ValueError, match="2 parts against 3"):
        bp.turn_from(ref[:2], ref)


def _rows(stdout: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip("|").split("|")] for line in stdout.splitlines()
            if line.startswith("| ") and not line.startswith("| run")]


@pytest.mark.slow
def test_a_run_prints_one_row_per_run_with_run_0_as_its_own_reference(tmp_path: Path) -> None:
    sys.path.insert(0, str(SLAM_TESTS))
    try:
        from _drive import drive, loop_path, ring_world, write_flaser_log
    finally:
        sys.path.remove(str(SLAM_TESTS))
    from slamstop.sim import Laser

    laser = Laser(fov_deg=180.0, beams=181, max_range=5.0, noise_std=0.01)
    _T, odo, R, _H, _ang = drive(ring_world(), loop_path(1.15), np.random.default_rng(5), laser=laser)
    log = tmp_path / "sim.clf"
    write_flaser_log(log, odo, R)
    runs = {}
    for jobs in (1, 2):
        p = subprocess.run([sys.executable, str(script("bench_perturb")), str(log), "--runs", "2", "--max-range", "5",
                            "--split-x", "0", "--jobs", str(jobs), "--out", str(tmp_path / f"runs{jobs}")],
                           capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
        runs[jobs] = _rows(p.stdout)
    rows = runs[1]
    assert [r[0] for r in rows] == ["0 (as logged)", "1", "2"]
    assert rows[0][4] == "0.0" and rows[0][5].endswith("(1.00)")
    assert all(float(r[4]) < 5.0 for r in rows[1:])             # 1 % dropped: the ring stays a ring
    assert (tmp_path / "runs1" / "run_2" / "map.yaml").is_file()
    assert [r[:-1] for r in runs[2]] == [r[:-1] for r in rows]  # side by side: the same rows (not the times)


@pytest.mark.parametrize("opts, message", [
    (["x.clf", "--drop", "1.5"], "--drop must be in [0, 1), --runs >= 0 and --jobs >= 1"),
    (["x.clf", "--jobs", "0"], "--drop must be in [0, 1), --runs >= 0 and --jobs >= 1"),
    (["no-such.clf"], "no such log: no-such.clf"),
])
def test_bad_options_exit_2_before_any_run(opts: list[str], message: str, tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, str(script("bench_perturb")), *opts], capture_output=True, text=True,
                       cwd=tmp_path)
    assert p.returncode == 2 and message in p.stderr and "| run |" not in p.stdout
