"""CARMEN reader: FLASER/ODOM parsing, max-range readings, malformed lines, compression."""

from __future__ import annotations

import bz2
import math
import re
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from slamstop.errors import FormatError
from slamstop.io import read_carmen

INTEL = Path(__file__).resolve().parents[3] / "shared" / "data" / "logs" / "intel.clf.bz2"


def _flaser(ranges: Sequence[float], laser: Sequence[float], odom: Sequence[float], t: float, lt: float) -> str:
    r = " ".join(f"{v:.2f}" for v in ranges)
    return f"FLASER {len(ranges)} {r} {laser[0]} {laser[1]} {laser[2]} {odom[0]} {odom[1]} {odom[2]} {t} nohost {lt}\n"


LINES = [
    "# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp\n",
    "PARAM robot_frontlaser_offset 0.0 nohost 0\n",
    "ODOM 0.0 0.0 0.1 0 0 0 100.0 nohost 0.0\n",
    _flaser([1.0, 2.0, 81.83, 4.5], (0.0, 0.0, 0.1), (0.0, 0.0, 0.1), 100.05, 0.05),
    "ODOM 0.5 0.1 0.2 0 0 0 100.5 nohost 0.5\n",
    "FLASER 4 1.0 2.0 3.0 0.5 0.1 0.2 0.5 0.1 0.2 100.6 nohost\n",          # malformed: field count
    "ODOM 0.7 abc 0.2 0 0 0 100.7 nohost 0.7\n",                             # malformed: not a number
    _flaser([1.0, -2.0, 3.0, 4.0], (1.0, 0.0, 0.0), (1.0, 0.0, 0.0), 100.8, 0.8),  # malformed: negative
    _flaser([0.5, 5.0, 6.0, 2.5], (1.0, 0.2, 0.3), (1.1, 0.2, 0.3), 101.0, 1.0),
    "RLASER 0\n",
]


@pytest.fixture
def clf(tmp_path: Path) -> Path:
    p = tmp_path / "tiny.clf"
    p.write_text("".join(LINES))
    return p


def test_parses_flaser_and_odom_with_max_range(clf: Path) -> None:
    with pytest.warns(RuntimeWarning) as got:
        log = read_carmen(clf, max_range=5.0)
    messages = [str(w.message) for w in got]
    assert any(re.search(r"skipped 3 malformed line\(s\); first at line 6: FLASER: expected 15", m) for m in messages)
    # (the two lines' laser poses are 0 and 0.1 m off their odometry: no fixed mount)
    assert any(m.endswith("the odometry is used as the laser's, with no mount") for m in messages)
    assert log.n_scans == 2 and log.n_beams == 4 and log.n_malformed == 3
    np.testing.assert_allclose(log.ranges, [[1.0, 2.0, 5.0, 4.5], [0.5, 5.0, 5.0, 2.5]])
    np.testing.assert_array_equal(log.hits, [[True, True, False, True], [True, False, False, True]])
    np.testing.assert_allclose(log.laser_poses[1], [1.0, 0.2, 0.3])
    np.testing.assert_allclose(log.odometry[1], [1.1, 0.2, 0.3])
    np.testing.assert_allclose(log.timestamps, [100.05, 101.0])
    np.testing.assert_allclose(log.logger_timestamps, [0.05, 1.0])
    np.testing.assert_allclose(log.odom_poses, [[0.0, 0.0, 0.1], [0.5, 0.1, 0.2]])
    np.testing.assert_allclose(log.odom_timestamps, [100.0, 100.5])
    # 180 deg over 4 beams: -90, -45, 0, 45 deg
    np.testing.assert_allclose(np.degrees(log.angles), [-90.0, -45.0, 0.0, 45.0])
    assert log.duration == pytest.approx(0.95)


def test_default_range_limit_is_the_sensor_limit(clf: Path) -> None:
    with pytest.warns(RuntimeWarning):
        log = read_carmen(clf)
    assert log.max_range == 80.0
    np.testing.assert_allclose(log.ranges[0], [1.0, 2.0, 80.0, 4.5])
    np.testing.assert_array_equal(log.hits[0], [True, True, False, True])
    assert log.hits[1].all()


def test_bz2_gives_the_same_log(clf: Path, tmp_path: Path) -> None:
    z = tmp_path / "tiny.clf.bz2"
    z.write_bytes(bz2.compress(clf.read_bytes()))
    with pytest.warns(RuntimeWarning):
        a = read_carmen(clf, max_range=5.0)
    with pytest.warns(RuntimeWarning):
        b = read_carmen(z, max_range=5.0)
    np.testing.assert_array_equal(a.ranges, b.ranges)
    np.testing.assert_array_equal(a.odometry, b.odometry)


