"""One simulated exploration: world -> Simulation -> ActiveSlamAgent, with ground truth.

* :class:`SimRobot` adapts :class:`slamstop.sim.Simulation` to
  :class:`slamstop.explore.RobotInterface` and remembers the true pose of every scan.
* :func:`run_exploration` runs one exploration and returns an :class:`ExplorationResult`; every
  step record carries ``truth``: ``coverage`` (fraction of the observable area known),
  ``ate_rmse_m`` / ``ate_max_m`` (node estimates vs truth in the start frame), ``collisions``,
  ``true_distance_m``, ``map_rmse_m`` / ``map_max_m`` (estimated obstacles vs true ones).
* :func:`write_exploration` writes a run folder: ``steps.jsonl`` (flushed every step while
  the run goes), ``graph.g2o``, ``map.yaml``/``map.pgm``, ``trajectory.tum`` (estimate),
  ``truth.tum`` (truth in the start frame), ``run.json``, ``config.yaml`` (the explorer's and
  the SLAM front end's settings as plain data) and ``figures/``.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, SlamstopError
from ..explore import ActiveSlamAgent, ExploreConfig
from ..sim import Simulation, World, load_world
from ..slam import SlamConfig
from ..stopping import Monitor, StepRecord
from .metrics import ate_rmse, coverage, map_error, to_start_frame

__all__ = ["SimRobot", "ExplorationResult", "run_exploration", "write_exploration", "explore_to_dir"]


class SimRobot:
    """A :class:`~slamstop.sim.Simulation` seen through :class:`~slamstop.explore.RobotInterface`."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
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
        s = self.sim.step(v, w)
        return s.odometry, s.collided

    def scan(self) -> np.ndarray:
        self.scan_truth.append(self.sim.pose)
        return self.sim.scan()


@dataclass
class ExplorationResult:
    """What :func:`run_exploration` returns."""

    world: World
    sim: Simulation
    robot: SimRobot
    agent: ActiveSlamAgent
    seed: int
    wall_time_s: float = 0.0
    records: list[StepRecord] = field(default_factory=list)

    @property
    def sim_time_s(self) -> float:
        return self.sim.time

    @property
    def real_time_factor(self) -> float:
        return self.sim.time / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def truth(self) -> dict[str, Any]:
        """Ground-truth metrics of the current state."""
        return truth_metrics(self.world, self.sim, self.robot, self.agent)

    def summary(self) -> dict[str, Any]:
        last = self.records[-1] if self.records else None
        g = self.agent.slam.graph
        return {
            "world": self.world.name, "seed": self.seed, "steps": len(self.records),
            "sim_time_s": round(self.sim.time, 3), "wall_time_s": round(self.wall_time_s, 3),
            "real_time_factor": round(self.real_time_factor, 2), "nodes": g.n_nodes, "edges": g.n_edges,
            "loop_closures": g.n_loop_closures, "collisions": self.sim.collisions,
            "truth": None if last is None else last.truth,
        }


def truth_metrics(world: World, sim: Simulation, robot: SimRobot, agent: ActiveSlamAgent) -> dict[str, Any]:
    """The ``truth`` of a step record (the first scan is taken at the true start pose)."""
    start = np.asarray(robot.scan_truth[0]) if robot.scan_truth else np.asarray(world.start)
    cov = coverage(world, agent.grid, start, max_range=sim.laser.max_range, robot_radius=sim.robot.radius)
    est = agent.slam.graph.poses
    tru = to_start_frame(start, np.asarray(robot.scan_truth)[: len(est)])
    rmse, amax = ate_rmse(est, tru)
    m_rmse, m_max, _ = map_error(world, agent.grid, start)
    return {"coverage": cov, "ate_rmse_m": rmse, "ate_max_m": amax, "collisions": sim.collisions,
            "true_distance_m": sim.distance, "map_rmse_m": m_rmse, "map_max_m": m_max}


