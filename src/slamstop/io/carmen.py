"""CARMEN log reader (``.clf`` and ``.clf.bz2``): laser scans (FLASER, ROBOTLASER1 or RAWLASER1
lines) with the odometry of the laser at scan time, and ODOM lines.

Line formats (CARMEN logger)::

    FLASER n r_1 ... r_n x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp
    ROBOTLASER1 laser_type start_angle fov angular_resolution max_range accuracy remission_mode
        n r_1 ... r_n n_rem rem_1 ... rem_n_rem laser_x laser_y laser_theta robot_x robot_y robot_theta
        tv rv forward_safety_dist side_safety_dist turn_axis ipc_timestamp ipc_hostname logger_timestamp
    RAWLASER1 laser_type start_angle fov angular_resolution max_range accuracy remission_mode
        n r_1 ... r_n n_rem rem_1 ... rem_n_rem ipc_timestamp ipc_hostname logger_timestamp
    ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp

Readings at or beyond the range limit (``max_range``) are *max-range* readings: they are
clipped to ``max_range`` and flagged as no-return (``hits`` is False), so a map builder uses
them to clear free space but never as an obstacle. Malformed FLASER/ROBOTLASER1/RAWLASER1/ODOM lines
(wrong field count, non-numbers, non-finite values, negative ranges, an impossible laser
geometry) are counted, skipped and reported with one :mod:`warnings` warning; they never stop
the reader. A log whose scans come from different lasers (different beam counts or angular
resolutions) is a :class:`~slamstop.errors.FormatError`. Other message types (SYNC, RLASER,
RAWLASER2-4, TRUEPOS, ..., and PARAM lines other than the front laser's mount) are ignored.

**Limits** (a FormatError naming ``file:line``; the whole log is refused): a pose coordinate or
heading (laser pose, odometry, ODOM line) beyond :data:`MAX_COORDINATE` (1e6 m or rad: no robot
drives 1000 km, and beyond it a map would not fit in memory), a timestamp beyond
:data:`MAX_TIMESTAMP` (1e11 s), and a log in which every reading is 0 (nothing to map).

**Timestamps** of the scan stream used must not go back: a scan whose ``ipc_timestamp`` is
earlier than the latest one before it by more than :data:`MAX_TIME_JITTER_S` (1 s) means the
log is out of order, and the log is refused (FormatError with the line). A smaller step back is
clock jitter: the scan is kept, with its timestamp as logged (the Intel log has 631 such
places, up to 0.9 s, where one scan is stamped late and the next one on time); no scan is
dropped.

**One scan stream.** Some loggers write the same scans twice, as FLASER and as ROBOTLASER1.
The reader never interleaves the two: it uses the stream with more valid lines (ROBOTLASER1 on
a tie, as it states its own geometry and range limit), ignores the other and says so with a
warning.

**Scans as a LaserScan holds them.** The readings are rounded to float32 and the beam angles
are spread evenly between float32 end angles (:func:`laserscan_ranges`,
:func:`laserscan_angles`), which is how ``sensor_msgs/LaserScan`` stores them, so a log and the
same log written as a ROS bag are the same input to the SLAM (bit for bit; the front end turns
input differences of 1e-9 into different matches). The float32 rounding is at most 5e-7 relative,
which is below the printed precision of the logs (millimetres); the angles move by less than
5e-8 rad.

**FLASER**: the line does not state its geometry; beam i is at ``-fov/2 + i * step``
(:func:`flaser_angles`; ``fov_deg``, default 180°). ``step = fov / (n - 1)`` where that is a SICK
LMS step (1°, 0.5° or 0.25°: both ends of the sweep are in the line, as with mit-csail's 361
beams at -90°..90°), otherwise ``step = fov / n`` (the Intel log's 180 beams at -90°..89°,
fr079's 360 at -90°..89.5°: the sweep's last beam is not sent). That is how CARMEN's own log
reader places them (``readlog.c``: start angle -90°; ``carmen_laser_guess_angle_increment``:
1° for 180 or 181 beams, 0.5° for 360 or 361). Up to session 21 the step was ``fov / n`` for
every count, which put a 361-beam scan's beams up to 0.5° short of where they are.
``laser_poses`` = ``x y theta`` (the laser's pose: CARMEN writes the odometry ⊕ the
``robot_frontlaser_offset``), ``odometry`` = ``odom_x odom_y odom_theta`` ⊕ the laser mount
(``laser_mount``, the median of ``odom⁻¹ ⊕ laser pose``, as for ROBOTLASER1; where the lines do
not agree on one mount, a warning, ``odom_*`` as logged and ``laser_mount`` None), so the
odometry is the laser's: fr079's laser sits 0.04 m behind the robot's centre, and a turn on the spot
moves it by up to 8 cm (until session 21 the robot's odometry was used as the laser's; a zero
mount, as in the Intel and mit-csail logs, leaves ``odom_*`` bit for bit as logged).
``max_range`` = the argument (default :data:`DEFAULT_LASER_MAX_RANGE`).

**RAWLASER1** (the laser module's message, used only in a log without FLASER and ROBOTLASER1
lines, whose scans they repeat): the beams as for ROBOTLASER1 (below). The line has no pose:
the odometry at its ``ipc_timestamp`` is interpolated from the ODOM lines (:func:`interpolate_odometry`:
linear, the heading the short way round; held before the first and after the last), and the
laser sits on it at ``PARAM robot_frontlaser_offset`` / ``_side_offset`` / ``_angular_offset``
(0 where absent; ``laser_mount``). ``laser_poses`` and ``odometry`` are that laser pose. A log
with RAWLASER1 lines and no valid ODOM line is refused; scans not between two ODOM lines at most
0.5 s apart are counted in one warning. Checked on the Intel log with its FLASER lines rewritten
as RAWLASER1: the same scans, and an odometry within 1 cm of the FLASER lines' (median) where
the ODOM lines are dense.

**ROBOTLASER1**, field by field:

* beam angles: beam i is at ``start_angle + i * angular_resolution`` (CARMEN's definition;
  ``fov`` only checks that the beams fit: ``(n - 1) * resolution <= fov``). Nothing assumes
  180°. (``angular_resolution`` is logged to 6 decimals: when ``fov`` is a whole number k of
  steps to within that rounding, the step is ``fov / k``, e.g. 3.141593 / 180 for 0.017453.)
  All lines must share ``angular_resolution`` and ``fov``; their ``start_angle`` may
  differ by less than one resolution step, as with an *interlaced* SICK (the Freiburg clinic
  log cycles through -90°, -89.75°, -89.5°, -89.25°, with 181, 180, 180, 180 beams). Such a
  line is put on the common beam grid ``angles = s0 + i * resolution`` (``s0`` the smallest
  start angle) by rotating its sensor frame by ``delta = start_angle - s0`` (< one step):
  that is exact, the world direction of every beam is unchanged. ``angle_offsets`` holds
  ``delta`` per scan, and the common grid keeps the smallest beam count of the log (a line
  with one beam more loses its last beam). Beam counts that differ by more than one, or
  start angles a step or more apart, are a FormatError.
* ``max_range``: the log's own ``max_range`` field caps the limit: the limit applied is
  ``min(max_range argument or DEFAULT_LASER_MAX_RANGE, smallest max_range of the lines)``;
  readings at or beyond it are no-return. (The SICK's error codes 81.83 lie below the 81.9
  such logs state, so the default 80 m still applies to them.)
* ``laser_poses`` = ``laser_x laser_y laser_theta`` as logged.
* ``odometry`` = the odometry of the laser frame: ``robot_pose ⊕ mount ⊕ (0, 0, delta)``,
  where ``mount`` (``laser_mount``) is the per-component median over the lines of
  ``robot_pose⁻¹ ⊕ laser_pose``. For a consistent line ``robot_pose ⊕ mount`` is
  ``laser_x laser_y laser_theta`` (to the 6 printed decimals); it is composed from the robot
  pose rather than copied from the laser pose so that the odometry stays the raw odometry even
  in a log whose laser poses were replaced by corrected ones, the way corrected CARMEN logs
  do. A mount that is not constant (spread > 1 mm or 1 mrad) is reported with a warning.
  ``odometry[:, 2] - angle_offsets`` is the physical laser frame's heading.
* ``timestamps`` = ``ipc_timestamp``, ``logger_timestamps`` = ``logger_timestamp``;
  ``laser_type``, ``accuracy``, ``remission_mode``, the remissions, ``tv rv``, the safety
  distances and ``turn_axis`` are read past and not kept.
"""