def test_head_keeps_the_first_scans(clf: Path) -> None:
    with pytest.warns(RuntimeWarning):
        log = read_carmen(clf, max_range=5.0)
    h = log.head(1)
    assert h.n_scans == 1 and len(h.odom_poses) == 1
    np.testing.assert_array_equal(h.ranges[0], log.ranges[0])


def test_errors(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match="no such file"):
        read_carmen(tmp_path / "missing.clf")
    empty = tmp_path / "empty.clf"
    empty.write_text("# nothing\nODOM 0 0 0 0 0 0 1.0 nohost 0\n")
    with pytest.raises(FormatError, match="no valid FLASER, ROBOTLASER1 or RAWLASER1 line in the log"):
        read_carmen(empty)
    with pytest.raises(FormatError, match="max_range must be a positive number"):
        read_carmen(empty, max_range=-1)
    bad = tmp_path / "bad.clf.bz2"
    bad.write_bytes(b"this is not bzip2")
    with pytest.raises(FormatError, match="cannot read the log"):
        read_carmen(bad)


def test_flaser_beam_counts_must_agree(tmp_path: Path) -> None:
    p = tmp_path / "two_lasers.clf"
    p.write_text(LINES[3] + LINES[3] + _flaser([1.0, 2.0, 3.0], (1.0, 0.0, 0.0), (1.0, 0.0, 0.0), 100.8, 0.8))
    with pytest.raises(FormatError, match=r"two_lasers.clf:3: FLASER line has 3 beams, line 1 has 4: "
                                          r"the log holds scans of different lasers") as exc:
        read_carmen(p)
    assert exc.value.line == 3


def test_flaser_has_no_mount_and_no_angle_offsets(clf: Path) -> None:
    with pytest.warns(RuntimeWarning):
        log = read_carmen(clf, max_range=5.0)
    assert log.scan_type == "FLASER" and log.laser_mount is None
    assert log.angle_offsets is not None
    np.testing.assert_array_equal(log.angle_offsets, [0.0, 0.0])


def test_only_malformed_lines_never_crash(tmp_path: Path) -> None:
    p = tmp_path / "junk.clf"
    p.write_text("FLASER x\nFLASER 2 1 nan 0 0 0 0 0 0 1 h 1\nFLASER 2 1 1 0 0 0 0 0 0 1 h 1\n")
    with pytest.warns(RuntimeWarning, match="skipped 2 malformed"):
        log = read_carmen(p)
    assert log.n_scans == 1 and log.n_malformed == 2


@pytest.mark.skipif(not INTEL.is_file(), reason=f"real data not present: {INTEL}")
def test_intel_log() -> None:
    log = read_carmen(INTEL, max_range=5.0)
    assert log.n_scans == 13631 and log.n_beams == 180 and log.n_malformed == 0
    assert len(log.odom_poses) == 26915
    assert log.duration == pytest.approx(2691, abs=5)
    assert np.all(log.ranges <= 5.0) and not log.hits[log.ranges >= 5.0].any()
    assert math.isclose(log.angles[1] - log.angles[0], math.radians(1.0), rel_tol=1e-6)  # float32 ends


def test_scans_are_stored_as_a_laserscan_holds_them(tmp_path: Path) -> None:
    """Readings rounded to float32 and angles evenly between float32 ends, so that a log and
    the same log in a bag are the same input (the reference here: numpy's float32 casts)."""
    p = tmp_path / "f32.clf"
    r = [1.2345678, 2.0000001, 79.99999999, 80.0]
    p.write_text("FLASER 4 " + " ".join(map(str, r)) + " 0 0 0 0 0 0 1 h 1\n")
    log = read_carmen(p, max_range=80.0)
    f32 = np.array(r, dtype=np.float32).astype(np.float64)
    np.testing.assert_array_equal(log.ranges[0], np.minimum(f32, 80.0))
    np.testing.assert_array_equal(log.hits[0], f32 < 80.0)
    assert log.hits[0].tolist() == [True, True, False, False]   # 79.99999999 is 80 in float32
    a = log.angles
    assert a[0] == float(np.float32(-math.pi / 2)) and a[-1] == float(np.float32(math.pi / 4))
    np.testing.assert_allclose(np.diff(a), math.pi / 4, rtol=1e-6)
    np.testing.assert_allclose(a, -math.pi / 2 + math.pi * np.arange(4) / 4, atol=5e-8)


