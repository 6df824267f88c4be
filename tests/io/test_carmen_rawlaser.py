"""CARMEN reader: RAWLASER1 lines (the laser module's scans, no pose) with the odometry
interpolated from the ODOM lines."""

from __future__ import annotations

import bz2
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from slamstop.errors import FormatError
from slamstop.io import read_carmen
from slamstop.io.carmen import interpolate_odometry

LOGS = Path(__file__).resolve().parents[3] / "shared" / "data" / "logs"


def _raw(ranges: list[float], t: float, start: float = -math.pi / 2, fov: float = math.pi,
         res: float = math.pi / 4) -> str:
    r = " ".join(f"{v:.3f}" for v in ranges)
    return (f"RAWLASER1 0 {start:.6f} {fov:.6f} {res:.6f} 81.900000 0.010000 0 {len(ranges)} {r} 0 "
            f"{t:.6f} nohost {t:.6f}\n")


def _odom(x: float, y: float, th: float, t: float) -> str:
    return f"ODOM {x:.6f} {y:.6f} {th:.6f} 0 0 0 {t:.6f} nohost {t:.6f}\n"


def test_the_odometry_is_interpolated_at_each_scans_time_and_the_laser_mounted(tmp_path: Path) -> None:
    p = tmp_path / "raw.clf"
    p.write_text(
        "PARAM robot_frontlaser_offset 0.1 nohost 0\n"
        + _odom(0.0, 0.0, 3.0, 10.0) + _odom(1.0, 0.0, -3.0, 10.2)   # the heading crosses +-pi
        + _raw([1.0] * 5, 10.05) + _odom(1.0, 2.0, -3.0, 10.4) + _raw([2.0] * 5, 10.3) + _raw([3.0] * 5, 10.5)
    )
    with pytest.warns(RuntimeWarning, match=r":7: 1 of 3 RAWLASER1 scans are not between two ODOM lines at most"):
        log = read_carmen(p)      # (the last scan, after the last ODOM line: its pose held)
    assert log.scan_type == "RAWLASER1" and log.n_scans == 3 and log.n_beams == 5
    assert log.laser_mount == (0.1, 0.0, 0.0)
    np.testing.assert_allclose(np.degrees(log.angles), [-90, -45, 0, 45, 90], atol=1e-4)
    # 10.05: a quarter of the way from (0, 0, 3.0) to (1, 0, -3.0), the heading the short way round
    dth = (-3.0 - 3.0) + 2 * math.pi
    want_th = math.remainder(3.0 + 0.25 * dth, 2 * math.pi)
    odom = np.array([[0.25, 0.0, want_th], [1.0, 1.0, -3.0], [1.0, 2.0, -3.0]])   # the last one held
    laser = odom + np.c_[0.1 * np.cos(odom[:, 2]), 0.1 * np.sin(odom[:, 2]), np.zeros(3)]
    np.testing.assert_allclose(log.laser_poses, laser, atol=1e-9)
    np.testing.assert_allclose(log.odometry, laser, atol=1e-9)
    np.testing.assert_allclose(log.ranges[:, 0], [1.0, 2.0, 3.0])


def test_interpolation_against_a_loop_by_hand() -> None:
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 10, 30))
    P = np.c_[rng.normal(size=(30, 2)), rng.uniform(-math.pi, math.pi, 30)]
    q = rng.uniform(-1, 11, 200)
    got = interpolate_odometry(t, P, q)
    for k, tq in enumerate(q):
        if tq <= t[0]:
            want = P[0]
        elif tq >= t[-1]:
            want = P[-1]
        else:
            j = next(i for i in range(1, len(t)) if t[i] > tq)
            w = (tq - t[j - 1]) / (t[j] - t[j - 1])
            d = math.remainder(P[j, 2] - P[j - 1, 2], 2 * math.pi)
            want = np.array([P[j - 1, 0] + w * (P[j, 0] - P[j - 1, 0]), P[j - 1, 1] + w * (P[j, 1] - P[j - 1, 1]),
                             math.remainder(P[j - 1, 2] + w * d, 2 * math.pi)])
        np.testing.assert_allclose(got[k, :2], want[:2], atol=1e-12)
        assert abs(math.remainder(got[k, 2] - want[2], 2 * math.pi)) < 1e-12


