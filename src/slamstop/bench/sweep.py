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
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import RunConfig
from ..errors import ConfigError
from ..io.atomic import save_figure
from ..stopping import StepRecord, Trigger, gamma_series, parse_criterion
from .run import ExplorationResult, RunSummary
from .table import aggregate, format_latex, format_markdown, rows_from_records, write_csv

__all__ = ["RunSpec", "world_label", "run_one", "run_bench", "bench_into", "check_bench", "has_runs", "bench_runs",
           "tables_from_runs", "criterion_slug", "save_gamma_figure"]

_FORMATS = ("png", "svg")


def world_label(world: str) -> str:
    """A short name for a world: the preset name, the map's folder / file stem, or a generated
    world's canonical spec made file-name safe (``office:seed=5,size=40x30`` ->
    ``office_size=40x30_seed=5``).

    Raises:
        ConfigError: a bad generator spec.
    """
    from ..sim.generators import canonical_spec, is_world_spec

    p = Path(world)
    if p.suffix.lower() in (".yaml", ".yml"):
        return p.parent.name if p.stem == "map" else p.stem
    if is_world_spec(world):
        return criterion_slug(canonical_spec(world))
    return world


def criterion_slug(spec: str) -> str:
    """A file-name-safe form of a criterion spec."""
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", spec).strip("_")


@dataclass(frozen=True)
class RunSpec:
    """One exploration of the experiment: its complete configuration and its folder."""

    config: RunConfig
    out_dir: str

    @property
    def label(self) -> str:
        return world_label(self.config.sim.world)


def bench_runs(config: RunConfig, out_dir: str | os.PathLike[str]) -> list[RunSpec]:
    """The runs of an experiment: every ``bench.worlds`` entry with seeds 0..``bench.seeds``-1,
    each a RunConfig with ``sim.world`` and ``sim.seed`` set, in ``OUT/<world>/seed_<k>``."""
    out = Path(out_dir)
    return [RunSpec(config.with_values({"sim.world": w, "sim.seed": seed}), str(out / world_label(w) / f"seed_{seed}"))
            for w in config.bench.worlds for seed in range(config.bench.seeds)]


Snapshot = tuple[Any, Any, StepRecord]


def run_one(spec: RunSpec, folder: str | os.PathLike[str] | None = None) -> RunSummary:
    """Run one exploration (in this process) into its folder; returns its summary.

    The folder is ``folder`` (default ``spec.out_dir``, which is the name in the summary),
    written whole or partial-marked as :func:`~slamstop.bench.run.explore_to_dir` does (a
    non-empty folder is refused). Saves the map and graph at each criterion's first trigger to
    ``triggers/``; the run's figures go to ``<folder>/../../figures``.
    """
    from ..io.atomic import has_steps, staged_dir
    from ..slam import save_graph_map
    from .run import _prepare, as_run_config, explore_into

    run, _ = as_run_config(spec.config)
    world, monitor = _prepare(run, None)
    snapshots: dict[str, Snapshot] = {}
    target = Path(spec.out_dir if folder is None else folder)
    with staged_dir(target, keep_partial=has_steps) as stage:
        (stage / "triggers").mkdir()

        def on_step(result: ExplorationResult, rec: StepRecord) -> None:
            monitor = result.agent.monitor
            for trig in monitor.triggers if monitor is not None else ():
                if trig.fired and trig.step == rec.step and trig.criterion not in snapshots:
                    grid, graph = copy.deepcopy(result.agent.grid), result.agent.slam.graph.copy()
                    snapshots[trig.criterion] = (grid, graph, rec)
                    title = f"{trig.criterion}: step {rec.step}, {rec.time_s:.0f} s, {rec.known_area_m2:.1f} m²"
                    save_graph_map(stage / "triggers" / f"{criterion_slug(trig.criterion)}.png", grid, graph,
                                   title=title, size=6.0, dpi=100)

        result = explore_into(run, world, monitor, stage, name=spec.out_dir, progress=on_step)
    triggers = [] if result.agent.monitor is None else result.agent.monitor.triggers
    _run_figures(target, result, triggers, snapshots, spec.label)
    summary = result.summary(str(Path(spec.out_dir)))
    return RunSummary(**{**summary.to_dict(), "world": spec.label})


def save_gamma_figure(records: list[StepRecord], triggers: Sequence[Trigger], world: str, seed: int,
                      figs: Path) -> None:
    """``figs/<world>_seed<k>_gamma.{png,svg}``: ΔD-opt and ΔA per step with the triggers."""
    from matplotlib.figure import Figure

    from .figures import plot_gamma

    figs.mkdir(parents=True, exist_ok=True)
    gamma = next((parse_criterion(t.criterion) for t in triggers if t.criterion.startswith("gamma")), None)
    fig = Figure(figsize=(8, 3.5))
    ax = fig.subplots()
    threshold = None if gamma is None else gamma.params["threshold"]
    plot_gamma(ax, records, list(triggers), threshold=None if threshold is None else float(threshold))
    title = f"{world}, seed {seed}: ΔD-opt and ΔA per step"
    finite = [v for t in gamma_series(records) for v in (t.delta_u, t.delta_a) if math.isfinite(v)]
    if finite and max(finite) > 60.0:  # the first steps (U from a handful of nodes) dwarf the rest
        ax.set_ylim(min(-10.0, min(finite) - 2.0), 60.0)
        title += " (axis clipped at 60 %)"
    ax.set_title(title, fontsize=10)
    save_figure(fig, figs / f"{world}_seed{seed}_gamma", formats=_FORMATS)