from __future__ import annotations

import bz2
import gzip
import io
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError
from .files import open_regular

__all__ = ["CarmenLog", "read_carmen", "flaser_angles", "interpolate_odometry", "laserscan_angles",
           "laserscan_ranges", "DEFAULT_LASER_MAX_RANGE", "MAX_COORDINATE", "MAX_TIMESTAMP", "MAX_TIME_JITTER_S",
           "SICK_STEPS_DEG"]

#: Range limit used when none is given: the SICK LMS of the classic CARMEN logs reports
#: no-return as values just above 80 m (81.83 in the Intel log).
DEFAULT_LASER_MAX_RANGE = 80.0

#: Two ROBOTLASER1 angles (rad) that differ by less than this are the same (6 decimals logged).
_ANGLE_TOL = 1e-5
#: The resolution is logged to 6 decimals: when ``fov`` is a whole number k of steps to within
#: this (rad), the step is taken as ``fov / k``.
_RES_ROUNDING = 1e-6
#: Spread of the per-line laser mount beyond which it is reported as not constant (m, rad).
_MOUNT_TOL = 1e-3
#: the PARAM lines of the front laser's mount on the robot (x, y offsets in m, yaw in rad):
#: RAWLASER1 lines have no pose, so their laser odometry is the ODOM lines' ⊕ this mount
_MOUNT_PARAMS = ("robot_frontlaser_offset", "robot_frontlaser_side_offset", "robot_frontlaser_angular_offset")
#: RAWLASER1: a scan whose ODOM lines before and after are farther apart than this (s) is warned about
_ODOM_GAP_S = 0.5
#: Largest |x|, |y| (m) and |theta| (rad) of a pose in a log.
MAX_COORDINATE = 1e6
#: Largest |timestamp| (s) in a log (Unix time is 1.7e9 s in 2024).
MAX_TIMESTAMP = 1e11
#: How far (s) a scan's timestamp may lie before the latest earlier one (clock jitter).
MAX_TIME_JITTER_S = 1.0