def test_rawlaser_without_odom_lines_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "raw.clf"
    p.write_text(_raw([1.0] * 5, 1.0) + _raw([1.0] * 5, 2.0))
    with pytest.raises(FormatError, match=r"2 RAWLASER1 lines but no valid ODOM line"):
        read_carmen(p)


def test_flaser_lines_win_over_rawlaser_lines_without_a_word(tmp_path: Path) -> None:
    p = tmp_path / "both.clf"
    flaser = "FLASER 4 1.0 1.0 1.0 1.0 0.5 0 0 0.5 0 0 1.0 nohost 1.0\n"
    p.write_text(_odom(0, 0, 0, 0.9) + flaser + _raw([2.0] * 5, 1.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = read_carmen(p)
    assert log.scan_type == "FLASER" and log.n_beams == 4


def test_a_malformed_rawlaser_line_is_skipped_and_counted(tmp_path: Path) -> None:
    p = tmp_path / "raw.clf"
    p.write_text(_odom(0, 0, 0, 0.8) + _odom(1, 0, 0, 1.2) + _raw([1.0] * 5, 1.0)
                 + "RAWLASER1 0 -1.57 3.14 0.78 81.9 0.01 0 5 1 1 1\n")
    with pytest.warns(RuntimeWarning, match=r"skipped 1 malformed line\(s\); first at line 4: RAWLASER1"):
        log = read_carmen(p)
    assert log.n_scans == 1 and log.n_malformed == 1


def test_scans_far_from_any_odom_line_are_warned_about(tmp_path: Path) -> None:
    p = tmp_path / "raw.clf"
    p.write_text(_odom(0, 0, 0, 0.0) + _odom(0.1, 0, 0, 0.1) + _raw([1.0] * 5, 0.05) + _odom(1, 0, 0, 3.0)
                 + _raw([1.0] * 5, 1.0) + _raw([1.0] * 5, 2.0))
    with pytest.warns(RuntimeWarning, match=r":5: 2 of 3 RAWLASER1 scans are not between two ODOM lines"):
        read_carmen(p)


def test_the_intel_scans_as_rawlaser_lines_give_the_same_scans_and_nearly_the_same_odometry(tmp_path: Path) -> None:
    """The real Intel log with its FLASER lines rewritten as RAWLASER1 (no pose): the same
    readings and beams, and where the ODOM lines are dense the odometry interpolated from them
    is within centimetres of the one CARMEN attached to each FLASER line."""
    src = LOGS / "intel.clf.bz2"
    if not src.is_file():
        pytest.skip(f"{src} not present (the shared real data is beside the repo, not in it)")
    dst = tmp_path / "intel_raw.clf"
    n_lines = 6000
    with bz2.open(src, "rt") as fh, open(dst, "w") as out:
        for k, line in enumerate(fh):
            if k >= n_lines:
                break
            f = line.split()
            if f and f[0] == "FLASER":
                n = int(f[1])
                out.write(f"RAWLASER1 0 -1.570796 3.141593 0.017453 81.900000 0.010000 0 {n} {' '.join(f[2:2 + n])} "
                          f"0 {f[2 + n + 6]} {f[2 + n + 7]} {f[2 + n + 8]}\n")
            else:
                out.write(line)
    head = dst.with_name("intel_head.clf")
    with bz2.open(src, "rt") as fh, open(head, "w") as out:
        for k, line in enumerate(fh):
            if k >= n_lines:
                break
            out.write(line)
    a = read_carmen(head)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # (the gaps between Intel's ODOM lines)
        b = read_carmen(dst)
    assert b.scan_type == "RAWLASER1" and b.n_scans == a.n_scans > 1000
    np.testing.assert_array_equal(b.ranges, a.ranges)
    np.testing.assert_allclose(b.angles, a.angles, atol=1e-6)
    j = np.searchsorted(b.odom_timestamps, b.timestamps, side="right")
    ok = (j > 0) & (j < len(b.odom_timestamps))
    dense = np.zeros(len(j), bool)
    dense[ok] = b.odom_timestamps[j[ok]] - b.odom_timestamps[j[ok] - 1] <= 0.15
    assert dense.sum() > 0.5 * b.n_scans
    d = np.hypot(*(b.odometry[dense, :2] - a.odometry[dense, :2]).T)
    assert np.median(d) < 0.01 and np.percentile(d, 95) < 0.05
