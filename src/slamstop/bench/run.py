"""One simulated exploration: RunConfig -> world -> Simulation -> ActiveSlamAgent, with truth.

* :class:`SimRobot` adapts :class:`slamstop.sim.Simulation` to
  :class:`slamstop.explore.RobotInterface` and remembers the true pose of every scan.
* :func:`run_exploration` runs one exploration from a :class:`~slamstop.config.RunConfig`
  (or a world name plus keyword overrides) and returns an :class:`ExplorationResult`; every
  step record carries ``truth``: ``coverage`` (fraction of the observable area known),
  ``ate_rmse_m`` / ``ate_max_m`` (node estimates vs truth in the start frame), ``collisions``,
  ``true_distance_m``, ``map_rmse_m`` / ``map_max_m`` (estimated obstacles vs true ones).
* :func:`explore_to_dir` writes a run folder: ``config.yaml`` first (the complete RunConfig:
  ``slamstop explore --config DIR/config.yaml`` repeats the run bit for bit), ``steps.jsonl``
  (flushed every step while the run goes), then :func:`write_exploration`: ``graph.g2o``,
  ``map.yaml``/``map.pgm``, ``trajectory.tum`` (estimate), ``truth.tum`` (truth in the start
  frame; ``run.json`` has the start pose in the world frame), ``run.json`` and ``figures/``.
  The folder is whole or absent (:func:`slamstop.io.atomic.staged_dir`; a non-empty one is
  refused unless ``overwrite``; an interrupted run is kept partial-marked, docs/reliability.md).
* :class:`SimBagRecorder` records a run as a ROS 2 MCAP bag while it goes (``bag=`` of
  :func:`run_exploration` / :func:`explore_to_dir`; ``slamstop explore --bag``).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import RunConfig, SimConfig, dump_config
from ..errors import ConfigError
from ..explore import ActiveSlamAgent, ExploreConfig
from ..io.atomic import output_dir, save_figure, write_text_atomic
from ..sim import DiffDriveRobot, Laser, OdometryNoise, Simulation, World, load_world
from ..slam import SlamConfig
from ..stopping import Monitor, StepRecord
from .metrics import ate_rmse, coverage, false_closures, map_error, to_start_frame

if TYPE_CHECKING:
    from ..io.mcap_writer import McapBagWriter

__all__ = ["SimRobot", "SimBagRecorder", "ExplorationResult", "RunSummary", "run_exploration", "write_exploration",
           "explore_into", "explore_to_dir", "make_simulation", "as_run_config"]

WorldArg = RunConfig | World | str | os.PathLike[str]


class SimBagRecorder:
    """Records a simulated run into a ROS 2 bag while it goes (``slamstop explore --bag``).

    Topics (frames ``world``, ``odom``, ``base_link``, ``laser``, ``truth``):

    * ``/odom`` (``nav_msgs/msg/Odometry``, ``odom -> base_link``) and ``/tf`` (``odom ->
      base_link`` and ``world -> truth``) after every control step, and at time 0. The odometry
      is the composition of the robot's odometry increments from zero, as the explorer's
      mapper composes them (bit for bit).
    * ``/truth`` (``geometry_msgs/msg/PoseStamped`` in ``world``): the true pose (not an
      Odometry, so ``/odom`` stays the bag's only odometry topic).
    * ``/tf_static``: ``base_link -> laser`` (the simulated laser is at the robot's centre)
      and ``world -> odom`` (the true start pose: odometry and truth in one picture).
    * ``/scan`` (``sensor_msgs/msg/LaserScan``) every ``sim.scan_period``: each scan the
      explorer takes (the same ranges), and where it took none, one cast by the recorder with
      its own generator ``rng``, so the run itself is unchanged by recording.

    Stamps are the simulated time (s since the start). Hooks: :meth:`fill` before each control
    step and at the end, :meth:`moved` after each step, :meth:`scanned` after each scan.
    """

    def __init__(self, writer: McapBagWriter, sim: Simulation, rng: np.random.Generator) -> None:
        from ..io.mcap_writer import stamp_ns

        self.writer = writer
        self.sim = sim
        self.rng = rng
        self._stamp = stamp_ns
        self.odom = np.zeros(3)
        self.n_scans = 0
        self._last_scan_step: int | None = None
        writer.transforms("/tf_static", stamp_ns(sim.time), [("base_link", "laser", (0.0, 0.0, 0.0)),
                                                             ("world", "odom", tuple(sim.pose))])
        self.moved(np.zeros(3))

    def moved(self, increment: np.ndarray) -> None:
        """After a control step with odometry ``increment`` (at time 0: zero)."""
        from ..graph.se2 import compose_one

        sim, w = self.sim, self.writer
        if sim.steps:
            self.odom = compose_one(self.odom, increment)
        t = self._stamp(sim.time)
        truth = sim.pose
        w.odometry("/odom", t, "odom", "base_link", self.odom, twist=np.asarray(increment, float) / sim.dt)
        w.transforms("/tf", t, [("odom", "base_link", self.odom), ("world", "truth", truth)])
        w.pose_stamped("/truth", t, "world", truth)

    def scanned(self, ranges: np.ndarray) -> None:
        """After the robot took a scan (``ranges``) at the current time."""
        laser = self.sim.laser
        self.writer.laser_scan("/scan", self._stamp(self.sim.time), "laser", ranges, angle_min=laser.angle_min,
                               angle_increment=laser.angle_increment, angle_max=laser.angle_max, range_min=0.0,
                               range_max=laser.max_range, scan_time=self.sim.scan_period)
        self._last_scan_step = self.sim.steps
        self.n_scans += 1

    def fill(self) -> None:
        """A scan of the recorder's own at the current time if one is due and the robot took none."""
        sim = self.sim
        if self._last_scan_step == sim.steps:
            return
        if self._last_scan_step is None or (sim.steps - self._last_scan_step) * sim.dt >= sim.scan_period - 1e-9:
            self.scanned(sim.laser.scan(sim.world, sim.pose, self.rng))


class SimRobot:
    """A :class:`~slamstop.sim.Simulation` seen through :class:`~slamstop.explore.RobotInterface`
    (with a :class:`SimBagRecorder`, everything it senses is recorded)."""

    def __init__(self, sim: Simulation, recorder: SimBagRecorder | None = None) -> None:
        self.sim = sim
        self.recorder = recorder
        self.scan_truth: list[np.ndarray] = []

    @property
    def time(self) -> float:
        return self.sim.time

    @property
    def dt(self) -> float:
        return self.sim.dt

    @property
    def angles(self) -> np.ndarray:
        return self.sim.laser.angles

    @property
    def max_range(self) -> float:
        return self.sim.laser.max_range

    @property
    def scan_due(self) -> bool:
        return self.sim.scan_due

    def step(self, v: float, w: float) -> tuple[np.ndarray, bool]:
        if self.recorder is not None:
            self.recorder.fill()
        s = self.sim.step(v, w)
        if self.recorder is not None:
            self.recorder.moved(s.odometry)
        return s.odometry, s.collided

    def scan(self) -> np.ndarray:
        self.scan_truth.append(self.sim.pose)
        ranges = self.sim.scan()
        if self.recorder is not None:
            self.recorder.scanned(ranges)
        return ranges


@dataclass(frozen=True)
class RunSummary:
    """What one exploration came to (``run.json``'s ``summary``, a row of ``bench.json``)."""

    world: str
    seed: int
    steps: int
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float
    nodes: int
    edges: int
    loop_closures: int
    collisions: int
    #: the ``truth`` of the last step record (simulation only)
    truth: dict[str, Any] | None = None
    #: accepted loop closures that are false against the simulator's truth (relative-pose
    #: error above 0.2 m or 3 degrees, :func:`slamstop.bench.metrics.false_closures`)
    false_closures: int | None = None
    #: the run folder, when the run was written to one
    out_dir: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class ExplorationResult:
    """What :func:`run_exploration` returns."""

    world: World
    sim: Simulation
    robot: SimRobot
    agent: ActiveSlamAgent
    config: RunConfig
    wall_time_s: float = 0.0
    records: list[StepRecord] = field(default_factory=list)

    @property
    def seed(self) -> int:
        return self.config.sim.seed

    @property
    def sim_time_s(self) -> float:
        return self.sim.time

    @property
    def real_time_factor(self) -> float:
        return self.sim.time / self.wall_time_s if self.wall_time_s > 0 else math.inf

    @property
    def start_pose(self) -> np.ndarray:
        """The true pose of the first scan in the world frame (the origin of the estimate)."""
        return np.asarray(self.robot.scan_truth[0] if self.robot.scan_truth else self.world.start, dtype=float)

    def truth(self) -> dict[str, Any]:
        """Ground-truth metrics of the current state."""
        return truth_metrics(self.world, self.sim, self.robot, self.agent)

    def summary(self, out_dir: str | None = None) -> RunSummary:
        last = self.records[-1] if self.records else None
        g = self.agent.slam.graph
        return RunSummary(
            world=self.world.name, seed=self.seed, steps=len(self.records), sim_time_s=round(self.sim.time, 3),
            wall_time_s=round(self.wall_time_s, 3), real_time_factor=round(self.real_time_factor, 2),
            nodes=g.n_nodes, edges=g.n_edges, loop_closures=g.n_loop_closures, collisions=self.sim.collisions,
            truth=None if last is None else last.truth, out_dir=out_dir,
            false_closures=false_closures(g, np.asarray(self.robot.scan_truth).reshape(-1, 3)[: g.n_nodes]),
        )


def truth_metrics(world: World, sim: Simulation, robot: SimRobot, agent: ActiveSlamAgent) -> dict[str, Any]:
    """The ``truth`` of a step record (the first scan is taken at the true start pose)."""
    start = np.asarray(robot.scan_truth[0]) if robot.scan_truth else np.asarray(world.start)
    cov = coverage(world, agent.grid, start, max_range=sim.laser.max_range, robot_radius=sim.robot.radius)
    est = agent.slam.graph.poses
    tru = to_start_frame(start, np.asarray(robot.scan_truth)[: len(est)])
    rmse, amax = ate_rmse(est, tru)
    m_rmse, m_max, _ = map_error(world, agent.grid, start)
    return {"coverage": cov, "ate_rmse_m": rmse, "ate_max_m": amax, "collisions": sim.collisions,
            "true_distance_m": sim.distance, "map_rmse_m": m_rmse, "map_max_m": m_max,
            "false_closures": false_closures(agent.slam.graph, tru)}


def make_simulation(world: World, sim: SimConfig) -> Simulation:
    """The simulation ``sim`` describes, in ``world``, with its one generator seeded by ``sim.seed``."""
    return Simulation(
        world,
        robot=DiffDriveRobot(sim.robot_radius, sim.robot_max_v, sim.robot_max_w),
        laser=Laser(sim.laser_fov_deg, sim.laser_beams, sim.laser_max_range, sim.laser_noise_std),
        odometry_noise=OdometryNoise(*sim.odometry_noise),
        dt=sim.dt, scan_period=sim.scan_period, rng=np.random.default_rng(sim.seed),
    )


def as_run_config(world: WorldArg = "bookstore", *, seed: int | None = None, max_time: float | None = None,
                  config: ExploreConfig | None = None, slam_config: SlamConfig | None = None,
                  criteria: Sequence[str] | None = None, stop: str | None = None,
                  stop_when_done: bool | None = None) -> tuple[RunConfig, World | None]:
    """The RunConfig of a run given as a RunConfig, a World or a world name, with keyword
    overrides (``None``: keep); and the World object when one was given."""
    base = world if isinstance(world, RunConfig) else RunConfig()
    world_obj = world if isinstance(world, World) else None
    values: dict[str, Any] = {}
    if not isinstance(world, RunConfig):
        values["sim.world"] = world.name if isinstance(world, World) else os.fspath(world)
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {seed!r}")
        values["sim.seed"] = int(seed)
    if max_time is not None:
        values["sim.max_time"] = max_time
    if criteria is not None:
        values["stopping.criteria"] = list(criteria)
    if stop is not None:
        values["stopping.stop"] = stop
    if stop_when_done is not None:
        values["stopping.stop_when_done"] = stop_when_done
    run = base.with_values(values) if values else base
    if config is not None or slam_config is not None:
        run = run.replace(explore=config or run.explore, slam=slam_config or run.slam)
    return run, world_obj


def _prepare(run: RunConfig, world: World | None) -> tuple[World, Monitor | None]:
    """Load the world and build the monitor (so bad input fails before anything runs)."""
    w = world if world is not None else load_world(run.sim.world, run.sim.seed, close_gaps=run.sim.close_gaps)
    specs = run.stopping.monitored()
    return w, (Monitor(list(specs)) if specs else None)


def run_exploration(
    world: WorldArg = "bookstore",
    *,
    seed: int | None = None,
    max_time: float | None = None,
    config: ExploreConfig | None = None,
    slam_config: SlamConfig | None = None,
    criteria: Sequence[str] | None = None,
    stop: str | None = None,
    stop_when_done: bool | None = None,
    truth_every_step: bool = True,
    on_step: Callable[[ExplorationResult, StepRecord], None] | None = None,
    bag: str | os.PathLike[str] | None = None,
) -> ExplorationResult:
    """Explore for ``sim.max_time`` simulated seconds (or until ``stopping`` ends the run).

    ``world`` is a :class:`~slamstop.config.RunConfig`, or a World / preset name / map YAML
    with the defaults; the keywords override single fields (``seed`` -> ``sim.seed``,
    ``max_time`` -> ``sim.max_time``, ``config`` -> ``explore``, ``slam_config`` -> ``slam``,
    ``criteria`` / ``stop`` / ``stop_when_done`` -> ``stopping``). The same configuration gives
    the same run bit for bit. Criteria are monitored online (``result.agent.monitor``); with
    ``stopping.stop_when_done`` the run ends once every criterion has fired, and it ends when
    ``stopping.stop`` fires. ``on_step(result, record)`` is called after every step. With
    ``bag`` (a ``.mcap`` file), the run is recorded into it as it goes (:class:`SimBagRecorder`;
    the file appears when the run ends, complete).
    """
    run, world_obj = as_run_config(world, seed=seed, max_time=max_time, config=config, slam_config=slam_config,
                                   criteria=criteria, stop=stop, stop_when_done=stop_when_done)
    w, monitor = _prepare(run, world_obj)
    writer = _bag_writer(bag)
    return _explore_recorded(run, w, monitor, writer, truth_every_step=truth_every_step, on_step=on_step)


def _bag_writer(bag: str | os.PathLike[str] | None) -> McapBagWriter | None:
    """The bag to record into (checked and opened before the run starts)."""
    if bag is None:
        return None
    from ..io.mcap_writer import McapBagWriter

    if Path(bag).suffix.lower() != ".mcap":
        raise ConfigError(f"the bag must be a .mcap file (a ROS 2 MCAP bag), got {os.fspath(bag)!r}")
    return McapBagWriter(bag)


def _explore_recorded(run: RunConfig, w: World, monitor: Monitor | None, writer: McapBagWriter | None,
                      **kwargs: Any) -> ExplorationResult:
    """:func:`_explore`, recording into ``writer`` (closed at the end; dropped on an error)."""
    if writer is None:
        return _explore(run, w, monitor, **kwargs)
    try:
        result = _explore(run, w, monitor, bag=writer, **kwargs)
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return result


def _explore(run: RunConfig, w: World, monitor: Monitor | None, *, truth_every_step: bool = True,
             on_step: Callable[[ExplorationResult, StepRecord], None] | None = None,
             bag: McapBagWriter | None = None) -> ExplorationResult:
    sim = make_simulation(w, run.sim)
    # the recorder's own scans draw from their own generator: recording changes nothing of the run
    recorder = None if bag is None else SimBagRecorder(bag, sim, np.random.default_rng([run.sim.seed, 0x626167]))
    robot = SimRobot(sim, recorder)
    stop = None if run.stopping.stop is None else run.stopping.stop.strip()

    def truth_fn(agent: ActiveSlamAgent) -> dict[str, Any]:
        return truth_metrics(w, sim, robot, agent)

    t0 = time.perf_counter()
    agent = ActiveSlamAgent(robot, run.explore, run.slam, monitor=monitor,
                            truth_fn=truth_fn if truth_every_step else None,
                            grid_resolution=run.slam.grid_resolution, beam_step=run.explore.map_beam_step)
    result = ExplorationResult(w, sim, robot, agent, run)

    switch = None if run.stopping.switch is None else run.stopping.switch.strip()

    def progress(a: ActiveSlamAgent) -> None:
        result.records = a.records
        result.wall_time_s = time.perf_counter() - t0
        if switch is not None and monitor is not None and not a.exploiting and monitor.trigger(switch).fired:
            a.exploit()  # stop or switch: from the next step on, active loop closing only
        if on_step is not None:
            on_step(result, a.records[-1])

    def should_stop(a: ActiveSlamAgent) -> bool:
        return stop is not None and monitor is not None and monitor.trigger(stop).fired

    agent.run(run.sim.max_time, progress=progress, stop_when_done=run.stopping.stop_when_done,
              should_stop=should_stop)
    if recorder is not None:
        recorder.fill()
    result.records = agent.records
    result.wall_time_s = time.perf_counter() - t0
    return result


def _save_figures(result: ExplorationResult, folder: Path) -> list[Path]:
    from matplotlib.figure import Figure

    from ..slam import save_graph_map
    from ..slam.plot import graph_map_title
    from .figures import plot_step_series

    folder.mkdir(parents=True, exist_ok=True)
    g = result.agent.slam.graph
    out = save_graph_map(folder / "map_graph.png", result.agent.grid, g,
                         title=graph_map_title(g, f"{result.world.name} seed {result.seed}"))
    fig = Figure(figsize=(8, 6))
    axes = fig.subplots(2, 1, sharex=True)
    plot_step_series(axes[0], result.records, "d_opt", label="U (graph D-opt)", colour="tab:blue")
    plot_step_series(axes[1], result.records, "known_area_m2", label="known area (m²)", colour="tab:red")
    axes[0].set_xlabel("")
    return out + save_figure(fig, folder / "utility_area.png")


def write_exploration(result: ExplorationResult, out_dir: str | os.PathLike[str], *,
                      extra: Mapping[str, Any] | None = None, name: str | os.PathLike[str] | None = None
                      ) -> dict[str, Path]:
    """Write the run folder (all files but ``steps.jsonl``, which is written while running):
    ``config.yaml``, graph, map, trajectories, ``run.json`` (``"complete": true``), figures.
    ``name`` is the folder's name in ``run.json``'s summary (default ``out_dir``; a staged run
    is written elsewhere and renamed to ``name``)."""
    import json

    from ..graph import write_graph
    from ..io.tum import write_tum

    out = output_dir(out_dir)
    shown = str(Path(name)) if name is not None else str(out)
    agent = result.agent
    paths = {"graph": out / "graph.g2o", "map": out / "map.yaml", "trajectory": out / "trajectory.tum",
             "truth": out / "truth.tum", "run": out / "run.json", "config": out / "config.yaml"}
    write_text_atomic(paths["config"], dump_config(result.config))
    write_graph(agent.slam.graph, paths["graph"])
    if agent.grid.log_odds.size:
        agent.grid.save(paths["map"])
    t, est = agent.node_trajectory()
    write_tum(paths["trajectory"], t, est)
    tru = to_start_frame(result.start_pose, np.asarray(result.robot.scan_truth)[: len(est)])
    write_tum(paths["truth"], t, tru)
    run = {
        "world": result.world.name, "seed": result.seed,
        #: the start pose (x, y, theta) in the world (map) frame: trajectory.tum, truth.tum and
        #: the map are in the frame of this pose
        "start_pose_world": [float(v) for v in result.start_pose],
        "config": result.config.to_dict(),
        "wall_time_s": result.wall_time_s, "sim_time_s": result.sim_time_s,
        "real_time_factor": result.real_time_factor, "summary": result.summary(shown).to_dict(),
        "outcomes": [vars(o) for o in agent.outcomes],
        "triggers": None if agent.monitor is None else [t.to_dict() for t in agent.monitor.triggers],
    }
    if extra:
        run.update(extra)
    # figures before run.json: a folder whose run.json says complete has all its files
    figures = _save_figures(result, out / "figures")
    run["complete"] = True
    write_text_atomic(paths["run"], json.dumps(run, indent=2, default=float) + "\n")
    for p in figures:
        paths[p.stem] = p
    return paths


def explore_into(run: RunConfig, world: World, monitor: Monitor | None, folder: Path, *,
                 name: str | os.PathLike[str] | None = None,
                 progress: Callable[[ExplorationResult, StepRecord], None] | None = None,
                 bag: McapBagWriter | None = None) -> ExplorationResult:
    """Explore into ``folder`` (an existing, empty folder: a :func:`~slamstop.io.atomic.staged_dir`):
    ``config.yaml`` first, ``steps.jsonl`` as it goes, then :func:`write_exploration`
    (``name``: the folder's final name, for ``run.json``). ``bag`` is closed at the end."""
    from ..io.steplog import StepLogWriter

    try:
        write_text_atomic(folder / "config.yaml", dump_config(run))
    except BaseException:
        if bag is not None:
            bag.abort()
        raise
    with StepLogWriter(folder / "steps.jsonl") as log:
        def on_step(res: ExplorationResult, rec: StepRecord) -> None:
            log.write(rec)
            if progress is not None:
                progress(res, rec)

        result = _explore_recorded(run, world, monitor, bag, on_step=on_step)
    write_exploration(result, folder, name=name)
    return result


def explore_to_dir(world: WorldArg, out_dir: str | os.PathLike[str], *, seed: int | None = None,
                   max_time: float | None = None, config: ExploreConfig | None = None,
                   slam_config: SlamConfig | None = None, criteria: Sequence[str] | None = None,
                   stop: str | None = None, stop_when_done: bool | None = None,
                   progress: Callable[[ExplorationResult, StepRecord], None] | None = None,
                   bag: str | os.PathLike[str] | None = None, overwrite: bool = False) -> ExplorationResult:
    """:func:`run_exploration` into a run folder that is whole or absent
    (:func:`~slamstop.io.atomic.staged_dir`): written into a hidden sibling, renamed to
    ``out_dir`` when complete. An existing non-empty ``out_dir`` is refused unless
    ``overwrite``. Interrupted or failed after its first step record, the run is kept as a
    partial folder (``run.json``: ``"complete": false`` and the reason; ``steps.jsonl`` a clean
    prefix); before it, nothing is left. The world, criteria, ``bag`` and ``out_dir`` are
    checked before anything runs; the bag (``bag``, see :func:`run_exploration`) is complete
    when the run is."""
    from contextlib import ExitStack

    from ..io.atomic import has_steps, preload_plotting, staged_dir

    run, world_obj = as_run_config(world, seed=seed, max_time=max_time, config=config, slam_config=slam_config,
                                   criteria=criteria, stop=stop, stop_when_done=stop_when_done)
    w, monitor = _prepare(run, world_obj)
    writer = _bag_writer(bag)
    preload_plotting()
    with ExitStack() as stack:
        try:
            folder = stack.enter_context(staged_dir(out_dir, overwrite=overwrite, keep_partial=has_steps))
        except BaseException:
            if writer is not None:
                writer.abort()
            raise
        return explore_into(run, w, monitor, folder, name=out_dir, progress=progress, bag=writer)
    raise AssertionError("unreachable")  # pragma: no cover (mypy: ExitStack may swallow)
