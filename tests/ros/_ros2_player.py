"""ROS 2 test player and recorder (run by .venv-ros2's python, inside the test's namespace).

    python _ros2_player.py BAG OUT.jsonl [--rate R]

Waits until the monitor node subscribes ``/scan`` and ``/odom`` and publishes ``explore/resume``,
then publishes the bag's ``/scan`` and ``/odom`` messages in bag order, ``--rate`` times faster
than recorded, with ``/clock`` at each message's stamp; meanwhile it records what the node
publishes on ``slamstop/status``, ``explore/resume`` and ``slamstop/stop`` (one JSON line each,
in arrival order, with the arrival time ``t``: ``time.monotonic()``) and stops ``--settle`` s
after the last status message. ``--times FILE`` writes when each scan was published (JSON:
``[[stamp_ns, t], ...]``, the same clock; for benchmarks/bench_ros.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Bool, String


def _stamp(dst, src) -> None:
    dst.sec, dst.nanosec = int(src.sec), int(src.nanosec)


def _convert(topic: str, msg):
    if topic == "/scan":
        out = LaserScan()
        _stamp(out.header.stamp, msg.header.stamp)
        out.header.frame_id = msg.header.frame_id
        for f in ("angle_min", "angle_max", "angle_increment", "time_increment", "scan_time", "range_min",
                  "range_max"):
            setattr(out, f, float(getattr(msg, f)))
        out.ranges = np.asarray(msg.ranges, dtype=np.float32).tolist()
        return out
    out = Odometry()
    _stamp(out.header.stamp, msg.header.stamp)
    out.header.frame_id, out.child_frame_id = msg.header.frame_id, msg.child_frame_id
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    out.pose.pose.position.x, out.pose.pose.position.y, out.pose.pose.position.z = p.x, p.y, p.z
    o = out.pose.pose.orientation
    o.x, o.y, o.z, o.w = q.x, q.y, q.z, q.w
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("bag")
    ap.add_argument("out")
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--settle", type=float, default=3.0)
    ap.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the node")
    ap.add_argument("--times", default=None, help="write the scans' publish times here")
    ap.add_argument("--map-topic", default=None, help="record the OccupancyGrid messages of this topic (a summary)")
    ap.add_argument("--goal-topic", default=None, help="publish a geometry_msgs/PoseStamped goal here ...")
    ap.add_argument("--goal-action", default=None,
                    help="publish action_msgs/GoalStatusArray on ACTION/_action/status: the previous goal "
                         "succeeded, a new one executing ...")
    ap.add_argument("--goal-every", type=int, default=20, help="... after every this many odometry messages")
    ap.add_argument("--max-messages", type=int, default=None, help="play only the first this many messages")
    a = ap.parse_args()

    with AnyReader([Path(a.bag)]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/scan", "/odom")]
        msgs = []
        for conn, t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            msgs.append((t, stamp, conn.topic, _convert(conn.topic, msg)))
    msgs = msgs[:a.max_messages]

    rclpy.init(args=["slamstop_test_player"])
    node = rclpy.create_node("slamstop_test_player")
    reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pubs = {"/scan": node.create_publisher(LaserScan, "/scan", reliable),
            "/odom": node.create_publisher(Odometry, "/odom", reliable)}
    clock = node.create_publisher(Clock, "/clock", reliable)
    goals = status_pub = None
    if a.goal_action:
        from action_msgs.msg import GoalStatus, GoalStatusArray

        status_pub = node.create_publisher(GoalStatusArray, a.goal_action + "/_action/status", latched)
    if a.goal_topic:
        from geometry_msgs.msg import PoseStamped

        goals = node.create_publisher(PoseStamped, a.goal_topic,
                                      QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                                 reliability=ReliabilityPolicy.RELIABLE))
    events: list[dict] = []
    last_status = [time.monotonic()]

    def on_status(m: String) -> None:
        events.append({"topic": "status", "data": json.loads(m.data), "t": time.monotonic()})
        last_status[0] = time.monotonic()

    node.create_subscription(String, "slamstop/status", on_status, reliable)
    node.create_subscription(Bool, "explore/resume", lambda m: events.append({"topic": "resume", "data": m.data,
                                                                                 "t": time.monotonic()}),
                             QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                        reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(Bool, "slamstop/stop", lambda m: events.append({"topic": "stop", "data": m.data,
                                                                              "t": time.monotonic()}),
                             latched)

    if a.map_topic:
        def on_map(m: OccupancyGrid) -> None:
            cells = np.asarray(m.data, dtype=np.int8)
            events.append({"topic": "map", "t": time.monotonic(), "data": {
                "frame_id": m.header.frame_id, "stamp": m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                "width": m.info.width, "height": m.info.height, "resolution": m.info.resolution,
                "origin": [m.info.origin.position.x, m.info.origin.position.y],
                "known": int(np.count_nonzero(cells >= 0)), "occupied": int(np.count_nonzero(cells > 50))}})

        node.create_subscription(OccupancyGrid, a.map_topic, on_map, latched)
    deadline = time.monotonic() + a.wait
    while time.monotonic() < deadline and not (
            pubs["/scan"].get_subscription_count() and pubs["/odom"].get_subscription_count()
            and node.count_publishers("explore/resume") and node.count_subscribers("/clock")
            and (goals is None or goals.get_subscription_count())
            and (status_pub is None or status_pub.get_subscription_count())):
        rclpy.spin_once(node, timeout_sec=0.05)
    if time.monotonic() >= deadline:
        print("the monitor node did not come up", file=sys.stderr)
        return 3
    time.sleep(0.5)  # let the node's side of the discovery settle too
    t0_wall, t0_bag = time.monotonic(), msgs[0][0]
    published: list[tuple[int, float]] = []
    goal_stamps: list[int] = []
    n_odom = 0
    for t, stamp, topic, msg in msgs:
        due = t0_wall + (t - t0_bag) / 1e9 / a.rate
        while (wait := due - time.monotonic()) > 0:
            rclpy.spin_once(node, timeout_sec=wait)
        c = Clock()
        c.clock.sec, c.clock.nanosec = divmod(stamp, 1_000_000_000)
        clock.publish(c)
        pubs[topic].publish(msg)
        if topic == "/scan":
            published.append((stamp, time.monotonic()))
        else:
            n_odom += 1
            if goals is not None and n_odom % a.goal_every == 0:  # a goal stamped as this odometry
                from geometry_msgs.msg import PoseStamped

                g = PoseStamped()
                _stamp(g.header.stamp, msg.header.stamp)
                g.header.frame_id = "map"
                goals.publish(g)
                goal_stamps.append(stamp)
            if status_pub is not None and n_odom % a.goal_every == 0:
                arr = GoalStatusArray()
                for k, code in ((len(goal_stamps) - 1, GoalStatus.STATUS_SUCCEEDED),
                                (len(goal_stamps), GoalStatus.STATUS_EXECUTING)):
                    if k < 0:
                        continue
                    st = GoalStatus()
                    st.goal_info.goal_id.uuid = np.full(16, k, dtype=np.uint8)
                    _stamp(st.goal_info.stamp, msg.header.stamp if code == GoalStatus.STATUS_EXECUTING
                           else st.goal_info.stamp)
                    st.status = code
                    arr.status_list.append(st)
                status_pub.publish(arr)
                goal_stamps.append(stamp)
    last_status[0] = time.monotonic()
    while time.monotonic() - last_status[0] < a.settle:
        rclpy.spin_once(node, timeout_sec=0.05)
    if a.times:
        Path(a.times).write_text(json.dumps(published), encoding="utf-8")
    with open(a.out, "w", encoding="utf-8") as fh:
        for e in events:
            fh.write(json.dumps(e) + "\n")
        fh.write(json.dumps({"topic": "player", "data": {
            "scans": sum(1 for m in msgs if m[2] == "/scan"), "odometry": sum(1 for m in msgs if m[2] == "/odom"),
            "seconds": time.monotonic() - t0_wall, "t0": t0_wall, "goals": goal_stamps}}) + "\n")
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
