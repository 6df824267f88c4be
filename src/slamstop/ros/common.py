"""The node logic both ROS nodes wrap, free of any middleware (docs/ros.md).

:class:`MonitorOptions` are the node's settings (each a command-line flag and a ROS parameter,
:data:`PARAMETERS`), checked at start: a bad criterion spec is the one-line
:class:`~slamstop.errors.ConfigError` of the spec parser. :class:`MonitorLogic` is fed plain
Python values from the messages (:meth:`MonitorLogic.on_scan`, :meth:`~MonitorLogic.on_odometry`,
:meth:`~MonitorLogic.on_goal`, and :meth:`~MonitorLogic.on_timer` from a wall-clock timer),
owns an :class:`~slamstop.online.OnlineSlam`, and hands the adapter what to publish through a
:class:`Sinks` of callbacks:

* ``status(dict)``: one ``{"event": "step", ...}`` per step record (:func:`status_json` makes
  the strict JSON text), and the occasional ``no_scans`` / ``no_odometry`` / ``reset`` event;
* ``stop(bool, dict)``: True once when the stop criterion fires (publish ``slamstop/stop``
  True, latched, and ``explore/resume`` False), False after a reset that follows a stop;
* ``resume()``: publish ``explore/resume`` False again (at the stop and at every timer tick for
  ``resume_publish_s`` seconds after it);
* ``log(level, text)``: ``"info"``, ``"warn"`` or ``"error"``.

Stamps are the messages' header stamps: an ``int`` is nanoseconds (``sec * 10**9 + nanosec``,
exact; what the adapters pass), a float seconds. Scans wait (a bounded queue, as a tf2 message
filter) until the odometry reaches their stamp, so each scan's pose is interpolated exactly as
:func:`slamstop.io.bags.read_bag` interpolates it (on integer nanoseconds): a bag's messages
fed here give the step records of ``slamstop slam BAG``. Nothing a method
receives raises out of it: bad messages are dropped and logged (rate-limited), an odometry
jump is re-based (taken as no motion, the scan matcher corrects it), stamps going back are
rejected, and a clock that keeps going back (a bag played again, a simulator restarted)
resets the run.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import threading
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConfigError, SlamstopError
from ..graph.se2 import compose, inverse
from ..io.bags import compose_se2, interpolate_se2, scan_angles, scan_ranges
from ..io.carmen import MAX_TIME_JITTER_S
from ..slam.config import SlamConfig
from ..stopping import Monitor, StepRecord, Trigger
from ..stopping.criteria import percent_change
from .args import DEFAULT_STOP, PARAMETERS, add_monitor_arguments

if TYPE_CHECKING:
    from ..config import RunConfig
    from ..online import OnlineSlam, StepRule
    from ..slam.grid import OccupancyGrid

__all__ = ["DEFAULT_STOP", "PARAMETERS", "MonitorOptions", "MonitorLogic", "Sinks", "Inbox", "GoalTracker",
           "status_json",
           "add_monitor_arguments", "options_from_args"]

#: stamps of one stream going back (by more than the clock jitter) this many times in a row
#: mean the clock restarted: the run is reset
RESET_AFTER_BACKWARD = 3

_NS = 1_000_000_000


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class MonitorOptions:
    """The node's settings. Each field is a ROS parameter of the same name (:data:`PARAMETERS`)
    and a ``--flag`` (``_`` as ``-``); see docs/ros.md.

    Args:
        stop: the criterion that stops the explorer (``name:param=value`` spec); ``None``: none
            (monitor only).
        criteria: further criteria, monitored and reported in the status.
        step_distance: a step every this many metres of odometry travel (the default rule).
        step_time: a step every this many seconds instead (``None``: not this rule).
        step_goal_topic: a step at each goal on this ``geometry_msgs/PoseStamped`` topic instead.
        step_goal_action: a step at each goal of this action (its goal status topic: a goal
            accepted, a goal finished; :class:`GoalTracker`) instead; with ``step_goal_topic``
            too, both count.
        scan_topic, odom_topic: the ``sensor_msgs/LaserScan`` and ``nav_msgs/Odometry`` inputs.
        status_topic: the per-step status (``std_msgs/String``, JSON).
        resume_topic: ``std_msgs/Bool`` False when the stop criterion fires (m-explore's).
        stop_topic: ``std_msgs/Bool`` True when the stop criterion fires (latched).
        map_topic: the shadow map (``nav_msgs/OccupancyGrid``) every ``map_period_s``; ``None``: off.
        laser_mount: the laser's pose ``(x, y, yaw)`` in the odometry's child frame; ``None``:
            from ``/tf_static`` where the node reads it, else the identity.
        scan_timeout_s: say so in the status when no scan came for this long (wall time).
        resume_publish_s: keep publishing ``resume_topic`` False this long after the stop.
        queue_size: scans waiting for odometry at most (the oldest is dropped beyond).
        odom_jump_m, odom_jump_rad: an odometry message this far from the previous one is a
            jump: re-based (taken as no motion) and logged.
        slam: the SLAM settings (``slam.max_range``: the range limit; ``None``: the scans'
            ``range_max``).
    """

    stop: str | None = DEFAULT_STOP
    criteria: tuple[str, ...] = ()
    step_distance: float = 5.0
    step_time: float | None = None
    step_goal_topic: str | None = None
    step_goal_action: str | None = None
    scan_topic: str = "scan"
    odom_topic: str = "odom"
    status_topic: str = "slamstop/status"
    resume_topic: str = "explore/resume"
    stop_topic: str = "slamstop/stop"
    map_topic: str | None = None
    map_period_s: float = 5.0
    laser_mount: tuple[float, float, float] | None = None
    scan_timeout_s: float = 5.0
    resume_publish_s: float = 10.0
    queue_size: int = 100
    odom_jump_m: float = 1.0
    odom_jump_rad: float = 1.0
    slam: SlamConfig = field(default_factory=SlamConfig)

    def __post_init__(self) -> None:
        for name in ("step_distance", "map_period_s", "scan_timeout_s", "resume_publish_s", "odom_jump_m",
                     "odom_jump_rad"):
            _positive(name, getattr(self, name))
        if self.step_time is not None:
            _positive("step_time", self.step_time)
        if not (isinstance(self.queue_size, int) and not isinstance(self.queue_size, bool) and self.queue_size >= 1):
            raise ConfigError(f"queue_size must be an integer >= 1, got {self.queue_size!r}")
        if self.step_time is not None and (self.step_goal_topic is not None or self.step_goal_action is not None):
            raise ConfigError("give one step rule: step_time or goals (step_goal_topic, step_goal_action), not both")
        for name in ("scan_topic", "odom_topic", "status_topic", "resume_topic", "stop_topic"):
            value = getattr(self, name)
            if not (isinstance(value, str) and value.strip()):
                raise ConfigError(f"{name} must be a topic name, got {value!r}")
        if self.laser_mount is not None:
            m = tuple(self.laser_mount)
            if len(m) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in m):
                raise ConfigError(f"laser_mount must be three finite numbers (x, y, yaw), got {self.laser_mount!r}")
            object.__setattr__(self, "laser_mount", tuple(float(v) for v in m))
        object.__setattr__(self, "criteria", tuple(c.strip() for c in self.criteria))
        if self.stop is not None:
            object.__setattr__(self, "stop", self.stop.strip())
        if not self.specs:
            raise ConfigError("nothing to monitor: give a stop criterion or criteria")
        Monitor(self.specs)  # every spec parsed now: a bad one is the node's one-line start error

    @property
    def specs(self) -> list[str]:
        """The monitored specs: ``stop`` first, then ``criteria`` (once each)."""
        specs = list(self.criteria)
        if self.stop is not None and self.stop not in specs:
            specs.insert(0, self.stop)
        return specs

    def rule(self) -> StepRule:
        """The step rule: goals, time, else distance."""
        from ..online import StepRule

        if self.step_goal_topic is not None or self.step_goal_action is not None:
            return StepRule.goals()
        if self.step_time is not None:
            return StepRule.time(self.step_time)
        return StepRule.distance(self.step_distance)

    @classmethod
    def from_run_config(cls, config: RunConfig, **values: Any) -> MonitorOptions:
        """Options from a RunConfig (``slam``; ``stopping.stop`` (else :data:`DEFAULT_STOP`),
        ``stopping.criteria``, ``stopping.step_distance``), then ``values`` (``None`` skipped)."""
        base: dict[str, Any] = {"stop": config.stopping.stop or DEFAULT_STOP, "criteria": config.stopping.criteria,
                                "step_distance": config.stopping.step_distance, "slam": config.slam}
        base.update({k: v for k, v in values.items() if v is not None})
        return cls.from_values(base)

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> MonitorOptions:
        """Options from plain values (unknown names refused; ``""``, ``[]`` and ``0`` of the
        optional fields mean ``None``, as ROS parameters cannot be ``None``)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"unknown option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        out: dict[str, Any] = {}
        for name, value in values.items():
            spec = PARAMETERS.get(name)
            out[name] = value if spec is None else _from_parameter(name, value, spec[0])
        return cls(**out)

    def parameters(self) -> dict[str, Any]:
        """The options as ROS parameter values (``None`` as ``""``, ``[]`` or ``0.0``)."""
        out: dict[str, Any] = {}
        for name, (kind, _help) in PARAMETERS.items():
            value = getattr(self, name)
            empty: Any = {"str": "", "float": 0.0, "floats": [], "strs": [], "int": 0}[kind]
            out[name] = empty if value is None else (list(value) if kind in ("floats", "strs") else value)
        return out


def _positive(name: str, value: object) -> None:
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0):
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")


