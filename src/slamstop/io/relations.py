"""Relation-based trajectory error of Kümmerle et al. 2009 ("On measuring the accuracy of SLAM
algorithms", Autonomous Robots 27(4)).

A relations file holds one relation per line, ``t1 t2 x y z roll pitch yaw``: the true motion
δ*_ij from the pose at time t1 to the pose at time t2, in the frame of the first (the format of
the Freiburg SLAM evaluation datasets). For an estimated trajectory, δ_ij = x_i⁻¹ ⊕ x_j, and the
error of a relation is ε_ij = δ*_ij⁻¹ ⊕ δ_ij; its translational part is ‖(εx, εy)‖ (m) and its
rotational part |εθ| (reported in degrees). The metric is the mean (and std) of both over all
relations, as in the paper's tables; the mean squared errors and the largest errors are reported
too.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError, SlamstopError
from .table import check_magnitude, read_numeric_rows

__all__ = ["Relations", "RelationError", "RelationResiduals", "read_relations", "relation_residuals", "relation_error",
           "evaluate_relations", "evaluate_relation_residuals"]


@dataclass(frozen=True)
class Relations:
    """(k,) start times, (k,) end times and (k, 3) true relative motions (x, y, yaw)."""

    t1: np.ndarray
    t2: np.ndarray
    motion: np.ndarray

    def __len__(self) -> int:
        return len(self.t1)


@dataclass(frozen=True)
class RelationError:
    """Summary of the relation errors (translations in m, rotations in degrees); the largest
    ones too, since one missed loop closure shows there long before it moves the mean."""

    n_relations: int
    n_skipped: int
    trans_mean: float
    trans_std: float
    rot_mean_deg: float
    rot_std_deg: float
    trans_sq_mean: float
    rot_sq_mean_deg2: float
    trans_max: float
    rot_max_deg: float

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


@dataclass(frozen=True)
class RelationResiduals:
    """The error of each relation that matched the trajectory (k,) arrays: its times, its
    translational error (m) and its rotational error (degrees); and how many were skipped."""

    t1: np.ndarray
    t2: np.ndarray
    trans: np.ndarray
    rot_deg: np.ndarray
    n_skipped: int

    def summary(self) -> RelationError:
        """The mean, std, mean square and largest of the errors (:class:`RelationError`)."""
        et, er = self.trans, self.rot_deg
        return RelationError(
            n_relations=len(et), n_skipped=self.n_skipped,
            trans_mean=float(et.mean()), trans_std=float(et.std()),
            rot_mean_deg=float(er.mean()), rot_std_deg=float(er.std()),
            trans_sq_mean=float(np.mean(et**2)), rot_sq_mean_deg2=float(np.mean(er**2)),
            trans_max=float(et.max()), rot_max_deg=float(er.max()),
        )

    def worst(self, n: int) -> list[dict[str, float]]:
        """The ``n`` relations with the largest translational error, largest first."""
        order = np.argsort(-self.trans, kind="stable")[: max(int(n), 0)]
        return [{"t1": float(self.t1[q]), "t2": float(self.t2[q]), "trans": float(self.trans[q]),
                 "rot_deg": float(self.rot_deg[q])} for q in order]


def read_relations(path: str | Path) -> Relations:
    """Read a relations file (``t1 t2 x y z roll pitch yaw`` per line; ``#`` comments)."""
    a, lines = read_numeric_rows(path, 8, "t1 t2 x y z roll pitch yaw")
    check_magnitude(a, lines, [2, 3, 4], "x y z", path)
    if not len(a):
        raise FormatError("no relations in the file", path)
    return Relations(a[:, 0].copy(), a[:, 1].copy(), a[:, [2, 3, 7]].copy())


def _wrap(a: np.ndarray) -> np.ndarray:
    out: np.ndarray = (a + np.pi) % (2.0 * np.pi) - np.pi
    return out


def _between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy, _wrap(b[:, 2] - a[:, 2])])


def _lookup(times: np.ndarray, query: np.ndarray, tol: float) -> np.ndarray:
    """Index of the trajectory time nearest to each query, or -1 if farther than tol."""
    order = np.argsort(times, kind="stable")
    ts = times[order]
    k = np.clip(np.searchsorted(ts, query), 1, len(ts) - 1) if len(ts) > 1 else np.zeros(len(query), int)
    if len(ts) > 1:
        left = ts[k - 1]
        right = ts[k]
        k = np.where(np.abs(query - left) <= np.abs(right - query), k - 1, k)
    idx = order[k]
    return np.where(np.abs(times[idx] - query) <= tol, idx, -1)


def relation_residuals(
    timestamps: np.ndarray, poses: np.ndarray, relations: Relations, time_tolerance: float = 0.01
) -> RelationResiduals:
    """Kümmerle relation error of each relation against a trajectory ((n,) times, (n, 3) poses).

    Each relation time is matched to the nearest trajectory time; relations with an end
    farther than ``time_tolerance`` (s) from every trajectory time are skipped (counted).

    Raises:
        SlamstopError: the trajectory is empty or no relation can be matched.
    """
    t = np.asarray(timestamps, dtype=float).reshape(-1)
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    if len(t) == 0 or len(t) != len(p):
        raise SlamstopError(f"trajectory needs (n,) timestamps and (n, 3) poses with n > 0, got {t.shape}, {p.shape}")
    i = _lookup(t, relations.t1, time_tolerance)
    j = _lookup(t, relations.t2, time_tolerance)
    ok = (i >= 0) & (j >= 0)
    if not np.any(ok):
        raise SlamstopError(
            f"no relation matches the trajectory's timestamps within {time_tolerance} s "
            f"(trajectory {t.min():.3f}..{t.max():.3f}, relations {relations.t1.min():.3f}..{relations.t2.max():.3f})"
        )
    est = _between(p[i[ok]], p[j[ok]])
    err = _between(relations.motion[ok], est)
    return RelationResiduals(relations.t1[ok].copy(), relations.t2[ok].copy(), np.hypot(err[:, 0], err[:, 1]),
                             np.degrees(np.abs(err[:, 2])), int((~ok).sum()))


def relation_error(
    timestamps: np.ndarray, poses: np.ndarray, relations: Relations, time_tolerance: float = 0.01
) -> RelationError:
    """The summary of :func:`relation_residuals` (same arguments and errors)."""
    return relation_residuals(timestamps, poses, relations, time_tolerance).summary()


def evaluate_relations(trajectory: str | Path, relations: str | Path, time_tolerance: float = 0.01) -> RelationError:
    """Read a TUM trajectory and a relations file and compute :func:`relation_error`."""
    return relation_error(*_read_both(trajectory, relations), time_tolerance)


def evaluate_relation_residuals(trajectory: str | Path, relations: str | Path,
                                time_tolerance: float = 0.01) -> RelationResiduals:
    """Read a TUM trajectory and a relations file and compute :func:`relation_residuals`."""
    return relation_residuals(*_read_both(trajectory, relations), time_tolerance)


def _read_both(trajectory: str | Path, relations: str | Path) -> tuple[np.ndarray, np.ndarray, Relations]:
    from .tum import read_tum

    t, p = read_tum(trajectory)
    return t, p, read_relations(relations)
