"""Bag reader: hand-made ROS 1 / ROS 2 sqlite3 / MCAP bags (written with rosbags' writers) read
back against independent computations: odometry interpolation, the laser mount (static tf, a tf
chain, an upside-down laser), range classification; and every bad-input case."""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from slamstop.errors import FormatError

try:
    import rosbags  # noqa: F401
except ImportError:  # the `bags` extra is absent: CI (CI=true) installs it, so there this fails
    if os.environ.get("CI"):
        raise
    pytest.skip("the 'bags' extra (rosbags) is not installed: pip install -e '.[bags]'", allow_module_level=True)

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from slamstop.graph.se2 import compose, wrap_angle
from slamstop.io.bags import bag_topics, interpolate_se2, is_bag, read_bag

NS = 1_000_000_000
TF_MSG = "geometry_msgs/TransformStamped[] transforms"


class Maker:
    """Messages of one ROS version and a writer for one storage kind."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.ros1 = kind == "ros1"
        if self.ros1:
            self.ts = get_typestore(Stores.ROS1_NOETIC)
            self.ts.register(get_types_from_msg(TF_MSG, "tf2_msgs/msg/TFMessage"))  # not in Noetic's store
        else:
            self.ts = get_typestore(Stores.ROS2_HUMBLE)
        self.T = self.ts.types

    def header(self, stamp: int, frame: str) -> Any:
        t = self.T["builtin_interfaces/msg/Time"](sec=stamp // NS, nanosec=stamp % NS)
        if self.ros1:
            return self.T["std_msgs/msg/Header"](seq=0, stamp=t, frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=t, frame_id=frame)

    def scan(self, stamp: int, ranges: Any, *, angle_min: float = -1.0, inc: float = 0.5,
             angle_max: float | None = None, range_min: float = 0.1, range_max: float = 8.0,
             frame: str = "laser") -> tuple[str, Any]:
        r = np.asarray(ranges, dtype=np.float32)
        a1 = angle_min + (len(r) - 1) * inc if angle_max is None else angle_max
        return "sensor_msgs/msg/LaserScan", self.T["sensor_msgs/msg/LaserScan"](
            header=self.header(stamp, frame), angle_min=angle_min, angle_max=a1, angle_increment=inc,
            time_increment=0.0, scan_time=0.0, range_min=range_min, range_max=range_max, ranges=r,
            intensities=np.zeros(0, np.float32))

    def _pose(self, p: Any, z: float = 0.0, q: Any = None) -> tuple[Any, Any]:
        x, y, yaw = p
        qx, qy, qz, qw = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)) if q is None else q
        return (self.T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                self.T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))

    def odom(self, stamp: int, pose: Any, frame: str = "odom", child: str = "base_link") -> tuple[str, Any]:
        T = self.T
        v, q = self._pose(pose)
        return "nav_msgs/msg/Odometry", T["nav_msgs/msg/Odometry"](
            header=self.header(stamp, frame), child_frame_id=child,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=v.x, y=v.y, z=0.0),
                                                 orientation=q), covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                                                   angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
                covariance=np.zeros(36)))

    def tf(self, stamp: int, links: list[tuple[str, str, Any]]) -> tuple[str, Any]:
        """links: (parent, child, (x, y, yaw)) or (parent, child, (x, y, z, qx, qy, qz, qw))."""
        items = []
        for parent, child, p in links:
            v, q = self._pose(p) if len(p) == 3 else self._pose((*p[:2], 0.0), p[2], p[3:])
            items.append(self.T["geometry_msgs/msg/TransformStamped"](
                header=self.header(stamp, parent), child_frame_id=child,
                transform=self.T["geometry_msgs/msg/Transform"](translation=v, rotation=q)))
        return "tf2_msgs/msg/TFMessage", self.T["tf2_msgs/msg/TFMessage"](transforms=items)

    def write(self, path: Path, messages: list[tuple[str, int, tuple[str, Any]]]) -> Path:
        """messages: (topic, receive time ns, (msgtype, msg)), written in that order."""
        if self.ros1:
            from rosbags.rosbag1 import Writer as W1

            path = path.with_suffix(".bag")
            with W1(path) as w:
                conns: dict[str, Any] = {}
                for topic, t, (typ, msg) in messages:
                    if topic not in conns:
                        conns[topic] = w.add_connection(topic, typ, typestore=self.ts)
                    w.write(conns[topic], t, self.ts.serialize_ros1(msg, typ))
            return path
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as W2

        plugin = StoragePlugin.SQLITE3 if self.kind == "sqlite3" else StoragePlugin.MCAP
        with W2(path, version=9, storage_plugin=plugin) as w:
            conns = {}
            for topic, t, (typ, msg) in messages:
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, typ, typestore=self.ts)
                w.write(conns[topic], t, self.ts.serialize_cdr(msg, typ))
        if self.kind == "mcap-file":  # the bare storage file, without metadata.yaml
            (inner,) = path.glob("*.mcap")
            bare = path.parent / f"{path.name}.mcap"
            shutil.move(inner, bare)
            shutil.rmtree(path)
            return bare
        return path


KINDS = ["ros1", "sqlite3", "mcap", "mcap-file"]

#: the odometry: 20 Hz along a curve whose yaw passes +-pi
ODOM_T = np.arange(0, 41) * NS // 20


def odom_pose(t_ns: np.ndarray) -> np.ndarray:
    s = np.asarray(t_ns, float) / NS
    return np.stack([0.5 * s, 0.2 * s**2, wrap_angle(2.9 + 0.6 * s)], axis=-1)


#: the scans: 5 Hz, 13 ms after an odometry stamp, and one exactly on a stamp
SCAN_T = np.array([13, 213, 413, 600, 813, 1013, 1413, 1813], dtype=np.int64) * NS // 1000
RANGES = [1.0, float("nan"), float("inf"), -float("inf"), 0.05, 8.0, 9.5, 7.99]
MOUNT = (0.2, -0.05, 0.3)


def standard_bag(tmp_path: Path, kind: str, *, mount: Any = MOUNT, odom: bool = True, tf_chain: bool = False,
                 extra: list[tuple[str, int, tuple[str, Any]]] | None = None) -> tuple[Path, Maker]:
    m = Maker(kind)
    msgs: list[tuple[str, int, tuple[str, Any]]] = []
    if mount is not None:
        msgs.append(("/tf_static", 0, m.tf(0, [("base_link", "laser", mount)])))
    poses = odom_pose(ODOM_T)
    events = [(int(t), "o", i) for i, t in enumerate(ODOM_T)] + [(int(t), "s", i) for i, t in enumerate(SCAN_T)]
    for t, what, i in sorted(events):
        recv = t + 7_000_000  # receive time after the stamp: the reader must use the stamps
        if what == "o":
            if odom:
                msgs.append(("/odom", recv, m.odom(t, tuple(poses[i]))))
            if tf_chain:  # odom -> base_footprint dynamic; base_footprint -> base_link static below
                msgs.append(("/tf", recv, m.tf(t, [("odom", "base_footprint", tuple(poses[i]))])))
        else:
            msgs.append(("/scan", recv, m.scan(t, RANGES)))
    if tf_chain:
        msgs.append(("/tf_static", 1, m.tf(0, [("base_footprint", "base_link", (0.1, 0.0, -0.2))])))
    msgs += extra or []
    msgs.sort(key=lambda x: x[1])
    return m.write(tmp_path / f"b_{kind}", msgs), m


def expected_interpolation(t_ns: np.ndarray) -> np.ndarray:
    """By hand: the bracketing odometry samples, x and y linear, yaw by the shorter arc."""
    out = []
    poses = odom_pose(ODOM_T)
    for t in t_ns:
        i = max(k for k in range(len(ODOM_T)) if ODOM_T[k] <= t)
        if ODOM_T[i] == t:
            out.append(poses[i])
            continue
        f = (t - ODOM_T[i]) / (ODOM_T[i + 1] - ODOM_T[i])
        a, b = poses[i], poses[i + 1]
        d = math.remainder(b[2] - a[2], 2 * math.pi)
        out.append([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), math.remainder(a[2] + f * d, 2 * math.pi)])
    return np.array(out)


def test_interpolate_se2_against_hand_computed_poses() -> None:
    t = np.array([0, 100, 200])
    p = np.array([[0.0, 0.0, 3.0], [1.0, 2.0, -3.0], [1.0, 2.0, -3.0]])
    q = np.array([0, 25, 75, 100, 150, 200])
    out = interpolate_se2(t, p, q)
    # from yaw 3.0 to -3.0 the short way is through pi (0.283 rad), not through 0 (6 rad)
    short = 2 * math.pi - 6.0
    want = [[0, 0, 3.0], [0.25, 0.5, 3.0 + 0.25 * short], [0.75, 1.5, 3.0 + 0.75 * short - 2 * math.pi],
            [1, 2, -3], [1, 2, -3], [1, 2, -3]]
    np.testing.assert_allclose(out, want, atol=1e-12)
    assert np.array_equal(out[0], p[0]) and np.array_equal(out[3], p[1])  # samples exactly
    with pytest.raises(ValueError, match="as many sample times as poses"):
        interpolate_se2(t, p[:2], q)


@pytest.mark.parametrize("kind", KINDS)
def test_round_trip_scans_odometry_and_mount(tmp_path: Path, kind: str) -> None:
    path, _ = standard_bag(tmp_path, kind)
    assert is_bag(path)
    assert bag_topics(path) == {"/odom": "nav_msgs/msg/Odometry", "/scan": "sensor_msgs/msg/LaserScan",
                                "/tf_static": "tf2_msgs/msg/TFMessage"}
    log = read_bag(path)
    assert log.n_scans == len(SCAN_T) and log.n_beams == len(RANGES) and log.n_malformed == 0
    np.testing.assert_array_equal(log.timestamps, SCAN_T / NS)        # header stamps, not receive times
    np.testing.assert_allclose(log.angles, -1.0 + 0.5 * np.arange(len(RANGES)), atol=1e-7)
    assert log.max_range == 8.0
    # 1.0 hit; NaN invalid; +inf max-range; -inf invalid; 0.05 < range_min invalid; 8.0 >= range_max
    # max-range; 9.5 max-range; 7.99 a hit
    np.testing.assert_array_equal(log.hits[0], [True, False, False, False, False, False, False, True])
    np.testing.assert_allclose(log.ranges[0], [1.0, 0.0, 8.0, 0.0, 0.0, 8.0, 8.0, 7.99], atol=1e-6)
    base = expected_interpolation(SCAN_T)
    np.testing.assert_allclose(log.odom_poses, base, atol=1e-9)
    assert np.array_equal(log.odom_poses[3], odom_pose(ODOM_T)[12])  # on a stamp: the sample itself
    laser = compose(base, np.tile(MOUNT, (len(base), 1)))              # odom ⊕ mount (graph.se2)
    np.testing.assert_allclose(log.odometry, laser, atol=1e-9)
    np.testing.assert_allclose(log.laser_poses, laser, atol=1e-9)


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_odometry_from_a_tf_chain(tmp_path: Path, kind: str) -> None:
    path, _ = standard_bag(tmp_path, kind, odom=False, tf_chain=True)
    log = read_bag(path)
    # odom -> base_footprint (interpolated) ⊕ base_footprint -> base_link (static) ⊕ mount
    base = compose(expected_interpolation(SCAN_T), np.tile((0.1, 0.0, -0.2), (len(SCAN_T), 1)))
    np.testing.assert_allclose(log.odom_poses, base, atol=1e-9)
    np.testing.assert_allclose(log.odometry, compose(base, np.tile(MOUNT, (len(base), 1))), atol=1e-9)
    # a tf topic named as the odometry gives the same
    np.testing.assert_array_equal(read_bag(path, odom_topic="/tf").odometry, log.odometry)


def test_upside_down_laser_is_mirrored(tmp_path: Path) -> None:
    # laser 0.3 m ahead, 0.4 m up, yawed by 0.5 rad, then rolled by pi (upside down)
    yaw = 0.5
    q_yaw = np.array([0, 0, math.sin(yaw / 2), math.cos(yaw / 2)])
    q_roll = np.array([1.0, 0, 0, 0])  # pi about x

    def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        ax, ay, az, aw = a
        bx, by, bz, bw = b
        return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                         aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])

    q = qmul(q_yaw, q_roll)
    path, _ = standard_bag(tmp_path, "mcap", mount=(0.3, 0.0, 0.4, *q))
    log = read_bag(path)
    # beam i of the laser points at yaw - a_i in the base plane: the log's beams, ordered by
    # their base-plane angle, are the bag's beams reversed, at -a
    a = -1.0 + 0.5 * np.arange(len(RANGES))
    np.testing.assert_allclose(log.angles, -a[::-1], atol=1e-7)
    np.testing.assert_allclose(log.ranges[0], [7.99, 8.0, 8.0, 0.0, 0.0, 8.0, 0.0, 1.0], atol=1e-6)
    # an end point computed in 3-D by hand equals the log's planar end point
    R = np.array([[math.cos(yaw), math.sin(yaw), 0], [math.sin(yaw), -math.cos(yaw), 0], [0, 0, -1]])  # Rz(yaw)Rx(pi)
    beam = 0  # bag beam 0 (1.0 m at -1.0 rad) is the log's last beam
    pt_laser = 1.0 * np.array([math.cos(a[beam]), math.sin(a[beam]), 0.0])
    pt_base = R @ pt_laser + np.array([0.3, 0.0, 0.4])
    pose = log.odometry[0]
    base = log.odom_poses[0]
    c, s = math.cos(base[2]), math.sin(base[2])
    want = base[:2] + np.array([[c, -s], [s, c]]) @ pt_base[:2]
    got = pose[:2] + log.ranges[0, -1] * np.array([math.cos(pose[2] + log.angles[-1]),
                                                   math.sin(pose[2] + log.angles[-1])])
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_negative_increment_and_mount_option(tmp_path: Path) -> None:
    m = Maker("mcap")
    msgs = [("/odom", 0, m.odom(0, (0.0, 0.0, 0.0))), ("/odom", NS, m.odom(NS, (1.0, 0.0, 0.0))),
            ("/scan", NS // 2, m.scan(NS // 2, [1.0, 2.0, 3.0], angle_min=0.5, inc=-0.5))]
    path = m.write(tmp_path / "neg", msgs)
    log = read_bag(path, laser_mount=(0.0, 0.1, math.pi / 2))      # no tf in the bag: the option
    np.testing.assert_allclose(log.angles, [-0.5, 0.0, 0.5], atol=1e-7)
    np.testing.assert_allclose(log.ranges[0], [3.0, 2.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(log.odometry[0], [0.5, 0.1, math.pi / 2], atol=1e-12)
    # the laser in the base frame: no mount needed
    np.testing.assert_allclose(read_bag(path, laser_frame="base_link").odometry[0], [0.5, 0, 0], atol=1e-12)


def test_max_range_option_and_scans_just_outside_the_odometry(tmp_path: Path) -> None:
    m = Maker("sqlite3")
    msgs = [("/tf_static", 0, m.tf(0, [("base_link", "laser", (0.0, 0.0, 0.0))]))]
    msgs += [("/scan", t, m.scan(t, [1.0, 3.0, 5.0])) for t in (NS // 10, NS, 2 * NS)]
    msgs += [("/odom", t, m.odom(t, (t / NS, 0.0, 0.0))) for t in (NS // 2, NS, 3 * NS // 2)]
    path = m.write(tmp_path / "edge", msgs)
    with pytest.warns(RuntimeWarning, match=r"dropped 2 scan\(s\) of /scan outside the odometry's time span "
                      r"\(1 before, 1 after\)"):
        log = read_bag(path, max_range=4.0)
    assert log.n_scans == 1 and log.n_malformed == 2 and log.max_range == 4.0
    np.testing.assert_array_equal(log.hits[0], [True, True, False])
    np.testing.assert_allclose(log.ranges[0], [1.0, 3.0, 4.0], atol=1e-6)


def test_two_scan_topics_need_a_name(tmp_path: Path) -> None:
    m = Maker("mcap")
    path, _ = standard_bag(tmp_path, "mcap", extra=[("/scan2", 5, m.scan(5, [1.0, 2.0]))])
    with pytest.raises(FormatError, match=r"several sensor_msgs/LaserScan topics \(/scan, /scan2\): name one with "
                       "--scan-topic"):
        read_bag(path)
    assert read_bag(path, scan_topic="/scan").n_scans == len(SCAN_T)


def _truncate(path: Path) -> None:
    target = path if path.is_file() else next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
    data = target.read_bytes()
    target.write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize("kind", KINDS)
def test_truncated_bag(tmp_path: Path, kind: str) -> None:
    path, _ = standard_bag(tmp_path, kind)
    _truncate(path)
    with pytest.raises(FormatError, match=rf"^{path}: cannot read the bag"):
        read_bag(path)


def _bag(tmp_path: Path, msgs: list[tuple[str, int, tuple[str, Any]]], kind: str = "mcap") -> Path:
    return Maker(kind).write(tmp_path / "bad", msgs)


def test_errors_name_the_file_topic_and_message(tmp_path: Path) -> None:
    m = Maker("mcap")
    odo = [("/odom", t, m.odom(t, (t / NS, 0.0, 0.0))) for t in range(0, 3 * NS, NS // 10)]
    static = [("/tf_static", 0, m.tf(0, [("base_link", "laser", (0.1, 0.0, 0.0))]))]
    scans = [("/scan", t, m.scan(t, [1.0, 2.0, 3.0])) for t in range(NS // 20, 2 * NS, NS // 5)]

    with pytest.raises(FormatError, match="no such bag file or folder"):
        read_bag(tmp_path / "missing.bag")
    p = _bag(tmp_path / "a", odo)
    with pytest.raises(FormatError, match=rf"^{p}: no sensor_msgs/LaserScan topic; "
                       r"topics: /odom \(nav_msgs/Odometry\)$"):
        read_bag(p)
    p = _bag(tmp_path / "b", scans)
    with pytest.raises(FormatError, match=r"no odometry: no nav_msgs/Odometry topic and no /tf; "
                       r"topics: /scan \(sensor_msgs/LaserScan\)"):
        read_bag(p)
    p = _bag(tmp_path / "c", scans + odo + static)
    with pytest.raises(FormatError, match=r"no topic /laser; topics: /odom \(nav_msgs/Odometry\), /scan"):
        read_bag(p, scan_topic="/laser")
    with pytest.raises(FormatError, match=r"--odom-topic /scan is a sensor_msgs/msg/LaserScan, not a "
                       "nav_msgs/msg/Odometry or tf2_msgs/msg/TFMessage"):
        read_bag(p, odom_topic="/scan")
    # odometry that ends before the scans (more than max_gap after it)
    p = _bag(tmp_path / "d", scans + odo[:8] + static)
    with pytest.raises(FormatError, match=r"the odometry \(/odom, 0.000 .. 0.700 s\) does not cover the scans of "
                       r"/scan \(0.050 .. 1.850 s; scan 4 at 0.850 s\)"):
        read_bag(p)
    # a gap in the odometry
    p = _bag(tmp_path / "e", scans + odo[:3] + odo[20:] + static)
    with pytest.raises(FormatError, match=r"scan 1 of /scan at 0.250 s falls in a 1.800 s gap of the /odom data"):
        read_bag(p)
    # ranges disagreeing with the angles, at message 2
    bad = [*scans[:2], ("/scan", scans[2][1], m.scan(scans[2][1], [1.0] * 5, angle_max=-1.0 + 0.5 * 9))]
    p = _bag(tmp_path / "f", bad + odo + static)
    with pytest.raises(FormatError, match=r"message 2 of /scan: 5 ranges, but angle_min -1 .. angle_max 3.5 by "
                       r"angle_increment 0.5 make 10.0 beams"):
        read_bag(p)
    # the beam geometry changing
    p = _bag(tmp_path / "g", [*scans[:1], ("/scan", NS, m.scan(NS, [1.0] * 4)), *odo, *static])
    with pytest.raises(FormatError, match=r"message 1 of /scan: beam geometry changed \(4 beams"):
        read_bag(p)
    # a missing tf link
    p = _bag(tmp_path / "h", scans + odo)
    with pytest.raises(FormatError, match=r"no tf link base_link -> laser in /tf_static or /tf \(tf frames: none\); "
                       "name the frames with --laser-frame / --base-frame, or give the mount with --laser-mount"):
        read_bag(p)
    # a tf chain that does not reach the base frame
    tf = [("/tf", t, m.tf(t, [("odom", "base_footprint", (t / NS, 0.0, 0.0))])) for t in range(0, 3 * NS, NS // 10)]
    p = _bag(tmp_path / "i", scans + tf + static)
    with pytest.raises(FormatError, match=r"no tf chain odom -> base_link on /tf \(tf frames: base_footprint, "
                       r"base_link, laser, odom\); name the frames with --odom-frame / --base-frame"):
        read_bag(p)
    # no range limit
    p = _bag(tmp_path / "j", [("/scan", NS, m.scan(NS, [1.0, 2.0], range_max=float("inf"))), *odo, *static])
    with pytest.raises(FormatError, match=r"message 0 of /scan: range_max is inf: give max_range \(--max-range\)"):
        read_bag(p)
    assert read_bag(p, max_range=10.0).max_range == 10.0
    # two odometry topics
    p = _bag(tmp_path / "k", scans + odo + static + [("/odom2", 3, m.odom(3, (0.0, 0.0, 0.0)))])
    with pytest.raises(FormatError, match=r"several nav_msgs/Odometry topics \(/odom, /odom2\): name one with "
                       "--odom-topic"):
        read_bag(p)
    # bad options
    with pytest.raises(FormatError, match="max_range must be a positive number"):
        read_bag(p, max_range=-1.0)
    with pytest.raises(FormatError, match=r"laser_mount must be three finite numbers \(x, y, yaw\)"):
        read_bag(p, laser_mount=(1.0, 2.0))


def test_poses_beyond_the_limit_and_scans_without_a_return_name_the_bag(tmp_path: Path) -> None:
    """Found by the second CLI probe: a 1e308 or NaN odometry or mount gave numpy warnings and
    a grid error naming no file; scans with no return (all NaN) said only "cannot save an empty
    occupancy grid"."""
    m = Maker("mcap")
    odo = [("/odom", t, m.odom(t, (t / NS, 0.0, 0.0))) for t in range(0, 3 * NS, NS // 10)]
    far = [("/odom", t, m.odom(t, (1e308, 0.0, 0.0))) for t in range(0, 3 * NS, NS // 10)]
    static = [("/tf_static", 0, m.tf(0, [("base_link", "laser", (0.1, 0.0, 0.0))]))]
    nan_mount = [("/tf_static", 0, m.tf(0, [("base_link", "laser", (math.nan, 0.0, 0.0))]))]
    scans = [("/scan", t, m.scan(t, [1.0, 2.0, 3.0])) for t in range(NS // 20, 2 * NS, NS // 5)]
    no_return = [("/scan", t, m.scan(t, [math.nan, math.inf, 9.0])) for t in range(NS // 20, 2 * NS, NS // 5)]
    (tmp_path / "a").mkdir()
    p = _bag(tmp_path / "a", scans + far + static)
    with pytest.raises(FormatError, match=rf"^{p}: scan 0 of /scan: the laser's pose \(1e\+308, 0, 0\) from the "
                       r"odometry and the mount must be finite, with \|x\|, \|y\| <= 1e\+09 m$"):
        read_bag(p)
    (tmp_path / "b").mkdir()
    p = _bag(tmp_path / "b", scans + odo + nan_mount)
    with pytest.raises(FormatError, match=r"scan 0 of /scan: the laser's pose \(nan, nan, nan\)"):
        read_bag(p)
    (tmp_path / "c").mkdir()
    p = _bag(tmp_path / "c", no_return + odo + static)
    with pytest.raises(FormatError, match=rf"^{p}: no reading of the 10 scans of /scan is a return \(each is NaN, inf "
                       r"or outside range_min .. range_max\): nothing to map$"):
        read_bag(p)
