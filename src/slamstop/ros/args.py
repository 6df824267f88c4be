"""The monitor nodes' options as data and as command-line flags (standard library only, so the
CLI can build its parser without loading a node; :mod:`slamstop.ros.common` checks the values)."""

from __future__ import annotations

import argparse

__all__ = ["DEFAULT_STOP", "PARAMETERS", "add_monitor_arguments", "ROS1_PARAMETERS", "add_ros1_arguments"]

#: the paper's criterion: Γ < 2 % for 3 consecutive steps
DEFAULT_STOP = "gamma:threshold=2,window=3"

#: ROS parameters: name -> (kind, help); kinds: str, float, int, floats, strs (the SLAM settings
#: come from the ``config`` file and ``set`` overrides, see :func:`add_monitor_arguments`)
PARAMETERS: dict[str, tuple[str, str]] = {
    "stop": ("str", f"the criterion that stops the explorer (default {DEFAULT_STOP}; '' none)"),
    "criteria": ("strs", "further criteria specs, monitored and reported"),
    "step_distance": ("float", "a step every this many metres travelled (default 5)"),
    "step_time": ("float", "a step every this many seconds instead (0: off)"),
    "step_goal_topic": ("str", "a step at each geometry_msgs/PoseStamped goal on this topic instead ('' off)"),
    "step_goal_action": ("str", "a step at each goal of this action (e.g. navigate_to_pose: its goal status "
                                "topic) instead ('' off)"),
    "scan_topic": ("str", "the sensor_msgs/LaserScan topic"),
    "odom_topic": ("str", "the nav_msgs/Odometry topic"),
    "status_topic": ("str", "per-step status, std_msgs/String JSON"),
    "resume_topic": ("str", "std_msgs/Bool False at the stop (m-explore's explore/resume)"),
    "stop_topic": ("str", "std_msgs/Bool True at the stop (latched)"),
    "map_topic": ("str", "publish the shadow map (nav_msgs/OccupancyGrid) here ('' off)"),
    "map_period_s": ("float", "seconds between map messages"),
    "laser_mount": ("floats", "the laser's pose x,y,yaw in the base frame ([]: /tf_static, else identity)"),
    "scan_timeout_s": ("float", "report 'no scans' after this many seconds without one"),
    "resume_publish_s": ("float", "keep publishing resume False this long after the stop"),
    "queue_size": ("int", "scans waiting for odometry at most"),
    "odom_jump_m": ("float", "an odometry step longer than this is a jump (re-based)"),
    "odom_jump_rad": ("float", "an odometry turn larger than this is a jump (re-based)"),
}


def add_monitor_arguments(p: argparse.ArgumentParser, ros_args: bool = True) -> None:
    """The node's flags (each option of :data:`PARAMETERS` as ``--name-with-dashes``), and
    ``--config FILE`` / ``--set KEY=VALUE`` / ``--max-range M`` for the SLAM settings
    (``ros_args``: and ROS 2's ``--ros-args ...``)."""
    for name, (kind, text) in PARAMETERS.items():
        flag = "--" + name.replace("_", "-")
        if kind == "strs":
            p.add_argument(flag, dest=name, nargs="+", default=None, metavar="SPEC", help=text)
        elif kind == "float":
            p.add_argument(flag, dest=name, type=float, default=None, metavar="X", help=text)
        elif kind == "int":
            p.add_argument(flag, dest=name, type=int, default=None, metavar="N", help=text)
        elif kind == "floats":
            p.add_argument(flag, dest=name, default=None, metavar="X,Y,YAW", help=text)
        else:
            p.add_argument(flag, dest=name, default=None, metavar="TEXT", help=text)
    p.add_argument("--max-range", type=float, default=None, metavar="M",
                   help="laser range limit in m (default: the scans' range_max; slam.max_range)")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="run configuration (slam and stopping sections): a run folder's config.yaml")
    p.add_argument("--set", dest="overrides", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                   help="override one configuration key, e.g. --set slam.loop_min_score=0.6")
    if ros_args:
        p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[], metavar="ARG",
                       help="the rest goes to ROS (e.g. --ros-args -p use_sim_time:=true -r scan:=/front/scan)")


# ---------------------------------------------------------------------------- ROS 1
#: the ROS 1 node's own parameters (beside :data:`PARAMETERS`): name -> (kind, help); kinds as
#: there, and ``bool``
ROS1_PARAMETERS: dict[str, tuple[str, str]] = {
    "cancel_move_base": ("bool", "at the stop, also cancel every move_base goal (ROS 1 explore_lite has no "
                         "resume topic)"),
    "cancel_topic": ("str", "the actionlib_msgs/GoalID cancel topic (default move_base/cancel)"),
    "scan_queue": ("int", "rospy's queue of scans not yet handed to the node (default 1000)"),
    "base_frame": ("str", "the laser mount from /tf_static (when laser_mount is not given): this frame ('' the "
                   "odometry's child_frame_id) ..."),
    "laser_frame": ("str", "... to this one ('' the scans' frame_id)"),
}


def add_ros1_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of ``slamstop ros1 monitor``: :func:`add_monitor_arguments`' (no ``--ros-args``),
    the ROS 1 options, and ROS 1's ``NAME:=VALUE`` words (remappings, private parameters,
    roslaunch's ``__name:=`` / ``__log:=``)."""
    add_monitor_arguments(p, ros_args=False)
    p.add_argument("--cancel-move-base", dest="cancel_move_base", action="store_true", default=None,
                   help=ROS1_PARAMETERS["cancel_move_base"][1])
    p.add_argument("--cancel-topic", dest="cancel_topic", default=None, metavar="TOPIC",
                   help=ROS1_PARAMETERS["cancel_topic"][1])
    p.add_argument("--scan-queue", dest="scan_queue", type=int, default=None, metavar="N",
                   help=ROS1_PARAMETERS["scan_queue"][1])
    p.add_argument("--base-frame", dest="base_frame", default=None, metavar="FRAME",
                   help=ROS1_PARAMETERS["base_frame"][1])
    p.add_argument("--laser-frame", dest="laser_frame", default=None, metavar="FRAME",
                   help=ROS1_PARAMETERS["laser_frame"][1])
    p.add_argument("remaps", nargs="*", default=[], metavar="NAME:=VALUE",
                   help="ROS 1 remappings and private parameters, as rosrun takes them: scan:=/base_scan "
                   "_cancel_move_base:=true")