@pytest.mark.parametrize("n, fov, first, step", [
    (180, 180.0, -90.0, 1.0),      # the Intel log: the sweep's last beam (+90) not sent
    (181, 180.0, -90.0, 1.0),      # both ends
    (360, 180.0, -90.0, 0.5),      # fr079
    (361, 180.0, -90.0, 0.5),      # mit-csail
    (400, 100.0, -50.0, 0.25),
    (401, 100.0, -50.0, 0.25),
    (4, 180.0, -90.0, 45.0),       # not a SICK step either way: fov / n, as before
    (10, 90.0, -45.0, 9.0),
])
def test_flaser_beams_are_placed_as_carmens_reader_places_them(n: int, fov: float, first: float, step: float) -> None:
    """CARMEN's readlog: start -90 deg, 1 deg for 180 or 181 beams, 0.5 deg for 360 or 361."""
    from slamstop.io.carmen import flaser_angles

    a = flaser_angles(n, fov)
    assert len(a) == n
    np.testing.assert_allclose(a, np.radians(first + step * np.arange(n)), rtol=0, atol=5e-8)


def test_a_361_beam_flaser_scan_reaches_from_minus_90_to_90_degrees(tmp_path: Path) -> None:
    p = tmp_path / "361.clf"
    p.write_text("".join(_flaser([2.0] * 361, (0.1 * k, 0, 0), (0.1 * k, 0, 0), 1.0 + k, 1.0 + k) for k in range(2)))
    log = read_carmen(p)
    assert log.n_beams == 361
    np.testing.assert_allclose(np.degrees(log.angles[[0, 180, 360]]), [-90.0, 0.0, 90.0], atol=3e-6)
    np.testing.assert_allclose(np.diff(log.angles), math.radians(0.5), rtol=1e-6)


def test_the_mit_csail_log_has_361_beams_half_a_degree_apart() -> None:
    path = INTEL.with_name("mit-csail.clf.bz2")
    if not path.is_file():
        pytest.skip(f"{path} not present (the shared real data is beside the repo, not in it)")
    log = read_carmen(path)
    assert log.n_beams == 361
    np.testing.assert_allclose(np.degrees(log.angles[[0, -1]]), [-90.0, 90.0], atol=3e-6)


def _mounted(mount: tuple[float, float, float], odom: np.ndarray) -> np.ndarray:
    """``odom ⊕ mount`` row by row (an independent SE(2) composition for the test)."""
    c, s_ = np.cos(odom[:, 2]), np.sin(odom[:, 2])
    return np.c_[odom[:, 0] + c * mount[0] - s_ * mount[1], odom[:, 1] + s_ * mount[0] + c * mount[1],
                 odom[:, 2] + mount[2]]


def test_a_flaser_laser_offset_makes_the_odometry_the_lasers(tmp_path: Path) -> None:
    """FLASER's ``x y theta`` is the odometry ⊕ the front laser's offset (fr079: 0.04 m behind
    the centre): the reader finds the mount and gives the laser's odometry; while the robot
    turns on the spot the laser moves, and the robot's odometry alone would not say so."""
    odom = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.0, 0.0, 1.0], [0.3, 0.1, 1.2], [0.6, 0.3, 1.4]])
    mount = (-0.04, 0.0, 0.0)
    laser = _mounted(mount, odom)
    p = tmp_path / "offset.clf"
    p.write_text("".join(_flaser([2.0] * 180, [f"{v:.6f}" for v in laser[k]], [f"{v:.6f}" for v in odom[k]],
                                 10.0 + k, float(k)) for k in range(len(odom))))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = read_carmen(p)
    assert log.laser_mount is not None
    np.testing.assert_allclose(log.laser_mount, mount, atol=2e-6)
    np.testing.assert_allclose(log.odometry, laser, atol=2e-6)
    np.testing.assert_allclose(log.laser_poses, laser, atol=1e-6)
    turned = np.hypot(*(log.odometry[2, :2] - log.odometry[0, :2]))
    assert turned == pytest.approx(2 * 0.04 * math.sin(0.5), abs=1e-5)   # the laser moved on the turn


def test_a_flaser_log_without_an_offset_keeps_its_odometry_bit_for_bit(tmp_path: Path) -> None:
    p = tmp_path / "zero.clf"
    odom = [(0.123456, -1.5, 0.25), (0.2, -1.4, 3.1415), (0.3, -1.3, -3.1415)]
    p.write_text("".join(_flaser([2.0] * 180, o, o, 10.0 + k, float(k)) for k, o in enumerate(odom)))
    log = read_carmen(p)
    assert log.laser_mount == (0.0, 0.0, 0.0)
    np.testing.assert_array_equal(log.odometry, np.array(odom))


def test_the_fr079_log_has_its_laser_4_cm_behind_the_centre() -> None:
    path = INTEL.with_name("fr079.clf.bz2")
    if not path.is_file():
        pytest.skip(f"{path} not present (the shared real data is beside the repo, not in it)")
    log = read_carmen(path)
    assert log.laser_mount is not None
    np.testing.assert_allclose(log.laser_mount, (-0.04, 0.0, 0.0), atol=1e-6)
    np.testing.assert_allclose(log.odometry, log.laser_poses, atol=2e-6)
