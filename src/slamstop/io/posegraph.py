"""2D pose-graph files: g2o (``VERTEX_SE2``/``EDGE_SE2``) and TORO (``VERTEX2``/``EDGE2``).

* g2o: ``EDGE_SE2 i j dx dy dth I11 I12 I13 I22 I23 I33`` (upper triangle, row by row);
* TORO: ``EDGE2 i j dx dy dth Ixx Ixy Iyy Itt Ixt Iyt`` (its own order);
* ``FIX id`` lines are accepted (node 0 is always the anchor), ``#`` starts a comment.

Parsing returns plain arrays (:class:`PoseGraphData`); errors name the file and line.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError
from .atomic import write_text_atomic
from .files import read_text_regular, shorten

__all__ = ["PoseGraphData", "parse_posegraph", "format_posegraph", "write_text_atomic"]

_VERTEX = {"VERTEX_SE2": "g2o", "VERTEX2": "toro"}
_EDGE = {"EDGE_SE2": "g2o", "EDGE2": "toro"}
_KNOWN = "VERTEX_SE2, EDGE_SE2, VERTEX2, EDGE2, FIX"
#: Vertex ids are signed 64-bit integers (what the arrays hold): |id| <= 2^63 - 1.
MAX_ID = 2**63 - 1


@dataclass
class PoseGraphData:
    """A parsed pose-graph file. Node indices 0..n-1 follow the sorted file ids."""

    ids: np.ndarray  # (n,) file ids, sorted
    poses: np.ndarray | None  # (n, 3); None when the file has no vertices (edges only)
    edge_i: np.ndarray  # (m,) node indices
    edge_j: np.ndarray
    measurements: np.ndarray  # (m, 3)
    information: np.ndarray  # (m, 3, 3)
    edge_lines: np.ndarray  # (m,) line number of each edge
    has_vertices: bool
    format: str  # "g2o" or "toro"


def _info_from_fields(v: list[float], fmt: str) -> np.ndarray:
    if fmt == "g2o":
        i11, i12, i13, i22, i23, i33 = v
    else:  # TORO: xx xy yy tt xt yt
        i11, i12, i22, i33, i13, i23 = v
    return np.array([[i11, i12, i13], [i12, i22, i23], [i13, i23, i33]])


def parse_posegraph(path: str | os.PathLike[str]) -> PoseGraphData:
    """Read a g2o or TORO 2D pose graph (format told by its tags, line by line).

    Raises:
        FormatError: ``path:line: what`` for a file that is missing or not a regular file, not
            UTF-8, an unknown tag, a wrong field count, a non-number, an id beyond
            :data:`MAX_ID`, a non-finite or not positive-definite value, an undefined vertex.
    """
    p = Path(path)
    text = read_text_regular(p)

    vertices: dict[int, tuple[np.ndarray, int]] = {}
    e_ids: list[tuple[int, int]] = []
    e_meas: list[list[float]] = []
    e_info: list[np.ndarray] = []
    e_lines: list[int] = []
    formats: set[str] = set()
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tok = line.split()
        tag = tok[0]
        if tag in _VERTEX:
            formats.add(_VERTEX[tag])
            if len(tok) != 5:
                raise FormatError(f"{tag} needs 4 values (id x y theta), found {len(tok) - 1}", p, lineno)
            vid = _int(tok[1], p, lineno)
            if vid in vertices:
                raise FormatError(f"vertex {vid} defined twice (first on line {vertices[vid][1]})", p, lineno)
            pose = np.array([_float(t, p, lineno) for t in tok[2:5]])
            if not np.all(np.isfinite(pose)):
                raise FormatError(f"vertex {vid} pose is not finite", p, lineno)
            vertices[vid] = (pose, lineno)
        elif tag in _EDGE:
            fmt = _EDGE[tag]
            formats.add(fmt)
            if len(tok) != 12:
                raise FormatError(
                    f"{tag} needs 11 values (i j dx dy dtheta and 6 information entries), found {len(tok) - 1}",
                    p,
                    lineno,
                )
            a, b = _int(tok[1], p, lineno), _int(tok[2], p, lineno)
            if a == b:
                raise FormatError(f"edge {a}->{b} joins a vertex to itself", p, lineno)
            vals = [_float(t, p, lineno) for t in tok[3:]]
            e_ids.append((a, b))
            e_meas.append(vals[:3])
            e_info.append(_info_from_fields(vals[3:], fmt))
            e_lines.append(lineno)
        elif tag == "FIX":
            for t in tok[1:]:
                _int(t, p, lineno)
        else:
            raise FormatError(f"unknown tag {shorten(tag)} (slamstop reads {_KNOWN})", p, lineno)

    if not vertices and not e_ids:
        raise FormatError("no vertices or edges (empty pose graph file)", p)
    if len(formats) > 1:
        raise FormatError("mixes g2o (VERTEX_SE2/EDGE_SE2) and TORO (VERTEX2/EDGE2) tags", p)

    meas = np.array(e_meas, dtype=float).reshape(-1, 3)
    info = np.array(e_info, dtype=float).reshape(-1, 3, 3)
    lines = np.array(e_lines, dtype=np.int64)
    pairs = np.array(e_ids, dtype=np.int64).reshape(-1, 2)
    if not np.all(np.isfinite(meas)):
        k = int(np.argmax(~np.all(np.isfinite(meas), axis=1)))
        raise FormatError("edge measurement is not finite", p, int(lines[k]))
    if len(info):
        bad = ~np.all(np.isfinite(info), axis=(1, 2))
        if np.any(bad):
            raise FormatError("edge information is not finite", p, int(lines[np.argmax(bad)]))
        eig_min = np.linalg.eigvalsh(info)[:, 0]
        if np.any(eig_min <= 0):
            k = int(np.argmax(eig_min <= 0))
            raise FormatError(
                f"edge information is not positive definite (smallest eigenvalue {eig_min[k]:.3g})", p, int(lines[k])
            )

    if vertices:
        ids = np.array(sorted(vertices), dtype=np.int64)
        index = {v: k for k, v in enumerate(ids.tolist())}
        for (a, b), ln in zip(e_ids, e_lines, strict=True):
            for v in (a, b):
                if v not in index:
                    raise FormatError(f"edge {a}->{b} names vertex {v}, which the file does not define", p, ln)
        poses = np.array([vertices[v][0] for v in ids.tolist()])
    else:
        poses = None
        ids = np.unique(pairs)
        index = {v: k for k, v in enumerate(ids.tolist())}
    ei = np.array([index[a] for a, _ in e_ids], dtype=np.int64)
    ej = np.array([index[b] for _, b in e_ids], dtype=np.int64)
    return PoseGraphData(ids, poses, ei, ej, meas, info, lines, bool(vertices), formats.pop())


def _int(tok: str, p: Path, lineno: int) -> int:
    if len(tok) > 32:  # also keeps int() away from its 4300-digit limit
        raise FormatError(f"id {shorten(tok)} is beyond the id limit |id| <= 2^63 - 1", p, lineno)
    try:
        value = int(tok)
    except ValueError:
        raise FormatError(f"expected an integer id, found {shorten(tok)}", p, lineno) from None
    if abs(value) > MAX_ID:
        raise FormatError(f"id {value} is beyond the id limit |id| <= 2^63 - 1", p, lineno)
    return value


def _float(tok: str, p: Path, lineno: int) -> float:
    try:
        return float(tok)
    except ValueError:
        raise FormatError(f"expected a number, found {shorten(tok)}", p, lineno) from None


def format_posegraph(
    poses: np.ndarray,
    edge_i: np.ndarray,
    edge_j: np.ndarray,
    measurements: np.ndarray,
    information: np.ndarray,
    fmt: str = "g2o",
) -> str:
    """The text of a g2o or TORO file (full double precision, round-trips exactly)."""
    if fmt not in ("g2o", "toro"):
        raise FormatError(f"unknown pose-graph format {fmt!r} (use 'g2o' or 'toro')")
    vtag, etag = ("VERTEX_SE2", "EDGE_SE2") if fmt == "g2o" else ("VERTEX2", "EDGE2")
    out = [f"{vtag} {k} {x!r} {y!r} {t!r}" for k, (x, y, t) in enumerate(np.asarray(poses, dtype=float).tolist())]
    info = np.asarray(information, dtype=float)
    if fmt == "g2o":
        fields = info[:, [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]
    else:
        fields = info[:, [0, 0, 1, 2, 0, 1], [0, 1, 1, 2, 2, 2]]
    for a, b, z, f in zip(edge_i.tolist(), edge_j.tolist(), np.asarray(measurements).tolist(), fields.tolist(),
                          strict=True):
        out.append(f"{etag} {a} {b} " + " ".join(repr(v) for v in z + f))
    return "\n".join(out) + "\n"