def _from_parameter(name: str, value: Any, kind: str) -> Any:
    """A ROS parameter value as an option (empty values of optional options as ``None``)."""
    optional = name in ("stop", "step_time", "step_goal_topic", "step_goal_action", "map_topic", "laser_mount")
    if value is None:
        return None
    if kind in ("floats", "strs"):
        if isinstance(value, str):
            value = [v for v in value.split(",") if v.strip()] if kind == "floats" else \
                [v for v in value.split() if v]
        try:
            items = tuple(float(v) for v in value) if kind == "floats" else tuple(str(v) for v in value)
        except (TypeError, ValueError):
            raise ConfigError(f"{name} must be a list of {'numbers' if kind == 'floats' else 'strings'}, "
                              f"got {value!r}") from None
        return None if optional and not items else items
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ConfigError(f"{name} must be a number, got {value!r}")
        try:
            number = float(value)
        except ValueError:
            raise ConfigError(f"{name} must be a number, got {value!r}") from None
        return None if optional and number == 0.0 else number
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} must be an integer, got {value!r}")
        return value
    if not isinstance(value, str):
        raise ConfigError(f"{name} must be a string, got {value!r}")
    return None if optional and not value.strip() else value


# ---------------------------------------------------------------------------- command line
def options_from_args(args: argparse.Namespace, extra: Mapping[str, Any] | None = None) -> MonitorOptions:
    """:class:`MonitorOptions` from :func:`add_monitor_arguments`' flags: ``--config`` (else the
    ``logs`` preset, as ``slamstop slam``: a real robot's SLAM), ``--max-range``, ``--set``, then
    the flags, then ``extra`` (e.g. the ROS parameters given on the command line; names as in
    :data:`PARAMETERS`)."""
    from ..config import resolve_config

    cfg = resolve_config(config_file=args.config, preset=None if args.config else "logs",
                         flags={"slam.max_range": args.max_range}, overrides=args.overrides)
    values = {name: getattr(args, name) for name in PARAMETERS if getattr(args, name, None) is not None}
    values.update(extra or {})
    base = MonitorOptions.from_run_config(cfg)
    merged = {name: getattr(base, name) for name in PARAMETERS}
    merged.update(values)
    merged["slam"] = base.slam
    return MonitorOptions.from_values(merged)