@dataclass(frozen=True)
class CarmenLog:
    """The laser scans and odometry of a CARMEN log, as arrays (one row per scan line).

    Attributes:
        path: the file read.
        ranges: (n_scans, n_beams) ranges in m, clipped to ``max_range``.
        hits: (n_scans, n_beams) True where the reading is a real return (< ``max_range``).
        angles: (n_beams,) beam angles in the laser frame (rad): FLASER :func:`flaser_angles`,
            ROBOTLASER1 and RAWLASER1 ``s0 + i * angular_resolution`` (see the module docstring).
        laser_poses: (n_scans, 3) the logged laser pose (x, y, theta); RAWLASER1 (no pose
            logged): the interpolated odometry ⊕ the mount.
        odometry: (n_scans, 3) the odometry (x, y, theta) at scan time of the frame the scan is
            measured in: FLASER ``odom_*`` ⊕ laser mount, ROBOTLASER1 robot pose ⊕ laser mount
            ⊕ (0, 0, ``angle_offsets``), RAWLASER1 the ODOM lines interpolated at the scan's time
            ⊕ laser mount ⊕ (0, 0, ``angle_offsets``).
        timestamps: (n_scans,) the ipc timestamps (s, the first timestamp field).
        logger_timestamps: (n_scans,) the logger timestamps (s since the log began).
        odom_poses: (n_odom, 3) the ODOM lines' (x, y, theta).
        odom_timestamps: (n_odom,) the ODOM lines' ipc timestamps.
        max_range: the range limit applied (m).
        n_malformed: how many FLASER/ROBOTLASER1/RAWLASER1/ODOM (and mount PARAM) lines were
            skipped as malformed.
        scan_type: the line type the scans come from, ``"FLASER"``, ``"ROBOTLASER1"`` or
            ``"RAWLASER1"``.
        laser_mount: the laser's pose on the robot (x, y, theta): the median of
            ``robot_pose⁻¹ ⊕ laser_pose`` (ROBOTLASER1) or ``odom⁻¹ ⊕ laser pose`` (FLASER; None
            where the FLASER lines do not agree on one); RAWLASER1 the ``robot_frontlaser_*``
            PARAM lines (0 where absent).
        angle_offsets: (n_scans,) the rotation (rad) of each scan's frame against the physical
            laser that puts its beams on ``angles`` (ROBOTLASER1 or RAWLASER1 interlaced scans;
            0 otherwise).
    """

    path: str
    ranges: np.ndarray
    hits: np.ndarray
    angles: np.ndarray
    laser_poses: np.ndarray
    odometry: np.ndarray
    timestamps: np.ndarray
    logger_timestamps: np.ndarray
    odom_poses: np.ndarray
    odom_timestamps: np.ndarray
    max_range: float
    n_malformed: int
    scan_type: str = "FLASER"
    laser_mount: tuple[float, float, float] | None = None
    angle_offsets: np.ndarray | None = None

    @property
    def n_scans(self) -> int:
        return int(self.ranges.shape[0])

    @property
    def n_beams(self) -> int:
        return int(self.ranges.shape[1])

    @property
    def duration(self) -> float:
        """Time between the first and the last scan (s)."""
        return float(self.timestamps[-1] - self.timestamps[0]) if self.n_scans else 0.0

    def head(self, n_scans: int) -> CarmenLog:
        """The first ``n_scans`` scans (and the ODOM lines up to the last of them)."""
        n = max(0, min(int(n_scans), self.n_scans))
        t_end = self.timestamps[n - 1] if n else -math.inf
        k = int(np.searchsorted(self.odom_timestamps, t_end, side="right"))
        return CarmenLog(
            self.path, self.ranges[:n], self.hits[:n], self.angles, self.laser_poses[:n],
            self.odometry[:n], self.timestamps[:n], self.logger_timestamps[:n],
            self.odom_poses[:k], self.odom_timestamps[:k], self.max_range, self.n_malformed,
            self.scan_type, self.laser_mount,
            None if self.angle_offsets is None else self.angle_offsets[:n],
        )


