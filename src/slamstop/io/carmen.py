"""CARMEN log reader (``.clf`` and ``.clf.bz2``): FLASER laser scans with the odometry at scan
time, and ODOM lines.

Line formats (CARMEN logger)::

    FLASER n r_1 ... r_n x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp
    ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp

Readings at or beyond the range limit (``max_range``) are *max-range* readings: they are
clipped to ``max_range`` and flagged as no-return (``hits`` is False), so a map builder uses
them to clear free space but never as an obstacle. Malformed FLASER/ODOM lines (wrong field
count, non-numbers, non-finite values, a beam count different from the first scan) are counted,
skipped and reported with one :mod:`warnings` warning; they never stop the reader. Other
message types (PARAM, SYNC, RLASER, TRUEPOS, ...) are ignored.
"""

from __future__ import annotations

import bz2
import gzip
import io
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError

__all__ = ["CarmenLog", "read_carmen", "DEFAULT_LASER_MAX_RANGE"]

#: Range limit used when none is given: the SICK LMS of the classic CARMEN logs reports
#: no-return as values just above 80 m (81.83 in the Intel log).
DEFAULT_LASER_MAX_RANGE = 80.0


@dataclass(frozen=True)
class CarmenLog:
    """The laser scans and odometry of a CARMEN log, as arrays (one row per FLASER line).

    Attributes:
        path: the file read.
        ranges: (n_scans, n_beams) ranges in m, clipped to ``max_range``.
        hits: (n_scans, n_beams) True where the reading is a real return (< ``max_range``).
        angles: (n_beams,) beam angles in the laser frame (rad), ``-fov/2 + i * fov / n``.
        laser_poses: (n_scans, 3) the logged laser pose (x, y, theta).
        odometry: (n_scans, 3) the raw odometry (x, y, theta) at scan time.
        timestamps: (n_scans,) the ipc timestamps (s, the first timestamp field).
        logger_timestamps: (n_scans,) the logger timestamps (s since the log began).
        odom_poses: (n_odom, 3) the ODOM lines' (x, y, theta).
        odom_timestamps: (n_odom,) the ODOM lines' ipc timestamps.
        max_range: the range limit applied (m).
        n_malformed: how many FLASER/ODOM lines were skipped as malformed.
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
        )


def _open_text(path: Path) -> io.TextIOBase:
    name = path.name.lower()
    if name.endswith(".bz2"):
        return bz2.open(path, "rt", encoding="ascii", errors="replace")
    if name.endswith(".gz"):
        return gzip.open(path, "rt", encoding="ascii", errors="replace")
    return open(path, encoding="ascii", errors="replace")


def read_carmen(path: str | Path, max_range: float | None = None, fov_deg: float = 180.0) -> CarmenLog:
    """Read the FLASER and ODOM lines of a CARMEN log.

    Args:
        path: a ``.clf`` file, optionally compressed (``.bz2``, ``.gz``).
        max_range: range limit in m (default :data:`DEFAULT_LASER_MAX_RANGE`); readings at or
            beyond it become max-range readings (clipped, ``hits`` False).
        fov_deg: the laser's field of view; beam i is at ``-fov/2 + i * fov / n``.

    Raises:
        FormatError: the file cannot be read, or it holds no valid FLASER line.
    """
    p = Path(path)
    limit = DEFAULT_LASER_MAX_RANGE if max_range is None else float(max_range)
    if not (math.isfinite(limit) and limit > 0):
        raise FormatError(f"max_range must be a positive number, got {max_range!r}", p)
    if not (0 < fov_deg <= 360):
        raise FormatError(f"fov_deg must be in (0, 360], got {fov_deg!r}", p)
    if not p.is_file():
        raise FormatError("no such file", p)

    scans: list[np.ndarray] = []
    scan_meta: list[tuple[float, ...]] = []
    odom: list[tuple[float, ...]] = []
    n_beams = -1
    malformed: list[tuple[int, str]] = []
    try:
        with _open_text(p) as fh:
            for lineno, line in enumerate(fh, start=1):
                if line.startswith("FLASER"):
                    f = line.split()
                    try:
                        n = int(f[1])
                        if n <= 0 or len(f) != 2 + n + 9:
                            raise ValueError(f"expected {2 + max(n, 0) + 9} fields, got {len(f)}")
                        if n_beams > 0 and n != n_beams:
                            raise ValueError(f"{n} beams, the log's first scan has {n_beams}")
                        r = np.array(f[2 : 2 + n], dtype=float)
                        meta = (*(float(v) for v in f[2 + n : 2 + n + 7]), float(f[2 + n + 8]))
                        if not (np.all(np.isfinite(r)) and all(map(math.isfinite, meta))):
                            raise ValueError("non-finite value")
                        if np.any(r < 0):
                            raise ValueError("negative range")
                    except (ValueError, IndexError) as exc:
                        malformed.append((lineno, f"FLASER: {exc}"))
                        continue
                    n_beams = n
                    scans.append(r)
                    scan_meta.append(meta)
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
                    odom.append(vals)
    except (OSError, EOFError, UnicodeError) as exc:
        raise FormatError(f"cannot read the log ({exc})", p) from None

    if malformed:
        first_line, why = malformed[0]
        warnings.warn(
            f"{p}: skipped {len(malformed)} malformed line(s); first at line {first_line}: {why}",
            RuntimeWarning, stacklevel=2,
        )
    if not scans:
        raise FormatError("no valid FLASER line in the log", p)

    raw = np.vstack(scans)
    meta_a = np.array(scan_meta, dtype=float)
    hits = raw < limit
    ranges = np.minimum(raw, limit)
    fov = math.radians(fov_deg)
    angles = -0.5 * fov + fov * np.arange(n_beams) / n_beams
    odom_a = np.array(odom, dtype=float).reshape(-1, 4)
    order = np.argsort(odom_a[:, 3], kind="stable")
    odom_a = odom_a[order]
    return CarmenLog(
        path=str(p), ranges=ranges, hits=hits, angles=angles,
        laser_poses=meta_a[:, 0:3].copy(), odometry=meta_a[:, 3:6].copy(),
        timestamps=meta_a[:, 6].copy(), logger_timestamps=meta_a[:, 7].copy(),
        odom_poses=odom_a[:, 0:3].copy(), odom_timestamps=odom_a[:, 3].copy(),
        max_range=limit, n_malformed=len(malformed),
    )
