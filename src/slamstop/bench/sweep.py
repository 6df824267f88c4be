"""The paper's experiment: many explorations, every criterion monitored in the same run.

:func:`run_bench` explores every world with every seed in parallel processes. Each run
monitors all criteria at once (a criterion that fires is recorded and the run goes on) until
all have fired or the hard time limit, exactly as the paper evaluates them. At each trigger
the run keeps a copy of the map and graph (the paper's Figure 3). Afterwards the table is
built by replaying each run's ``steps.jsonl`` (:mod:`slamstop.bench.table`).

Output folder::

    OUT/results.csv  table.md  table.tex  bench.json
    OUT/<world>/seed_<k>/   the run folder of `slamstop explore` (steps.jsonl, graph.g2o, ...)
    OUT/<world>/seed_<k>/triggers/<criterion>.png   map and graph when the criterion fired
    OUT/figures/<world>_seed<k>_gamma.{png,svg}     ΔD-opt and ΔA per step (Figure 2)
    OUT/figures/<world>_seed<k>_triggers.{png,svg}  maps at the triggers (Figure 3)
    OUT/figures/<world>_seed<k>_trajectory.{png,svg} trajectory, odometry and loop closures (Figure 1)
"""

from __future__ import annotations

import copy
import json
import math
import os
import re
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import BenchConfig
from ..errors import ConfigError, SlamstopError
from ..stopping import StepRecord, gamma_series, parse_criterion
from .table import aggregate, format_latex, format_markdown, rows_from_records, write_csv

__all__ = ["RunSpec", "world_label", "run_one", "run_bench", "tables_from_runs", "criterion_slug", "save_gamma_figure"]


def world_label(world: str) -> str:
    """A short name for a world: the preset name, or the map's folder / file stem."""
    p = Path(world)
    if p.suffix.lower() in (".yaml", ".yml"):
        return p.parent.name if p.stem == "map" else p.stem
    return world


def criterion_slug(spec: str) -> str:
    """A file-name-safe form of a criterion spec."""
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", spec).strip("_")


@dataclass(frozen=True)
class RunSpec:
    """One exploration of the experiment."""

    world: str
    seed: int
    criteria: tuple[str, ...]
    max_time: float
    out_dir: str
    utility: str | None = None