@dataclass(frozen=True)
class _Scan:
    """One valid scan line: its ranges and the numbers the arrays are built from."""

    lineno: int
    ranges: np.ndarray
    laser: tuple[float, float, float]
    odom: tuple[float, float, float]  # FLASER odom_*, ROBOTLASER1 robot_*
    t: float
    lt: float
    start: float = math.nan  # ROBOTLASER1 geometry
    fov: float = math.nan
    res: float = math.nan
    max_range: float = math.nan


def _open_text(path: Path) -> io.TextIOBase:
    name = path.name.lower()
    raw = open_regular(path)
    try:
        if name.endswith(".bz2"):
            return bz2.open(raw, "rt", encoding="ascii", errors="replace")
        if name.endswith(".gz"):
            return gzip.open(raw, "rt", encoding="ascii", errors="replace")
        return io.TextIOWrapper(raw, encoding="ascii", errors="replace")
    except BaseException:
        raw.close()
        raise


def _check_pose(kind: str, what: str, pose: tuple[float, ...], p: Path, lineno: int) -> None:
    if max(abs(v) for v in pose) > MAX_COORDINATE:
        raise FormatError(f"{kind} {what} {' '.join(f'{v:.6g}' for v in pose)}: beyond the limit "
                          f"|x|, |y|, |theta| <= {MAX_COORDINATE:g}", p, lineno)


def _check_scan(kind: str, s: _Scan, p: Path) -> None:
    _check_pose(kind, "laser pose", s.laser, p, s.lineno)
    _check_pose(kind, "odometry", s.odom, p, s.lineno)
    for t in (s.t, s.lt):
        if abs(t) > MAX_TIMESTAMP:
            raise FormatError(f"{kind} timestamp {t:.6g}: beyond the limit |t| <= {MAX_TIMESTAMP:g} s", p, s.lineno)


def laserscan_angles(first: float, last: float, n: int) -> np.ndarray:
    """``n`` beam angles from ``first`` to ``last`` as a ``sensor_msgs/LaserScan`` carries them:
    both ends rounded to float32 (its ``angle_min`` / ``angle_max`` fields), the beams evenly
    between (what :func:`slamstop.io.read_bag` takes from such a message)."""
    return np.linspace(float(np.float32(first)), float(np.float32(last)), n)


#: the angular steps (degrees) of a SICK LMS: a FLASER scan of n beams over fov whose
#: fov / (n - 1) is one of these holds both ends of the sweep
SICK_STEPS_DEG = (1.0, 0.5, 0.25)


def flaser_angles(n: int, fov_deg: float = 180.0) -> np.ndarray:
    """The beam angles (rad, as :func:`laserscan_angles` carries them) of a FLASER line of ``n``
    beams over ``fov_deg``: ``-fov/2 + i * step``, with ``step = fov / (n - 1)`` where that is
    one of :data:`SICK_STEPS_DEG` and ``fov / n`` otherwise (see the module docstring)."""
    fov = math.radians(fov_deg)
    first = -0.5 * fov
    if n >= 2 and any(abs(fov_deg / (n - 1) - s) <= 1e-9 * s for s in SICK_STEPS_DEG):
        return laserscan_angles(first, first + fov, n)
    return laserscan_angles(first, first + fov * (n - 1) / n, n)


