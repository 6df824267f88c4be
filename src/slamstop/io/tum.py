"""TUM trajectory files: one pose per line, ``timestamp x y z qx qy qz qw``.

Planar (SE(2)) poses are written with z = 0 and a quaternion about the z axis; reading takes
the yaw of the quaternion. Lines starting with ``#`` and blank lines are skipped.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np

from ..errors import FormatError

__all__ = ["write_tum", "read_tum", "yaw_to_quaternion", "quaternion_to_yaw"]


def yaw_to_quaternion(yaw: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (qx, qy, qz, qw) of rotations by ``yaw`` about z."""
    yaw = np.asarray(yaw, dtype=float)
    q = np.zeros(yaw.shape + (4,))
    q[..., 2] = np.sin(0.5 * yaw)
    q[..., 3] = np.cos(0.5 * yaw)
    return q


def quaternion_to_yaw(q: np.ndarray) -> np.ndarray:
    """Yaw (rotation about z) of (..., 4) quaternions (qx, qy, qz, qw), normalised or not."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # scale-invariant form (the quaternion need not be normalised)
    return np.arctan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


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
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; a trajectory is a normal file
        with os.fdopen(fd, "w") as fh:
            fh.write("# timestamp x y z qx qy qz qw\n")
            np.savetxt(fh, rows, fmt=["%.6f"] + ["%.6f"] * 3 + ["%.9f"] * 4)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM file; returns (n,) timestamps and (n, 3) poses (x, y, yaw).

    Raises:
        FormatError: missing file, a line that is not eight numbers, or a zero quaternion.
    """
    path = Path(path)
    if not path.is_file():
        raise FormatError("no such file", path)
    rows: list[list[float]] = []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, start=1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            f = s.split()
            if len(f) != 8:
                raise FormatError(f"expected 8 numbers (t x y z qx qy qz qw), got {len(f)} fields", path, lineno)
            try:
                v = [float(x) for x in f]
            except ValueError:
                raise FormatError(f"not a number in {s!r}", path, lineno) from None
            if not all(map(math.isfinite, v)):
                raise FormatError("non-finite value", path, lineno)
            if math.hypot(*v[4:8]) < 1e-9:
                raise FormatError("zero quaternion", path, lineno)
            rows.append(v)
    a = np.array(rows, dtype=float).reshape(-1, 8)
    poses = np.column_stack([a[:, 1], a[:, 2], quaternion_to_yaw(a[:, 4:8])])
    return a[:, 0].copy(), poses