def _run_figures(out: Path, result: ExplorationResult, triggers: Sequence[Trigger],
                 snapshots: dict[str, Snapshot], world: str) -> None:
    from matplotlib.figure import Figure

    from ..slam import plot_graph_map, save_graph_map

    seed = result.seed
    figs = out.parent.parent / "figures"
    save_gamma_figure(result.records, triggers, world, seed, figs)

    if snapshots:
        k = len(snapshots)
        fig = Figure(figsize=(4.2 * k, 4.4))
        axes = fig.subplots(1, k, squeeze=False)[0]
        order = sorted(snapshots.items(), key=lambda kv: kv[1][2].step)
        for ax, (label, (grid, graph, rec)) in zip(axes, order, strict=True):
            plot_graph_map(ax, grid, graph)
            cov = (rec.truth or {}).get("coverage")
            cov_s = "" if cov is None else f", {100 * cov:.1f} %"
            ax.set_title(f"{label}\n{rec.time_s:.0f} s, {rec.known_area_m2:.1f} m²{cov_s}", fontsize=8)
            ax.set_aspect("equal")
        fig.tight_layout()
        save_figure(fig, figs / f"{world}_seed{seed}_triggers", formats=_FORMATS)

    save_graph_map(figs / f"{world}_seed{seed}_trajectory", result.agent.grid, result.agent.slam.graph,
                   title=f"{world}, seed {seed}: trajectory, odometry (red) and loop closures (blue)",
                   size=6.0, node_size=4.0, formats=_FORMATS)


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


def check_bench(config: RunConfig) -> tuple[str, ...]:
    """The criteria of an experiment, with its criteria and worlds checked (before anything runs)."""
    from ..sim import load_world

    criteria = config.stopping.monitored()
    if not criteria:
        raise ConfigError("bench: give at least one criterion (stopping.criteria)")
    for spec in criteria:
        parse_criterion(spec)  # raises ConfigError with the reason
    for w in config.bench.worlds:
        load_world(w, close_gaps=config.sim.close_gaps)  # raises FormatError / ConfigError naming the world
    labels = [world_label(w) for w in config.bench.worlds]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"two worlds share a name: {labels}")
    return criteria


def has_runs(folder: Path) -> bool:
    """Whether a (staged) bench folder holds at least one run with step records."""
    from ..io.atomic import has_steps

    return any(has_steps(p.parent) for p in folder.glob("*/seed_*/steps.jsonl"))


def bench_into(config: RunConfig, folder: Path, name: str | os.PathLike[str], criteria: tuple[str, ...], *,
               progress: Callable[[RunSummary], None] | None = None) -> list[dict[str, Any]]:
    """The experiment into ``folder`` (an empty folder: a staged one), named ``name`` in the
    run summaries: the runs, the tables and ``bench.json`` (``"complete": true``)."""
    from ..io.atomic import write_text_atomic

    specs = bench_runs(config, name)
    folders = [folder / world_label(s.config.sim.world) / f"seed_{s.config.sim.seed}" for s in specs]
    summaries: list[RunSummary] = []
    if config.bench.jobs == 1:
        for s, f in zip(specs, folders, strict=True):
            summaries.append(run_one(s, f))
            if progress:
                progress(summaries[-1])
    else:
        with ProcessPoolExecutor(max_workers=config.bench.jobs) as pool:
            futures = [pool.submit(run_one, s, f) for s, f in zip(specs, folders, strict=True)]
            for fut in as_completed(futures):
                summaries.append(fut.result())
                if progress:
                    progress(summaries[-1])
    runs = [(s.label, s.config.sim.seed, f) for s, f in zip(specs, folders, strict=True)]
    rows = tables_from_runs(folder, runs, criteria)
    write_text_atomic(folder / "bench.json", json.dumps({"config": config.to_dict(), "runs": [
        s.to_dict() for s in sorted(summaries, key=lambda s: (s.world, s.seed))], "complete": True},
        indent=2, default=float) + "\n")
    return rows


def run_bench(config: RunConfig, out_dir: str | os.PathLike[str], *,
              progress: Callable[[RunSummary], None] | None = None, overwrite: bool = False) -> list[dict[str, Any]]:
    """Run the whole experiment; returns the result rows (one per world, seed and criterion).

    Every run monitors ``stopping.monitored()`` (at least one criterion is needed). Criteria
    and worlds are checked before anything runs. ``progress(summary)`` is called as each run
    finishes. ``OUT/bench.json`` holds the configuration and the run summaries.

    The bench folder is one :func:`~slamstop.io.atomic.staged_dir` (whole or absent; an
    existing non-empty ``out_dir`` is refused unless ``overwrite``, which replaces it whole).
    Interrupted or failed once a run has step records, it is kept partial: ``bench.json`` has
    ``"complete": false`` and the reason, each run folder is complete or partial-marked.
    """
    from ..io.atomic import staged_dir

    criteria = check_bench(config)
    with staged_dir(out_dir, overwrite=overwrite, keep_partial=has_runs, marker="bench.json") as folder:
        return bench_into(config, folder, out_dir, criteria, progress=progress)
    raise AssertionError("unreachable")  # pragma: no cover (mypy: a context manager may swallow)
