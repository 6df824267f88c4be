"""The ROS 2 live stopping monitor: ``slamstop ros2 monitor`` (rclpy; docs/ros.md).

A thin adapter around :class:`slamstop.ros.common.MonitorLogic`: it converts the messages,
declares every option as a ROS parameter, and publishes what the logic hands it.

* in: ``scan`` (``sensor_msgs/LaserScan``, sensor-data QoS: best effort, depth 1000, so a
  busy machine loses nothing), ``odom`` (``nav_msgs/Odometry``, the same: reliable and
  best-effort publishers both match), with
  ``step_goal_topic`` goals (``geometry_msgs/PoseStamped``, reliable), with ``step_goal_action``
  the action's goal status (``action_msgs/GoalStatusArray`` on ``<action>/_action/status``);
* out: ``slamstop/status`` (``std_msgs/String``, JSON, reliable, depth 100), ``explore/resume``
  (``std_msgs/Bool`` False at the stop; reliable, volatile, as m-explore-ros2 subscribes: sent
  when a subscriber is matched, and again every 0.5 s for ``resume_publish_s``),
  ``slamstop/stop`` (``std_msgs/Bool``, transient local: False from the start, True at the
  stop), and with ``map_topic`` the shadow map as of the latest step (``nav_msgs/OccupancyGrid``,
  transient local).

Message times are the header stamps (so ``use_sim_time`` and ``/clock`` playback need nothing
else); the timeouts and re-publishing run on a steady wall-clock timer. Needs rclpy: ``make
ros2`` builds ``.venv-ros2``, or use the rclpy of a ROS 2 install.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from ..errors import SlamstopError
from ..io.bags import yaw_of_quaternion
from .args import PARAMETERS
from .common import GoalTracker, Inbox, MonitorLogic, MonitorOptions, Sinks, options_from_args, status_json

__all__ = ["run", "NODE_NAME"]

NODE_NAME = "slamstop_monitor"
TIMER_PERIOD_S = 0.5


def _import_rclpy() -> Any:
    try:
        import rclpy
    except ImportError as exc:
        raise SlamstopError(f"slamstop ros2 needs rclpy ({exc}): `make ros2` builds .venv-ros2 with it, or "
                            "source a ROS 2 install (/opt/ros/jazzy/setup.bash) and install slamstop there") from None
    return rclpy


def run(args: argparse.Namespace) -> int:
    """``slamstop ros2 monitor``: check the options, then spin the node until shut down."""
    options_from_args(args)  # every flag checked before ROS starts: a bad spec is a one-line error
    rclpy = _import_rclpy()
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=[NODE_NAME, "--ros-args", *args.ros_args] if args.ros_args else [NODE_NAME])
    node = None
    try:
        node = _make_node(args)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # rclpy's shutdown race (ros2/rclpy#398, ros2/ros2cli#854): Ctrl-C's handler shuts the
        # context down while the executor builds its next wait set, which then raises
        # RCLError "the given context is not valid" instead of ExternalShutdownException. That
        # is the same shutdown; any other error (the context still up) is a real one.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.inbox.close(drain=False, timeout=5.0)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _make_node(args: argparse.Namespace) -> Any:
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.node import Node

    class MonitorNode(Node):  # type: ignore[misc]  # rclpy ships no type information
        def __init__(self) -> None:
            super().__init__(NODE_NAME)
            self.options = self._options(args, ParameterDescriptor)
            self._setup()

        # ---------------------------------------------------------- parameters
        def _options(self, args: argparse.Namespace, descriptor: Any) -> MonitorOptions:
            """The flags as the parameters' defaults (and ``config``, ``set``, ``max_range`` for
            the SLAM settings); the parameters (``-p name:=value``, a params file) override
            them; checked like the flags."""
            defaults = options_from_args(args).parameters()
            defaults.update({"config": args.config or "", "set": list(args.overrides),
                             "max_range": 0.0 if args.max_range is None else float(args.max_range)})
            values: dict[str, Any] = {}
            for name, value in defaults.items():
                empty_list = isinstance(value, list) and not value
                self.declare_parameter(name, None if empty_list else value,
                                       descriptor(dynamic_typing=True, description=_describe(name)))
                values[name] = self.get_parameter(name).value
            ns = argparse.Namespace(config=values.pop("config") or None, overrides=list(values.pop("set") or []),
                                    max_range=values.pop("max_range") or None)
            for name in PARAMETERS:
                setattr(ns, name, values.get(name))
            return options_from_args(ns)

        # ---------------------------------------------------------- set-up
        def _setup(self) -> None:
            from nav_msgs.msg import OccupancyGrid, Odometry
            from rclpy.clock import Clock, ClockType
            from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
            from sensor_msgs.msg import LaserScan
            from std_msgs.msg import Bool, String

            o = self.options
            best_effort = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                                     reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
            reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.VOLATILE)
            latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self._String, self._Bool, self._OccupancyGrid = String, Bool, OccupancyGrid
            self.status_pub = self.create_publisher(String, o.status_topic, reliable)
            self.resume_pub = self.create_publisher(Bool, o.resume_topic, QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.VOLATILE))
            self.stop_pub = self.create_publisher(Bool, o.stop_topic, latched)
            self.map_pub = None if o.map_topic is None else self.create_publisher(OccupancyGrid, o.map_topic, latched)
            self._resume_waiting = False
            self._odom_frame = ""
            self.logic = MonitorLogic(o, Sinks(status=self._status, stop=self._stop, resume=self._resume,
                                               log=self._log))
            self.inbox = Inbox(self.logic)  # the SLAM runs on its worker thread, never in a callback
            self.create_subscription(LaserScan, o.scan_topic, self._on_scan, best_effort)
            self.create_subscription(Odometry, o.odom_topic, self._on_odom, best_effort)
            if o.step_goal_topic is not None:
                from geometry_msgs.msg import PoseStamped

                self.create_subscription(PoseStamped, o.step_goal_topic, self._on_goal,
                                         QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                                    reliability=ReliabilityPolicy.RELIABLE))
            if o.step_goal_action is not None:
                from action_msgs.msg import GoalStatusArray

                self.goals = GoalTracker.ros2()
                # an action server's status topic is reliable and transient local: a volatile
                # reader matches it (and takes no stale goals of before the start)
                self.create_subscription(GoalStatusArray, o.step_goal_action.rstrip("/") + "/_action/status",
                                         self._on_goal_status,
                                         QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                                    reliability=ReliabilityPolicy.RELIABLE))
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(TIMER_PERIOD_S, self._on_timer, clock=steady)
            if self.map_pub is not None:
                self.create_timer(o.map_period_s, self._publish_map, clock=steady)
            self.stop_pub.publish(Bool(data=False))
            rule = o.rule()
            every = "" if rule.kind == "goal" else f" {rule.value:g}"
            self.get_logger().info(
                f"slamstop monitor: stop {o.stop or '(none)'}; criteria {', '.join(o.specs)}; step rule {rule.kind}"
                f"{every}; scans on {self.resolve_topic_name(o.scan_topic)}, "
                f"odometry on {self.resolve_topic_name(o.odom_topic)}")

        # ---------------------------------------------------------- input
        def _on_scan(self, msg: Any) -> None:
            try:
                self.inbox.scan(_ns(msg.header.stamp), msg.angle_min, msg.angle_increment,
                                np.array(msg.ranges, dtype=np.float32), msg.range_min, msg.range_max,
                                angle_max=msg.angle_max)
            except Exception as exc:  # a message the conversion cannot read: logged, never fatal
                self._log("warn", f"dropped a scan ({type(exc).__name__}: {exc})")

        def _on_odom(self, msg: Any) -> None:
            try:
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                self._odom_frame = self._odom_frame or str(msg.header.frame_id).lstrip("/")
                self.inbox.odometry(_ns(msg.header.stamp), p.x, p.y, yaw_of_quaternion(q.x, q.y, q.z, q.w))
            except Exception as exc:
                self._log("warn", f"dropped an odometry message ({type(exc).__name__}: {exc})")

        def _on_goal(self, msg: Any) -> None:
            try:
                stamp = _ns(msg.header.stamp)
                self.inbox.goal(stamp if stamp > 0 else self.get_clock().now().nanoseconds)
            except Exception as exc:
                self._log("warn", f"dropped a goal ({type(exc).__name__}: {exc})")

        def _on_goal_status(self, msg: Any) -> None:
            try:
                for st in msg.status_list:
                    event = self.goals.update(bytes(bytearray(st.goal_info.goal_id.uuid)), st.status)
                    if event == "new":
                        stamp = _ns(st.goal_info.stamp)
                        self.inbox.goal(stamp if stamp > 0 else self.get_clock().now().nanoseconds)
                    elif event == "done":
                        self.inbox.goal(self.get_clock().now().nanoseconds, reached=True)
            except Exception as exc:
                self._log("warn", f"dropped a goal status ({type(exc).__name__}: {exc})")

        def _on_timer(self) -> None:
            self.inbox.timer(time.monotonic())
            if self._resume_waiting:
                self._resume()

        # ---------------------------------------------------------- output
        def _status(self, status: dict[str, Any]) -> None:
            status = {**status, "node_time": self.get_clock().now().nanoseconds / 1e9}
            self.status_pub.publish(self._String(data=status_json(status)))

        def _stop(self, value: bool, info: dict[str, Any]) -> None:
            self.stop_pub.publish(self._Bool(data=bool(value)))

        def _resume(self) -> None:
            """``resume_topic`` False, now if a subscriber is matched, else at the first tick that has one."""
            if self.resume_pub.get_subscription_count() > 0:
                self.resume_pub.publish(self._Bool(data=False))
                self._resume_waiting = False
            else:
                self._resume_waiting = True

        def _log(self, level: str, text: str) -> None:
            logger = self.get_logger()  # one call site per severity (rclpy refuses a change at one site)
            if level == "error":
                logger.error(text)
            elif level == "warn":
                logger.warning(text)
            else:
                logger.info(text)

        def _publish_map(self) -> None:
            self.inbox.call(self._publish_map_now)

        def _publish_map_now(self) -> None:
            try:
                grid = self.logic.map()
                if grid is None or self.map_pub is None:
                    return
                self.map_pub.publish(_occupancy_grid(self._OccupancyGrid, grid, self.get_clock().now().to_msg(),
                                                     self._odom_frame or "odom"))
            except Exception as exc:
                self._log("warn", f"map not published ({type(exc).__name__}: {exc})")

    return MonitorNode()


def _describe(name: str) -> str:
    if name in PARAMETERS:
        return PARAMETERS[name][1]
    return {"config": "run configuration file (slam settings)", "set": "configuration overrides KEY=VALUE",
            "max_range": "laser range limit in m (0: the scans' range_max)"}[name]


def _ns(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds (exact)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _occupancy_grid(msg_type: Any, grid: Any, stamp: Any, frame_id: str) -> Any:
    """A ``nav_msgs/OccupancyGrid`` of a slamstop grid, in ``frame_id`` (the odometry's frame:
    the SLAM estimate starts at the first odometry pose)."""
    occ = grid.to_occupancy()
    x0, _x1, y0, _y1 = grid.extent()
    msg = msg_type()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.info.map_load_time = stamp
    msg.info.resolution = float(grid.resolution)
    msg.info.height, msg.info.width = (int(v) for v in occ.shape)
    msg.info.origin.position.x, msg.info.origin.position.y = float(x0), float(y0)
    msg.info.origin.orientation.w = 1.0
    msg.data = occ.reshape(-1).tolist()
    return msg