def laserscan_ranges(raw: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """(ranges, hits) of logged readings as a LaserScan carries them: each reading rounded to
    float32 (its ``ranges`` field; CARMEN logs print centimetres or millimetres, so nothing of
    the reading is lost: float32 keeps 5e-7 relative), readings at or beyond ``limit`` clipped to
    it and flagged no-return."""
    r = np.asarray(raw, dtype=np.float64).astype(np.float32).astype(np.float64)
    hits = r < limit
    return np.minimum(r, limit), hits


def _checked_ranges(fields: list[str]) -> np.ndarray:
    r = np.array(fields, dtype=float)
    if not np.all(np.isfinite(r)):
        raise ValueError("non-finite value")
    if np.any(r < 0):
        raise ValueError("negative range")
    return r


def _parse_flaser(f: list[str], lineno: int) -> _Scan:
    n = int(f[1])
    if n <= 0 or len(f) != 2 + n + 9:
        raise ValueError(f"expected {2 + max(n, 0) + 9} fields, got {len(f)}")
    r = np.array(f[2 : 2 + n], dtype=float)
    meta = (*(float(v) for v in f[2 + n : 2 + n + 7]), float(f[2 + n + 8]))
    if not (np.all(np.isfinite(r)) and all(map(math.isfinite, meta))):
        raise ValueError("non-finite value")
    if np.any(r < 0):
        raise ValueError("negative range")
    return _Scan(lineno, r, (meta[0], meta[1], meta[2]), (meta[3], meta[4], meta[5]), meta[6], meta[7])


_LaserLine = tuple[float, float, float, float, np.ndarray, tuple[float, ...]]


def _laser_line(f: list[str], n_tail: int, meta_of: Callable[[list[str]], tuple[float, ...]]) -> _LaserLine:
    """The fields a ROBOTLASER1 and a RAWLASER1 line share: ``(start, fov, res, max_range, ranges,
    meta)``, with ``meta_of`` taking the numbers it needs from the ``n_tail`` fields after the
    remissions; every number finite, the laser's geometry possible."""
    if len(f) < 10:
        raise ValueError(f"expected at least {10 + n_tail} fields, got {len(f)}")
    start, fov, res, max_range = (float(v) for v in f[2:6])
    n = int(f[8])
    if n <= 0:
        raise ValueError(f"{n} readings")
    k = 9 + n
    if len(f) <= k:
        raise ValueError(f"expected at least {k + 1 + n_tail} fields, got {len(f)}")
    n_rem = int(f[k])
    if n_rem < 0 or len(f) != k + 1 + n_rem + n_tail:
        raise ValueError(f"expected {k + 1 + max(n_rem, 0) + n_tail} fields, got {len(f)}")
    r = _checked_ranges(f[9:k])
    np.array(f[k + 1 : k + 1 + n_rem], dtype=float)  # the remissions must be numbers
    meta = meta_of(f[k + 1 + n_rem :])
    if not all(map(math.isfinite, (start, fov, res, max_range, *meta))):
        raise ValueError("non-finite value")
    if not (res > 0 and 0 < fov <= 2 * math.pi + _ANGLE_TOL and max_range > 0):
        raise ValueError(f"impossible laser: fov {fov}, resolution {res}, max_range {max_range}")
    if (n - 1) * res > fov + 0.5 * res:
        raise ValueError(f"{n} beams every {math.degrees(res):.3f} deg do not fit a {math.degrees(fov):.3f} deg fov")
    return start, fov, res, max_range, r, meta


def _parse_robotlaser(f: list[str], lineno: int) -> _Scan:
    start, fov, res, max_range, r, meta = _laser_line(
        f, 14, lambda tail: (*(float(v) for v in tail[0:6]), float(tail[11]), float(tail[13])))
    return _Scan(lineno, r, (meta[0], meta[1], meta[2]), (meta[3], meta[4], meta[5]), meta[6], meta[7],
                 start=start, fov=fov, res=res, max_range=max_range)


def _parse_rawlaser(f: list[str], lineno: int) -> _Scan:
    """A RAWLASER1 line (the laser module's message: geometry and readings, no pose; the pose
    fields are filled from the ODOM lines later)."""
    start, fov, res, max_range, r, meta = _laser_line(f, 3, lambda tail: (float(tail[0]), float(tail[2])))
    return _Scan(lineno, r, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), meta[0], meta[1], start=start, fov=fov, res=res,
                 max_range=max_range)


