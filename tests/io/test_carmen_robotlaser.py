"""CARMEN reader, ROBOTLASER1 lines: geometry, range limit, laser mount and odometry, remissions,
malformed lines, interlaced scans, the one-stream rule for mixed logs, the errors."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from slamstop.errors import FormatError
from slamstop.io import read_carmen

CLINIC = Path(__file__).resolve().parents[3] / "shared" / "data" / "logs" / "fr-clinic_robotlaser.clf.bz2"


def _rl(ranges: Sequence[float], laser: Sequence[float], robot: Sequence[float], t: float, lt: float, *,
        start: float = -math.pi / 2, fov: float = math.pi, res: float = math.pi / 4, max_range: float = 81.9,
        remissions: Sequence[float] = ()) -> str:
    r = " ".join(f"{v:.3f}" for v in ranges)
    rem = " ".join(f"{v:.3f}" for v in remissions)
    pose = " ".join(f"{v:.6f}" for v in (*laser, *robot))
    return (f"ROBOTLASER1 0 {start:.6f} {fov:.6f} {res:.6f} {max_range:.6f} 0.010000 0 {len(ranges)} {r} "
            f"{len(remissions)} {rem} {pose} 0.1 0.0 0.5 0.3 0.0 {t:.6f} nohost {lt:.6f}\n").replace("  ", " ")


def _write(tmp_path: Path, lines: Sequence[str], name: str = "rl.clf") -> Path:
    p = tmp_path / name
    p.write_text("".join(lines))
    return p


def _oplus(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    """SE(2) composition, written out (independent of the reader's vectorised one)."""
    x, y, th = a
    return (x + math.cos(th) * b[0] - math.sin(th) * b[1], y + math.sin(th) * b[0] + math.cos(th) * b[1],
            math.remainder(th + b[2], 2 * math.pi))


FIVE = [1.0, 2.0, 3.0, 4.0, 5.0]


def test_beam_angles_come_from_start_and_resolution_not_180_deg(tmp_path: Path) -> None:
    # 5 beams every 0.5 rad from -1 rad: a 2 rad (114.6 deg) laser
    line = _rl(FIVE, (0, 0, 0), (0, 0, 0), 10.0, 0.0, start=-1.0, fov=2.0, res=0.5)
    log = read_carmen(_write(tmp_path, [line, line]))
    assert log.scan_type == "ROBOTLASER1" and log.n_scans == 2 and log.n_beams == 5
    np.testing.assert_allclose(log.angles, np.linspace(-1.0, 1.0, 5), atol=1e-9)
    np.testing.assert_array_equal(log.angle_offsets, [0.0, 0.0])
    np.testing.assert_allclose(log.ranges[0], FIVE)


def test_181_beams_every_degree_span_minus_90_to_90(tmp_path: Path) -> None:
    line = _rl([2.0] * 181, (0, 0, 0), (0, 0, 0), 1.0, 0.0, res=math.radians(1.0))
    log = read_carmen(_write(tmp_path, [line]))
    np.testing.assert_allclose(np.degrees(log.angles), np.arange(-90.0, 90.5, 1.0), atol=1e-4)


def test_a_resolution_that_does_not_divide_the_fov_is_kept_as_logged(tmp_path: Path) -> None:
    line = _rl([2.0] * 4, (0, 0, 0), (0, 0, 0), 1.0, 0.0, start=-0.5, fov=1.0, res=0.3)
    log = read_carmen(_write(tmp_path, [line]))
    np.testing.assert_allclose(log.angles, [-0.5, -0.2, 0.1, 0.4], atol=1e-9)


def test_odometry_is_the_robot_odometry_composed_with_the_laser_mount(tmp_path: Path) -> None:
    mount = (0.3, 0.1, 0.2)
    robots = [(1.0, 2.0, math.pi / 2), (2.0, -1.0, math.pi - 0.05)]
    # by hand: (1, 2, 90deg) + (0.3, 0.1, 0.2) = (1 - 0.1, 2 + 0.3, pi/2 + 0.2)
    #          (2, -1, pi-0.05) + mount
    #              = (2 - 0.3 cos(.05) - 0.1 sin(.05), -1 + 0.3 sin(.05) - 0.1 cos(.05), -pi + 0.15)
    lasers = [(0.9, 2.3, math.pi / 2 + 0.2),
              (2 - 0.3 * math.cos(0.05) - 0.1 * math.sin(0.05), -1 + 0.3 * math.sin(0.05) - 0.1 * math.cos(0.05),
               -math.pi + 0.15)]
    for r, las in zip(robots, lasers, strict=True):
        np.testing.assert_allclose(_oplus(r, mount), las, atol=1e-12)
    lines = [_rl(FIVE, las, r, 10.0 + k, k) for k, (r, las) in enumerate(zip(robots, lasers, strict=True))]
    log = read_carmen(_write(tmp_path, lines))
    assert log.laser_mount == pytest.approx(mount, abs=2e-6)
    np.testing.assert_allclose(log.odometry, lasers, atol=2e-6)
    np.testing.assert_allclose(log.laser_poses, lasers, atol=1e-6)
    np.testing.assert_allclose(log.timestamps, [10.0, 11.0])
    np.testing.assert_allclose(log.logger_timestamps, [0.0, 1.0])


def test_a_laser_pose_off_the_mount_is_reported_and_the_odometry_keeps_the_robot_pose(tmp_path: Path) -> None:
    mount = (0.2, 0.0, 0.0)
    robots = [(0.0, 0.0, 0.0), (1.0, 0.0, math.pi / 2), (2.0, 1.0, math.pi / 2)]
    lasers = [_oplus(r, mount) for r in robots]
    lasers[2] = (2.5, 1.7, 1.7)  # a corrected pose, not odometry
    lines = [_rl(FIVE, las, r, float(k), float(k)) for k, (r, las) in enumerate(zip(robots, lasers, strict=True))]
    with pytest.warns(RuntimeWarning, match=r"rl.clf:3: the laser pose is not a fixed mount on the robot pose"):
        log = read_carmen(_write(tmp_path, lines))
    assert log.laser_mount == pytest.approx(mount, abs=1e-6)
    np.testing.assert_allclose(log.odometry[2], (2.0, 1.2, math.pi / 2), atol=1e-6)  # robot + mount, by hand
    np.testing.assert_allclose(log.laser_poses[2], (2.5, 1.7, 1.7), atol=1e-6)


def test_remissions_present_and_absent_read_the_same(tmp_path: Path) -> None:
    a = _rl(FIVE, (0.2, 0, 0), (0, 0, 0), 5.0, 1.0)
    b = _rl(FIVE, (0.2, 0, 0), (0, 0, 0), 5.0, 1.0, remissions=[0.1, 0.2, 0.3, 0.4, 0.5])
    assert " 5 0.100 0.200 0.300 0.400 0.500 0.200000 " in b and " 0 0.200000 " in a
    la, lb = read_carmen(_write(tmp_path, [a], "a.clf")), read_carmen(_write(tmp_path, [b], "b.clf"))
    for name in ("ranges", "hits", "angles", "laser_poses", "odometry", "timestamps", "logger_timestamps"):
        np.testing.assert_array_equal(getattr(la, name), getattr(lb, name))
    np.testing.assert_allclose(lb.laser_poses[0], (0.2, 0, 0))


def test_the_log_s_own_max_range_caps_the_limit(tmp_path: Path) -> None:
    p = _write(tmp_path, [_rl([1.0, 4.0, 9.99, 10.0, 12.0], (0, 0, 0), (0, 0, 0), 1.0, 0.0, max_range=10.0)])
    log = read_carmen(p)
    assert log.max_range == 10.0
    np.testing.assert_allclose(log.ranges[0], [1.0, 4.0, 9.99, 10.0, 10.0])
    np.testing.assert_array_equal(log.hits[0], [True, True, True, False, False])
    assert read_carmen(p, max_range=100.0).max_range == 10.0
    small = read_carmen(p, max_range=3.0)
    assert small.max_range == 3.0
    np.testing.assert_array_equal(small.hits[0], [True, False, False, False, False])
    # a SICK logging max_range 81.9 but error codes 81.83: the default 80 m still applies
    sick = read_carmen(_write(tmp_path, [_rl([1, 2, 81.83, 81.91, 79.0], (0, 0, 0), (0, 0, 0), 1, 0)], "s.clf"))
    assert sick.max_range == 80.0
    np.testing.assert_array_equal(sick.hits[0], [True, True, False, False, True])


def test_malformed_lines_are_counted_and_skipped(tmp_path: Path) -> None:
    good = _rl(FIVE, (0, 0, 0), (0, 0, 0), 1.0, 0.0)
    f = good.split()
    lines = [
        good,
        " ".join(f[:-1]) + "\n",                                       # 2: a field short
        good.replace(" 3.000 ", " abc "),                              # 3: not a number
        good.replace(" 3.000 ", " nan "),                              # 4: non-finite
        good.replace(" 3.000 ", " -3.000 "),                           # 5: negative range
        good.replace(" 5 1.000", " 6 1.000"),                          # 6: beam count against fields
        good.replace(" 5.000 0 ", " 5.000 2 "),                        # 7: remission count against fields
        _rl([1.0] * 6, (0, 0, 0), (0, 0, 0), 1.0, 0.0),               # 8: 6 beams of 45 deg exceed 180 deg
        _rl(FIVE, (0, 0, 0), (0, 0, 0), 1.0, 0.0, res=0.0),           # 9: zero resolution
        "ROBOTLASER1\n",                                               # 10: nothing
        _rl(FIVE, (1, 0, 0), (1, 0, 0), 2.0, 1.0),
    ]
    with pytest.warns(RuntimeWarning,
                      match=r"skipped 9 malformed line\(s\); first at line 2: ROBOTLASER1: expected 29"):
        log = read_carmen(_write(tmp_path, lines))
    assert log.n_scans == 2 and log.n_malformed == 9
    np.testing.assert_allclose(log.laser_poses[:, 0], [0.0, 1.0])


def test_interlaced_scans_share_one_grid_by_rotating_their_frame(tmp_path: Path) -> None:
    res = math.radians(1.0)
    off = math.radians(0.25)
    robot = (3.0, 1.0, 0.4)
    mount = (0.22, 0.0, 0.0)
    laser = _oplus(robot, mount)
    full = _rl([1.0 + 0.01 * i for i in range(181)], laser, robot, 1.0, 0.0, res=res)
    shifted = _rl([2.0 + 0.01 * i for i in range(180)], laser, robot, 2.0, 1.0, start=-math.pi / 2 + off, res=res)
    log = read_carmen(_write(tmp_path, [full, shifted]))
    assert log.n_beams == 180                         # the 181st beam (+90 deg) of the full scan is dropped
    np.testing.assert_allclose(np.degrees(log.angles), np.arange(-90.0, 90.0, 1.0), atol=1e-4)
    np.testing.assert_allclose(log.angle_offsets, [0.0, off], atol=1e-6)  # type: ignore[arg-type]
    np.testing.assert_allclose(log.ranges[1], [2.0 + 0.01 * i for i in range(180)])
    # the world end point of every beam, computed from the line's own numbers
    for s, start, ranges in ((0, -math.pi / 2, log.ranges[0]), (1, -math.pi / 2 + off, log.ranges[1])):
        phys = [laser[2] + start + i * res for i in range(180)]
        want = np.c_[laser[0] + ranges * np.cos(phys), laser[1] + ranges * np.sin(phys)]
        o = log.odometry[s]
        got = np.c_[o[0] + ranges * np.cos(o[2] + log.angles), o[1] + ranges * np.sin(o[2] + log.angles)]
        np.testing.assert_allclose(got, want, atol=1e-5)
    np.testing.assert_allclose(log.odometry[1, 2] - log.angle_offsets[1], laser[2], atol=1e-6)  # type: ignore[index]
    h = log.head(1)
    assert h.n_scans == 1 and h.angle_offsets is not None and len(h.angle_offsets) == 1


@pytest.mark.parametrize(("extra", "match", "line"), [
    (_rl([1.0] * 9, (0, 0, 0), (0, 0, 0), 3.0, 2.0, res=math.pi / 8),
     r"rl.clf:3: ROBOTLASER1 angular resolution 22.5000 deg, line 1 has 45.0000 deg: the log holds scans of "
     r"different lasers", 3),
    (_rl([1.0] * 5, (0, 0, 0), (0, 0, 0), 3.0, 2.0, fov=2.0 * math.pi, res=math.pi / 4),
     r"rl.clf:3: ROBOTLASER1 fov 360.0000 deg, line 1 has 180.0000 deg", 3),
    (_rl([1.0] * 4, (0, 0, 0), (0, 0, 0), 3.0, 2.0, start=-math.pi / 4),
     r"rl.clf:3: ROBOTLASER1 start angle -45.0000 deg, line 1 has -90.0000 deg: a step \(45.0000 deg\) or more apart",
     3),
    (_rl([1.0] * 3, (0, 0, 0), (0, 0, 0), 3.0, 2.0),
     r"rl.clf:3: ROBOTLASER1 line has 3 beams, line 1 has 5: the log holds scans of different lasers", 3),
])
def test_scans_of_different_lasers_are_an_error(tmp_path: Path, extra: str, match: str, line: int) -> None:
    good = _rl(FIVE, (0, 0, 0), (0, 0, 0), 1.0, 0.0)
    with pytest.raises(FormatError, match=match) as exc:
        read_carmen(_write(tmp_path, [good, good, extra]))
    assert exc.value.line == line


def _fl(n: int, t: float) -> str:
    return f"FLASER {n} " + " ".join(["1.5"] * n) + f" 0 0 0 0 0 0 {t} nohost {t}\n"


def test_a_mixed_log_uses_the_stream_with_more_lines(tmp_path: Path) -> None:
    rl = [_rl(FIVE, (0, 0, 0), (0, 0, 0), float(k), float(k)) for k in range(3)]
    fl = [_fl(180, k + 0.5) for k in range(2)]
    mixed = [rl[0], fl[0], rl[1], fl[1], rl[2]]
    with pytest.warns(RuntimeWarning, match=r"3 ROBOTLASER1 and 2 FLASER lines; using the ROBOTLASER1 lines "
                                             r"\(the stream with more lines\), ignoring the FLASER lines"):
        log = read_carmen(_write(tmp_path, mixed, "mixed.clf"))
    assert log.scan_type == "ROBOTLASER1" and log.n_scans == 3 and log.n_beams == 5
    np.testing.assert_allclose(log.timestamps, [0.0, 1.0, 2.0])
    more_fl = [fl[0], rl[0], fl[1], _fl(180, 9.0)]
    with pytest.warns(RuntimeWarning, match=r"3 FLASER and 1 ROBOTLASER1 lines; using the FLASER lines"):
        log = read_carmen(_write(tmp_path, more_fl, "more_fl.clf"))
    assert log.scan_type == "FLASER" and log.n_scans == 3 and log.n_beams == 180
    with pytest.warns(RuntimeWarning, match=r"2 ROBOTLASER1 and 2 FLASER lines; using the ROBOTLASER1 lines"):
        log = read_carmen(_write(tmp_path, [rl[0], fl[0], rl[1], fl[1]], "tie.clf"))
    assert log.scan_type == "ROBOTLASER1"


def test_the_unused_stream_s_beam_count_does_not_matter(tmp_path: Path) -> None:
    lines = [_rl(FIVE, (0, 0, 0), (0, 0, 0), 1.0, 0.0), _rl(FIVE, (0, 0, 0), (0, 0, 0), 2.0, 1.0), _fl(180, 1.5)]
    with pytest.warns(RuntimeWarning, match="using the ROBOTLASER1 lines"):
        assert read_carmen(_write(tmp_path, lines)).n_beams == 5


def test_no_valid_scan_line_names_both_line_types(tmp_path: Path) -> None:
    with pytest.warns(RuntimeWarning, match="skipped 1 malformed"), \
            pytest.raises(FormatError, match=r"rl.clf: no valid FLASER, ROBOTLASER1 or RAWLASER1 line in the log"):
        read_carmen(_write(tmp_path, ["ROBOTLASER1 0 x\n", "ODOM 0 0 0 0 0 0 1.0 nohost 0\n"]))


@pytest.mark.skipif(not CLINIC.is_file(), reason=f"real data not present: {CLINIC}")
def test_fr_clinic_log() -> None:
    log = read_carmen(CLINIC, max_range=40.0)
    assert log.scan_type == "ROBOTLASER1" and log.n_malformed == 0
    # 6917 lines, an interlaced SICK: 181 beams from -90 deg and 180 from -89.75/-89.5/-89.25 deg
    assert log.n_scans == 6917 and log.n_beams == 180 and len(log.odom_poses) == 0
    assert log.duration == pytest.approx(4820, abs=1)
    assert log.max_range == 40.0
    np.testing.assert_allclose(np.degrees(log.angles), np.arange(-90.0, 90.0, 1.0), atol=2e-3)
    assert log.angle_offsets is not None
    offsets, counts = np.unique(np.round(np.degrees(log.angle_offsets), 3), return_counts=True)
    np.testing.assert_allclose(offsets, [0.0, 0.25, 0.5, 0.75], atol=1e-3)
    assert counts.tolist() == [1748, 1709, 1725, 1735]
    assert log.laser_mount == pytest.approx((0.22, 0.0, 0.0), abs=1e-5)   # 22 cm ahead, not rotated
    d = log.odometry - log.laser_poses
    d[:, 2] = np.mod(d[:, 2] - log.angle_offsets + math.pi, 2 * math.pi) - math.pi
    assert np.abs(d).max() < 1e-5