def run_exploration(
    world: World | str | os.PathLike[str] = "bookstore",
    *,
    seed: int = 0,
    max_time: float = 1200.0,
    config: ExploreConfig | None = None,
    slam_config: SlamConfig | None = None,
    criteria: list[str] | None = None,
    truth_every_step: bool = True,
    stop_when_done: bool = False,
    stop: str | None = None,
    on_step: Callable[[ExplorationResult, StepRecord], None] | None = None,
) -> ExplorationResult:
    """Explore ``world`` (a World, a preset name or a map YAML) for ``max_time`` simulated s.

    ``seed`` seeds the preset's layout (presets only) and the one Generator of the simulation
    (odometry and range noise): the same seed gives the same run bit for bit.
    ``criteria`` (specs) are monitored online (``result.agent.monitor``); with
    ``stop_when_done`` the run ends once every criterion has fired (else at ``max_time``).
    ``stop`` (a spec) ends the run when that one criterion fires (it is monitored too).
    ``on_step(result, record)`` is called after every step (e.g. to write the log).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {seed!r}")
    w = world if isinstance(world, World) else load_world(world, int(seed))
    cfg = config or ExploreConfig()
    sim = Simulation(w, rng=np.random.default_rng(int(seed)))
    if abs(sim.robot.radius - cfg.robot_radius) > 1e-12:
        raise ConfigError(f"explore.robot_radius {cfg.robot_radius} != the simulated robot's {sim.robot.radius}")
    robot = SimRobot(sim)
    if stop is not None:
        stop = stop.strip()
        criteria = _with_stop(criteria, stop)
    monitor = Monitor(criteria) if criteria else None
    holder: dict[str, ExplorationResult] = {}

    def truth_fn(agent: ActiveSlamAgent) -> dict[str, Any]:
        return truth_metrics(w, sim, robot, agent)

    t0 = time.perf_counter()
    agent = ActiveSlamAgent(robot, cfg, slam_config, monitor=monitor,
                            truth_fn=truth_fn if truth_every_step else None)
    result = ExplorationResult(w, sim, robot, agent, int(seed))
    holder["r"] = result

    def progress(a: ActiveSlamAgent) -> None:
        result.records = a.records
        result.wall_time_s = time.perf_counter() - t0
        if on_step is not None:
            on_step(result, a.records[-1])

    def should_stop(a: ActiveSlamAgent) -> bool:
        return stop is not None and a.monitor is not None and a.monitor.trigger(stop).fired

    agent.run(max_time, progress=progress, stop_when_done=stop_when_done, should_stop=should_stop)
    result.records = agent.records
    result.wall_time_s = time.perf_counter() - t0
    return result


def _save_figures(result: ExplorationResult, folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from ..slam import plot_graph_map
    from .figures import plot_step_series

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    fig, ax = plt.subplots(figsize=(8, 8))
    try:
        plot_graph_map(ax, result.agent.grid, result.agent.slam.graph)
        g = result.agent.slam.graph
        ax.set_title(f"{result.world.name} seed {result.seed}: {g.n_nodes} nodes, "
                     f"{g.n_edges - g.n_loop_closures} odometry edges (red), "
                     f"{g.n_loop_closures} loop closures (blue)", fontsize=9)
        p = folder / "map_graph.png"
        fig.savefig(p, dpi=110, bbox_inches="tight")
        out.append(p)
    finally:
        plt.close(fig)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    try:
        plot_step_series(axes[0], result.records, "d_opt", label="U (graph D-opt)", colour="tab:blue")
        plot_step_series(axes[1], result.records, "known_area_m2", label="known area (m²)", colour="tab:red")
        axes[0].set_xlabel("")
        p = folder / "utility_area.png"
        fig.savefig(p, dpi=110, bbox_inches="tight")
        out.append(p)
    finally:
        plt.close(fig)
    return out


def write_exploration(result: ExplorationResult, out_dir: str | os.PathLike[str], *,
                      config_extra: dict[str, Any] | None = None) -> dict[str, Path]:
    """Write the run folder (all files but ``steps.jsonl``, which is written while running)."""
    from ..graph import write_graph
    from ..io.tum import write_tum

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    agent = result.agent
    paths = {"graph": out / "graph.g2o", "map": out / "map.yaml", "trajectory": out / "trajectory.tum",
             "truth": out / "truth.tum", "run": out / "run.json"}
    write_graph(agent.slam.graph, paths["graph"])
    if agent.grid.log_odds.size:
        agent.grid.save(paths["map"])
    t, est = agent.node_trajectory()
    write_tum(paths["trajectory"], t, est)
    tru = to_start_frame(np.asarray(result.robot.scan_truth[0]), np.asarray(result.robot.scan_truth)[: len(est)])
    write_tum(paths["truth"], t, tru)
    run = {
        "world": result.world.name, "seed": result.seed,
        "explore_config": agent.cfg.to_dict(),
        "slam_config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(agent.slam.config).items()},
        "wall_time_s": result.wall_time_s, "sim_time_s": result.sim_time_s,
        "real_time_factor": result.real_time_factor, "summary": result.summary(),
        "outcomes": [vars(o) for o in agent.outcomes],
        "triggers": None if agent.monitor is None else [t.to_dict() for t in agent.monitor.triggers],
    }
    if config_extra:
        run.update(config_extra)
    import yaml

    config_doc = {"world": result.world.name, "seed": result.seed, "explore": run["explore_config"],
                  "slam": run["slam_config"]}
    paths["config"] = out / "config.yaml"
    paths["config"].write_text(yaml.safe_dump(config_doc, sort_keys=False), encoding="utf-8")
    tmp = paths["run"].with_suffix(".json.tmp")
    tmp.write_text(json.dumps(run, indent=2, default=float) + "\n", encoding="utf-8")
    tmp.replace(paths["run"])
    for p in _save_figures(result, out / "figures"):
        paths[p.stem] = p
    return paths


def _with_stop(criteria: list[str] | None, stop: str | None) -> list[str] | None:
    """The monitored specs: ``criteria`` plus ``stop`` (once)."""
    specs = [c.strip() for c in (criteria or [])]
    if stop is not None and stop.strip() not in specs:
        specs.append(stop.strip())
    return specs or None


def explore_to_dir(world: str | os.PathLike[str], out_dir: str | os.PathLike[str], *, seed: int = 0, max_time: float = 1200.0,
                   config: ExploreConfig | None = None, criteria: list[str] | None = None,
                   stop_when_done: bool = False, stop: str | None = None,
                   progress: Callable[[ExplorationResult, StepRecord], None] | None = None) -> ExplorationResult:
    """:func:`run_exploration` writing ``steps.jsonl`` as it goes, then :func:`write_exploration`."""
    from ..io.steplog import StepLogWriter

    # load (and so check) the world before anything is written
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {seed!r}")
    w = load_world(world, int(seed))
    criteria = _with_stop(criteria, stop)
    if criteria:
        Monitor(criteria)  # check the specs too
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SlamstopError(f"cannot create output folder {out}: {exc.strerror or exc}") from None
    with StepLogWriter(out / "steps.jsonl") as log:
        def on_step(res: ExplorationResult, rec: StepRecord) -> None:
            log.write(rec)
            if progress is not None:
                progress(res, rec)

        result = run_exploration(w, seed=seed, max_time=max_time, config=config, criteria=criteria,
                                 stop_when_done=stop_when_done, stop=stop, on_step=on_step)
    write_exploration(result, out, config_extra={"command": {"world": str(world), "seed": seed,
                                                             "max_time": max_time}})
    return result
