"""Writing planar robot data as a ROS 2 MCAP file (``.mcap``) that Foxglove, ``ros2 bag`` and
:func:`slamstop.io.bags.read_bag` open.

:class:`McapBagWriter` streams messages into one MCAP file (profile ``ros2``, CDR messages,
``ros2msg`` schemas, zstd chunks) as they come, so a long run is never held in memory. The file
is written under a temporary name beside the target and renamed into place by
:meth:`McapBagWriter.close`: it is complete or absent (:meth:`McapBagWriter.abort`, or an
exception inside ``with``, removes it).

The messages are the standard ones: ``sensor_msgs/msg/LaserScan``, ``nav_msgs/msg/Odometry``,
``geometry_msgs/msg/PoseStamped`` and ``tf2_msgs/msg/TFMessage`` (``/tf``; ``/tf_static`` with
the transient-local QoS that ``ros2 bag play`` needs for it). Poses are planar ``(x, y, yaw)``; stamps are integer
nanoseconds, and each message is logged at its header stamp, so playback follows the robot's
clock. Needs the ``bags`` extra (``pip install 'slamstop[bags]'``: ``rosbags`` serialises the
messages, ``mcap`` writes the file).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from contextlib import ExitStack
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from ..errors import SlamstopError
from .atomic import atomic_path

__all__ = ["McapBagWriter", "TF_STATIC_QOS", "stamp_ns"]

#: The offered QoS of a latched ``/tf_static`` in rosbag2's metadata format (history keep-last 1,
#: reliable, transient local): ``ros2 bag play`` then re-publishes it to late subscribers.
TF_STATIC_QOS = (
    "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n"
    "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  avoid_ros_namespace_conventions: false\n"
)

Pose2 = Sequence[float] | np.ndarray


def stamp_ns(t: float) -> int:
    """Seconds to integer nanoseconds (rounded), the stamps of :class:`McapBagWriter`."""
    return int(round(float(t) * 1e9))


class McapBagWriter:
    """A ROS 2 MCAP file written message by message.

    Args:
        path: the ``.mcap`` file to write (its folder must exist).
        library: the writer's name recorded in the file header.

    Raises:
        SlamstopError: the optional dependencies are missing, or the file cannot be created.
    """

    def __init__(self, path: str | os.PathLike[str], *, library: str = "slamstop") -> None:
        try:
            from mcap.writer import CompressionType, Writer
            from rosbags.typesys import Stores, get_typestore
        except ImportError as exc:
            raise SlamstopError(f"writing bags needs the 'bags' extra: pip install 'slamstop[bags]' ({exc})") from None
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise SlamstopError(f"{self.path}: cannot write the bag: folder {self.path.parent} does not exist")
        self._typestore: Any = get_typestore(Stores.ROS2_HUMBLE)
        self._types: dict[str, Any] = self._typestore.types
        self._stack = ExitStack()
        try:
            tmp = self._stack.enter_context(atomic_path(self.path))
            self._file = self._stack.enter_context(open(tmp, "wb"))  # noqa: SIM115 - open until close()
        except OSError as exc:
            self._stack.close()
            raise SlamstopError(f"{self.path}: cannot write the bag ({exc})") from None
        self._writer: Any = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library=library)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._sequence: dict[int, int] = {}
        self.n_messages = 0
        self._closed = False

    # ------------------------------------------------------------------ plumbing
    def _channel(self, topic: str, msgtype: str, *, latched: bool = False) -> int:
        if topic in self._channels:
            cid, have = self._channels[topic]
            if have != msgtype:
                raise SlamstopError(f"{self.path}: topic {topic} carries {have}, not {msgtype}")
            return cid
        if msgtype not in self._schemas:
            text, _ = self._typestore.generate_msgdef(msgtype, ros_version=2)
            self._schemas[msgtype] = self._writer.register_schema(
                name=msgtype, encoding="ros2msg", data=str(text).encode())
        metadata = {"offered_qos_profiles": TF_STATIC_QOS} if latched else {}
        cid = int(self._writer.register_channel(topic=topic, message_encoding="cdr",
                                                schema_id=self._schemas[msgtype], metadata=metadata))
        self._channels[topic] = (cid, msgtype)
        return cid

    def _write(self, topic: str, msgtype: str, stamp: int, msg: object, *, latched: bool = False) -> None:
        if self._closed:
            raise SlamstopError(f"{self.path}: the bag is closed")
        cid = self._channel(topic, msgtype, latched=latched)
        data = bytes(self._typestore.serialize_cdr(msg, msgtype))
        seq = self._sequence.get(cid, 0)
        self._sequence[cid] = seq + 1
        self._writer.add_message(channel_id=cid, log_time=stamp, data=data, publish_time=stamp, sequence=seq)
        self.n_messages += 1

    def _header(self, stamp: int, frame_id: str) -> Any:
        t = self._types
        return t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000),
            frame_id=frame_id)

    def _pose3(self, pose: Pose2) -> tuple[Any, Any]:
        t = self._types
        x, y, yaw = (float(v) for v in pose)
        return (t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw)))

    # ------------------------------------------------------------------ messages
    def laser_scan(self, topic: str, stamp: int, frame_id: str, ranges: np.ndarray, *, angle_min: float,
                   angle_increment: float, range_min: float, range_max: float, angle_max: float | None = None,
                   scan_time: float = 0.0, time_increment: float = 0.0) -> None:
        """A ``sensor_msgs/msg/LaserScan``; ``angle_max`` defaults to the last beam's angle."""
        r = np.asarray(ranges, dtype=np.float32).reshape(-1)
        a_max = angle_min + (len(r) - 1) * angle_increment if angle_max is None else angle_max
        msg = self._types["sensor_msgs/msg/LaserScan"](
            header=self._header(stamp, frame_id), angle_min=float(angle_min), angle_max=float(a_max),
            angle_increment=float(angle_increment), time_increment=float(time_increment),
            scan_time=float(scan_time), range_min=float(range_min), range_max=float(range_max),
            ranges=r, intensities=np.zeros(0, dtype=np.float32))
        self._write(topic, "sensor_msgs/msg/LaserScan", stamp, msg)

    def odometry(self, topic: str, stamp: int, frame_id: str, child_frame_id: str, pose: Pose2, *,
                 twist: Pose2 | None = None) -> None:
        """A ``nav_msgs/msg/Odometry``: ``pose`` of ``child_frame_id`` in ``frame_id``, ``twist``
        ``(vx, vy, w)`` in the child frame (zero covariances)."""
        t = self._types
        point, quat = self._pose3(pose)
        vx, vy, w = (0.0, 0.0, 0.0) if twist is None else (float(v) for v in twist)
        zero36 = np.zeros(36, dtype=np.float64)
        msg = t["nav_msgs/msg/Odometry"](
            header=self._header(stamp, frame_id), child_frame_id=child_frame_id,
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=t["geometry_msgs/msg/Pose"](position=point, orientation=quat), covariance=zero36),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](linear=t["geometry_msgs/msg/Vector3"](x=vx, y=vy, z=0.0),
                                                   angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=w)),
                covariance=zero36.copy()))
        self._write(topic, "nav_msgs/msg/Odometry", stamp, msg)

    def pose_stamped(self, topic: str, stamp: int, frame_id: str, pose: Pose2) -> None:
        """A ``geometry_msgs/msg/PoseStamped``: ``pose`` in ``frame_id``."""
        t = self._types
        point, quat = self._pose3(pose)
        msg = t["geometry_msgs/msg/PoseStamped"](header=self._header(stamp, frame_id),
                                                 pose=t["geometry_msgs/msg/Pose"](position=point, orientation=quat))
        self._write(topic, "geometry_msgs/msg/PoseStamped", stamp, msg)

    def transforms(self, topic: str, stamp: int, links: Iterable[tuple[str, str, Pose2]], *,
                   latched: bool | None = None) -> None:
        """One ``tf2_msgs/msg/TFMessage`` of ``(parent, child, (x, y, yaw))`` links; ``latched``
        (default: the topic is ``/tf_static``) offers the transient-local QoS."""
        t = self._types
        items = []
        for parent, child, pose in links:
            point, quat = self._pose3(pose)
            items.append(t["geometry_msgs/msg/TransformStamped"](
                header=self._header(stamp, parent), child_frame_id=child,
                transform=t["geometry_msgs/msg/Transform"](
                    translation=t["geometry_msgs/msg/Vector3"](x=point.x, y=point.y, z=0.0), rotation=quat)))
        self._write(topic, "tf2_msgs/msg/TFMessage", stamp, t["tf2_msgs/msg/TFMessage"](transforms=items),
                    latched=topic.endswith("tf_static") if latched is None else latched)

    # ------------------------------------------------------------------ life cycle
    def close(self) -> Path:
        """Finish the file and move it into place; returns its path."""
        if not self._closed:
            try:
                self._writer.finish()
            except BaseException:
                self.abort()
                raise
            self._closed = True
            self._stack.close()  # closes the file, renames it onto ``path``
        return self.path

    def abort(self) -> None:
        """Drop the file (nothing is left at :attr:`path`)."""
        if not self._closed:
            self._closed = True
            exc = SlamstopError("bag aborted")
            self._stack.__exit__(type(exc), exc, None)  # atomic_path removes the temporary file

    def __enter__(self) -> McapBagWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

