"""benchmarks/bench_perturb.py: the comparison with run 0, the drift, the relations, and whole runs on a
simulated log."""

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


def test_drift_turns_each_step_by_the_distance_it_drives() -> None:
    """A straight drive of 1 m steps with 10 deg/m of drift: each step turns 10 deg more, so
    the odometry walks a regular 36-gon (back at the start after 36 steps); turning on the
    spot adds nothing."""
    bp = load("bench_perturb")
    from slamstop.io.carmen import CarmenLog

    n = 37
    odo = np.column_stack([np.arange(n, dtype=float), np.zeros(n), np.zeros(n)])
    odo = np.vstack([odo, [[36.0, 0.0, 1.0]]])  # then a turn on the spot
    log = CarmenLog(path="x", ranges=np.zeros((n + 1, 2)), hits=np.zeros((n + 1, 2), bool), angles=np.zeros(2),
                    laser_poses=odo, odometry=odo, timestamps=np.arange(n + 1.0), logger_timestamps=np.arange(n + 1.0),
                    odom_poses=np.zeros((0, 3)), odom_timestamps=np.zeros(0), max_range=5.0, n_malformed=0)
    d = bp.drifted(log, 10.0).odometry
    assert np.allclose(d[:, 2][:4], np.radians([0, 10, 20, 30]))
    assert np.allclose(np.hypot(*np.diff(d[:n, :2], axis=0).T), 1.0)  # the steps' lengths are kept
    assert np.allclose(d[36, :2], [0.0, 0.0], atol=1e-9)                # the 36-gon is closed
    assert np.isclose(d[37, 2] - d[36, 2], 1.0)                         # the turn on the spot as logged
    assert bp.drifted(log, 0.0) is log
    back = bp.drifted(log, -10.0).odometry                              # to the right: the mirror image
    assert np.allclose(back[:, 1], -d[:, 1]) and np.allclose(back[:n, 0], d[:n, 0])


