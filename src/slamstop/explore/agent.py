"""The active graph-SLAM agent: robot -> SLAM -> plan -> drive, one StepRecord per step.

One **active-SLAM step** = one goal chosen and driven to. :class:`ActiveSlamAgent` is the loop;
each job is a part that can be used and tested on its own:

* :class:`~slamstop.explore.mapper.Mapper`: graph SLAM, the occupancy grid kept in step with
  the graph (rebuilt from all node scans when an optimisation moved a node by more than a
  cell), the map view and the pose estimate; takes a scan when one is due and would make a
  node (so every scan becomes a node);
* :class:`~slamstop.explore.planner.Planner`: costmap, Dijkstra, frontier goals (skipping
  blacklisted ones), revisit goals once no frontier is left, the relaxed-safety-margin retry
  (a :class:`~slamstop.explore.planner.Plan`), and the choice among the ``max_candidates``
  cheapest by the D-optimality of their hypothetical graphs (one factorisation);
* :class:`~slamstop.explore.driver.Driver`: pure pursuit to the goal until it is reached, the
  frontier is seen, the path is blocked and no new path exists, no progress is made, the step
  times out or the robot collides; every motion goes through the safety stop of
  :class:`~slamstop.explore.driver.Motion` (never nearer than the margin to a mapped
  obstacle, and never nearer at all once inside it);
* :class:`~slamstop.explore.recovery.Recovery`: back up after a collision, escape from a
  lethal cell, turn on the spot when there is nothing to go to;
* :class:`~slamstop.explore.emitter.Emitter`: the step's
  :class:`~slamstop.stopping.StepRecord`, kept and fed to the stopping monitor.

Failed goals are blacklisted. The agent talks to the robot through :class:`RobotInterface`
only; it never sees the truth. Ground truth reaches the records through ``truth_fn`` (called
with the agent, its result is stored in the record's ``truth`` and never read back).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..slam import GraphSlam, OccupancyGrid, SlamConfig
from ..stopping import Monitor, StepRecord
from .config import ExploreConfig
from .driver import Driver, Motion
from .emitter import Emitter
from .frontiers import Blacklist
from .mapper import Mapper
from .maps import MapView
from .planner import Plan, Planner, cell_of
from .recovery import Recovery
from .robot import RobotInterface

__all__ = ["RobotInterface", "ActiveSlamAgent", "StepOutcome"]


@dataclass(frozen=True)
class StepOutcome:
    """How one step went.

    ``kind``: ``frontier``, ``revisit`` or ``recovery``; ``status``: ``reached``,
    ``explored``, ``unexplored`` (reached, but the frontier is still there), ``blocked``,
    ``no_progress``, ``timeout``, ``collision``, ``time_limit``, or for recoveries ``turned``
    and ``escaped``; ``goal``: the goal (x, y) in the map frame; ``utility``: U of the chosen
    candidate's hypothetical graph; ``candidates``: how many were scored; ``safety_margin``:
    the margin (m) the step planned and drove with (0 when no frontier was reachable with
    the configured one, see :meth:`ActiveSlamAgent.step`).
    """

    kind: str
    status: str
    goal: tuple[float, float] | None
    start_time: float
    end_time: float
    utility: float | None
    candidates: int
    safety_margin: float | None = None


_FAILED = ("blocked", "no_progress", "timeout", "collision")


class ActiveSlamAgent:
    """Explores with a robot through active graph SLAM.

    Args:
        robot: a :class:`RobotInterface`.
        config: explorer settings.
        slam_config: settings of the SLAM front end (:class:`slamstop.slam.SlamConfig`).
        monitor: optional stopping monitor, updated with every record.
        truth_fn: optional ``f(agent) -> mapping`` of ground-truth metrics for each record.
        grid_resolution: occupancy grid cell size (m).
        beam_step: every ``beam_step``-th beam goes into the occupancy grid (SLAM matching
            uses all of them).

    Attributes:
        mapper, planner, motion, driver, recovery, emitter: the parts (see the module docstring).
        outcomes: the :class:`StepOutcome` of every step.
    """

    def __init__(self, robot: RobotInterface, config: ExploreConfig | None = None,
                 slam_config: SlamConfig | None = None, *, monitor: Monitor | None = None,
                 truth_fn: Callable[[ActiveSlamAgent], Mapping[str, Any]] | None = None,
                 grid_resolution: float = 0.05, beam_step: int = 3) -> None:
        if not isinstance(robot, RobotInterface):
            raise ConfigError("robot must implement RobotInterface (time, dt, angles, max_range, "
                              "scan_due, step, scan)")
        if isinstance(beam_step, bool) or not isinstance(beam_step, int) or beam_step < 1:
            raise ConfigError(f"beam_step must be an integer >= 1, got {beam_step!r}")
        self.robot = robot
        self.cfg = config or ExploreConfig()
        self.truth_fn = truth_fn
        self.beam_step = beam_step
        self.outcomes: list[StepOutcome] = []
        self.mapper = Mapper(robot, slam_config, grid_resolution=grid_resolution, beam_step=beam_step,
                             occupied_above=self.cfg.occupied_above, redraw=self.cfg.map_redraw)
        self.planner = Planner(self.mapper.slam, self.cfg, fov=self.mapper.fov, max_range=self.mapper.max_range)
        self.motion = Motion(robot, self.mapper, self.cfg)
        self.recovery = Recovery(self.motion, self.cfg)
        self.driver = Driver(self.motion, self.cfg, on_collision=self.recovery.backup)
        self.emitter = Emitter(self.mapper, min_frontier_cells=self.cfg.min_frontier_cells, monitor=monitor,
                               truth=self._truth)

    # ------------------------------------------------------------------ the loop
    def exploit(self) -> None:
        """From the next step on, only revisit old nodes (active loop closing), never explore
        frontiers: the "stop or switch" mode's second phase."""
        self.planner.exploit = True

    @property
    def exploiting(self) -> bool:
        """True once :meth:`exploit` was called."""
        return self.planner.exploit

    def run(self, max_time: float, *, stop_when_done: bool = False,
            progress: Callable[[ActiveSlamAgent], None] | None = None,
            should_stop: Callable[[ActiveSlamAgent], bool] | None = None) -> list[StepRecord]:
        """Steps until ``max_time`` seconds of robot time, or the monitor is done (if
        ``stop_when_done``), or ``should_stop(agent)`` says so after a step."""
        if not (isinstance(max_time, (int, float)) and max_time > 0 and math.isfinite(max_time)):
            raise ConfigError(f"max_time must be a positive number of seconds, got {max_time!r}")
        self.motion.deadline = float(max_time)
        while not self.motion.time_up():
            self.step()
            if progress is not None:
                progress(self)
            if stop_when_done and self.monitor is not None and self.monitor.done:
                break
            if should_stop is not None and should_stop(self):
                break
        return self.records

    def step(self) -> StepRecord:
        """Choose one goal, drive to it and emit the step's record.

        If no frontier is reachable keeping the safety margin but one is without it, the step
        plans and drives with ``safety_margin = 0`` (``StepOutcome.safety_margin``). With
        nothing to go to the robot escapes from a lethal cell or turns on the spot; after two
        steps in a row without motion it turns on the spot, so that time passes and the laser
        sees around.
        """
        t0 = self.time
        if len(self.outcomes) >= 2 and all(o.end_time <= o.start_time for o in self.outcomes[-2:]):
            return self._finish(StepOutcome("recovery", self.recovery.turn(), None, t0, self.time, None, 0), None)
        view = self.mapper.refresh()
        pose = self.mapper.pose_estimate()
        start = cell_of(view, pose)
        if not view.inside(np.array(start))[0]:
            raise ConfigError("the robot is outside its own map")  # cannot happen: scans grow it
        plan = self.planner.plan(view, start, pose, step=len(self.records))
        self.motion.config = plan.config
        if not plan.targets:
            return self._finish(self._recover(view, plan, start, pose, t0), None)
        choice = self.planner.choose(plan, view, pose)
        status = self.driver.drive(choice.path_xy, choice.frontier)
        if status in _FAILED or status == "unexplored":
            self.planner.blacklist.add(choice.goal)
        outcome = StepOutcome(plan.kind, status, choice.goal, t0, self.time, choice.utility, choice.candidates,
                              plan.config.safety_margin)
        return self._finish(outcome, choice.utility)

    def _recover(self, view: MapView, plan: Plan, start: tuple[int, int], pose: np.ndarray,
                 t0: float) -> StepOutcome:
        """Nothing to go to: escape if the robot stands in a lethal cell, else turn."""
        if not math.isfinite(plan.costmap.cost[start]):
            escaped = self.recovery.escape(view, plan.costmap, start, pose)
            if escaped is not None:
                return StepOutcome("recovery", escaped[0], escaped[1], t0, self.time, None, 0)
        return StepOutcome("recovery", self.recovery.turn(), None, t0, self.time, None, 0)

    def _finish(self, outcome: StepOutcome, utility: float | None) -> StepRecord:
        self.outcomes.append(outcome)
        return self.emitter.emit(utility)

    def _truth(self) -> Mapping[str, Any] | None:
        return None if self.truth_fn is None else self.truth_fn(self)

    # ------------------------------------------------------------------ state (from the parts)
    @property
    def time(self) -> float:
        """The robot's time (s)."""
        return float(self.robot.time)

    @property
    def slam(self) -> GraphSlam:
        return self.mapper.slam

    @property
    def grid(self) -> OccupancyGrid:
        return self.mapper.grid

    @property
    def view(self) -> MapView:
        return self.mapper.view

    @property
    def odom(self) -> np.ndarray:
        return self.mapper.odom

    @property
    def max_range(self) -> float:
        return self.mapper.max_range

    @property
    def fov(self) -> float:
        return self.mapper.fov

    @property
    def scan_times(self) -> list[float]:
        return self.mapper.scan_times

    @property
    def scan_odometry(self) -> list[np.ndarray]:
        return self.mapper.scan_odometry

    @property
    def slam_seconds(self) -> float:
        """Wall-clock seconds spent in the SLAM front end (``GraphSlam.add_scan``), for profiling."""
        return self.mapper.slam_seconds

    @property
    def blacklist(self) -> Blacklist:
        return self.planner.blacklist

    @property
    def collisions(self) -> int:
        """Collisions while driving (not during back-ups)."""
        return self.motion.collisions

    @property
    def records(self) -> list[StepRecord]:
        return self.emitter.records

    @property
    def monitor(self) -> Monitor | None:
        return self.emitter.monitor

    @monitor.setter
    def monitor(self, monitor: Monitor | None) -> None:
        self.emitter.monitor = monitor

    def pose_estimate(self) -> np.ndarray:
        """The robot's pose in the map frame: last node's estimate ⊕ odometry since it."""
        return self.mapper.pose_estimate()

    def node_trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Times and current pose estimates of every scan (every scan is a node)."""
        return self.mapper.node_trajectory()
