"""The ROS 1 node: ``slamstop ros1 monitor`` (rospy; docs/ros.md).

A thin adapter around :class:`slamstop.ros.common.MonitorLogic`: it converts the messages
(``sensor_msgs/LaserScan`` on ``scan``, ``nav_msgs/Odometry`` on ``odom``, optionally
``geometry_msgs/PoseStamped`` goals and an action's ``actionlib_msgs/GoalStatusArray``, e.g.
``move_base/status``), reads the options from private ``~`` parameters (over the command-line
flags), and publishes what the logic hands it: ``slamstop/status`` (``std_msgs/String`` JSON,
one per step), at the stop the latched ``slamstop/stop`` (``std_msgs/Bool`` True) and
``explore/resume`` (``std_msgs/Bool`` False), and, with ``~cancel_move_base``, a cancel-all
``actionlib_msgs/GoalID`` on ``move_base/cancel``; with ``~map_topic``, the shadow map
(``nav_msgs/OccupancyGrid``, latched, in the odometry's frame, stamped with the step's scan)
at a step, at most every ``~map_period_s``.

rospy follows ``/use_sim_time`` and ``/clock`` by itself; message stamps (the header stamps)
drive the SLAM, and the no-scan watchdog runs on the wall clock in the main thread, so a paused
or restarted bag (``/clock`` going back) neither blocks nor kills the node. rospy calls each
subscription's callback in its own thread; they hand plain values to one
:class:`~slamstop.ros.common.Inbox`, whose worker alone touches the logic (in arrival order).

rospy is ROS 1's (Debian's ``python3-rospy`` under ``/usr/bin/python3``, ``make ros1``'s
``.venv-ros1``, or a ROS install's); ROS 2's ``std_msgs`` in the same interpreter is refused.
Nothing in the project imports this module (the CLI loads it).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..errors import ConfigError, SlamstopError
from ..io.bags import yaw_of_quaternion
from .args import PARAMETERS, ROS1_PARAMETERS
from .common import GoalTracker, Inbox, MonitorLogic, MonitorOptions, Sinks, options_from_args, status_json

__all__ = ["Ros1Options", "run", "import_rospy", "static_mount", "Ros1Monitor"]

#: the wall-clock period of the watchdog (MonitorLogic.on_timer)
TIMER_PERIOD_S = 0.5

#: the node's name (``__name:=`` renames it)
NODE_NAME = "slamstop_monitor"


@dataclass(frozen=True)
class Ros1Options:
    """The ROS 1 node's own settings (beside :class:`~slamstop.ros.common.MonitorOptions`).

    Args:
        cancel_move_base: at the stop, also cancel every move_base goal (ROS 1's explore_lite
            has no resume topic).
        cancel_topic: where (``actionlib_msgs/GoalID``; empty id and zero stamp: cancel all).
        scan_queue: rospy's subscriber queue for scans (older ones dropped when the node lags).
        base_frame, laser_frame: the frames of the laser mount's ``/tf_static`` lookup (when
            ``laser_mount`` is not given; ``None``: the odometry's ``child_frame_id`` and the
            scans' ``frame_id``).
    """

    cancel_move_base: bool = False
    cancel_topic: str = "move_base/cancel"
    scan_queue: int = 1000
    base_frame: str | None = None
    laser_frame: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.cancel_move_base, bool):
            raise ConfigError(f"cancel_move_base must be true or false, got {self.cancel_move_base!r}")
        if not (isinstance(self.cancel_topic, str) and self.cancel_topic.strip()):
            raise ConfigError(f"cancel_topic must be a topic name, got {self.cancel_topic!r}")
        q = self.scan_queue
        if isinstance(q, bool) or not isinstance(q, int) or q < 1:
            raise ConfigError(f"scan_queue must be an integer >= 1, got {q!r}")
        for name in ("base_frame", "laser_frame"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, str):
                raise ConfigError(f"{name} must be a frame name, got {value!r}")

    @classmethod
    def from_values(cls, values: dict[str, Any]) -> Ros1Options:
        """From plain values (ROS parameters; ``""`` as ``None`` for the optional names)."""
        v = dict(values)
        for name in ("base_frame", "laser_frame"):
            if v.get(name) == "":
                v[name] = None
        return cls(**v)


# ---------------------------------------------------------------------------- rospy
def import_rospy() -> SimpleNamespace:
    """rospy and the message classes, or a one-line SlamstopError saying how to get them."""
    try:
        import rospy
        from actionlib_msgs.msg import GoalID, GoalStatusArray
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import OccupancyGrid, Odometry
        from rospy.numpy_msg import numpy_msg
        from sensor_msgs.msg import LaserScan
        from std_msgs.msg import Bool, String
        from tf2_msgs.msg import TFMessage
    except ImportError as exc:
        raise SlamstopError(f"ROS 1 is not importable here ({exc}): run `make ros1` and use .venv-ros1/bin/slamstop "
                            "(or /usr/bin/python3 with Debian's python3-rospy, or source a ROS 1 setup.bash)") from None
    if not hasattr(String, "_md5sum"):  # ROS 2's std_msgs (rclpy wheels) shadows ROS 1's
        import std_msgs

        raise SlamstopError(f"std_msgs here is ROS 2's ({std_msgs.__file__}), not ROS 1's: run the ROS 1 node from "
                            ".venv-ros1 or /usr/bin/python3, never from the ROS 2 venv")
    return SimpleNamespace(rospy=rospy, LaserScan=numpy_msg(LaserScan), Odometry=Odometry, PoseStamped=PoseStamped,
                           GoalID=GoalID, GoalStatusArray=GoalStatusArray, Bool=Bool, String=String,
                           TFMessage=TFMessage, OccupancyGrid=OccupancyGrid)


def _ns(stamp: Any) -> int:
    """A rospy Time as integer nanoseconds (exact; the logic converts as the bag reader does)."""
    return int(stamp.secs) * 1_000_000_000 + int(stamp.nsecs)


def _frame(name: str) -> str:
    return str(name).lstrip("/")


def _rotation(q: tuple[float, float, float, float]) -> np.ndarray:
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(n) and n > 1e-9):
        raise ValueError(f"not a rotation quaternion: {q}")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def static_mount(links: dict[str, tuple[str, np.ndarray]], base: str,
                 laser: str) -> tuple[tuple[float, float, float], bool] | None:
    """The laser's planar pose ``(x, y, yaw)`` in ``base`` from static tf links (``child ->
    (parent, 4x4)``), composed in 3-D along the chain from ``laser`` up to ``base``, and whether
    the laser is upside down (its z axis points down); ``None`` when no chain joins them."""
    m = np.eye(4)
    frame, seen = laser, set()
    while frame != base:
        if frame not in links or frame in seen:
            return None
        seen.add(frame)
        parent, t = links[frame]
        m = t @ m
        frame = parent
    return (float(m[0, 3]), float(m[1, 3]), math.atan2(m[1, 0], m[0, 0])), bool(m[2, 2] < 0)


class Ros1Monitor:
    """The node's subscriptions and publishers around one :class:`MonitorLogic`.

    Made after ``rospy.init_node``; :meth:`spin` runs the wall-clock watchdog until shutdown.
    """

    def __init__(self, options: MonitorOptions, ros1: Ros1Options, ros: SimpleNamespace) -> None:
        self.options, self.ros1, self.ros = options, ros1, ros
        rospy = ros.rospy
        self.n_status = 0
        self.pub_status = rospy.Publisher(options.status_topic, ros.String, queue_size=100)
        self.pub_stop = rospy.Publisher(options.stop_topic, ros.Bool, queue_size=1, latch=True)
        self.pub_resume = rospy.Publisher(options.resume_topic, ros.Bool, queue_size=1, latch=True)
        self.pub_cancel = (rospy.Publisher(ros1.cancel_topic, ros.GoalID, queue_size=1)
                           if ros1.cancel_move_base else None)
        self.pub_map = (None if options.map_topic is None else
                        rospy.Publisher(options.map_topic, ros.OccupancyGrid, queue_size=1, latch=True))
        self._next_map = -math.inf
        log: dict[str, Callable[[str], None]] = {"info": rospy.loginfo, "warn": rospy.logwarn,
                                                 "error": rospy.logerr}
        self.logic = MonitorLogic(options, Sinks(status=self._status, stop=self._stop, resume=self._resume,
                                                 log=lambda level, text: log.get(level, rospy.logwarn)(text)))
        self.inbox = Inbox(self.logic)
        self.pub_stop.publish(ros.Bool(data=False))  # latched: not stopped (yet)
        self.static_links: dict[str, tuple[str, np.ndarray]] = {}
        self.odom_frame: str | None = None  # the odometry's child_frame_id
        self.map_frame = "odom"  # the odometry's frame_id: the shadow map's frame
        self._mount_tried = False
        self.subs = [
            rospy.Subscriber(options.scan_topic, ros.LaserScan, self._on_scan, queue_size=ros1.scan_queue,
                             buff_size=1 << 24),
            rospy.Subscriber(options.odom_topic, ros.Odometry, self._on_odom, queue_size=1000),
        ]
        if options.laser_mount is None:
            self.subs.append(rospy.Subscriber("/tf_static", ros.TFMessage, self._on_tf_static, queue_size=10))
        if options.step_goal_topic is not None:
            self.subs.append(rospy.Subscriber(options.step_goal_topic, ros.PoseStamped, self._on_goal, queue_size=10))
        if options.step_goal_action is not None:  # e.g. move_base: its actionlib status topic
            self.goals = GoalTracker.ros1()
            self.subs.append(rospy.Subscriber(options.step_goal_action.rstrip("/") + "/status", ros.GoalStatusArray,
                                              self._on_goal_status, queue_size=10))

    # ------------------------------------------------------------------ output (on the inbox's worker)
    def _status(self, status: dict[str, Any]) -> None:
        # node_time: the node's ROS clock (/clock under /use_sim_time), as the ROS 2 node adds it
        self.pub_status.publish(self.ros.String(data=status_json({**status, "node_time": self.ros.rospy.get_time()})))
        self.n_status += 1
        # the map of a step, at most every map_period_s: the grid as the step's record saw it
        # (updating it at other times would change later records: the grid grows by batches)
        now = time.monotonic()
        if self.pub_map is not None and status.get("event") == "step" and now >= self._next_map:
            self._next_map = now + self.options.map_period_s
            self._publish_map(status["stamp"])

    def _stop(self, stopped: bool, info: dict[str, Any]) -> None:
        self.pub_stop.publish(self.ros.Bool(data=stopped))
        if stopped and self.pub_cancel is not None:
            if self.pub_cancel.get_num_connections() == 0:
                self.ros.rospy.logwarn(f"cancelling move_base goals on {self.pub_cancel.resolved_name}: "
                                       "no subscriber (is move_base running?)")
            self.pub_cancel.publish(self.ros.GoalID())  # empty id, zero stamp: cancel every goal

    def _resume(self) -> None:
        self.pub_resume.publish(self.ros.Bool(data=False))

    # ------------------------------------------------------------------ input (rospy threads)
    def _on_scan(self, msg: Any) -> None:
        self.inbox.call(partial(self._scan, _frame(msg.header.frame_id), _ns(msg.header.stamp), msg.angle_min,
                                msg.angle_increment, msg.ranges, msg.range_min, msg.range_max, msg.angle_max))

    def _scan(self, frame: str, *values: Any) -> None:  # on the worker
        if self.logic.core is None:  # a run's first scan: its laser mount first
            self._resolve_mount(frame)
        self.logic.on_scan(*values)

    def _on_odom(self, msg: Any) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        # not a rotation (e.g. all zero): a NaN yaw, refused (and counted) by the logic
        yaw = yaw_of_quaternion(q.x, q.y, q.z, q.w) if math.isfinite(norm) and norm > 1e-6 else math.nan
        if self.odom_frame is None and msg.child_frame_id:
            self.map_frame = _frame(msg.header.frame_id) or self.map_frame
            self.odom_frame = _frame(msg.child_frame_id)
        self.inbox.odometry(_ns(msg.header.stamp), p.x, p.y, yaw)

    def _on_goal(self, msg: Any) -> None:
        self.inbox.goal(_ns(msg.header.stamp) or self._now())

    def _on_goal_status(self, msg: Any) -> None:
        # a goal accepted: a new goal (at its stamp); finished: reached, now or at the array's stamp
        # if that is later (ROS 1 orders messages within a topic, not across topics: the status
        # published at /clock's next tick can arrive before that tick does)
        for st in msg.status_list:
            event = self.goals.update(str(st.goal_id.id), st.status)
            if event == "new":
                self.inbox.goal(_ns(st.goal_id.stamp) or self._now())
            elif event == "done":
                self.inbox.goal(max(self._now(), _ns(msg.header.stamp)), reached=True)

    def _now(self) -> int:
        """The ROS time (/clock under /use_sim_time) in nanoseconds."""
        return int(self.ros.rospy.get_rostime().to_nsec())

    def _on_tf_static(self, msg: Any) -> None:
        links = dict(self.static_links)  # replaced whole: the worker reads it
        for tr in msg.transforms:
            t, q = tr.transform.translation, tr.transform.rotation
            try:
                m = np.eye(4)
                m[:3, :3] = _rotation((q.x, q.y, q.z, q.w))
                m[:3, 3] = (t.x, t.y, t.z)
            except ValueError as exc:
                self.ros.rospy.logwarn(f"/tf_static {tr.header.frame_id} -> {tr.child_frame_id}: {exc}; ignored")
                continue
            links[_frame(tr.child_frame_id)] = (_frame(tr.header.frame_id), m)
        self.static_links = links

    def _resolve_mount(self, scan_frame: str) -> None:
        """Before a run's first scan: the mount from /tf_static (unless given), else the identity."""
        if self.options.laser_mount is not None:
            return
        base = self.ros1.base_frame or self.odom_frame or "base_link"
        laser = self.ros1.laser_frame or scan_frame
        found = static_mount(self.static_links, base, laser)
        if found is None:
            if not self._mount_tried:
                self.ros.rospy.logwarn(f"no /tf_static chain {base} -> {laser}: the laser is taken at the base "
                                       "(set ~laser_mount [x, y, yaw] or ~base_frame / ~laser_frame)")
            mount, mirrored = (0.0, 0.0, 0.0), False
        else:
            mount, mirrored = found
            if not self._mount_tried:
                self.ros.rospy.loginfo(f"laser mount {base} -> {laser} from /tf_static: {mount}"
                                       + (" (upside down: mirrored)" if mirrored else ""))
        self._mount_tried = True
        self.logic.set_mount(mount, mirrored)

    def _map_message(self, stamp: float) -> None:
        grid = self.logic.map()
        if grid is None or self.pub_map is None:
            return
        occ = grid.to_occupancy()  # int8 [row, col], row 0 at the smallest y: row-major is ROS's order
        x0, _x1, y0, _y1 = grid.extent()
        msg = self.ros.OccupancyGrid()
        msg.header.stamp = msg.info.map_load_time = self.ros.rospy.Time.from_sec(stamp)  # the step's
        msg.header.frame_id = self.map_frame
        msg.info.resolution = float(grid.resolution)
        msg.info.height, msg.info.width = (int(v) for v in occ.shape)
        msg.info.origin.position.x, msg.info.origin.position.y = float(x0), float(y0)
        msg.info.origin.orientation.w = 1.0
        msg.data = occ.reshape(-1).tolist()
        self.pub_map.publish(msg)

    # ------------------------------------------------------------------ main loop
    def spin(self) -> None:
        """The wall-clock watchdog (no scans, no odometry, resume re-publishing) until
        shutdown. Wall time, not ROS time: under /use_sim_time a paused /clock must still
        be reported, and a /clock going back must not stop the loop (as it stops a rospy.Timer)."""
        rospy = self.ros.rospy
        try:
            while not rospy.is_shutdown():
                self.inbox.timer(time.monotonic())
                time.sleep(TIMER_PERIOD_S)
        finally:
            self.inbox.close(drain=False, timeout=5.0)

    def _publish_map(self, stamp: float) -> None:  # on the worker
        try:
            self._map_message(stamp)
        except (SlamstopError, ValueError) as exc:
            self.ros.rospy.logwarn(f"map not published: {exc}")