# ---------------------------------------------------------------------------- output
def _no_op(*_args: Any) -> None:
    return None


@dataclass
class Sinks:
    """Where :class:`MonitorLogic` sends its output (each a no-op by default)."""

    status: Callable[[dict[str, Any]], None] = _no_op
    stop: Callable[[bool, dict[str, Any]], None] = _no_op
    resume: Callable[[], None] = _no_op
    log: Callable[[str, str], None] = _no_op


def _finite(value: Any) -> Any:
    """NaN / inf as None, recursively (strict JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def status_json(status: Mapping[str, Any]) -> str:
    """One status as strict JSON text (NaN and infinities as null)."""
    return json.dumps(_finite(dict(status)), allow_nan=False, ensure_ascii=False, separators=(",", ":"))


def _trigger_dict(t: Trigger) -> dict[str, Any]:
    return {"criterion": t.criterion, "step": t.step, "time_s": t.time_s, "value": t.value, "reason": t.reason}


# ---------------------------------------------------------------------------- the logic
@dataclass
class _Scan:
    stamp_ns: int
    ranges: np.ndarray
    hits: np.ndarray

    @property
    def stamp(self) -> float:
        return _seconds(self.stamp_ns)


class MonitorLogic:
    """The node: messages in (as plain values), status and stop events out through ``sinks``.

    Args:
        options: the settings (:class:`MonitorOptions`).
        sinks: the output callbacks.

    Attributes:
        core: the :class:`~slamstop.online.OnlineSlam` of the current run (``None`` until the
            first scan sets the laser's geometry).
        counts: messages received, processed and dropped, by reason (also in each status).
        resets: how many times the run was reset.
    """

    def __init__(self, options: MonitorOptions, sinks: Sinks | None = None) -> None:
        self.options = options
        given = sinks or Sinks()
        self.sinks = Sinks(status=self._guard(given.status), stop=self._guard(given.stop),
                           resume=self._guard(given.resume), log=self._guard(given.log))
        self.mount: tuple[float, float, float] = options.laser_mount or (0.0, 0.0, 0.0)
        self.mirrored = False
        self.counts: dict[str, int] = {}
        self._warned: dict[str, int] = {}
        self.resets = 0
        self._new_run()
        # the wall-clock side (on_timer)
        self._timer_scans = 0
        self._timer_odoms = 0
        self._last_scan_wall: float | None = None
        self._last_odom_wall: float | None = None
        self._started_wall: float | None = None
        self._silent_reported = False
        self._no_odom_reported = False
        self._resume_until: float | None = None

    def _guard(self, fn: Callable[..., None]) -> Callable[..., None]:
        """``fn`` that never raises: an adapter's failing publisher is counted (``sink_errors``),
        not taken for a SLAM failure."""
        def call(*args: Any) -> None:
            try:
                fn(*args)
            except Exception:  # the adapter's own problem: counted, the run goes on
                self._count("sink_errors")

        return call

    # ------------------------------------------------------------------ state
    def _new_run(self) -> None:
        self.core: OnlineSlam | None = None
        self.geometry: tuple[int, float, float, float] | None = None  # n, angle_min, increment, angle_max
        self.limit = math.inf
        self.reverse = False
        self.pending: deque[_Scan] = deque()
        self.odom_first: int | None = None             # stamps in integer nanoseconds
        self.odom_last: int | None = None
        self._odom_t: list[int] = []                    # the odometry buffer (base poses, re-based)
        self._odom_p: list[np.ndarray] = []
        self._raw_last: np.ndarray | None = None
        self._rebase: np.ndarray | None = None
        self._back = {"scan": 0, "odometry": 0}
        self.stopped = False
        self.last_scan_stamp: int | None = None

    def set_mount(self, mount: Sequence[float], mirrored: bool = False) -> bool:
        """Set the laser mount (e.g. from ``/tf_static``) before the first scan is processed;
        ``mirrored``: an upside-down laser (beam angle a points at -a). False (and logged) once
        the run has started or when the mount is not three finite numbers."""
        try:
            m = tuple(float(v) for v in mount)
        except (TypeError, ValueError):
            m = ()
        if len(m) != 3 or not all(math.isfinite(v) for v in m):
            self._warn("mount", f"laser mount must be three finite numbers, got {tuple(mount)}: ignored")
            return False
        if self.core is not None:
            self._warn("mount_late", "laser mount arrived after the first scan: ignored")
            return False
        self.mount = (m[0], m[1], m[2])
        self.mirrored = bool(mirrored)
        return True

    def _count(self, key: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1

    def _warn(self, key: str, text: str, level: str = "warn") -> None:
        """Log ``text``: the first time for ``key``, then every 100th time (with the count)."""
        n = self._warned.get(key, 0) + 1
        self._warned[key] = n
        if n == 1 or n % 100 == 0:
            self.sinks.log(level, text if n == 1 else f"{text} ({n} times)")

    def _drop(self, key: str, text: str) -> None:
        """Count a dropped message and log why (each reason rate-limited on its own)."""
        self._count("dropped_" + key)
        self._warn(key + ":" + re.sub(r"\d+(\.\d+)?", "#", text), f"dropped: {text}")

    # ------------------------------------------------------------------ input
    def on_scan(self, stamp: float | int, angle_min: float, angle_increment: float,
                ranges: Sequence[float] | np.ndarray, range_min: float, range_max: float,
                angle_max: float | None = None) -> None:
        """One ``sensor_msgs/LaserScan`` (``stamp``: the header stamp, see the module). ``angle_max``
        (when given) lets the beam angles be those :func:`~slamstop.io.bags.read_bag` uses."""
        self._count("scans")
        self._timer_scans += 1
        try:
            self._scan(stamp, angle_min, angle_increment, ranges, range_min, range_max, angle_max)
        except SlamstopError as exc:
            self._drop("scan", str(exc))
        except Exception as exc:  # nothing a node receives may kill it
            self._failed(exc)

    def on_odometry(self, stamp: float | int, x: float, y: float, yaw: float) -> None:
        """One ``nav_msgs/Odometry`` pose of the base (``stamp``: the header stamp)."""
        self._count("odometry")
        self._timer_odoms += 1
        try:
            self._odometry(stamp, x, y, yaw)
        except SlamstopError as exc:
            self._drop("odometry", str(exc))
        except Exception as exc:
            self._failed(exc)

    def on_goal(self, stamp: float | int, reached: bool = False) -> None:
        """A goal event (a new goal, or ``reached``): ends a step under the goal rule (scans
        still waiting for odometry count in the next step)."""
        self._count("goals")
        try:
            t = _seconds(_ns(stamp, "goal"))
            if self.core is None:
                return
            rec = self.core.goal_reached(t) if reached else self.core.new_goal(t)
            if rec is not None:
                self._emit(rec, t)
        except SlamstopError as exc:
            self._drop("goal", str(exc))
        except Exception as exc:
            self._failed(exc)

    def on_timer(self, now: float) -> None:
        """Call every ~0.5 s with a monotonic wall-clock time (s): the no-scan / no-odometry
        reports and the re-publishing of the resume message."""
        try:
            t = float(now)
        except (TypeError, ValueError):
            self._warn("timer", f"timer time must be a number of seconds, got {now!r}")
            return
        try:
            self._timer(t)
        except Exception as exc:
            self._failed(exc)

    def _failed(self, exc: BaseException) -> None:
        """An unexpected error inside the SLAM: logged, and the run reset (its state is unknown)."""
        self._count("errors")
        self.sinks.log("error", f"internal error ({type(exc).__name__}: {exc}); the run is reset")
        self._reset("internal error")

    def _reset(self, why: str) -> None:
        was_stopped = self.stopped
        self.resets += 1
        self._new_run()
        self.sinks.log("warn", f"run reset: {why}")
        self.sinks.status({"event": "reset", "reason": why, "resets": self.resets, "counts": dict(self.counts)})
        if was_stopped:
            self._resume_until = None
            self.sinks.stop(False, {"reason": f"run reset: {why}"})

    def _backward(self, stream: str, t_ns: int, latest_ns: int) -> bool:
        """A stamp of ``stream`` more than the jitter before the latest: rejected (False), or, the
        :data:`RESET_AFTER_BACKWARD`-th time in a row, the run is reset (True: go on with it)."""
        if t_ns >= latest_ns - round(MAX_TIME_JITTER_S * _NS):
            self._back[stream] = 0
            return True
        self._back[stream] += 1
        t, latest = _seconds(t_ns), _seconds(latest_ns)
        if self._back[stream] >= RESET_AFTER_BACKWARD:
            self._reset(f"{stream} stamps went back ({t:.3f} s after {latest:.3f} s, "
                        f"{RESET_AFTER_BACKWARD} messages in a row)")
            return True
        self._drop(f"{stream}_back", f"{stream} stamp {t:.6f} goes back {latest - t:.3f} s (latest {latest:.6f})")
        return False

    def _odometry(self, stamp: float | int, x: float, y: float, yaw: float) -> None:
        t_ns = _ns(stamp, "odometry")
        t = _seconds(t_ns)
        try:
            raw = np.array([float(x), float(y), float(yaw)])
        except (TypeError, ValueError):
            raise SlamstopError(f"odometry at {t:.6f}: pose must be numbers, got {(x, y, yaw)!r}") from None
        if not np.all(np.isfinite(raw)):
            raise SlamstopError(f"odometry at {t:.6f} is not finite: {raw.tolist()}")
        if self.odom_last is not None:
            if not self._backward("odometry", t_ns, self.odom_last):
                return
            if self.odom_last is not None and t_ns < self.odom_last:
                raise SlamstopError(f"odometry stamp {t:.6f} goes back {(self.odom_last - t_ns) / _NS:.3f} s "
                                    f"(latest {self.odom_last / _NS:.6f})")
        pose = raw if self._rebase is None else compose(self._rebase, raw)
        last = self._raw_last
        if last is not None and self._odom_p:
            jump = float(np.hypot(raw[0] - last[0], raw[1] - last[1]))
            turn = abs(_wrap(float(raw[2] - last[2])))
            if jump > self.options.odom_jump_m or turn > self.options.odom_jump_rad:
                # re-based: the new raw pose continues from the last corrected one
                self._rebase = compose(self._odom_p[-1], inverse(raw))
                pose = self._odom_p[-1].copy()
                self._count("odometry_jumps")
                self._warn("jump", f"odometry jumped {jump:.2f} m, {math.degrees(turn):.0f} deg at {t:.6f}: "
                                   "re-based (taken as no motion)")
        self._odom_t.append(t_ns)
        self._odom_p.append(pose)
        if len(self._odom_t) > 4096:  # a window: scans come at most a few seconds late
            del self._odom_t[:2048], self._odom_p[:2048]
        self._raw_last = raw
        self.odom_last = t_ns
        if self.odom_first is None:
            self.odom_first = t_ns
        self._flush()

    def laser_odometry(self, stamp_ns: int) -> np.ndarray:
        """The laser's odometry pose at ``stamp_ns`` as :func:`~slamstop.io.bags.read_bag` makes
        it: the base poses interpolated on integer-nanosecond stamps as tf2 does, composed with
        the mount (the buffer must not be empty)."""
        base = interpolate_se2(np.asarray(self._odom_t, dtype=np.int64), np.asarray(self._odom_p),
                               np.asarray([stamp_ns], dtype=np.int64))
        out: np.ndarray = compose_se2(base, np.broadcast_to(np.asarray(self.mount), base.shape))[0]
        return out

    def _scan(self, stamp: float | int, angle_min: float, angle_increment: float,
              ranges: Sequence[float] | np.ndarray, range_min: float, range_max: float,
              angle_max: float | None) -> None:
        t_ns = _ns(stamp, "scan")
        t = _seconds(t_ns)
        try:
            r = np.asarray(ranges, dtype=np.float64).reshape(-1)
            n = len(r)
            a0, inc, r_lo, r_hi = float(angle_min), float(angle_increment), float(range_min), float(range_max)
            a1 = a0 + (n - 1) * inc if angle_max is None else float(angle_max)
        except (TypeError, ValueError):
            raise SlamstopError(f"scan at {t:.6f}: ranges and angles must be numbers") from None
        if self.geometry is None:
            try:
                angles = scan_angles(n, a0, a1, inc)
            except ValueError as exc:
                raise SlamstopError(f"scan at {t:.6f}: {exc}") from None
            limit = self.options.slam.max_range
            if limit is None:
                if not (math.isfinite(r_hi) and r_hi > 0):
                    raise SlamstopError(f"scan at {t:.6f}: range_max is {r_hi}: give max_range")
                limit = r_hi
            self._start(angles, inc < 0, float(limit))
            self.geometry = (n, a0, inc, a1)
        else:
            g = self.geometry
            if n != g[0] or not (abs(a0 - g[1]) < 1e-6 and abs(inc - g[2]) < 1e-9):
                raise SlamstopError(f"scan at {t:.6f}: beam geometry changed ({n} beams from {a0:.6g} by {inc:.6g}; "
                                    f"the first scan has {g[0]} from {g[1]:.6g} by {g[2]:.6g})")
        if self.last_scan_stamp is not None and not self._backward("scan", t_ns, self.last_scan_stamp):
            return
        rr, hits = scan_ranges(r, r_lo, r_hi, self.limit)
        if self.reverse:
            rr, hits = rr[::-1].copy(), hits[::-1].copy()
        if self.mirrored:
            rr, hits = rr[::-1].copy(), hits[::-1].copy()
        self.last_scan_stamp = t_ns if self.last_scan_stamp is None else max(self.last_scan_stamp, t_ns)
        if len(self.pending) >= self.options.queue_size:
            old = self.pending.popleft()
            self._drop("queue_full", f"scan at {old.stamp:.6f}: {self.options.queue_size} scans waiting for "
                                     "odometry (queue_size)")
        self.pending.append(_Scan(t_ns, rr, hits))
        self._flush()

    def _start(self, angles: np.ndarray, reverse: bool, limit: float) -> None:
        """The first scan: the core of this run, with the odometry received so far."""
        from ..online import OnlineSlam

        a = np.asarray(angles, dtype=float)
        if reverse:  # clockwise beams: turned round so the angles increase
            a = a[::-1].copy()
        if self.mirrored:  # upside down: beam angle a points at -a
            a = -a[::-1]
        self.reverse = reverse
        self.limit = limit
        self.core = OnlineSlam(a, self.options.slam, rule=self.options.rule(), stop=self.options.stop,
                               criteria=self.options.criteria)

    def _flush(self) -> None:
        """Process the waiting scans the odometry covers, in order."""
        core = self.core
        if core is None:
            return
        while self.pending:
            scan = self.pending[0]
            if self.odom_first is not None and scan.stamp_ns < self.odom_first:
                self.pending.popleft()
                self._drop("before_odometry", f"scan at {scan.stamp:.6f} is before the first odometry "
                                              f"({self.odom_first / _NS:.6f})")
                continue
            if self.odom_last is None or self.odom_last < scan.stamp_ns:
                return
            self.pending.popleft()
            try:
                rec = core.add_scan(scan.stamp, scan.ranges, scan.hits, self.laser_odometry(scan.stamp_ns))
            except SlamstopError as exc:
                self._drop("scan", str(exc))
                continue
            self._count("processed")
            if rec is not None:
                self._emit(rec, scan.stamp)

    def _timer(self, now: float) -> None:
        if self._started_wall is None:
            self._started_wall = now
        if self._timer_scans:
            self._last_scan_wall, self._timer_scans, self._silent_reported = now, 0, False
        if self._timer_odoms:
            self._last_odom_wall, self._timer_odoms, self._no_odom_reported = now, 0, False
        timeout = self.options.scan_timeout_s
        since = self._last_scan_wall if self._last_scan_wall is not None else self._started_wall
        if now - since >= timeout and not self._silent_reported:
            self._silent_reported = True
            what = "no scans yet" if self._last_scan_wall is None else "no scans"
            text = f"{what} on {self.options.scan_topic} for {now - since:.1f} s"
            self.sinks.log("warn", text)
            self.sinks.status({"event": "no_scans", "message": text, "seconds": round(now - since, 3),
                               "counts": dict(self.counts)})
        since_odom = self._last_odom_wall if self._last_odom_wall is not None else self._started_wall
        if self.pending and now - since_odom >= timeout and not self._no_odom_reported:
            self._no_odom_reported = True
            text = (f"{len(self.pending)} scans wait for odometry on {self.options.odom_topic} "
                    f"(none for {now - since_odom:.1f} s)")
            self.sinks.log("warn", text)
            self.sinks.status({"event": "no_odometry", "message": text, "seconds": round(now - since_odom, 3),
                               "counts": dict(self.counts)})
        if self.stopped:
            if self._resume_until is None:
                self._resume_until = now + self.options.resume_publish_s
            if now <= self._resume_until:
                self.sinks.resume()

    # ------------------------------------------------------------------ output
    def _emit(self, rec: StepRecord, stamp: float) -> None:
        core = self.core
        assert core is not None
        trig = core.stop_trigger
        stop_now = (trig is not None and trig.fired and not self.stopped
                    and trig.criterion in {t.criterion for t in core.new_triggers})
        self.stopped = self.stopped or stop_now
        self.sinks.status(self.step_status(rec, stamp))
        if stop_now and trig is not None:
            self._resume_until = None
            self.sinks.log("info", f"stop: {trig.criterion} fired at step {trig.step} ({trig.reason})")
            self.sinks.stop(True, _trigger_dict(trig))
            self.sinks.resume()

    def step_status(self, rec: StepRecord, stamp: float) -> dict[str, Any]:
        """The status of one step: its record's metrics (``record``: the record itself, as in
        ``steps.jsonl``), ΔU, ΔA and Γ in percent (``None`` at the first step), each
        criterion's state, and the message counts."""
        core = self.core
        assert core is not None
        prev = core.records[-2] if len(core.records) >= 2 and core.records[-1] is rec else None
        du = da = gamma = None
        if prev is not None:
            du = percent_change(prev.d_opt, rec.d_opt, "d_opt", rec.step)
            da = percent_change(prev.known_area_m2, rec.known_area_m2, "known_area_m2", rec.step)
            gamma = du + abs(da)
        fired_now = {t.criterion for t in core.new_triggers}
        criteria = []
        monitor = core.monitor
        if monitor is not None:
            verdicts = monitor.last_verdicts()
            for trig in monitor.triggers:
                state = _trigger_dict(trig)
                v = verdicts.get(trig.criterion)
                state.update(fired=trig.fired, fired_now=trig.criterion in fired_now,
                             stop=trig.criterion == core.stop)
                if not trig.fired and v is not None:
                    state.update(value=v.value, reason=v.reason)
                criteria.append(state)
        return {"event": "step", "step": rec.step, "stamp": stamp, "time_s": rec.time_s, "U": rec.d_opt,
                "dU_pct": du, "dA_pct": da, "gamma_pct": gamma, "area_m2": rec.known_area_m2, "nodes": rec.nodes,
                "edges": rec.edges, "loop_closures": rec.loop_closures, "distance_m": rec.distance_m,
                "stopped": self.stopped,
                "criteria": criteria, "resets": self.resets, "counts": dict(self.counts), "record": rec.to_dict()}

    def map(self) -> OccupancyGrid | None:
        """The shadow map (:class:`~slamstop.slam.grid.OccupancyGrid`) as of the latest step
        (``None`` before it). Read only: bringing the map up to date between steps would make
        the next record depend on when the map was asked for."""
        if self.core is None or not self.core.records:
            return None
        return self.core.grid


