"""TUM trajectories: output format, round trip, errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from slamstop.errors import FormatError
from slamstop.io import read_tum, write_tum


def test_format_and_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    t = 976052857.0 + np.cumsum(rng.uniform(0.05, 0.2, 50))
    poses = np.column_stack([rng.normal(0, 5, 50), rng.normal(0, 5, 50), rng.uniform(-math.pi, math.pi, 50)])
    p = tmp_path / "traj.tum"
    write_tum(p, t, poses)
    rows = [line.split() for line in p.read_text().splitlines() if not line.startswith("#")]
    assert len(rows) == 50 and all(len(r) == 8 for r in rows)
    a = np.array(rows, dtype=float)
    np.testing.assert_allclose(a[:, 0], t, atol=1e-6)
    np.testing.assert_allclose(a[:, 3], 0.0)                       # z = 0
    np.testing.assert_allclose(a[:, 4:6], 0.0)                     # rotation about z only
    np.testing.assert_allclose(a[:, 6], np.sin(poses[:, 2] / 2), atol=1e-8)
    np.testing.assert_allclose(a[:, 7], np.cos(poses[:, 2] / 2), atol=1e-8)
    t2, p2 = read_tum(p)
    np.testing.assert_allclose(t2, t, atol=1e-6)
    np.testing.assert_allclose(p2[:, :2], poses[:, :2], atol=1e-6)
    np.testing.assert_allclose(np.angle(np.exp(1j * (p2[:, 2] - poses[:, 2]))), 0.0, atol=1e-7)


def test_reads_general_quaternions(tmp_path: Path) -> None:
    p = tmp_path / "q.tum"
    # a non-normalised quaternion for a 90 degree yaw, and a comment and a blank line
    p.write_text("# c\n\n1.0 1 2 0.5 0 0 2 2\n")
    _, poses = read_tum(p)
    np.testing.assert_allclose(poses, [[1.0, 2.0, math.pi / 2]])


def test_errors(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match="no such file"):
        read_tum(tmp_path / "nope.tum")
    p = tmp_path / "bad.tum"
    p.write_text("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n")
    with pytest.raises(FormatError, match=r"bad.tum:2: expected 8 numbers"):
        read_tum(p)
    p.write_text("1 0 0 0 0 0 0 x\n")
    with pytest.raises(FormatError, match=r":1: not a number"):
        read_tum(p)
    p.write_text("1 0 0 0 0 0 0 0\n")
    with pytest.raises(FormatError, match="zero quaternion"):
        read_tum(p)
    with pytest.raises(FormatError, match=r"need \(n,\) timestamps and \(n, 3\) poses"):
        write_tum(tmp_path / "w.tum", [1.0, 2.0], np.zeros((3, 3)))
    assert not (tmp_path / "w.tum").exists()
