"""A short simulated drive as a ROS 2 MCAP bag, for the node tests (ROS 2 and ROS 1).

The ring-corridor world of the SLAM tests, driven once round with noisy odometry: ``/odom``
(``nav_msgs/Odometry``, ``odom -> base_link``) every 0.1 s, ``/scan`` (``sensor_msgs/LaserScan``,
181 beams over 180 deg, 5 m) every 0.2 s stamped 0.03 s after an odometry message (so the node
interpolates), and ``/tf_static`` ``base_link -> laser`` at ``MOUNT``. :func:`bag_messages`
reads a bag back as the plain values the node logic is fed, in the bag's order.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from slamstop.graph.se2 import between, compose
from slamstop.io.bags import yaw_of_quaternion
from slamstop.io.mcap_writer import McapBagWriter
from slamstop.sim import Laser, OdometryNoise

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "slam"))
from _drive import loop_path, ring_world

#: the laser's pose on the base (x, y, yaw)
MOUNT = (0.1, 0.0, 0.0)
DT = 0.1
T0 = 1000.0


def make_bag(path: Path, laps: float = 1.15, seed: int = 3) -> Path:
    """Write the drive to ``path`` (an ``.mcap``)."""
    rng = np.random.default_rng(seed)
    world = ring_world()
    truth = loop_path(laps, step=0.05)
    laser = Laser(fov_deg=180.0, beams=181, max_range=5.0, noise_std=0.01)
    noise = OdometryNoise(alpha1=0.05, alpha2=0.02, alpha3=0.01, alpha4=0.001)
    odom = [truth[0].copy()]
    for k in range(1, len(truth)):
        odom.append(compose(odom[-1], noise.sample(between(truth[k - 1], truth[k]), rng)))
    mount = np.array(MOUNT)
    ns = 1_000_000_000
    with McapBagWriter(path) as w:
        w.transforms("/tf_static", int(T0 * ns), [("base_link", "laser", MOUNT)])
        for k in range(len(truth)):
            t = T0 + k * DT
            w.odometry("/odom", round(t * ns), "odom", "base_link", odom[k])
            if k % 2 == 1:
                r = laser.scan(world, compose(truth[k], mount), rng)
                w.laser_scan("/scan", round((t + 0.03) * ns), "laser", r, angle_min=float(laser.angles[0]),
                             angle_increment=float(laser.angles[1] - laser.angles[0]),
                             angle_max=float(laser.angles[-1]), range_min=0.0, range_max=laser.max_range)
    return path


def bag_messages(path: Path) -> list[tuple[str, int, dict[str, Any]]]:
    """(kind, header stamp in integer ns, fields) of the bag's ``/scan`` and ``/odom`` messages in bag order;
    fields: a scan's ``angle_min, angle_increment, angle_max, ranges, range_min, range_max``,
    an odometry's ``x, y, yaw``."""
    from rosbags.highlevel import AnyReader

    out: list[tuple[str, int, dict[str, Any]]] = []
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/scan", "/odom")]
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec  # int ns, exact
            if conn.topic == "/scan":
                out.append(("scan", stamp, {"angle_min": msg.angle_min, "angle_increment": msg.angle_increment,
                                            "angle_max": msg.angle_max, "ranges": np.array(msg.ranges),
                                            "range_min": msg.range_min, "range_max": msg.range_max}))
            else:
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                out.append(("odom", stamp, {"x": p.x, "y": p.y, "yaw": yaw_of_quaternion(q.x, q.y, q.z, q.w)}))
    return out
