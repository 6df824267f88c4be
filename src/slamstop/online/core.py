"""The streaming core: stamped scans and odometry in, SLAM, step cutting, records and verdicts out.

:class:`OnlineSlam` is fed one message at a time (:meth:`OnlineSlam.add_scan`, optionally
:meth:`OnlineSlam.add_odometry`, and goal events), runs :class:`~slamstop.slam.GraphSlam`
incrementally, cuts steps by a :class:`StepRule`, builds one
:class:`~slamstop.stopping.StepRecord` per step (:func:`slamstop.slam.records.step_record`)
and feeds a :class:`~slamstop.stopping.Monitor`. The offline pipeline
(:func:`slamstop.slam.pipeline.run_slam`) runs its loop through this class, so the records of
a log fed message by message are those of ``slamstop slam`` by construction.

No middleware is imported here; a ROS node converts its messages and calls these methods.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import SlamstopError
from ..graph.se2 import compose
from ..io.bags import interpolate_se2
from ..io.carmen import MAX_TIME_JITTER_S
from ..slam.frontend import GraphSlam, SlamConfig
from ..slam.grid import OccupancyGrid
from ..slam.mapkeeper import MapKeeper
from ..slam.records import step_record
from ..stopping import Monitor, StepRecord, Trigger

__all__ = ["StepRule", "OnlineSlam", "STEP_RULES"]

#: the step rules: a step every ``value`` metres travelled, every ``value`` seconds, or at goal events
STEP_RULES = ("distance", "time", "goal")


@dataclass(frozen=True)
class StepRule:
    """When a step ends.

    * ``distance``: when the odometry travel reaches the next multiple of ``value`` m (the log
      pipeline's rule, ``stopping.step_distance``; default 5 m);
    * ``time``: at the first scan at or after the next multiple of ``value`` s since the first scan;
    * ``goal``: at every goal event (:meth:`OnlineSlam.goal_reached`, :meth:`OnlineSlam.new_goal`)
      after at least one scan since the previous step (``value`` unused).
    """

    kind: str = "distance"
    value: float = 5.0

    def __post_init__(self) -> None:
        if self.kind not in STEP_RULES:
            raise SlamstopError(f"step rule must be one of {', '.join(STEP_RULES)}, got {self.kind!r}")
        v = self.value
        if self.kind != "goal" and not (isinstance(v, (int, float)) and not isinstance(v, bool)
                                        and math.isfinite(v) and v > 0):
            unit = "step_distance" if self.kind == "distance" else "step_time"
            raise SlamstopError(f"{unit} must be a finite number > 0, got {v!r}")

    @classmethod
    def distance(cls, metres: float = 5.0) -> StepRule:
        return cls("distance", metres)

    @classmethod
    def time(cls, seconds: float) -> StepRule:
        return cls("time", seconds)

    @classmethod
    def goals(cls) -> StepRule:
        return cls("goal", 0.0)


def _stamp(stamp: float, what: str) -> float:
    try:
        t = float(stamp)
    except (TypeError, ValueError):
        raise SlamstopError(f"{what} stamp must be a number of seconds, got {stamp!r}") from None
    if not math.isfinite(t):
        raise SlamstopError(f"{what} stamp must be finite, got {t}")
    return t


def _pose(pose: object, what: str) -> np.ndarray:
    p = np.asarray(pose, dtype=float)
    if p.shape != (3,):
        raise SlamstopError(f"{what} must be a planar pose (x, y, yaw), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise SlamstopError(f"{what} must be finite, got {p.tolist()}")
    return p


class OnlineSlam:
    """Incremental graph SLAM with step records and a stopping monitor.

    Args:
        angles: the laser's beam angles (rad, increasing); every scan has this many ranges.
        config: the SLAM settings (as for a log: ``grid_resolution``, ``no_return_range`` and
            ``final_batch`` are read too).
        rule: the step rule (default: every 5 m travelled).
        stop: the stop criterion's spec (``"gamma:threshold=2,window=3"``), or ``None``.
        criteria: further criteria specs, monitored and reported.
        laser_mount: the laser's pose in the frame of the poses given to :meth:`add_odometry`
            (``(x, y, yaw)``); poses interpolated from that buffer are composed with it. Poses
            given to :meth:`add_scan` directly are the laser's already.

    Attributes:
        slam, grid, keeper: the SLAM front end, its occupancy grid and the grid's keeper.
        records: the step records so far.
        monitor: the monitor of ``stop`` and ``criteria`` (``None`` without criteria).
        new_triggers: the triggers that fired at the latest record.
        n_scans: scans processed.
    """

    def __init__(self, angles: np.ndarray, config: SlamConfig | None = None, *, rule: StepRule | None = None,
                 stop: str | None = None, criteria: Sequence[str] = (),
                 laser_mount: Sequence[float] | None = None) -> None:
        self.config = config or SlamConfig()
        self.rule = rule or StepRule()
        self.slam = GraphSlam(np.asarray(angles, dtype=float), self.config)
        self.grid = OccupancyGrid(resolution=self.config.grid_resolution)
        # lazy rebuilds (only when a record or the output needs the grid), skipped when no node
        # moved by more than half a cell (rotations by the distance they move the longest beam
        # end): the grid of a record is within half a cell of a rebuild from its estimate
        self.keeper = MapKeeper(self.slam, self.grid, no_return_range=self.config.no_return_range, tolerance=0.5,
                                rotation_arm=None, lazy=True)
        specs = [s.strip() for s in criteria]
        self.stop = None if stop is None else stop.strip()
        if self.stop is not None and self.stop not in specs:
            specs.insert(0, self.stop)
        self.monitor: Monitor | None = Monitor(specs) if specs else None
        self.mount = None if laser_mount is None else _pose(laser_mount, "laser_mount")
        self.records: list[StepRecord] = []
        self.new_triggers: list[Trigger] = []
        self.n_scans = 0
        self.t_first: float | None = None
        self.t_latest = -math.inf
        self._next = self.rule.value           # the next distance or elapsed time that ends a step
        self._scans_since_step = 0
        self._odom_t: list[float] = []
        self._odom_p: list[np.ndarray] = []

    # ------------------------------------------------------------------ input
    @property
    def n_beams(self) -> int:
        return int(len(self.slam.angles))

    def add_odometry(self, stamp: float, pose: Sequence[float]) -> None:
        """Buffer one odometry pose (for :meth:`odometry_at`); stamps must not go back."""
        t = _stamp(stamp, "odometry")
        p = _pose(pose, "odometry pose")
        if self._odom_t and t < self._odom_t[-1]:
            raise SlamstopError(f"odometry stamp {t:.6f} goes back {self._odom_t[-1] - t:.3f} s "
                                f"(latest {self._odom_t[-1]:.6f})")
        self._odom_t.append(t)
        self._odom_p.append(p)
        if len(self._odom_t) > 4096:  # keep a window: scans come at most a few seconds late
            del self._odom_t[:2048], self._odom_p[:2048]

    def odometry_covers(self, stamp: float) -> bool:
        """True when buffered odometry reaches ``stamp`` (so :meth:`odometry_at` interpolates)."""
        return bool(self._odom_t) and self._odom_t[-1] >= stamp

    def odometry_at(self, stamp: float) -> np.ndarray:
        """The laser's odometry pose at ``stamp``: the buffered poses interpolated as tf2 does
        (held at the ends), composed with ``laser_mount``."""
        if not self._odom_t:
            raise SlamstopError("no odometry received yet")
        t = _stamp(stamp, "scan")
        p = interpolate_se2(np.asarray(self._odom_t), np.asarray(self._odom_p), np.asarray([t]))[0]
        return p if self.mount is None else compose(p, self.mount)

    def add_scan(self, stamp: float, ranges: Sequence[float] | np.ndarray, hits: Sequence[bool] | np.ndarray | None,
                 odometry: Sequence[float] | np.ndarray | None = None) -> StepRecord | None:
        """Process one scan; return the step record when this scan ends a step.

        Args:
            stamp: the scan's time (s, any epoch); may go back by up to 1 s (clock jitter;
                record times never go back), more is refused.
            ranges: one range per beam (m, finite, >= 0; no-return beams clipped to the range
                limit, invalid ones 0, as the log readers give them).
            hits: True where a beam has a return (``None``: all of them).
            odometry: the laser's odometry pose at ``stamp``; ``None``: :meth:`odometry_at`.

        Raises SlamstopError (nothing changed) on bad input.
        """
        t = _stamp(stamp, "scan")
        if t < self.t_latest - MAX_TIME_JITTER_S:
            raise SlamstopError(f"scan stamp {t:.6f} goes back {self.t_latest - t:.3f} s "
                                f"(latest {self.t_latest:.6f}; at most {MAX_TIME_JITTER_S:g} s allowed)")
        r = np.asarray(ranges, dtype=float).reshape(-1)
        if len(r) != self.n_beams:
            raise SlamstopError(f"scan at {t:.6f} has {len(r)} ranges, the laser has {self.n_beams} beams")
        if not np.all(np.isfinite(r)) or np.any(r < 0):
            raise SlamstopError(f"scan at {t:.6f}: ranges must be finite and >= 0 "
                                "(clip no-return readings to the range limit, set invalid ones to 0)")
        h = None if hits is None else np.asarray(hits, dtype=bool).reshape(-1)
        if h is not None and len(h) != len(r):
            raise SlamstopError(f"scan at {t:.6f} has {len(h)} hit flags for {len(r)} ranges")
        odom = self.odometry_at(t) if odometry is None else _pose(odometry, "scan odometry")
        if self.t_first is None:
            self.t_first = t
        self.t_latest = max(self.t_latest, t)
        self.slam.add_scan(odom, r, h, t)
        self.n_scans += 1
        self._scans_since_step += 1
        rule = self.rule
        if rule.kind == "distance" and self.slam.distance >= self._next:
            rec = self._step(t)
            while self._next <= self.slam.distance:
                self._next += rule.value
            return rec
        if rule.kind == "time" and t - self.t_first >= self._next:
            rec = self._step(t)
            while self._next <= t - self.t_first:
                self._next += rule.value
            return rec
        return None

    def goal_reached(self, stamp: float) -> StepRecord | None:
        """A goal was reached (or given up): ends a step under the ``goal`` rule."""
        return self._goal_event(stamp)

    def new_goal(self, stamp: float) -> StepRecord | None:
        """A new goal was sent: ends a step under the ``goal`` rule."""
        return self._goal_event(stamp)

    def _goal_event(self, stamp: float) -> StepRecord | None:
        t = _stamp(stamp, "goal event")
        if self.rule.kind != "goal" or self._scans_since_step == 0:
            return None  # not the rule, or nothing new since the last step (one step per goal leg)
        return self._step(max(t, self.t_latest - MAX_TIME_JITTER_S))

    # ------------------------------------------------------------------ output
    def _step(self, t: float) -> StepRecord:
        assert self.t_first is not None
        # record times never go back (logs keep sub-second clock jitter as logged; larger
        # backward steps are refused): a step's time is the latest scan time so far
        t_rec = max(t - self.t_first, self.records[-1].time_s if self.records else 0.0)
        rec = step_record(self.slam, self.keeper.update(), step=len(self.records), time_s=t_rec, decimals=6)
        self.records.append(rec)
        self._scans_since_step = 0
        self.new_triggers = [] if self.monitor is None else self.monitor.update(rec)
        return rec

    @property
    def stop_trigger(self) -> Trigger | None:
        """The stop criterion's trigger (``None`` without a stop criterion)."""
        if self.monitor is None or self.stop is None:
            return None
        return self.monitor.trigger(self.stop)

    @property
    def stop_fired(self) -> bool:
        """True once the stop criterion has fired."""
        trig = self.stop_trigger
        return trig is not None and trig.fired

    def finish(self, batch: bool | None = None) -> OccupancyGrid:
        """The end of the run: the final optimisation (``config.final_batch`` unless ``batch``
        is given) and a rebuilt grid (returned). No record is cut."""
        self.slam.finish(batch=self.config.final_batch if batch is None else batch)
        return self.keeper.update(force=True)
