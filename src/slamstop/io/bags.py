"""ROS bag reader: laser scans and the laser's odometry from ROS 1 ``.bag`` files, ROS 2 bag
folders (sqlite3 or MCAP storage), bare ``.db3`` and ``.mcap`` files, without a ROS install.

:func:`read_bag` gives a :class:`~slamstop.io.carmen.CarmenLog`, the scan + odometry stream the
SLAM pipeline (:func:`slamstop.slam.pipeline.run_slam`) consumes:

* **Scans** from one ``sensor_msgs/LaserScan`` topic. Beam ``i`` is at ``angle_min + i *
  angle_increment`` (a negative increment is turned round so the angles increase); the range
  count may differ from ``(angle_max - angle_min) / angle_increment + 1`` by one beam at most
  (drivers round differently), more is an error. Readings at or beyond ``range_max`` (or the
  ``max_range`` limit) and ``+inf`` are *max-range* readings (no return, clipped to the limit,
  they clear free space); NaN, ``-inf`` and readings below ``range_min`` are invalid (no
  return, range 0: no information). Every scan must have the first scan's beam geometry.
* **Odometry** from a ``nav_msgs/Odometry`` topic (the pose of its ``child_frame_id``) or from
  the ``/tf`` tree (the chain ``odom_frame -> base_frame``, any number of links, each
  interpolated), in either case interpolated to each scan's header stamp as tf2 does:
  translation linearly, rotation along the shorter arc (:func:`interpolate_se2`). Poses are
  projected on the plane (x, y, yaw).
* **The laser mount** (``base_frame -> laser frame``, the scans' ``frame_id`` unless
  ``laser_frame`` is given) from ``/tf_static`` (or, failing that, the first ``/tf`` message of
  each link: the mount is constant), composed in 3-D, so an upside-down laser is mirrored; or
  given as ``laser_mount=(x, y, yaw)``. The log's odometry is that of the **laser**:
  ``odom ⊕ mount``, because the SLAM takes a scan's origin to be the pose it is given.
* **Time** is the header stamps (so the playback rate or the recording's receive times do not
  matter); scans are ordered by stamp.
* **Topics** are found by type when there is one candidate; name them with ``scan_topic`` /
  ``odom_topic`` (a ``tf2_msgs/TFMessage`` topic as ``odom_topic`` selects the tf chain). No
  usable pair is an error that lists the bag's topics.

Scans slightly outside the odometry's time span (up to ``max_gap`` s, e.g. a laser that
started first) are dropped with one warning; farther out, or inside an odometry gap longer
than ``max_gap``, is an error. Every error is a :class:`~slamstop.errors.FormatError` naming
the bag, and the topic and message index where they apply. Messages are decoded one at a time
(nothing but the output arrays is kept). Needs the ``bags`` extra (``rosbags``).
"""

from __future__ import annotations

import contextlib
import math
import os
import struct
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError
from .carmen import CarmenLog
from .files import check_regular
from .table import MAX_POSITION_M

__all__ = ["read_bag", "is_bag", "bag_topics", "interpolate_se2", "scan_ranges", "scan_angles", "compose_se2",
           "yaw_of_quaternion",
           "SCAN_TYPE", "ODOMETRY_TYPE", "TF_TYPE"]

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
TF_TYPE = "tf2_msgs/msg/TFMessage"

_NS = 1_000_000_000


# ---------------------------------------------------------------------------- SE(2) helpers
def _wrap(a: np.ndarray) -> np.ndarray:
    out: np.ndarray = (a + np.pi) % (2 * np.pi) - np.pi
    return out


def compose_se2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a ⊕ b`` of (..., 3) arrays of planar poses (yaw wrapped to [-pi, pi))."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out: np.ndarray = np.stack([a[..., 0] + c * b[..., 0] - s * b[..., 1],
                                a[..., 1] + s * b[..., 0] + c * b[..., 1],
                                _wrap(a[..., 2] + b[..., 2])], axis=-1)
    return out