def test_reference_relations_are_local_steps_and_revisits() -> None:
    """Local relations every 10 scans; loop relations between scans with >= 10 m of driving
    between them within 3 m (a 40 m square driven four times: each lap revisits the ones
    before), each the reference's motion."""
    bp = load("bench_perturb")
    t = np.arange(200.0)  # 1 s per scan, a 50 s lap of a 10 m square
    side = np.minimum(t % 50 / 12.5, 4.0)
    corner = np.array([[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]], float)
    k = np.minimum(side.astype(int), 3)
    xy = corner[k] + (side - k)[:, None] * (corner[k + 1] - corner[k])
    poses = np.column_stack([xy, np.zeros(len(t))])
    rel, n_local = bp.reference_relations(t, poses, max_loop=10_000)
    assert n_local == 19 and np.array_equal(rel.t1[:n_local], np.arange(0, 190, 10.0))
    loop_t1, loop_t2 = rel.t1[n_local:], rel.t2[n_local:]
    assert len(loop_t1) > 0 and np.all(loop_t2 - loop_t1 >= 12.5)  # 10 m at 0.8 m/s
    assert np.all(np.hypot(*(poses[loop_t2.astype(int), :2] - poses[loop_t1.astype(int), :2]).T) <= 3)
    # every revisit 50 s later (the same place, a lap on) is among them, and no pair 5 s apart
    pairs = set(zip(loop_t1.astype(int), loop_t2.astype(int), strict=True))
    assert {(a, a + 50) for a in range(150)} <= pairs and not any(b - a == 5 for a, b in pairs)
    from slamstop.graph.se2 import between
    a, b = rel.t1.astype(int), rel.t2.astype(int)
    assert np.allclose(rel.motion, between(poses[a], poses[b]))
    few, _ = bp.reference_relations(t, poses, max_loop=7)
    assert len(few) == n_local + 7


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
    runs, last = {}, {}
    for jobs, more in ((1, []), (2, ["--broken", "0"])):
        p = subprocess.run([sys.executable, str(script("bench_perturb")), str(log), "--runs", "2", "--max-range", "5",
                            "--turn", "1", *more,
                            "--split-x", "0", "--jobs", str(jobs), "--out", str(tmp_path / f"runs{jobs}")],
                           capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
        runs[jobs] = _rows(p.stdout)
        last[jobs] = p.stdout.strip().splitlines()[-1]
    # the ring holds (below), so no run is broken at 1 m, and every one at 0 m
    assert last[1] == "broken (a loop relation more than 1 m off run 0's): 0 of 2 runs"
    assert last[2] == "broken (a loop relation more than 0 m off run 0's): 2 of 2 runs (1, 2)"
    rows = runs[1]
    assert [r[0] for r in rows] == ["0 (as logged)", "1", "2"]
    assert rows[0][4] == "0.0" and rows[0][5].endswith("(1.00)")
    assert all(float(r[4]) < 5.0 for r in rows[1:])             # 1 % dropped: the ring stays a ring
    assert rows[0][6] == "0.0" and all(float(r[6]) > 0.5 for r in rows[1:])  # 1 deg/m: the odometry is off
    for r in rows[1:]:  # ... and the SLAM holds the ring all the same (mean / max of run 0's relations)
        assert all(float(r[c].split(" / ")[1]) < 0.3 for c in (7, 8)), r
    assert (tmp_path / "runs1" / "run_2" / "map.yaml").is_file()
    assert [r[:-1] for r in runs[2]] == [r[:-1] for r in rows]  # side by side: the same rows (not the times)
    # --first: other draws; run 3 drifts to the left as run 1 does, so without --drop it is run 1
    p = subprocess.run([sys.executable, str(script("bench_perturb")), str(log), "--runs", "1", "--first", "3",
                        "--max-range", "5", "--turn", "1", "--drop", "0", "--split-x", "0"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    again = _rows(p.stdout)
    assert [r[0] for r in again] == ["0 (as logged)", "3"]
    assert again[1][6] == rows[1][6]  # (the same drift: the same odometry error)
    # --reference: run 0's own trajectory as the reference gives the same rows, and run 0 is held
    # against it too (the same code: the same trajectory, no error)
    p = subprocess.run([sys.executable, str(script("bench_perturb")), str(log), "--runs", "2", "--max-range", "5",
                        "--turn", "1", "--split-x", "0", "--reference",
                        str(tmp_path / "runs1" / "run_0" / "trajectory.tum")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    ref_rows = _rows(p.stdout)
    assert ref_rows[0][7:9] == ["0.000 / 0.00", "0.000 / 0.00"]
    assert [r[:-1] for r in ref_rows[1:]] == [r[:-1] for r in rows[1:]]
    assert p.stdout.strip().splitlines()[-1] == (
        "broken (a loop relation more than 1 m off the reference's): 0 of 3 runs")


@pytest.mark.parametrize("opts, message", [
    (["x.clf", "--drop", "1.5"], "--drop must be in [0, 1), --runs >= 0, --jobs >= 1 and --turn finite"),
    (["x.clf", "--jobs", "0"], "--drop must be in [0, 1), --runs >= 0, --jobs >= 1 and --turn finite"),
    (["x.clf", "--turn", "nan"], "--drop must be in [0, 1), --runs >= 0, --jobs >= 1 and --turn finite"),
    (["x.clf", "--first", "0"], "--first must be >= 1 and --broken a finite number >= 0"),
    (["x.clf", "--broken", "-1"], "--first must be >= 1 and --broken a finite number >= 0"),
    (["x.clf", "--broken", "inf"], "--first must be >= 1 and --broken a finite number >= 0"),
    (["no-such.clf"], "no such log: no-such.clf"),
    (["x.clf", "--reference", "none.tum"], "--reference none.tum: "),
])
def test_bad_options_exit_2_before_any_run(opts: list[str], message: str, tmp_path: Path) -> None:
    (tmp_path / "x.clf").write_text("")  # (a log that is there: the options are checked first)
    p = subprocess.run([sys.executable, str(script("bench_perturb")), *opts], capture_output=True, text=True,
                       cwd=tmp_path)
    assert p.returncode == 2 and message in p.stderr and "| run |" not in p.stdout
