"""ROS 1 test player and recorder (run by ROS 1's Python inside the test's namespace, with the
test's roscore; tests/ros/test_ros1_node.py).

    python _ros1_player.py PLAYER.json

``PLAYER.json``: ``messages`` (an ``.npz`` from the test: ``scan_ns``, ``ranges``, the scan
geometry, ``odom_ns``, ``odom_pose`` as x, y, z, qx, qy, qz, qw), ``tf_static`` (links
``[parent, child, x, y, yaw]``), ``rate`` (playback speed), ``inject`` (bad messages to send
at ``inject_at`` of the way, see :func:`_bad_messages`), ``cancel`` (wait for the node's
``move_base/cancel`` publisher too), ``settle_s``, ``wait_s`` (for the node, default 40),
``drain_s`` (at most, after the playback; default 20), ``goal_events`` (``[stamp ns, goal id,
status]`` published on ``/move_base/status`` at their stamps), ``limit_s`` (play only that
many seconds of the drive), ``ready`` and ``out`` (files).

Waits for the master, sets ``/use_sim_time`` (so the node, started after ``ready`` appears,
runs on ``/clock``), latches ``/tf_static``, waits until the node subscribes ``/scan`` and
``/odom`` and publishes what it records, then publishes the messages in stamp order ``rate``
times faster than recorded with ``/clock`` at each stamp, and records what the node publishes
(``slamstop/status``, ``slamstop/stop``, ``explore/resume``, ``move_base/cancel``, a summary of
each ``slamstop/map``) with the stamp played last and the arrival time ``t``
(``time.monotonic()``, the clock of ``info["published"]``: each scan's stamp and publish time),
until no status came for 1.5 s (and at least ``settle_s`` after the playback). Every wait is
bounded.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np


def _wait(cond: Any, timeout: float, what: str, step: float = 0.05) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(step)


def _bad_messages(rospy: Any, LaserScan: Any, Odometry: Any, t: float) -> list[tuple[str, Any]]:
    """Messages that must not kill the node (each dropped): a scan of another beam count, an
    odometry with a zero quaternion, an odometry stamped 50 s back."""
    stamp = rospy.Time.from_sec(t)
    short = LaserScan()
    short.header.stamp, short.header.frame_id = stamp, "laser"
    short.angle_min, short.angle_max, short.angle_increment = -1.0, 1.0, 0.5
    short.range_min, short.range_max, short.ranges = 0.0, 5.0, [1.0] * 5
    bad_q = Odometry()
    bad_q.header.stamp, bad_q.child_frame_id = stamp, "base_link"
    bad_q.pose.pose.orientation.w = 0.0
    back = Odometry()
    back.header.stamp, back.child_frame_id = rospy.Time.from_sec(t - 50.0), "base_link"
    back.pose.pose.orientation.w = 1.0
    return [("scan", short), ("odom", bad_q), ("odom", back)]


def main(config_file: str) -> int:
    import rosgraph

    cfg = json.loads(Path(config_file).read_text())
    _wait(rosgraph.is_master_online, 30, "the roscore")
    try:
        received, info = _play(cfg)
        result: dict[str, Any] = {"received": received, "info": info}
    except Exception as exc:
        result = {"error": f"{type(exc).__name__}: {exc}"}
    Path(cfg["out"]).write_text(json.dumps(result))
    return 0


def _play(cfg: dict[str, Any]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    import rospy
    from actionlib_msgs.msg import GoalID, GoalStatus, GoalStatusArray
    from geometry_msgs.msg import TransformStamped
    from nav_msgs.msg import OccupancyGrid, Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import LaserScan
    from std_msgs.msg import Bool, String
    from tf2_msgs.msg import TFMessage

    data = np.load(cfg["messages"])
    rospy.init_node("slamstop_test_player", disable_signals=True)
    rospy.set_param("/use_sim_time", True)  # after init: the player itself runs on the wall clock
    received: list[dict[str, Any]] = []
    lock = threading.Lock()
    played = {"t": None}

    def keep(topic: str) -> Any:
        def cb(msg: Any) -> None:
            if topic == "map":  # a summary of the grid
                occ = np.asarray(msg.data, dtype=np.int8)
                value = {"frame": msg.header.frame_id, "width": msg.info.width, "height": msg.info.height,
                         "resolution": msg.info.resolution, "n": len(occ), "known": int(np.sum(occ >= 0)),
                         "occupied": int(np.sum(occ >= 65)), "min": int(occ.min()), "max": int(occ.max()),
                         "origin": [msg.info.origin.position.x, msg.info.origin.position.y],
                         "stamp": msg.header.stamp.to_sec()}
            else:
                value = msg.data if hasattr(msg, "data") else {"id": msg.id, "stamp": msg.stamp.to_sec()}
            with lock:
                received.append({"topic": topic, "data": value, "played": played["t"], "t": time.monotonic()})
        return cb

    subs = [rospy.Subscriber("/slamstop/status", String, keep("status"), queue_size=1000),
            rospy.Subscriber("/slamstop/stop", Bool, keep("stop"), queue_size=10),
            rospy.Subscriber("/explore/resume", Bool, keep("resume"), queue_size=10),
            rospy.Subscriber("/move_base/cancel", GoalID, keep("cancel"), queue_size=10),
            rospy.Subscriber("/slamstop/map", OccupancyGrid, keep("map"), queue_size=10)]
    pub_clock = rospy.Publisher("/clock", Clock, queue_size=10)
    pub_scan = rospy.Publisher("/scan", LaserScan, queue_size=1000)
    pub_odom = rospy.Publisher("/odom", Odometry, queue_size=1000)
    pub_tf = rospy.Publisher("/tf_static", TFMessage, queue_size=1, latch=True)
    links = []
    for parent, child, x, y, yaw in cfg["tf_static"]:
        tr = TransformStamped()
        tr.header.frame_id, tr.child_frame_id = parent, child
        tr.transform.translation.x, tr.transform.translation.y = x, y
        tr.transform.rotation.z, tr.transform.rotation.w = np.sin(yaw / 2), np.cos(yaw / 2)
        links.append(tr)
    pub_tf.publish(TFMessage(transforms=links))
    scan_ns, odom_ns = data["scan_ns"], data["odom_ns"]
    t0_ns = int(min(scan_ns[0], odom_ns[0]))
    pub_clock.publish(Clock(clock=rospy.Time(t0_ns // 10**9, t0_ns % 10**9)))

    Path(cfg["ready"]).write_text("ready")  # the test starts the node now
    # connected both ways (the cancel publisher exists only with --cancel-move-base)
    linked = [pub_scan, pub_odom, *subs[:3]] + ([subs[3]] if cfg.get("cancel") else [])
    goals = cfg.get("goal_events", [])  # [stamp ns, goal id, actionlib status] on /move_base/status
    pub_goal = rospy.Publisher("/move_base/status", GoalStatusArray, queue_size=10) if goals else None
    if pub_goal is not None:
        linked.append(pub_goal)
    _wait(lambda: all(x.get_num_connections() > 0 for x in linked), float(cfg.get("wait_s", 40)),
          "the monitor's subscriptions and publishers")

    # the messages in stamp order (odometry first at equal stamps), paced at `rate` x real time
    events = [(int(t), 0, k) for k, t in enumerate(odom_ns)] + [(int(t), 1, k) for k, t in enumerate(scan_ns)]
    events += [(int(g[0]), 2, k) for k, g in enumerate(goals)]
    events.sort()
    if cfg.get("limit_s") is not None:  # a prefix of the drive
        events = [e for e in events if e[0] - t0_ns <= float(cfg["limit_s"]) * 1e9]
    inject_at = int(len(events) * cfg.get("inject_at", 0.3)) if cfg.get("inject") else -1
    rate = float(cfg["rate"])
    published: list[tuple[int, float]] = []  # (scan stamp ns, when published: time.monotonic())
    start = time.monotonic()
    frame = str(data["frame"])
    for i, (t_ns, kind, k) in enumerate(events):
        due = start + (t_ns - t0_ns) * 1e-9 / rate
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        stamp = rospy.Time(t_ns // 10**9, t_ns % 10**9)
        pub_clock.publish(Clock(clock=stamp))
        with lock:
            played["t"] = t_ns * 1e-9
        if kind == 0:
            msg = Odometry()
            msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp, "odom", "base_link"
            pos, q = msg.pose.pose.position, msg.pose.pose.orientation
            pos.x, pos.y, pos.z, q.x, q.y, q.z, q.w = (float(v) for v in data["odom_pose"][k])
            pub_odom.publish(msg)
        elif kind == 2 and pub_goal is not None:
            _t, goal_id, status = goals[k]
            array = GoalStatusArray()
            array.header.stamp = stamp
            array.status_list = [GoalStatus(goal_id=GoalID(stamp=stamp, id=str(goal_id)), status=int(status))]
            pub_goal.publish(array)
        else:
            msg = LaserScan()
            msg.header.stamp, msg.header.frame_id = stamp, frame
            msg.angle_min, msg.angle_max, msg.angle_increment = (float(data["angle_min"]), float(data["angle_max"]),
                                                                 float(data["angle_increment"]))
            msg.range_min, msg.range_max = float(data["range_min"]), float(data["range_max"])
            msg.ranges = data["ranges"][k].tolist()
            pub_scan.publish(msg)
            published.append((t_ns, time.monotonic()))
        if i == inject_at:
            for which, bad in _bad_messages(rospy, LaserScan, Odometry, t_ns * 1e-9):
                (pub_scan if which == "scan" else pub_odom).publish(bad)
    played_end = time.monotonic()
    # until the statuses stop coming (the node works through its queue)
    def count() -> int:
        with lock:
            return sum(r["topic"] == "status" for r in received)

    last, quiet_since = -1, time.monotonic()
    end = time.monotonic() + float(cfg.get("drain_s", 20))
    while time.monotonic() < end:
        n = count()
        if n != last:
            last, quiet_since = n, time.monotonic()
        elif time.monotonic() - max(quiet_since, played_end + float(cfg.get("settle_s", 0))) > 1.5:
            break
        time.sleep(0.1)
    with lock:
        out = list(received)
    return out, {"played_s": played_end - start, "scans": len(published), "published": published}


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
