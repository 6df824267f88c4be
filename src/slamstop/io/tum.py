"""TUM trajectory files: one pose per line, ``timestamp x y z qx qy qz qw``.

Planar (SE(2)) poses are written with z = 0 and a quaternion about the z axis; reading takes
the yaw of the quaternion. Lines starting with ``#`` and blank lines are skipped.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FormatError
from .atomic import atomic_path
from .table import check_magnitude, read_numeric_rows

__all__ = ["write_tum", "read_tum", "yaw_to_quaternion", "quaternion_to_yaw"]


def yaw_to_quaternion(yaw: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (qx, qy, qz, qw) of rotations by ``yaw`` about z."""
    yaw = np.asarray(yaw, dtype=float)
    q = np.zeros((*yaw.shape, 4))
    q[..., 2] = np.sin(0.5 * yaw)
    q[..., 3] = np.cos(0.5 * yaw)
    return q


def quaternion_to_yaw(q: np.ndarray) -> np.ndarray:
    """Yaw (rotation about z) of (..., 4) quaternions (qx, qy, qz, qw), normalised or not."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # scale-invariant form (the quaternion need not be normalised)
    yaw: np.ndarray = np.arctan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)
    return yaw


def write_tum(path: str | Path, timestamps: np.ndarray, poses: np.ndarray) -> None:
    """Write (n,) timestamps and (n, 3) planar poses (x, y, theta) as a TUM file.

    The file is written to a temporary name and renamed, so it is never left half-written.
    """
    t = np.asarray(timestamps, dtype=float).reshape(-1)
    p = np.asarray(poses, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) != len(t):
        raise FormatError(f"need (n,) timestamps and (n, 3) poses, got {t.shape} and {p.shape}", path)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise FormatError("timestamps and poses must be finite", path)
    q = yaw_to_quaternion(p[:, 2])
    rows = np.column_stack([t, p[:, 0], p[:, 1], np.zeros(len(t)), q])
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write("# timestamp x y z qx qy qz qw\n")
        np.savetxt(fh, rows, fmt=["%.6f"] + ["%.6f"] * 3 + ["%.9f"] * 4)


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM file; returns (n,) timestamps and (n, 3) poses (x, y, yaw).

    Raises:
        FormatError: missing file, a line that is not eight numbers, a position beyond
            :data:`~slamstop.io.table.MAX_POSITION_M`, or a zero quaternion.
    """
    a, lines = read_numeric_rows(path, 8, "t x y z qx qy qz qw")
    check_magnitude(a, lines, [1, 2, 3], "x y z", path)
    zero = np.linalg.norm(a[:, 4:8], axis=1) < 1e-9
    if np.any(zero):
        raise FormatError("zero quaternion", path, int(lines[np.argmax(zero)]))
    poses = np.column_stack([a[:, 1], a[:, 2], quaternion_to_yaw(a[:, 4:8])])
    return a[:, 0].copy(), poses
