"""The Intel Research Lab log converted to a ROS 1 .bag and a ROS 2 MCAP bag reads back as the
CARMEN log (to the float32 of LaserScan) and gives the same SLAM nodes.

The converter (:func:`carmen_to_bag`) writes ``/scan`` and ``/odom`` at each FLASER line's
timestamp (made strictly increasing: the Intel log's ipc timestamps go back by up to 0.9 s at 631
places) and an identity ``base_link -> laser`` in ``/tf_static`` (CARMEN's FLASER odometry is the
laser's).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

try:
    import rosbags  # noqa: F401
except ImportError:  # the `bags` extra is absent: CI (CI=true) installs it, so there this fails
    if os.environ.get("CI"):
        raise
    pytest.skip("the 'bags' extra (rosbags) is not installed: pip install -e '.[bags]'", allow_module_level=True)

from slamstop.io import CarmenLog, read_bag, read_carmen
from slamstop.io.mcap_writer import McapBagWriter
from slamstop.slam import SlamConfig
from slamstop.slam.pipeline import run_slam

N_SCANS = 300


def monotonic_stamps(t: np.ndarray) -> list[int]:
    out: list[int] = []
    for v in t:
        s = round(float(v) * 1e9)
        out.append(s if not out or s > out[-1] else out[-1] + 1000)
    return out


def carmen_to_bag(log: CarmenLog, path: Path, kind: str) -> Path:
    """A ROS 1 .bag (``kind="ros1"``) or ROS 2 .mcap of a CARMEN log's scans and odometry."""
    inc = float(log.angles[1] - log.angles[0])
    ranges = np.where(log.hits, log.ranges, log.max_range)
    stamps = monotonic_stamps(log.timestamps)
    if kind == "mcap":
        with McapBagWriter(path) as w:
            w.transforms("/tf_static", stamps[0], [("base_link", "laser", (0.0, 0.0, 0.0))])
            for s, t in enumerate(stamps):
                w.odometry("/odom", t, "odom", "base_link", log.odometry[s])
                w.laser_scan("/scan", t, "laser", ranges[s], angle_min=float(log.angles[0]), angle_increment=inc,
                             range_min=0.0, range_max=log.max_range)
        return path
    import math

    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    T = ts.types

    def header(t: int, frame: str) -> object:
        return T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9,
                                                                                   nanosec=t % 10**9), frame_id=frame)

    def quat(yaw: float) -> object:
        return T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

    with Writer(path) as w:
        c_tf = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)
        c_odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        c_scan = w.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        tf = T["tf2_msgs/msg/TFMessage"](transforms=[T["geometry_msgs/msg/TransformStamped"](
            header=header(stamps[0], "base_link"), child_frame_id="laser",
            transform=T["geometry_msgs/msg/Transform"](translation=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                                                       rotation=quat(0.0)))])
        w.write(c_tf, stamps[0], ts.serialize_ros1(tf, "tf2_msgs/msg/TFMessage"))
        zero3 = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        for s, t in enumerate(stamps):
            x, y, th = (float(v) for v in log.odometry[s])
            odom = T["nav_msgs/msg/Odometry"](
                header=header(t, "odom"), child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=quat(th)),
                    covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=zero3, angular=zero3), covariance=np.zeros(36)))
            w.write(c_odom, t, ts.serialize_ros1(odom, "nav_msgs/msg/Odometry"))
            scan = T["sensor_msgs/msg/LaserScan"](
                header=header(t, "laser"), angle_min=float(log.angles[0]),
                angle_max=float(log.angles[0]) + (log.n_beams - 1) * inc, angle_increment=inc, time_increment=0.0,
                scan_time=0.0, range_min=0.0, range_max=log.max_range, ranges=ranges[s].astype(np.float32),
                intensities=np.zeros(0, np.float32))
            w.write(c_scan, t, ts.serialize_ros1(scan, "sensor_msgs/msg/LaserScan"))
    return path


@pytest.mark.parametrize("kind, name", [("ros1", "intel.bag"), ("mcap", "intel.mcap")])
def test_intel_as_a_bag(tmp_path: Path, data_file, kind: str, name: str) -> None:
    log = read_carmen(data_file("logs", "intel.clf.bz2")).head(N_SCANS)
    bag = read_bag(carmen_to_bag(log, tmp_path / name, kind))
    assert bag.n_scans == log.n_scans and bag.max_range == log.max_range
    np.testing.assert_allclose(bag.angles, log.angles, atol=5e-8)
    np.testing.assert_allclose(bag.odometry, log.odometry, atol=1e-12)
    np.testing.assert_array_equal(bag.hits, log.hits)
    np.testing.assert_allclose(bag.ranges, log.ranges, rtol=2**-24, atol=0)
    cfg = SlamConfig()
    a, b = run_slam(log, cfg, step_distance=1.0), run_slam(bag, cfg, step_distance=1.0)
    assert abs(a.graph.n_nodes - b.graph.n_nodes) <= 0.01 * a.graph.n_nodes
    assert a.steps and len(b.steps) == len(a.steps) and set(b.steps[0].to_dict()) == set(a.steps[0].to_dict())