def _private_parameters(rospy: Any, names: list[str]) -> dict[str, Any]:
    return {name: rospy.get_param("~" + name) for name in names if rospy.has_param("~" + name)}


def _options(args: argparse.Namespace, params: dict[str, Any]) -> tuple[MonitorOptions, Ros1Options]:
    """The options: the flags, then the private parameters (``~config``, ``~set`` and
    ``~max_range`` too), checked as the flags are."""
    ns = argparse.Namespace(**vars(args))
    if "config" in params:
        ns.config = params.pop("config") or None
    if "set" in params:
        value = params.pop("set")
        ns.overrides = list(value.split() if isinstance(value, str) else value or [])
    if "max_range" in params:
        value = params.pop("max_range")
        ns.max_range = None if value in (0, 0.0, "", None) else value
        if ns.max_range is not None and (isinstance(ns.max_range, bool) or not isinstance(ns.max_range, (int, float))):
            raise ConfigError(f"max_range must be a number of metres, got {ns.max_range!r}")
    common = {k: v for k, v in params.items() if k in PARAMETERS}
    flags = {k: getattr(args, k) for k in ROS1_PARAMETERS if getattr(args, k, None) is not None}
    ros1 = Ros1Options.from_values({**flags, **{k: v for k, v in params.items() if k in ROS1_PARAMETERS}})
    return options_from_args(ns, common), ros1


