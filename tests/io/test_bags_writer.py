"""McapBagWriter: write -> read round trips (rosbags and the reference ROS 2 decoder), atomic
files, error paths."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from slamstop.errors import SlamstopError

try:
    import mcap_ros2  # noqa: F401
    import rosbags  # noqa: F401
except ImportError:  # the `bags` extra is absent: CI (CI=true) installs it, so there this fails
    if os.environ.get("CI"):
        raise
    pytest.skip("the 'bags' extra (rosbags, mcap, mcap-ros2-support) is not installed: pip install -e '.[bags]'",
                allow_module_level=True)

from slamstop.graph.se2 import compose
from slamstop.io.bags import read_bag
from slamstop.io.mcap_writer import McapBagWriter, stamp_ns


def test_write_then_read(tmp_path: Path) -> None:
    p = tmp_path / "w.mcap"
    mount = (0.25, 0.0, math.pi)  # a laser looking backwards
    with McapBagWriter(p) as w:
        w.transforms("/tf_static", 0, [("base_link", "laser", mount)])
        for k in range(11):
            w.odometry("/odom", stamp_ns(0.1 * k), "odom", "base_link", (0.1 * k, 0.0, 0.05 * k))
        for k in range(5):
            w.laser_scan("/scan", stamp_ns(0.25 * k), "laser", np.array([1.0, 2.0, 30.0]), angle_min=-0.5,
                         angle_increment=0.5, range_min=0.0, range_max=20.0)
    assert w.n_messages == 17 and p.is_file() and sorted(os.listdir(tmp_path)) == ["w.mcap"]
    log = read_bag(p)
    np.testing.assert_allclose(log.timestamps, 0.25 * np.arange(5), atol=1e-12)
    np.testing.assert_allclose(log.angles, [-0.5, 0.0, 0.5], atol=1e-7)
    np.testing.assert_array_equal(log.hits, np.tile([True, True, False], (5, 1)))
    base = np.stack([0.25 * np.arange(5), np.zeros(5), 0.125 * np.arange(5)], axis=1)  # linear in time here
    np.testing.assert_allclose(log.odom_poses, base, atol=1e-12)
    np.testing.assert_allclose(log.odometry, compose(base, np.tile(mount, (5, 1))), atol=1e-12)


def test_files_are_complete_or_absent(tmp_path: Path) -> None:
    p = tmp_path / "a.mcap"
    with pytest.raises(RuntimeError, match="boom"), McapBagWriter(p) as w:
        w.odometry("/odom", 0, "odom", "base_link", (0.0, 0.0, 0.0))
        raise RuntimeError("boom")
    assert os.listdir(tmp_path) == []       # neither the bag nor its temporary file
    w = McapBagWriter(p)
    w.odometry("/odom", 0, "odom", "base_link", (0.0, 0.0, 0.0))
    assert not p.exists()                   # nothing at the name until close()
    w.abort()
    assert os.listdir(tmp_path) == []
    with pytest.raises(SlamstopError, match="the bag is closed"):
        w.odometry("/odom", 1, "odom", "base_link", (0.0, 0.0, 0.0))


def test_writer_errors(tmp_path: Path) -> None:
    with pytest.raises(SlamstopError, match=r"cannot write the bag: folder .*nowhere does not exist"):
        McapBagWriter(tmp_path / "nowhere" / "x.mcap")
    with McapBagWriter(tmp_path / "t.mcap") as w:
        w.odometry("/odom", 0, "odom", "base_link", (0.0, 0.0, 0.0))
        with pytest.raises(SlamstopError, match=r"topic /odom carries nav_msgs/msg/Odometry, not "
                           "geometry_msgs/msg/PoseStamped"):
            w.pose_stamped("/odom", 0, "odom", (0.0, 0.0, 0.0))


def test_stamps_and_latched_tf_static(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    assert stamp_ns(1.5) == 1_500_000_000 and stamp_ns(0.1 * 3) == 300_000_000
    p = tmp_path / "s.mcap"
    with McapBagWriter(p) as w:
        w.transforms("/tf_static", 0, [("base_link", "laser", (0.0, 0.0, 0.0))])
        w.transforms("/tf", 7, [("odom", "base_link", (0.0, 0.0, 0.0))])
    with open(p, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    qos = {c.topic: c.metadata.get("offered_qos_profiles", "") for c in summary.channels.values()}
    assert "durability: 1" in qos["/tf_static"] and qos["/tf"] == ""  # transient local for ros2 bag play