def _seconds(t_ns: int) -> float:
    """Integer nanoseconds as seconds, rounded as the bag reader rounds them (to float, then / 1e9)."""
    return float(t_ns) / _NS


def _ns(stamp: float | int, what: str) -> int:
    """A stamp as integer nanoseconds: an integer is nanoseconds already (``sec * 10**9 +
    nanosec``, exact), anything else is seconds."""
    if isinstance(stamp, (int, np.integer)) and not isinstance(stamp, bool):
        return int(stamp)
    try:
        t = float(stamp)
    except (TypeError, ValueError):
        raise SlamstopError(f"{what} stamp must be a number of seconds, got {stamp!r}") from None
    if not math.isfinite(t):
        raise SlamstopError(f"{what} stamp must be finite, got {t}")
    return round(t * _NS)


class Inbox:
    """The node's messages queued by the middleware's callbacks (from any thread) and handed to
    a :class:`MonitorLogic` in arrival order by one worker thread, so a slow step (a loop
    closure, numba compiling at the first scans) never blocks the callbacks and the
    middleware's own queues do not overflow.

    ``scan``, ``odometry``, ``goal`` and ``timer`` take the arguments of the logic's ``on_*``
    methods. Beyond ``maxsize`` waiting messages the oldest is dropped (counted as
    ``dropped_inbox_full`` and logged by the worker). :meth:`close` stops the worker after the
    queue is empty (or at once with ``drain=False``).
    """

    def __init__(self, logic: MonitorLogic, maxsize: int = 20000) -> None:
        self.logic = logic
        self.maxsize = int(maxsize)
        self._queue: deque[tuple[Callable[..., None], tuple[Any, ...], dict[str, Any]]] = deque()
        self._cv = threading.Condition()
        self._closing = False
        self._busy = False
        self.dropped = 0
        self._reported = 0
        self._thread = threading.Thread(target=self._run, name="slamstop-monitor", daemon=True)
        self._thread.start()

    def scan(self, *args: Any, **kw: Any) -> None:
        self._put(self.logic.on_scan, args, kw)

    def odometry(self, *args: Any) -> None:
        self._put(self.logic.on_odometry, args, {})

    def goal(self, *args: Any, **kw: Any) -> None:
        self._put(self.logic.on_goal, args, kw)

    def timer(self, now: float) -> None:
        self._put(self.logic.on_timer, (now,), {})

    def call(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` on the worker, in turn (e.g. publishing the map: the logic is not shared)."""
        self._put(fn, (), {})

    def _put(self, fn: Callable[..., None], args: tuple[Any, ...], kw: dict[str, Any]) -> None:
        with self._cv:
            if self._closing:
                return
            if len(self._queue) >= self.maxsize:
                self._queue.popleft()
                self.dropped += 1
            self._queue.append((fn, args, kw))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._queue and not self._closing:
                    self._cv.wait()
                if not self._queue:
                    return
                fn, args, kw = self._queue.popleft()
                self._busy = True
                lost = self.dropped - self._reported
                self._reported = self.dropped
            try:
                for _ in range(lost):
                    self.logic._drop("inbox_full", f"{self.maxsize} messages waiting: the oldest dropped")
                fn(*args, **kw)  # the logic's on_* methods never raise
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Wait until every queued message is handled; False on ``timeout``."""
        with self._cv:
            return self._cv.wait_for(lambda: not self._queue and not self._busy, timeout)

    def close(self, drain: bool = True, timeout: float | None = 30.0) -> None:
        """Stop the worker: after the queued messages (``drain``) or at once."""
        with self._cv:
            if not drain:
                self._queue.clear()
            self._closing = True
            self._cv.notify_all()
        self._thread.join(timeout)


class GoalTracker:
    """Goal events from an action's goal status messages (ROS 2 ``action_msgs/GoalStatusArray``
    on ``<action>/_action/status``, ROS 1 ``actionlib_msgs/GoalStatusArray`` on
    ``<action>/status``): :meth:`update` with one goal's id and status says ``"new"`` the first
    time a goal is seen active, ``"done"`` when it first reaches a terminal status (reached,
    cancelled, aborted: the explorer moves on either way), else ``None``.

    Args:
        active: the status codes of a goal being pursued.
        terminal: the status codes of a finished goal.
        keep: ids remembered at most (the oldest forgotten beyond).
    """

    def __init__(self, active: Sequence[int], terminal: Sequence[int], keep: int = 1000) -> None:
        self.active = frozenset(int(v) for v in active)
        self.terminal = frozenset(int(v) for v in terminal)
        self.keep = int(keep)
        self._seen: dict[bytes | str, int] = {}

    @classmethod
    def ros2(cls) -> GoalTracker:
        """ROS 2 ``action_msgs/GoalStatus``: accepted 1, executing 2, canceling 3 (active);
        succeeded 4, canceled 5, aborted 6 (terminal)."""
        return cls(active=(1, 2, 3), terminal=(4, 5, 6))

    @classmethod
    def ros1(cls) -> GoalTracker:
        """ROS 1 ``actionlib_msgs/GoalStatus``: pending 0, active 1, preempting 6, recalling 7
        (active); preempted 2, succeeded 3, aborted 4, rejected 5, recalled 8, lost 9 (terminal)."""
        return cls(active=(0, 1, 6, 7), terminal=(2, 3, 4, 5, 8, 9))

    def update(self, goal_id: bytes | str, status: int) -> str | None:
        """The event of one status entry: ``"new"``, ``"done"`` or ``None``."""
        s = int(status)
        before = self._seen.get(goal_id)
        if s not in self.active and s not in self.terminal:
            return None
        self._seen[goal_id] = s
        if len(self._seen) > self.keep:
            del self._seen[next(iter(self._seen))]
        if s in self.terminal:
            return "done" if before is None or before not in self.terminal else None
        return "new" if before is None else None