def interpolate_odometry(times: np.ndarray, poses: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The odometry ``(x, y, theta)`` at the times ``at``, linear between the two ODOM poses
    around each (the heading along the shorter way, wrapped to [-pi, pi)); before the first
    and after the last ODOM line, that line's pose. ``times`` ascending."""
    t = np.asarray(times, dtype=float)
    P = np.asarray(poses, dtype=float).reshape(-1, 3)
    q = np.asarray(at, dtype=float)
    if len(t) == 1:
        return np.repeat(P, len(q), axis=0)
    j = np.clip(np.searchsorted(t, q, side="right"), 1, len(t) - 1)
    t0, t1 = t[j - 1], t[j]
    span = t1 - t0
    w = np.clip(np.divide(q - t0, span, out=np.zeros_like(q), where=span > 0), 0.0, 1.0)
    a, b = P[j - 1], P[j]
    dth = np.mod(b[:, 2] - a[:, 2] + math.pi, 2 * math.pi) - math.pi
    th = np.mod(a[:, 2] + w * dth + math.pi, 2 * math.pi) - math.pi
    return np.stack([a[:, 0] + w * (b[:, 0] - a[:, 0]), a[:, 1] + w * (b[:, 1] - a[:, 1]), th], axis=-1)


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """SE(2) ``a ⊕ b`` row by row ((n, 3) or (3,) each); the heading wrapped to [-pi, pi)."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    th = np.mod(a[..., 2] + b[..., 2] + math.pi, 2 * math.pi) - math.pi
    return np.stack([x, y, th], axis=-1)


def _between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """SE(2) ``a⁻¹ ⊕ b`` row by row; the heading wrapped to [-pi, pi)."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    th = np.mod(b[..., 2] - a[..., 2] + math.pi, 2 * math.pi) - math.pi
    return np.stack([c * dx + s * dy, -s * dx + c * dy, th], axis=-1)


def _laser_odometry(base: np.ndarray, laser_poses: np.ndarray, scans: list[_Scan], p: Path,
                    flaser: bool) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """The laser's odometry ``base ⊕ mount`` and the mount: the median of ``base⁻¹ ⊕ laser pose``
    over the lines. A zero mount leaves ``base`` as it is, bit for bit. Where a line's differs
    from the median by more than ``_MOUNT_TOL`` a warning says so; ROBOTLASER1 then uses the
    median all the same, FLASER ``base`` and no mount (such a log's ``x y theta`` is not the
    odometry's laser pose: a corrected pose, say)."""
    per_line = _between(base, laser_poses)
    m = np.median(per_line, axis=0)
    mount = (float(m[0]), float(m[1]), float(m[2]))
    dev = np.abs(per_line - m)
    dev[:, 2] = np.abs(np.mod(dev[:, 2] + math.pi, 2 * math.pi) - math.pi)
    loose = bool(dev[:, :2].max() > _MOUNT_TOL or dev[:, 2].max() > _MOUNT_TOL)
    if loose:
        worst = int(np.argmax(dev.max(axis=1)))
        used = ("the odometry is used as the laser's, with no mount" if flaser
                else "the odometry uses the median mount")
        warnings.warn(
            f"{p}:{scans[worst].lineno}: the laser pose is not a fixed mount on the "
            f"{'odometry' if flaser else 'robot pose'} (up to {dev[:, :2].max():.4f} m / "
            f"{math.degrees(dev[:, 2].max()):.3f} deg from the median mount {mount[0]:.4f} {mount[1]:.4f} "
            f"{mount[2]:.4f}); {used}",
            RuntimeWarning, stacklevel=3,
        )
        if flaser:
            return base, None
    if not np.any(m):
        return base, mount
    return _compose(base, np.broadcast_to(m, base.shape)), mount


def _geometry(scans: list[_Scan], p: Path, kind: str = "ROBOTLASER1") -> tuple[np.ndarray, np.ndarray, int]:
    """The common beam grid of ROBOTLASER1 (or RAWLASER1) scans: (angles, per-scan offsets,
    beams kept)."""
    first = scans[0]
    for s in scans:
        for what, mine, theirs in (("angular resolution", s.res, first.res), ("fov", s.fov, first.fov)):
            if abs(mine - theirs) > _ANGLE_TOL:
                raise FormatError(
                    f"{kind} {what} {math.degrees(mine):.4f} deg, line {first.lineno} has "
                    f"{math.degrees(theirs):.4f} deg: the log holds scans of different lasers", p, s.lineno)
    starts = np.array([s.start for s in scans])
    counts = np.array([len(s.ranges) for s in scans])
    lo, hi = int(np.argmin(starts)), int(np.argmax(starts))
    if starts[hi] - starts[lo] >= first.res - _ANGLE_TOL:
        a, b = sorted((scans[lo], scans[hi]), key=lambda s: s.lineno)
        raise FormatError(
            f"{kind} start angle {math.degrees(b.start):.4f} deg, line {a.lineno} has "
            f"{math.degrees(a.start):.4f} deg: a step ({math.degrees(first.res):.4f} deg) or more "
            "apart, the beams do not share one grid", p, b.lineno)
    nlo, nhi = int(np.argmin(counts)), int(np.argmax(counts))
    if counts[nhi] - counts[nlo] > 1:
        a, b = sorted((scans[nlo], scans[nhi]), key=lambda s: s.lineno)
        raise FormatError(
            f"{kind} line has {len(b.ranges)} beams, line {a.lineno} has {len(a.ranges)}: "
            "the log holds scans of different lasers", p, b.lineno)
    n_beams = int(counts[nlo])
    s0 = float(starts[lo])
    res = first.res
    steps = round(first.fov / res)
    if steps > 0 and abs(first.fov / steps - res) <= _RES_ROUNDING:
        res = first.fov / steps  # 0.017453 logged, 3.141593 / 180 meant
    angles = laserscan_angles(s0, s0 + res * (n_beams - 1), n_beams)
    return angles, starts - angles[0], n_beams


def _warn_odometry_gaps(odom_t: np.ndarray, scan_t: np.ndarray, scans: list[_Scan], p: Path) -> None:
    """Warn where a RAWLASER1 scan's odometry is not between two ODOM lines at most
    ``_ODOM_GAP_S`` apart (held at the ends, or interpolated over a gap)."""
    j = np.searchsorted(odom_t, scan_t, side="right")
    before = np.where(j > 0, odom_t[np.maximum(j - 1, 0)], -np.inf)
    after = np.where(j < len(odom_t), odom_t[np.minimum(j, len(odom_t) - 1)], np.inf)
    bad = np.flatnonzero(after - before > _ODOM_GAP_S)
    if len(bad):
        warnings.warn(
            f"{p}:{scans[int(bad[0])].lineno}: {len(bad)} of {len(scans)} RAWLASER1 scans are not between two ODOM "
            f"lines at most {_ODOM_GAP_S:g} s apart; their odometry is held or interpolated over the gap",
            RuntimeWarning, stacklevel=3,
        )


def _check_times(kind: str, scans: list[_Scan], p: Path) -> None:
    """Refuse a scan stamped more than MAX_TIME_JITTER_S before the latest earlier scan."""
    t = np.array([s.t for s in scans], dtype=float)
    latest = np.maximum.accumulate(t)
    back = np.flatnonzero(t[1:] < latest[:-1] - MAX_TIME_JITTER_S) + 1
    if len(back):
        k = int(back[0])
        before = scans[int(np.flatnonzero(t[:k] == latest[k - 1])[0])]
        raise FormatError(
            f"{kind} timestamp {t[k]:.6f} goes back {latest[k - 1] - t[k]:.3f} s (line {before.lineno} has "
            f"{latest[k - 1]:.6f}; at most {MAX_TIME_JITTER_S:g} s of clock jitter is accepted): the log is "
            "out of order", p, scans[k].lineno)


def _read_scan(kind: str, parse: Callable[[list[str], int], _Scan], line: str, lineno: int, out: list[_Scan],
               malformed: list[tuple[int, str]], path: Path) -> None:
    """One scan line: parsed and checked onto ``out``, or counted in ``malformed`` (with why)."""
    try:
        scan = parse(line.split(), lineno)
    except (ValueError, IndexError) as exc:
        malformed.append((lineno, f"{kind}: {exc}"))
        return
    out.append(scan)
    _check_scan(kind, scan, path)


def read_carmen(path: str | Path, max_range: float | None = None, fov_deg: float = 180.0) -> CarmenLog:
    """Read the scan lines (FLASER, ROBOTLASER1 or RAWLASER1) and ODOM lines of a CARMEN log.

    See the module docstring for how each field of a line maps onto the arrays.

    Args:
        path: a ``.clf`` file, optionally compressed (``.bz2``, ``.gz``).
        max_range: range limit in m (default :data:`DEFAULT_LASER_MAX_RANGE`); readings at or
            beyond it become max-range readings (clipped, ``hits`` False). ROBOTLASER1 lines'
            own ``max_range`` caps it.
        fov_deg: FLASER only: the laser's field of view (:func:`flaser_angles`).
            (ROBOTLASER1 lines state their own geometry.)

    Raises:
        FormatError: the file cannot be read or is not a regular file, it holds no valid FLASER,
            ROBOTLASER1 or RAWLASER1 line (or RAWLASER1 lines without ODOM lines), the scans of
            the stream used come from different lasers (beam counts, angular resolutions), a
            value is beyond the limits or the timestamps go back (see the module docstring).
    """
    p = Path(path)
    limit = DEFAULT_LASER_MAX_RANGE if max_range is None else float(max_range)
    if not (math.isfinite(limit) and limit > 0):
        raise FormatError(f"max_range must be a positive number, got {max_range!r}", p)
    if not (0 < fov_deg <= 360):
        raise FormatError(f"fov_deg must be in (0, 360], got {fov_deg!r}", p)

    flaser: list[_Scan] = []
    robotlaser: list[_Scan] = []
    rawlaser: list[_Scan] = []
    params: dict[str, float] = {}
    odom: list[tuple[float, ...]] = []
    malformed: list[tuple[int, str]] = []
    try:
        with _open_text(p) as fh:
            for lineno, line in enumerate(fh, start=1):
                if line.startswith("FLASER"):
                    _read_scan("FLASER", _parse_flaser, line, lineno, flaser, malformed, p)
                elif line.startswith("ROBOTLASER1"):
                    _read_scan("ROBOTLASER1", _parse_robotlaser, line, lineno, robotlaser, malformed, p)
                elif line.startswith("RAWLASER1 "):
                    _read_scan("RAWLASER1", _parse_rawlaser, line, lineno, rawlaser, malformed, p)
                elif line.startswith("PARAM robot_frontlaser_"):
                    f = line.split()
                    if len(f) >= 3 and f[1] in _MOUNT_PARAMS and f[1] not in params:
                        try:
                            v = float(f[2])
                        except ValueError:
                            malformed.append((lineno, f"PARAM {f[1]}: not a number"))
                        else:
                            if math.isfinite(v) and abs(v) <= MAX_COORDINATE:
                                params[f[1]] = v
                            else:
                                malformed.append((lineno, f"PARAM {f[1]}: {f[2]}"))
                elif line.startswith("ODOM"):
                    f = line.split()
                    try:
                        if len(f) != 10:
                            raise ValueError(f"expected 10 fields, got {len(f)}")
                        vals = (float(f[1]), float(f[2]), float(f[3]), float(f[7]))
                        if not all(map(math.isfinite, vals)):
                            raise ValueError("non-finite value")
                    except ValueError as exc:
                        malformed.append((lineno, f"ODOM: {exc}"))
                        continue
                    _check_pose("ODOM", "pose", vals[:3], p, lineno)
                    if abs(vals[3]) > MAX_TIMESTAMP:
                        raise FormatError(f"ODOM timestamp {vals[3]:.6g}: beyond the limit |t| <= "
                                          f"{MAX_TIMESTAMP:g} s", p, lineno)
                    odom.append(vals)
    except (OSError, EOFError, UnicodeError) as exc:
        raise FormatError(f"cannot read the log ({exc})", p) from None

    if malformed:
        first_line, why = malformed[0]
        warnings.warn(
            f"{p}: skipped {len(malformed)} malformed line(s); first at line {first_line}: {why}",
            RuntimeWarning, stacklevel=2,
        )
    if not (flaser or robotlaser or rawlaser):
        raise FormatError("no valid FLASER, ROBOTLASER1 or RAWLASER1 line in the log", p)
    if flaser or robotlaser:  # (their lines carry the pose; a log's RAWLASER1 lines repeat their scans)
        scan_type = "ROBOTLASER1" if len(robotlaser) >= len(flaser) else "FLASER"
        scans = robotlaser if scan_type == "ROBOTLASER1" else flaser
    else:
        if not odom:
            raise FormatError(f"{len(rawlaser)} RAWLASER1 lines but no valid ODOM line: a RAWLASER1 line has "
                              "no pose, its odometry comes from the ODOM lines", p)
        scan_type, scans = "RAWLASER1", rawlaser
    if flaser and robotlaser:
        other, n_other = ("FLASER", len(flaser)) if scan_type == "ROBOTLASER1" else ("ROBOTLASER1", len(robotlaser))
        warnings.warn(
            f"{p}: {len(scans)} {scan_type} and {n_other} {other} lines; using the {scan_type} "
            f"lines (the stream with more lines), ignoring the {other} lines",
            RuntimeWarning, stacklevel=2,
        )

    _check_times(scan_type, scans, p)
    if not any(np.any(s.ranges > 0) for s in scans):
        raise FormatError(f"every reading of the {len(scans)} {scan_type} scans is 0: nothing to map", p)

    odom_a = np.array(odom, dtype=float).reshape(-1, 4)
    order = np.argsort(odom_a[:, 3], kind="stable")
    odom_a = odom_a[order]
    laser_poses = np.array([s.laser for s in scans], dtype=float)
    timestamps = np.array([s.t for s in scans], dtype=float)
    logger_timestamps = np.array([s.lt for s in scans], dtype=float)
    base = np.array([s.odom for s in scans], dtype=float)

    if scan_type == "FLASER":
        n_beams = len(scans[0].ranges)
        for s in scans:
            if len(s.ranges) != n_beams:
                raise FormatError(
                    f"FLASER line has {len(s.ranges)} beams, line {scans[0].lineno} has {n_beams}: "
                    "the log holds scans of different lasers", p, s.lineno)
        raw = np.vstack([s.ranges for s in scans])
        angles = flaser_angles(n_beams, fov_deg)
        offsets = np.zeros(len(scans))
        odometry, mount = _laser_odometry(base, laser_poses, scans, p, flaser=True)
    elif scan_type == "RAWLASER1":
        angles, offsets, n_beams = _geometry(scans, p, "RAWLASER1")
        raw = np.vstack([s.ranges[:n_beams] for s in scans])
        limit = min(limit, min(s.max_range for s in scans))
        base = interpolate_odometry(odom_a[:, 3], odom_a[:, 0:3], timestamps)
        _warn_odometry_gaps(odom_a[:, 3], timestamps, scans, p)
        mount = (params.get("robot_frontlaser_offset", 0.0), params.get("robot_frontlaser_side_offset", 0.0),
                 params.get("robot_frontlaser_angular_offset", 0.0))
        laser_poses = base if not any(mount) else _compose(base, np.broadcast_to(np.array(mount), base.shape))
        spin = np.zeros((len(scans), 3))
        spin[:, 2] = offsets
        odometry = _compose(laser_poses, spin)
    else:
        angles, offsets, n_beams = _geometry(scans, p)
        raw = np.vstack([s.ranges[:n_beams] for s in scans])
        limit = min(limit, min(s.max_range for s in scans))
        mounted, mount = _laser_odometry(base, laser_poses, scans, p, flaser=False)
        spin = np.zeros((len(scans), 3))
        spin[:, 2] = offsets
        odometry = _compose(mounted, spin)

    ranges, hits = laserscan_ranges(raw, limit)
    return CarmenLog(
        path=str(p), ranges=ranges, hits=hits, angles=angles,
        laser_poses=laser_poses, odometry=odometry,
        timestamps=timestamps, logger_timestamps=logger_timestamps,
        odom_poses=odom_a[:, 0:3].copy(), odom_timestamps=odom_a[:, 3].copy(),
        max_range=limit, n_malformed=len(malformed),
        scan_type=scan_type, laser_mount=mount, angle_offsets=offsets,
    )