def _snapshot_figure(path: Path, grid: Any, graph: Any, title: str) -> None:
    from matplotlib.figure import Figure

    from ..io.atomic import atomic_path
    from ..slam import plot_graph_map

    fig = Figure(figsize=(6, 6))
    ax = fig.subplots()
    plot_graph_map(ax, grid, graph)
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Run one exploration (in this process); returns a JSON-able summary.

    Saves the map and graph at each criterion's first trigger to ``triggers/``.
    """
    from .run import explore_to_dir

    out = Path(spec.out_dir)
    (out / "triggers").mkdir(parents=True, exist_ok=True)
    snapshots: dict[str, tuple[Any, Any, StepRecord]] = {}

    def on_step(result: Any, rec: StepRecord) -> None:
        monitor = result.agent.monitor
        for trig in monitor.triggers if monitor is not None else ():
            if trig.fired and trig.step == rec.step and trig.criterion not in snapshots:
                grid, graph = copy.deepcopy(result.agent.grid), result.agent.slam.graph.copy()
                snapshots[trig.criterion] = (grid, graph, rec)
                title = f"{trig.criterion}: step {rec.step}, {rec.time_s:.0f} s, {rec.known_area_m2:.1f} m²"
                _snapshot_figure(out / "triggers" / f"{criterion_slug(trig.criterion)}.png", grid, graph, title)

    kwargs: dict[str, Any] = {}
    if spec.utility is not None:
        from ..explore import ExploreConfig

        kwargs["config"] = ExploreConfig(utility=spec.utility)
    t0 = time.perf_counter()
    result = explore_to_dir(spec.world, out, seed=spec.seed, max_time=spec.max_time,
                            criteria=list(spec.criteria), stop_when_done=True, progress=on_step, **kwargs)
    _run_figures(out, result.records, result.agent.monitor.triggers, snapshots, world_label(spec.world), spec.seed,
                 result.agent)
    return {"world": world_label(spec.world), "seed": spec.seed, "out_dir": str(out),
            "sim_time_s": result.sim_time_s, "wall_time_s": time.perf_counter() - t0,
            "steps": len(result.records)}


def _save(fig: Any, base: Path) -> None:
    from ..io.atomic import atomic_path

    for ext in ("png", "svg"):
        with atomic_path(base.with_suffix(f".{ext}")) as tmp:
            fig.savefig(tmp, dpi=110, format=ext, bbox_inches="tight")


def save_gamma_figure(records: list[StepRecord], triggers: list[Any], world: str, seed: int, figs: Path) -> None:
    """``figs/<world>_seed<k>_gamma.{png,svg}``: ΔD-opt and ΔA per step with the triggers."""
    from matplotlib.figure import Figure

    from .figures import plot_gamma

    figs.mkdir(parents=True, exist_ok=True)
    gamma = next((parse_criterion(t.criterion) for t in triggers if t.criterion.startswith("gamma")), None)
    fig = Figure(figsize=(8, 3.5))
    ax = fig.subplots()
    plot_gamma(ax, records, triggers, threshold=None if gamma is None else gamma.params["threshold"])
    title = f"{world}, seed {seed}: ΔD-opt and ΔA per step"
    finite = [v for t in gamma_series(records) for v in (t.delta_u, t.delta_a) if math.isfinite(v)]
    if finite and max(finite) > 60.0:  # the first steps (U from a handful of nodes) dwarf the rest
        ax.set_ylim(min(-10.0, min(finite) - 2.0), 60.0)
        title += " (axis clipped at 60 %)"
    ax.set_title(title, fontsize=10)
    _save(fig, figs / f"{world}_seed{seed}_gamma")


def _run_figures(out: Path, records: list[StepRecord], triggers: list[Any],
                 snapshots: dict[str, tuple[Any, Any, StepRecord]], world: str, seed: int, agent: Any) -> None:
    from matplotlib.figure import Figure

    from ..slam import plot_graph_map

    figs = out.parent.parent / "figures"
    save_gamma_figure(records, triggers, world, seed, figs)

    if snapshots:
        k = len(snapshots)
        fig = Figure(figsize=(4.2 * k, 4.4))
        axes = fig.subplots(1, k, squeeze=False)[0]
        order = sorted(snapshots.items(), key=lambda kv: kv[1][2].step)
        for ax, (label, (grid, graph, rec)) in zip(axes, order):
            plot_graph_map(ax, grid, graph)
            cov = (rec.truth or {}).get("coverage")
            cov_s = "" if cov is None else f", {100 * cov:.1f} %"
            ax.set_title(f"{label}\n{rec.time_s:.0f} s, {rec.known_area_m2:.1f} m²{cov_s}", fontsize=8)
            ax.set_aspect("equal")
        fig.tight_layout()
        _save(fig, figs / f"{world}_seed{seed}_triggers")

    fig = Figure(figsize=(6, 6))
    ax = fig.subplots()
    plot_graph_map(ax, agent.grid, agent.slam.graph, node_size=4.0)
    ax.set_title(f"{world}, seed {seed}: trajectory, odometry (red) and loop closures (blue)", fontsize=9)
    ax.set_aspect("equal")
    _save(fig, figs / f"{world}_seed{seed}_trajectory")


def tables_from_runs(out_dir: str | os.PathLike[str], runs: list[tuple[str, int, Path]],
                     criteria: tuple[str, ...]) -> list[dict[str, Any]]:
    """Replay every run's ``steps.jsonl``; write ``results.csv``, ``table.md``, ``table.tex``."""
    from ..io.atomic import write_text_atomic
    from ..io.steplog import read_steps

    rows: list[dict[str, Any]] = []
    for world, seed, folder in runs:
        records = read_steps(folder / "steps.jsonl", StepRecord.from_dict)
        rows += rows_from_records(world, seed, records, criteria)
    out = Path(out_dir)
    write_csv(out / "results.csv", rows)
    table = aggregate(rows)
    write_text_atomic(out / "table.md", format_markdown(table))
    write_text_atomic(out / "table.tex", format_latex(table))
    return rows


def run_bench(config: BenchConfig, out_dir: str | os.PathLike[str], *,
              progress: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run the whole experiment; returns the result rows (one per world, seed and criterion).

    Criteria and worlds are checked before anything runs. ``progress(summary)`` is called as
    each run finishes.
    """
    from ..sim import load_world

    for spec in config.criteria:
        c = parse_criterion(spec)  # raises ConfigError with the reason
        del c
    for w in config.worlds:
        load_world(w)  # raises FormatError / ConfigError naming the world
    labels = [world_label(w) for w in config.worlds]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"two worlds share a name: {labels}")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SlamstopError(f"cannot create output folder {out}: {exc.strerror or exc}") from None
    specs = [RunSpec(w, seed, tuple(config.criteria), config.max_time, str(out / world_label(w) / f"seed_{seed}"),
                     config.utility)
             for w in config.worlds for seed in range(config.seeds)]
    summaries: list[dict[str, Any]] = []
    if config.jobs == 1:
        for s in specs:
            summaries.append(run_one(s))
            if progress:
                progress(summaries[-1])
    else:
        with ProcessPoolExecutor(max_workers=config.jobs) as pool:
            futures = [pool.submit(run_one, s) for s in specs]
            for f in as_completed(futures):
                summaries.append(f.result())
                if progress:
                    progress(summaries[-1])
    runs = [(world_label(s.world), s.seed, Path(s.out_dir)) for s in specs]
    rows = tables_from_runs(out, runs, tuple(config.criteria))
    from ..io.atomic import write_text_atomic

    write_text_atomic(out / "bench.json", json.dumps({"config": config.to_dict(), "runs": sorted(
        summaries, key=lambda s: (s["world"], s["seed"]))}, indent=2) + "\n")
    return rows
