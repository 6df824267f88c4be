"""A bag's ``/scan``, ``/odom`` and ``/tf_static`` as the arrays the ROS 1 player publishes
(``_ros1_player.py`` runs under ROS 1's Python, which has no rosbags; this runs in the main venv).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_messages(bag: Path, npz: Path) -> list[list[object]]:
    """Write the bag's scans (stamps in ns, float32 ranges, the geometry of the last scan) and
    odometry (stamps in ns; x, y, z, qx, qy, qz, qw as recorded, bit for bit) to ``npz``;
    return the ``/tf_static`` links as ``[parent, child, x, y, yaw]`` (planar links only)."""
    from rosbags.highlevel import AnyReader

    from slamstop.io.bags import yaw_of_quaternion

    scans: list[tuple[int, np.ndarray]] = []
    odom: list[tuple[int, tuple[float, ...]]] = []
    links: list[list[object]] = []
    geometry: dict[str, object] = {}
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/scan", "/odom", "/tf_static")]
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/tf_static":
                for tr in msg.transforms:
                    t, q = tr.transform.translation, tr.transform.rotation
                    if abs(q.x) > 1e-12 or abs(q.y) > 1e-12 or abs(t.z) > 1e-12:
                        raise ValueError(f"{bag}: /tf_static {tr.child_frame_id} is not planar")
                    links.append([tr.header.frame_id, tr.child_frame_id, t.x, t.y,
                                  yaw_of_quaternion(q.x, q.y, q.z, q.w)])
                continue
            ns = int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)
            if conn.topic == "/scan":
                scans.append((ns, np.asarray(msg.ranges, dtype=np.float32)))
                geometry = {k: getattr(msg, k) for k in ("angle_min", "angle_max", "angle_increment", "range_min",
                                                          "range_max")} | {"frame": msg.header.frame_id}
            else:
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                odom.append((ns, (p.x, p.y, p.z, q.x, q.y, q.z, q.w)))
    np.savez(npz, scan_ns=np.array([s[0] for s in scans]), ranges=np.stack([s[1] for s in scans]),
             odom_ns=np.array([o[0] for o in odom]), odom_pose=np.array([o[1] for o in odom]), **geometry)
    return links
