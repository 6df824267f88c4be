"""A CARMEN log as a ROS bag: the converter the Intel-log tests and the bag benchmark share.

:func:`carmen_to_bag` writes a :class:`~slamstop.io.carmen.CarmenLog`'s scans and odometry as a
ROS 1 ``.bag`` (rosbags' writer, Noetic types) or a ROS 2 ``.mcap``
(:class:`~slamstop.io.mcap_writer.McapBagWriter`): ``/scan`` (``sensor_msgs/LaserScan``, frame
``laser``) and ``/odom`` (``nav_msgs/Odometry``, ``odom -> base_link``) at each scan's timestamp,
made strictly increasing (the Intel log's ipc timestamps go back by up to 0.9 s at 631 places),
and an identity ``base_link -> laser`` in ``/tf_static`` (CARMEN's FLASER odometry is the
laser's). Readings without a return are written as ``range_max``. Needs the ``bags`` extra.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SlamstopError
from .carmen import CarmenLog

__all__ = ["carmen_to_bag", "monotonic_stamps"]


def monotonic_stamps(t: np.ndarray) -> list[int]:
    """Seconds to integer nanoseconds, each at least 1 µs after the one before."""
    out: list[int] = []
    for v in t:
        s = round(float(v) * 1e9)
        out.append(s if not out or s > out[-1] else out[-1] + 1000)
    return out


def _stamps(log: CarmenLog, repeat: int) -> Iterator[tuple[int, int]]:
    """(scan index, stamp) of ``repeat`` copies of the log one after the other (1 s apart)."""
    base = monotonic_stamps(log.timestamps)
    span = base[-1] - base[0] + 1_000_000_000 if base else 0
    for k in range(repeat):
        for s, t in enumerate(base):
            yield s, t + k * span


def carmen_to_bag(log: CarmenLog, path: str | os.PathLike[str], kind: str, *, repeat: int = 1) -> Path:
    """Write ``log`` as a ROS 1 ``.bag`` (``kind="ros1"``) or a ROS 2 ``.mcap`` (``kind="mcap"``).

    ``repeat`` writes the log that many times one after the other (the stamps of copy k are
    shifted by k times the log's span plus 1 s; the odometry jumps back at each copy), e.g. for
    reading benchmarks on a bag ten times a log. Messages are written as they are made.
    """
    if kind not in ("ros1", "mcap"):
        raise SlamstopError(f"bag kind must be 'ros1' or 'mcap', got {kind!r}")
    if repeat < 1 or log.n_scans == 0:
        raise SlamstopError(f"need a log with scans and repeat >= 1 (got {log.n_scans} scans, repeat {repeat})")
    p = Path(path)
    inc = float(log.angles[1] - log.angles[0])
    a0 = float(log.angles[0])
    ranges = np.where(log.hits, log.ranges, log.max_range)
    t0 = monotonic_stamps(log.timestamps[:1])[0]
    if kind == "mcap":
        from .mcap_writer import McapBagWriter

        with McapBagWriter(p) as w:
            w.transforms("/tf_static", t0, [("base_link", "laser", (0.0, 0.0, 0.0))])
            for s, t in _stamps(log, repeat):
                w.odometry("/odom", t, "odom", "base_link", log.odometry[s])
                w.laser_scan("/scan", t, "laser", ranges[s], angle_min=a0, angle_increment=inc,
                             range_min=0.0, range_max=log.max_range, angle_max=float(log.angles[-1]))
        return p
    try:
        from rosbags.rosbag1 import Writer
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    except ImportError as exc:
        raise SlamstopError(f"writing bags needs the 'bags' extra: pip install 'slamstop[bags]' ({exc})") from None

    ts = get_typestore(Stores.ROS1_NOETIC)  # Noetic's store lacks tf2_msgs/TFMessage
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    T: Any = ts.types

    def header(t: int, frame: str) -> Any:
        return T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](
            sec=t // 10**9, nanosec=t % 10**9), frame_id=frame)

    def quat(yaw: float) -> Any:
        return T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

    zero3 = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    with Writer(p) as bag:
        c_tf = bag.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)
        c_odom = bag.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        c_scan = bag.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        tf = T["tf2_msgs/msg/TFMessage"](transforms=[T["geometry_msgs/msg/TransformStamped"](
            header=header(t0, "base_link"), child_frame_id="laser",
            transform=T["geometry_msgs/msg/Transform"](translation=zero3, rotation=quat(0.0)))])
        bag.write(c_tf, t0, ts.serialize_ros1(tf, "tf2_msgs/msg/TFMessage"))
        for s, t in _stamps(log, repeat):
            x, y, th = (float(v) for v in log.odometry[s])
            odom = T["nav_msgs/msg/Odometry"](
                header=header(t, "odom"), child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=quat(th)),
                    covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=zero3, angular=zero3), covariance=np.zeros(36)))
            bag.write(c_odom, t, ts.serialize_ros1(odom, "nav_msgs/msg/Odometry"))
            scan = T["sensor_msgs/msg/LaserScan"](
                header=header(t, "laser"), angle_min=a0, angle_max=float(log.angles[-1]),
                angle_increment=inc, time_increment=0.0, scan_time=0.0, range_min=0.0, range_max=log.max_range,
                ranges=ranges[s].astype(np.float32), intensities=np.zeros(0, np.float32))
            bag.write(c_scan, t, ts.serialize_ros1(scan, "sensor_msgs/msg/LaserScan"))
    return p