def _inverse_se2(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out: np.ndarray = np.stack([-c * a[..., 0] - s * a[..., 1], s * a[..., 0] - c * a[..., 1], _wrap(-a[..., 2])],
                               axis=-1)
    return out


def yaw_of_quaternion(x: float, y: float, z: float, w: float) -> float:
    """The yaw (rotation about z, rad) of the unit quaternion ``(x, y, z, w)``."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _matrix(t: Sequence[float], q: Sequence[float]) -> np.ndarray:
    """4x4 homogeneous transform of translation ``t`` and quaternion ``q = (x, y, z, w)``."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(n) and n > 1e-9):
        raise ValueError(f"not a rotation quaternion: {tuple(q)}")
    x, y, z, w = x / n, y / n, z / n, w / n
    m = np.eye(4)
    m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    m[:3, 3] = [float(v) for v in t]
    return m


def interpolate_se2(times: np.ndarray, poses: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Planar poses at ``query`` times from samples ``poses`` (m, 3) at sorted ``times`` (m,).

    As tf2 interpolates: the translation linearly, the yaw along the shorter arc (so a sample
    pair across +-pi turns the short way). A query equal to a sample's time gives that sample
    exactly; queries outside ``[times[0], times[-1]]`` are held at the end samples.
    """
    t = np.asarray(times)
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    q = np.asarray(query)
    if len(t) != len(p) or len(t) == 0:
        raise ValueError(f"need as many sample times as poses (> 0), got {len(t)} and {len(p)}")
    i = np.clip(np.searchsorted(t, q, side="right") - 1, 0, len(t) - 1)
    j = np.minimum(i + 1, len(t) - 1)
    span = (t[j] - t[i]).astype(float)
    f = np.where(span > 0, (q - t[i]).astype(float) / np.where(span > 0, span, 1.0), 0.0)
    f = np.clip(f, 0.0, 1.0)
    out: np.ndarray = p[i].copy()
    moving = f > 0
    if np.any(moving):
        a, b, fm = p[i[moving]], p[j[moving]], f[moving]
        out[moving, :2] = a[:, :2] + fm[:, None] * (b[:, :2] - a[:, :2])
        out[moving, 2] = _wrap(a[:, 2] + fm * _wrap(b[:, 2] - a[:, 2]))
    return out


# ---------------------------------------------------------------------------- opening
def is_bag(path: str | os.PathLike[str]) -> bool:
    """True if ``path`` looks like a bag: a ``.bag``, ``.mcap`` or ``.db3`` file, or a folder
    with a ``metadata.yaml`` (a ROS 2 bag)."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    return p.suffix.lower() in (".bag", ".mcap", ".db3")


def _rosbags() -> Any:
    try:
        import rosbags.highlevel
    except ImportError as exc:
        raise FormatError(f"reading bags needs the 'bags' extra: pip install 'slamstop[bags]' ({exc})") from None
    return rosbags.highlevel


def _read_errors() -> tuple[type[BaseException], ...]:
    """What a damaged bag raises from the readers (rosbags' own errors, and what a truncated or
    corrupt container gives the storage libraries: rosbags' MCAP reader raises TypeError on a
    file cut after its magic, OverflowError or MemoryError on a record length field of 2^56 or
    more, which it tries to read whole)."""
    import sqlite3

    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError

    errors: list[type[BaseException]] = [AnyReaderError, Reader1Error, Reader2Error, SerdeError, OSError, EOFError,
                                         struct.error, ValueError, KeyError, IndexError, TypeError, OverflowError,
                                         MemoryError, sqlite3.Error]
    try:
        import apsw  # rosbags' sqlite3 storage

        errors.append(apsw.Error)
    except ImportError:  # pragma: no cover - a dependency of rosbags
        pass
    try:
        from mcap.exceptions import McapError

        errors.append(McapError)
    except ImportError:  # pragma: no cover - rosbags reads MCAP with its own code
        pass
    return tuple(errors)


def _canonical(msgtype: str | None) -> str:
    """``sensor_msgs/LaserScan`` and ``sensor_msgs/msg/LaserScan`` both as the latter."""
    if not msgtype:
        return ""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else msgtype


def _topic_list(topics: dict[str, str]) -> str:
    return ", ".join(f"{name} ({_canonical(t).replace('/msg/', '/')})" for name, t in sorted(topics.items())) or "none"


class _Bag:
    """An open bag: its topics, and its messages decoded one at a time."""

    def __init__(self, path: Path) -> None:
        hl = _rosbags()
        from rosbags.typesys import Stores, get_typestore

        self.path = path
        self.errors = _read_errors()
        if not path.exists():
            raise FormatError("no such bag file or folder", path)
        default = get_typestore(Stores.ROS1_NOETIC if path.suffix.lower() == ".bag" else Stores.ROS2_HUMBLE)
        try:
            self.reader: Any = hl.AnyReader([path], default_typestore=default)
            self.reader.open()
        except self.errors as exc:
            raise FormatError(f"cannot read the bag ({_why(exc)})", path) from None
        try:
            self.topics: dict[str, str] = {name: _canonical(info.msgtype) for name, info in self.reader.topics.items()}
        except self.errors as exc:
            self.close()
            raise FormatError(f"cannot read the bag ({_why(exc)})", path) from None

    def close(self) -> None:
        with contextlib.suppress(*self.errors):
            self.reader.close()

    def msgcount(self, topic: str) -> int:
        """The number of messages on ``topic`` the bag's index or summary states (0 if unknown)."""
        try:
            return sum(int(c.msgcount or 0) for c in self.reader.connections if c.topic == topic)
        except (AttributeError, TypeError, ValueError):
            return 0

    def messages(self, topics: Iterable[str]) -> Iterable[tuple[str, int, Any]]:
        """(topic, index on that topic, message) of ``topics``, in the bag's order."""
        wanted = set(topics)
        conns = [c for c in self.reader.connections if c.topic in wanted]
        counts = dict.fromkeys(wanted, 0)
        gen = self.reader.messages(connections=conns)
        while True:
            topic = "?"
            try:
                item = next(gen, None)
                if item is None:
                    return
                conn, _, raw = item
                topic = conn.topic
                msg = self.reader.deserialize(raw, conn.msgtype)
            except self.errors as exc:
                where = f"after message {counts[topic]} of {topic}" if topic in counts else "while reading"
                raise FormatError(f"cannot read the bag {where} ({_why(exc)})", self.path) from None
            yield topic, counts[topic], msg
            counts[topic] += 1


def _why(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def bag_topics(path: str | os.PathLike[str]) -> dict[str, str]:
    """The topics of a bag and their message types (``pkg/msg/Type``)."""
    bag = _Bag(Path(path))
    try:
        return dict(bag.topics)
    finally:
        bag.close()


# ---------------------------------------------------------------------------- decoding
def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * _NS + int(header.stamp.nanosec)


def _frame(name: str) -> str:
    return str(name).lstrip("/")


@dataclass(frozen=True)
class _Geometry:
    n: int
    angle_min: float
    angle_increment: float
    angle_max: float

    def angles(self) -> np.ndarray:
        """``angle_min + i * angle_increment``; when ``angle_max`` is the last beam's angle (to
        1 % of a beam), ``linspace(angle_min, angle_max, n)``, the same angles without the
        float32 rounding of the increment growing with i."""
        if abs((self.angle_max - self.angle_min) / self.angle_increment + 1.0 - self.n) < 0.01:
            return np.linspace(self.angle_min, self.angle_max, self.n)
        a: np.ndarray = self.angle_min + self.angle_increment * np.arange(self.n)
        return a


def _scan_geometry(msg: Any) -> _Geometry:
    """Beam count and angles of a LaserScan, checked against its own angle fields."""
    return _geometry(len(msg.ranges), msg.angle_min, msg.angle_max, msg.angle_increment)


def scan_angles(n: int, angle_min: float, angle_max: float, angle_increment: float) -> np.ndarray:
    """The beam angles of a LaserScan of ``n`` ranges, as :func:`read_bag` takes them (in the
    scan's order: decreasing for a negative increment); ValueError when the count does not fit
    the angle fields (more than one beam off) or they are not finite."""
    return _geometry(n, angle_min, angle_max, angle_increment).angles()


def _geometry(n: int, angle_min: float, angle_max: float, angle_increment: float) -> _Geometry:
    a0, a1, inc = float(angle_min), float(angle_max), float(angle_increment)
    if not (math.isfinite(a0) and math.isfinite(a1) and math.isfinite(inc) and inc != 0.0):
        raise ValueError(f"bad angles (angle_min {a0}, angle_max {a1}, angle_increment {inc})")
    if n < 2:
        raise ValueError(f"{n} ranges (a scan needs at least 2)")
    expected = (a1 - a0) / inc + 1.0
    if abs(n - expected) > 1.0 + 1e-3:
        raise ValueError(f"{n} ranges, but angle_min {a0:.6g} .. angle_max {a1:.6g} by angle_increment {inc:.6g} "
                         f"make {expected:.1f} beams")
    return _Geometry(n, a0, inc, a1)


def _scan_ranges(msg: Any, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """(ranges, hits) of one LaserScan (:func:`scan_ranges`)."""
    return scan_ranges(msg.ranges, float(msg.range_min), float(msg.range_max), limit)


def scan_ranges(ranges: Any, range_min: float, range_max: float, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """(ranges, hits) of one LaserScan's ``ranges``, ``range_min`` and ``range_max``, as
    :func:`read_bag` takes them: readings at or beyond ``min(limit, range_max)`` and ``+inf``
    clipped to ``limit`` (no return, they clear free space), NaN, ``-inf`` and readings below
    ``range_min`` set to 0 (no return, no information). The online core's input form
    (``limit`` finite: the range limit, e.g. ``range_max``)."""
    r = np.asarray(ranges, dtype=np.float64)
    r_min, r_max = float(range_min), float(range_max)
    top = min(limit, r_max) if math.isfinite(r_max) and r_max > 0 else limit
    with np.errstate(invalid="ignore"):
        invalid = np.isnan(r) | (r < max(r_min, 0.0)) | (r == -np.inf)
        far = ~invalid & (r >= top)
    hits = ~(invalid | far)
    ranges = np.where(hits, r, np.where(far, limit, 0.0))
    return ranges, hits


class _TfTree:
    """The /tf and /tf_static links of a bag: static ones as 4x4 transforms, dynamic ones as
    planar time series."""

    def __init__(self) -> None:
        self.static: dict[str, tuple[str, np.ndarray]] = {}          # child -> (parent, 4x4)
        self.first: dict[str, tuple[str, np.ndarray]] = {}           # child -> first dynamic (parent, 4x4)
        self.samples: dict[str, tuple[str, list[int], list[tuple[float, float, float]]]] = {}
        self.topic: dict[str, str] = {}

    def add(self, msg: Any, topic: str, static: bool) -> None:
        for tr in msg.transforms:
            parent, child = _frame(tr.header.frame_id), _frame(tr.child_frame_id)
            t, q = tr.transform.translation, tr.transform.rotation
            m = _matrix((t.x, t.y, t.z), (q.x, q.y, q.z, q.w))
            if static:
                self.static[child] = (parent, m)
                continue
            self.topic.setdefault(child, topic)
            self.first.setdefault(child, (parent, m))
            par, times, poses = self.samples.setdefault(child, (parent, [], []))
            if par != parent:
                raise ValueError(f"frame {child} has two parents ({par} and {parent})")
            times.append(_stamp(tr.header))
            poses.append((float(t.x), float(t.y), yaw_of_quaternion(q.x, q.y, q.z, q.w)))

    def frames(self) -> list[str]:
        names = set(self.static) | set(self.samples)
        names |= {p for p, _ in self.static.values()} | {p for p, _, _ in self.samples.values()}
        return sorted(names)

    def parent(self, child: str, dynamic: bool) -> str | None:
        if dynamic and child in self.samples:
            return self.samples[child][0]
        if child in self.static:
            return self.static[child][0]
        if child in self.first:
            return self.first[child][0]
        return None

    def path(self, source: str, target: str, dynamic: bool) -> tuple[list[str], list[str]] | None:
        """The frames from ``source`` up to the common ancestor, and from ``target`` up to it
        (each list starts at its frame and excludes the ancestor), or None if unconnected."""
        up_s = self._ancestors(source, dynamic)
        up_t = self._ancestors(target, dynamic)
        common = next((f for f in up_s if f in set(up_t)), None)
        if common is None:
            return None
        return up_s[: up_s.index(common)], up_t[: up_t.index(common)]

    def _ancestors(self, frame: str, dynamic: bool) -> list[str]:
        out = [frame]
        while (p := self.parent(out[-1], dynamic)) is not None and p not in out:
            out.append(p)
        return out

    def mount(self, base: str, laser: str) -> np.ndarray | None:
        """The constant 4x4 transform ``base -> laser`` (static links, else first dynamic)."""
        path = self.path(base, laser, dynamic=False)
        if path is None:
            return None
        up_b, up_l = path

        def to_ancestor(chain: list[str]) -> np.ndarray:
            m = np.eye(4)
            for f in chain:  # chain[0] is the frame itself: T_anc_f = T_anc_p ... T_p_f
                m = (self.static[f][1] if f in self.static else self.first[f][1]) @ m
            return m

        out: np.ndarray = np.linalg.inv(to_ancestor(up_b)) @ to_ancestor(up_l)
        return out

    def chain(self, source: str, target: str, stamps: np.ndarray, max_gap_ns: int
              ) -> np.ndarray | None:
        """Planar ``source -> target`` at each stamp (dynamic links interpolated), or None if
        the frames are not connected. Raises ValueError when a stamp is outside a link's data or
        in a gap longer than ``max_gap_ns``."""
        path = self.path(source, target, dynamic=True)
        if path is None:
            return None

        def to_ancestor(chain: list[str]) -> np.ndarray:
            pose = np.zeros((len(stamps), 3))
            for f in chain:
                pose = compose_se2(self._link(f, stamps, max_gap_ns), pose)
            return pose

        up_s, up_t = path
        return compose_se2(_inverse_se2(to_ancestor(up_s)), to_ancestor(up_t))

    def _link(self, child: str, stamps: np.ndarray, max_gap_ns: int) -> np.ndarray:
        if child in self.samples:
            parent, times, poses = self.samples[child]
            t = np.asarray(times, dtype=np.int64)
            p = np.asarray(poses, dtype=float)
            order = np.argsort(t, kind="stable")
            t, p = t[order], p[order]
            _check_coverage(t, stamps, max_gap_ns, f"tf {parent} -> {child} on {self.topic[child]}")
            return interpolate_se2(t, p, stamps)
        m = self.static[child][1]
        return np.broadcast_to(_planar(m)[0], (len(stamps), 3))


def _planar(m: np.ndarray) -> tuple[np.ndarray, bool]:
    """(x, y, yaw) of a 4x4 transform, and whether its z axis points down (mirrored plane)."""
    return np.array([m[0, 3], m[1, 3], math.atan2(m[1, 0], m[0, 0])]), bool(m[2, 2] < 0)


def _check_coverage(times: np.ndarray, stamps: np.ndarray, max_gap_ns: int, what: str) -> None:
    """Every stamp within the samples' span and no bracketing gap longer than ``max_gap_ns``."""
    if len(times) == 0:
        raise ValueError(f"no {what} data")
    bad = np.flatnonzero((stamps < times[0]) | (stamps > times[-1]))
    if len(bad):
        k = int(bad[0])
        raise ValueError(f"scan {k} at {stamps[k] / _NS:.3f} s is outside the {what} data "
                         f"({times[0] / _NS:.3f} .. {times[-1] / _NS:.3f} s)")
    j = np.clip(np.searchsorted(times, stamps, side="left"), 1, len(times) - 1) if len(times) > 1 else None
    if j is not None:
        gap = times[j] - times[j - 1]
        exact = times[np.clip(np.searchsorted(times, stamps), 0, len(times) - 1)] == stamps
        bad = np.flatnonzero((gap > max_gap_ns) & ~exact)
        if len(bad):
            k = int(bad[0])
            raise ValueError(f"scan {k} at {stamps[k] / _NS:.3f} s falls in a {gap[k] / _NS:.3f} s gap of the {what} "
                             f"data (max_gap {max_gap_ns / _NS:g} s)")


class _Rows:
    """Scan rows (ranges, hits) written into two preallocated arrays as the scans are decoded.

    Sized by the bag's own message count of the scan topic (its index or summary), doubled if
    more come; so the reader holds the output arrays and nothing per scan beside them (a list of
    per-scan arrays stacked at the end would hold the output three times at the peak).
    """

    def __init__(self, expected: int) -> None:
        self.expected = max(int(expected), 1)
        self.n = 0
        self.ranges = np.zeros((0, 0))
        self.hits = np.zeros((0, 0), dtype=bool)

    def append(self, r: np.ndarray, h: np.ndarray) -> None:
        if self.n == len(self.ranges):
            cap = max(self.expected, 2 * len(self.ranges))
            ranges, hits = np.empty((cap, len(r))), np.empty((cap, len(r)), dtype=bool)
            if self.n:
                ranges[: self.n], hits[: self.n] = self.ranges[: self.n], self.hits[: self.n]
            self.ranges, self.hits = ranges, hits
        self.ranges[self.n] = r
        self.hits[self.n] = h
        self.n += 1

    def arrays(self, order: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rows in ``order`` (no copy when they are in order and the buffer is full)."""
        ranges, hits = self.ranges[: self.n], self.hits[: self.n]
        if not np.array_equal(order, np.arange(self.n)):
            return ranges[order], hits[order]
        if self.n < len(self.ranges):
            return ranges.copy(), hits.copy()
        return ranges, hits


# ---------------------------------------------------------------------------- the reader
def _pick(topics: dict[str, str], msgtype: str, given: str | None, what: str, option: str,
          allowed: Sequence[str] | None = None) -> str | None:
    """The topic of ``msgtype`` (``given``, or the only one), None if there is none."""
    kinds = allowed or (msgtype,)
    if given is not None:
        if given not in topics:
            raise LookupError(f"no topic {given}; topics: {_topic_list(topics)}")
        if topics[given] not in kinds:
            raise LookupError(f"{option} {given} is a {topics[given]}, not a {' or '.join(kinds)}; "
                              f"topics: {_topic_list(topics)}")
        return given
    found = sorted(name for name, t in topics.items() if t == msgtype)
    if len(found) > 1:
        raise LookupError(f"several {what} topics ({', '.join(found)}): name one with {option}")
    return found[0] if found else None


def read_bag(
    path: str | os.PathLike[str],
    *,
    max_range: float | None = None,
    scan_topic: str | None = None,
    odom_topic: str | None = None,
    laser_frame: str | None = None,
    base_frame: str | None = None,
    odom_frame: str | None = None,
    laser_mount: Sequence[float] | None = None,
    max_gap: float = 1.0,
) -> CarmenLog:
    """Read the laser scans of a bag with the laser's odometry at each scan.

    Args:
        path: a ROS 1 ``.bag``, a ROS 2 bag folder (sqlite3 or MCAP storage), or a bare
            ``.mcap`` / ``.db3`` file.
        max_range: range limit in m (default: the scans' ``range_max``); readings at or
            beyond it are max-range readings (clipped, no return).
        scan_topic: the ``sensor_msgs/LaserScan`` topic (default: the only one).
        odom_topic: a ``nav_msgs/Odometry`` topic, or a ``tf2_msgs/TFMessage`` topic (``/tf``)
            for the tf chain (default: the only Odometry topic, else ``/tf``).
        laser_frame: the laser's tf frame (default: the scans' ``header.frame_id``).
        base_frame: the frame the odometry moves (default: the Odometry's
            ``child_frame_id``; ``base_link`` for the tf chain).
        odom_frame: the tf chain's fixed frame (default ``odom``; tf chain only).
        laser_mount: ``(x, y, yaw)`` of the laser in the base frame, instead of tf.
        max_gap: the longest odometry gap (s) a scan may be interpolated across, and how far
            before or after the odometry scans are dropped rather than refused.

    Returns:
        A :class:`~slamstop.io.carmen.CarmenLog`: ``odometry`` and ``laser_poses`` are the
        laser's odometry at each scan, ``odom_poses`` the base frame's, ``timestamps`` the
        header stamps (s), ``logger_timestamps`` the time since the first scan,
        ``n_malformed`` the scans dropped outside the odometry's span.

    Raises:
        FormatError: the bag cannot be read, has no usable scan + odometry pair, a scan's
            ranges disagree with its angles, the beam geometry changes, the odometry does not
            cover the scans, or a tf link is missing.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        check_regular(p)  # a FIFO or a device is refused at once (see slamstop.io.files)
    if max_range is not None and not (math.isfinite(max_range) and max_range > 0):
        raise FormatError(f"max_range must be a positive number, got {max_range!r}", p)
    if not (math.isfinite(max_gap) and max_gap > 0):
        raise FormatError(f"max_gap must be a positive number of seconds, got {max_gap!r}", p)
    mount_given: np.ndarray | None = None
    if laser_mount is not None:
        mount_given = np.asarray(laser_mount, dtype=float).reshape(-1)
        if mount_given.shape != (3,) or not np.all(np.isfinite(mount_given)):
            raise FormatError(f"laser_mount must be three finite numbers (x, y, yaw), got {laser_mount!r}", p)
    bag = _Bag(p)
    try:
        return _read(bag, max_range, scan_topic, odom_topic, laser_frame, base_frame, odom_frame, mount_given,
                     int(round(max_gap * _NS)))
    finally:
        bag.close()


def _read(bag: _Bag, max_range: float | None, scan_topic: str | None, odom_topic: str | None,
          laser_frame: str | None, base_frame: str | None, odom_frame: str | None,
          mount_given: np.ndarray | None, max_gap_ns: int) -> CarmenLog:
    p, topics = bag.path, bag.topics
    try:
        scan = _pick(topics, SCAN_TYPE, scan_topic, "sensor_msgs/LaserScan", "--scan-topic")
        if scan is None:
            raise LookupError(f"no sensor_msgs/LaserScan topic; topics: {_topic_list(topics)}")
        odom = _pick(topics, ODOMETRY_TYPE, odom_topic, "nav_msgs/Odometry", "--odom-topic",
                     allowed=(ODOMETRY_TYPE, TF_TYPE))
    except LookupError as exc:
        raise FormatError(str(exc.args[0]), p) from None
    tf_topics = sorted(name for name, t in topics.items() if t == TF_TYPE)
    use_tf = odom is None or topics[odom] == TF_TYPE
    if odom is None:
        if "/tf" not in tf_topics:
            raise FormatError(f"no odometry: no nav_msgs/Odometry topic and no /tf; topics: {_topic_list(topics)}", p)
        odom = "/tf"

    # one pass: scans, odometry, tf
    limit = math.inf if max_range is None else float(max_range)
    stamps: list[int] = []
    rows = _Rows(bag.msgcount(scan))
    frames: set[str] = set()
    geometry: _Geometry | None = None
    odom_t: list[int] = []
    odom_p: list[tuple[float, float, float]] = []
    odom_frames: tuple[str, str] | None = None
    tree = _TfTree()
    read = {scan, *tf_topics} | ({odom} if not use_tf else set())
    for topic, k, msg in bag.messages(read):
        try:
            if topic == scan:
                g = _scan_geometry(msg)
                if geometry is None:
                    geometry = g
                    r_max = float(msg.range_max)
                    if max_range is None:
                        limit = r_max if math.isfinite(r_max) and r_max > 0 else math.inf
                elif g.n != geometry.n or not (abs(g.angle_min - geometry.angle_min) < 1e-6
                                               and abs(g.angle_increment - geometry.angle_increment) < 1e-9):
                    raise ValueError(f"beam geometry changed ({g.n} beams from {g.angle_min:.6g} by "
                                     f"{g.angle_increment:.6g}; the first scan has {geometry.n} from "
                                     f"{geometry.angle_min:.6g} by {geometry.angle_increment:.6g})")
                if not math.isfinite(limit):
                    raise ValueError(f"range_max is {float(msg.range_max)}: give max_range (--max-range)")
                r, h = _scan_ranges(msg, limit)
                stamps.append(_stamp(msg.header))
                rows.append(r, h)
                frames.add(_frame(msg.header.frame_id))
            elif topic == odom and not use_tf:
                q = msg.pose.pose.orientation
                pos = msg.pose.pose.position
                fr = (_frame(msg.header.frame_id), _frame(msg.child_frame_id))
                if odom_frames is None:
                    odom_frames = fr
                elif fr != odom_frames:
                    raise ValueError(f"frames changed ({fr[0]} -> {fr[1]}; the first message has "
                                     f"{odom_frames[0]} -> {odom_frames[1]})")
                odom_t.append(_stamp(msg.header))
                odom_p.append((float(pos.x), float(pos.y), yaw_of_quaternion(q.x, q.y, q.z, q.w)))
            else:
                tree.add(msg, topic, static=topic.endswith("tf_static"))
        except (ValueError, AttributeError, TypeError) as exc:
            raise FormatError(f"message {k} of {topic}: {exc}", p) from None
    if geometry is None:
        raise FormatError(f"no messages on {scan}", p)
    if not use_tf and not odom_t:
        raise FormatError(f"no messages on {odom}", p)

    t_scan = np.asarray(stamps, dtype=np.int64)
    order = np.argsort(t_scan, kind="stable")
    t_scan = t_scan[order]
    ranges, hits = rows.arrays(order)
    angles = geometry.angles()
    if geometry.angle_increment < 0:  # clockwise beams: turn round so the angles increase
        angles, ranges, hits = angles[::-1].copy(), ranges[:, ::-1].copy(), hits[:, ::-1].copy()

    # the odometry's span: drop scans just outside it, refuse scans far outside
    if use_tf:
        fixed = odom_frame or "odom"
        base = base_frame or "base_link"
        if tree.path(fixed, base, dynamic=True) is None:
            raise FormatError(f"no tf chain {fixed} -> {base} on {odom} (tf frames: "
                              f"{', '.join(tree.frames()) or 'none'}); "
                              "name the frames with --odom-frame / --base-frame", p)
        span = _chain_span(tree, fixed, base)
        odom_label = f"tf {fixed} -> {base} on {odom}"
    else:
        assert odom_frames is not None
        base = base_frame or odom_frames[1]
        if not base:
            raise FormatError(f"the messages of {odom} have no child_frame_id: name the base frame with --base-frame",
                              p)
        ot = np.asarray(odom_t, dtype=np.int64)
        o_order = np.argsort(ot, kind="stable")
        ot, op = ot[o_order], np.asarray(odom_p, dtype=float)[o_order]
        span = (int(ot[0]), int(ot[-1]))
        odom_label = f"{odom}"
    keep = (t_scan >= span[0]) & (t_scan <= span[1])
    n_dropped = int(len(keep) - keep.sum())
    if n_dropped:
        early = t_scan[~keep & (t_scan < span[0])]
        late = t_scan[~keep & (t_scan > span[1])]
        if (len(early) and span[0] - early[0] > max_gap_ns) or (len(late) and late[-1] - span[1] > max_gap_ns) \
                or not keep.any():
            k = (int(np.searchsorted(t_scan, span[1], side="right")) if len(late)
                 else int(np.searchsorted(t_scan, span[0], side="left")) - 1)
            raise FormatError(f"the odometry ({odom_label}, {span[0] / _NS:.3f} .. {span[1] / _NS:.3f} s) does not "
                              f"cover the scans of {scan} ({t_scan[0] / _NS:.3f} .. {t_scan[-1] / _NS:.3f} s; "
                              f"scan {int(order[k])} at {t_scan[k] / _NS:.3f} s)", p)
        warnings.warn(f"{p}: dropped {n_dropped} scan(s) of {scan} outside the odometry's time span "
                      f"({len(early)} before, {len(late)} after)", RuntimeWarning, stacklevel=3)
        t_scan, ranges, hits, order = t_scan[keep], ranges[keep], hits[keep], order[keep]

    try:
        if use_tf:
            chain = tree.chain(fixed, base, t_scan, max_gap_ns)
            assert chain is not None
            base_odom = chain
        else:
            _check_coverage(ot, t_scan, max_gap_ns, odom_label)
            base_odom = interpolate_se2(ot, op, t_scan)
    except ValueError as exc:
        msg = str(exc)
        if msg.startswith("scan "):  # name the scan by its index on the topic
            idx, rest = msg[5:].split(" ", 1)
            msg = f"scan {int(order[int(idx)])} of {scan} {rest}"
        raise FormatError(msg, p) from None

    # the laser mount
    laser = laser_frame or (frames.pop() if len(frames) == 1 else None)
    if mount_given is not None:
        mount = mount_given
    elif laser is None:
        raise FormatError(f"the scans of {scan} have several frame_ids ({', '.join(sorted(frames))}): name the "
                          "laser frame with --laser-frame", p)
    elif laser == "" or laser == base:
        mount = np.zeros(3)
    else:
        m = tree.mount(base, laser)
        if m is None:
            raise FormatError(f"no tf link {base} -> {laser} in /tf_static or /tf (tf frames: "
                              f"{', '.join(tree.frames()) or 'none'}); name the frames with --laser-frame / "
                              "--base-frame, or give the mount with --laser-mount X,Y,YAW", p)
        if abs(m[2, 2]) < 0.9:
            tilt = math.degrees(math.acos(min(1.0, abs(float(m[2, 2])))))
            warnings.warn(f"{p}: the laser frame {laser} is tilted by {tilt:.0f} deg from the base plane; "
                          "its scans are used as if level", RuntimeWarning, stacklevel=3)
        mount, mirrored = _planar(m)
        if mirrored:  # upside down: beam angle a points at -a in the base plane
            angles, ranges, hits = -angles[::-1], ranges[:, ::-1].copy(), hits[:, ::-1].copy()
    with np.errstate(all="ignore"):  # a NaN or 1e308 pose is reported below, with the scan
        laser_odom = compose_se2(base_odom, np.broadcast_to(mount, base_odom.shape))
    far = ~np.all(np.abs(laser_odom) <= [MAX_POSITION_M, MAX_POSITION_M, math.inf], axis=1)  # NaN too
    if np.any(far):
        k = int(np.argmax(far))
        x, y, yaw = (float(v) for v in laser_odom[k])
        raise FormatError(f"scan {int(order[k])} of {scan}: the laser's pose ({x:g}, {y:g}, {yaw:g}) from the "
                          f"odometry and the mount must be finite, with |x|, |y| <= {MAX_POSITION_M:g} m", p)
    if not hits.any():
        raise FormatError(f"no reading of the {len(t_scan)} scans of {scan} is a return (each is NaN, inf or "
                          "outside range_min .. range_max): nothing to map", p)

    t_s = t_scan.astype(np.float64) / _NS
    return CarmenLog(
        path=str(p), ranges=ranges, hits=hits, angles=np.ascontiguousarray(angles), laser_poses=laser_odom.copy(),
        odometry=laser_odom, timestamps=t_s, logger_timestamps=t_s - (t_s[0] if len(t_s) else 0.0),
        odom_poses=base_odom, odom_timestamps=t_s.copy(), max_range=float(limit), n_malformed=n_dropped,
    )


def _chain_span(tree: _TfTree, source: str, target: str) -> tuple[int, int]:
    """The time span over which every dynamic link of the chain has data."""
    path = tree.path(source, target, dynamic=True)
    assert path is not None
    lo, hi = -(2**62), 2**62
    for f in (*path[0], *path[1]):
        if f in tree.samples:
            times = tree.samples[f][1]
            lo, hi = max(lo, min(times)), min(hi, max(times))
    return lo, hi
