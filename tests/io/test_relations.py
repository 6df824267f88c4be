"""Relation error (Kümmerle et al. 2009) on hand-made trajectories with known errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slamstop.cli import main
from slamstop.errors import FormatError, SlamstopError
from slamstop.io import read_relations, relation_error, write_tum
from slamstop.io.relations import Relations


def _relations_file(path: Path, t1, t2, motion) -> Path:
    with open(path, "w") as fh:
        fh.write("# t1 t2 x y z roll pitch yaw\n")
        for a, b, m in zip(t1, t2, motion, strict=True):
            fh.write(f"{a:.6f} {b:.6f} {m[0]:.9f} {m[1]:.9f} 0 0 0 {m[2]:.9f}\n")
    return path


def test_scale_error_gives_known_translation_error() -> None:
    t = np.arange(10.0)
    est = np.column_stack([1.1 * t, np.zeros(10), np.zeros(10)])     # truth: x_i = (i, 0, 0)
    rel = Relations(t[:-1], t[1:], np.tile([1.0, 0.0, 0.0], (9, 1)))
    r = relation_error(t, est, rel)
    assert r.n_relations == 9 and r.n_skipped == 0
    assert r.trans_mean == pytest.approx(0.1) and r.trans_std == pytest.approx(0.0, abs=1e-12)
    assert r.rot_mean_deg == pytest.approx(0.0, abs=1e-12)


def test_heading_drift_gives_known_errors() -> None:
    # truth: straight line x_i = (i, 0, 0); estimate: same positions, heading i * 2 deg.
    n = 8
    t = np.arange(n) * 0.5
    th = np.radians(2.0) * np.arange(n)
    est = np.column_stack([np.arange(n, dtype=float), np.zeros(n), th])
    rel = Relations(t[:-1], t[1:], np.tile([1.0, 0.0, 0.0], (n - 1, 1)))
    r = relation_error(t, est, rel)
    # estimated motion i->i+1 is R(-th_i)(1, 0) with a 2 deg turn; its error from (1, 0, 0) has
    # length |R(-th_i)(1,0) - (1,0)| = 2 sin(th_i / 2)
    et = 2 * np.sin(th[:-1] / 2)
    assert r.trans_mean == pytest.approx(et.mean(), rel=1e-9)
    assert r.trans_std == pytest.approx(et.std(), rel=1e-9)
    assert r.rot_mean_deg == pytest.approx(2.0) and r.rot_std_deg == pytest.approx(0.0, abs=1e-9)
    assert r.trans_sq_mean == pytest.approx(np.mean(et**2), rel=1e-9)
    assert r.trans_max == pytest.approx(et.max(), rel=1e-9) and et.argmax() == n - 2  # the last relation
    assert r.rot_max_deg == pytest.approx(2.0)


def test_timestamps_are_matched_within_tolerance() -> None:
    t = np.array([0.0, 1.0, 2.0])
    est = np.array([[0, 0, 0], [1, 0, 0], [2.5, 0, 0]], dtype=float)
    rel = Relations(np.array([0.004, 1.0, 5.0]), np.array([0.996, 2.003, 6.0]), np.tile([1.0, 0, 0], (3, 1)))
    r = relation_error(t, est, rel, time_tolerance=0.01)
    assert r.n_relations == 2 and r.n_skipped == 1
    assert r.trans_mean == pytest.approx(0.25)
    with pytest.raises(SlamstopError, match="no relation matches the trajectory's timestamps"):
        relation_error(t, est, Relations(np.array([7.0]), np.array([8.0]), np.zeros((1, 3))))


def test_files_and_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t = np.arange(5.0)
    est = np.column_stack([1.2 * t, np.zeros(5), np.zeros(5)])
    write_tum(tmp_path / "traj.tum", t, est)
    _relations_file(tmp_path / "rel.txt", t[:-1], t[1:], np.tile([1.0, 0.0, 0.0], (4, 1)))
    rel = read_relations(tmp_path / "rel.txt")
    assert len(rel) == 4
    assert main(["evaluate", "relations", str(tmp_path / "traj.tum"), str(tmp_path / "rel.txt"), "--json"]) == 0
    out = capsys.readouterr().out
    import json

    d = json.loads(out)
    assert d["trans_mean"] == pytest.approx(0.2) and d["n_relations"] == 4
    assert main(["evaluate", "relations", str(tmp_path / "traj.tum"), str(tmp_path / "rel.txt")]) == 0
    assert "translational error: 0.2000 +/- 0.0000 m (max 0.2000)" in capsys.readouterr().out


def test_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(FormatError, match="no such file"):
        read_relations(tmp_path / "none.txt")
    p = tmp_path / "bad.txt"
    p.write_text("0 1 1 0 0 0 0 0\n0 1 1 0 0 0 0\n")
    with pytest.raises(FormatError, match=r"bad.txt:2: expected 8 numbers"):
        read_relations(p)
    p.write_text("# only a comment\n")
    with pytest.raises(FormatError, match="no relations in the file"):
        read_relations(p)
    assert main(["evaluate", "relations", str(tmp_path / "none.tum"), str(p)]) == 2
    assert "error: " in capsys.readouterr().err
    with pytest.raises(SlamstopError, match="trajectory needs"):
        relation_error(np.zeros(0), np.zeros((0, 3)), Relations(np.zeros(1), np.ones(1), np.zeros((1, 3))))


def test_residuals_and_the_worst_relations(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Per-relation errors: one relation across a 'missed loop' (its truth says the robot is
    back at the start, the estimate 3 m away) stands out; ``--worst`` lists it first."""
    from slamstop.io.relations import relation_residuals

    t = np.arange(6.0)
    est = np.column_stack([t, np.zeros(6), np.zeros(6)])  # a straight drive, 1 m per second
    rel = Relations(np.array([0.0, 1.0, 2.0, 0.0]), np.array([1.0, 2.0, 3.0, 3.0]),
                    np.array([[1.0, 0, 0], [1.0, 0, 0], [1.02, 0, 0], [0.0, 0, 0]]))
    r = relation_residuals(t, est, rel)
    assert np.allclose(r.trans, [0.0, 0.0, 0.02, 3.0]) and np.allclose(r.rot_deg, 0.0) and r.n_skipped == 0
    assert [w["t2"] for w in r.worst(2)] == [3.0, 3.0] and r.worst(2)[0]["t1"] == 0.0
    assert r.worst(0) == [] and len(r.worst(10)) == 4
    s = r.summary()
    assert s == relation_error(t, est, rel) and s.trans_max == pytest.approx(3.0)
    assert s.trans_mean == pytest.approx(np.mean([0, 0, 0.02, 3.0]))
    write_tum(tmp_path / "traj.tum", t, est)
    _relations_file(tmp_path / "rel.txt", rel.t1, rel.t2, rel.motion)
    args = ["evaluate", "relations", str(tmp_path / "traj.tum"), str(tmp_path / "rel.txt")]
    assert main([*args, "--worst", "1"]) == 0
    out = capsys.readouterr().out
    assert "the 1 largest" in out and "  0.000000 3.000000: 3.0000 m, 0.000 deg" in out
    assert main([*args, "--worst", "2", "--json"]) == 0
    import json

    d = json.loads(capsys.readouterr().out)
    assert [w["trans"] for w in d["worst"]] == pytest.approx([3.0, 0.02]) and d["trans_max"] == pytest.approx(3.0)
    assert main([*args, "--json"]) == 0 and "worst" not in json.loads(capsys.readouterr().out)
    assert main([*args, "--worst", "-1"]) == 2
    assert "--worst must be >= 0" in capsys.readouterr().err