def run(args: argparse.Namespace) -> int:
    """``slamstop ros1 monitor`` (flags of :func:`slamstop.ros.args.add_ros1_arguments`): check
    the flags, start the node, spin until shutdown."""
    # a NAME:=VALUE word after --criteria SPEC... lands among the specs (no spec has ':=')
    if args.criteria:
        args.remaps = [*args.remaps, *(c for c in args.criteria if ":=" in c)]
        args.criteria = [c for c in args.criteria if ":=" not in c] or None
    _options(args, {})  # a bad flag (e.g. a criterion spec) is the one-line error, before ROS starts
    ros = import_rospy()
    rospy = ros.rospy
    import rosgraph

    if not rosgraph.is_master_online():
        raise SlamstopError(f"no ROS master at {rosgraph.get_master_uri()} (start roscore, or set ROS_MASTER_URI)")
    rospy.init_node(NODE_NAME, argv=["slamstop", *args.remaps])
    try:
        options, ros1 = _options(args, _private_parameters(rospy, [*PARAMETERS, *ROS1_PARAMETERS, "config", "set",
                                                                    "max_range"]))
        node = Ros1Monitor(options, ros1, ros)
    except SlamstopError as exc:
        rospy.signal_shutdown(f"bad options: {exc}")
        raise
    sim = bool(rospy.get_param("/use_sim_time", False))
    rospy.loginfo(f"slamstop monitor: stop {options.stop or '(none)'}, criteria {list(options.criteria)}, "
                  f"step rule {options.rule().kind}, scans on {rospy.resolve_name(options.scan_topic)}, odometry on "
                  f"{rospy.resolve_name(options.odom_topic)}" + (", sim time (/clock)" if sim else ""))
    node.spin()
    return 0
