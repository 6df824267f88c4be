"""The paper's experiment: many explorations, every criterion monitored in the same run.

:func:`run_bench` explores every world with every seed, in parallel processes or as Ray tasks
(:mod:`slamstop.bench.executors`, ``bench.executor``). Each run
monitors all criteria at once (a criterion that fires is recorded and the run goes on) until
all have fired or the hard time limit, exactly as the paper evaluates them. At each trigger
the run keeps a copy of the map and graph (the paper's Figure 3). Afterwards the table is
built by replaying each run's ``steps.jsonl`` (:mod:`slamstop.bench.table`).

A sweep is resumable: the bench folder is filled in place, run folder by run folder (each
whole), so the same command run again skips the runs whose folders are complete
(:func:`run_state`), does again the partial ones and the missing ones, and rebuilds the tables.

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
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..config import RunConfig
from ..errors import ConfigError, SlamstopError
from ..io.atomic import save_figure
from ..stopping import StepRecord, Trigger, gamma_series, parse_criterion
from .run import ExplorationResult, RunSummary
from .table import aggregate, format_latex, format_markdown, rows_from_records, write_csv

if TYPE_CHECKING:
    from ..sim import World
    from .executors import Executor

__all__ = ["RunSpec", "world_label", "run_one", "run_bench", "bench_into", "check_bench", "has_runs", "bench_runs",
           "tables_from_runs", "criterion_slug", "save_gamma_figure", "run_state", "sweep_folder",
           "check_resume"]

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
    """The runs of an experiment: every ``bench.worlds`` entry with ``bench.seeds`` seeds from
    ``bench.first_seed`` on, each a RunConfig with ``sim.world`` and ``sim.seed`` set, in ``OUT/<world>/seed_<k>``.
    How the runs are executed (``bench.jobs``, ``executor``, ``address``) is not part of a
    run's configuration: it is at the defaults there (:meth:`BenchConfig.execution_free`)."""
    out = Path(out_dir)
    base = config.replace(bench=config.bench.execution_free())
    return [RunSpec(base.with_values({"sim.world": w, "sim.seed": seed}), str(out / world_label(w) / f"seed_{seed}"))
            for w in config.bench.worlds
            for seed in range(config.bench.first_seed, config.bench.first_seed + config.bench.seeds)]


Snapshot = tuple[Any, Any, StepRecord]


def run_one(spec: RunSpec, folder: str | os.PathLike[str] | None = None, *, world: World | None = None) -> RunSummary:
    """Run one exploration (in this process) into its folder; returns its summary.

    The folder is ``folder`` (default ``spec.out_dir``, which is the name in the summary),
    written whole or partial-marked as :func:`~slamstop.bench.run.explore_to_dir` does (a
    non-empty folder is refused). Saves the map and graph at each criterion's first trigger to
    ``triggers/``; the run's figures go to ``<folder>/../../figures``, written before the run
    folder is put in place (a run folder in place has its figures). ``world``: the world of
    ``spec.config.sim.world`` already loaded (default: loaded here).
    """
    from ..io.atomic import has_steps, staged_dir
    from ..slam import save_graph_map
    from .run import _prepare, as_run_config, explore_into

    run, _ = as_run_config(spec.config)
    world, monitor = _prepare(run, world)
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


_RUN_FILES = ("config.yaml", "graph.g2o", "trajectory.tum", "truth.tum")


def _flat(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _config_difference(old: RunConfig, new: RunConfig) -> str | None:
    """The keys (up to 3) in which two run configurations differ, outside ``bench`` (which
    does not change a run); None when they agree."""
    a, b = _flat(old.to_dict()), _flat(new.to_dict())
    keys = [k for k in dict.fromkeys([*a, *b]) if not k.startswith("bench.") and a.get(k) != b.get(k)]
    if not keys:
        return None
    shown = "; ".join(f"{k}: {a.get(k)!r} there, {b.get(k)!r} now" for k in keys[:3])
    return shown + (f" (and {len(keys) - 3} more)" if len(keys) > 3 else "")


def _steps_complete(path: Path, steps: object) -> bool:
    """Whether ``steps.jsonl`` holds exactly ``steps`` whole lines."""
    try:
        data = path.read_bytes()
    except OSError:
        return False
    return isinstance(steps, int) and data.count(b"\n") == steps and (steps == 0 or data.endswith(b"\n"))


def run_state(spec: RunSpec, folder: Path) -> str:
    """What a sweep finds in a run's folder: ``"absent"``, ``"complete"`` or ``"partial"``.

    Complete: ``run.json`` says ``"complete": true``, ``steps.jsonl`` has the number of records
    its summary gives, the run's files and its figures in ``folder/../../figures`` are there.
    Anything else in the folder is partial (an interrupted run, a damaged folder): the sweep
    does it again.

    Raises:
        ConfigError: the folder's ``config.yaml`` is that of a different run (the keys that
            differ, outside ``bench``), or ``folder`` is a file.
    """
    from ..config import load_config

    if not (folder.exists() or folder.is_symlink()):
        return "absent"
    if not folder.is_dir() or folder.is_symlink():
        raise ConfigError(f"{folder} is in the way of a run folder (not a folder)")
    try:
        old = load_config(folder / "config.yaml") if (folder / "config.yaml").is_file() else None
    except SlamstopError:
        old = None  # unreadable: a damaged folder, done again
    if old is not None:
        diff = _config_difference(old, spec.config)
        if diff is not None:
            raise ConfigError(f"{folder} holds a run of a different configuration ({diff}); use --overwrite "
                              "to replace the whole sweep, or another --out")
    try:
        doc = json.loads((folder / "run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return "partial"
    if not isinstance(doc, dict) or doc.get("complete") is not True or not isinstance(doc.get("summary"), dict):
        return "partial"
    if not _steps_complete(folder / "steps.jsonl", doc["summary"].get("steps")):
        return "partial"
    figs = folder.parent.parent / "figures"
    stem = f"{spec.label}_seed{spec.config.sim.seed}"
    needed = [folder / f for f in _RUN_FILES] + [figs / f"{stem}_{k}.{ext}" for k in ("gamma", "trajectory")
                                                for ext in _FORMATS]
    return "complete" if all(p.is_file() for p in needed) else "partial"


def _done_summary(spec: RunSpec, folder: Path) -> RunSummary:
    """The summary of a complete run folder (its ``run.json``), as :func:`run_one` returns it."""
    summary = json.loads((folder / "run.json").read_text(encoding="utf-8"))["summary"]
    return RunSummary(**{**summary, "world": spec.label})


def bench_into(config: RunConfig, folder: Path, name: str | os.PathLike[str], criteria: tuple[str, ...], *,
               progress: Callable[[RunSummary], None] | None = None,
               skipped: Callable[[list[RunSummary]], None] | None = None,
               executor: Executor | None = None) -> list[dict[str, Any]]:
    """The experiment into ``folder`` (named ``name`` in the run summaries): the runs, the
    tables and ``bench.json`` (``"complete": true``).

    Runs whose folders are complete (:func:`run_state`) are kept; partial ones are removed and
    done again with the missing ones, by ``executor`` (entered by the caller; default:
    ``bench.executor``'s, :func:`~slamstop.bench.executors.make_executor`, entered here).
    Every run folder is checked before any is
    touched. ``skipped(summaries)`` is called once with the kept runs' summaries, before the
    others run; ``progress(summary)`` as each of them finishes."""
    from ..io.atomic import set_aside, write_text_atomic
    from .executors import make_executor

    specs = bench_runs(config, name)
    folders = [folder / world_label(s.config.sim.world) / f"seed_{s.config.sim.seed}" for s in specs]
    states = [run_state(s, f) for s, f in zip(specs, folders, strict=True)]
    summaries = [_done_summary(s, f) for s, f, st in zip(specs, folders, states, strict=True) if st == "complete"]
    todo = [(s, f) for s, f, st in zip(specs, folders, states, strict=True) if st != "complete"]
    for f, st in zip(folders, states, strict=True):
        if st == "partial":
            set_aside(f)
    if skipped is not None:
        skipped(list(summaries))
    with ExitStack() as stack:
        ex = executor if executor is not None else stack.enter_context(make_executor(config.bench))
        for summary in ex.run(todo):
            summaries.append(summary)
            if progress:
                progress(summary)
    runs = [(s.label, s.config.sim.seed, f) for s, f in zip(specs, folders, strict=True)]
    rows = tables_from_runs(folder, runs, criteria)
    write_text_atomic(folder / "bench.json", json.dumps({"config": config.to_dict(), "runs": [
        s.to_dict() for s in sorted(summaries, key=lambda s: (s.world, s.seed))], "complete": True},
        indent=2, default=float) + "\n")
    return rows


def check_resume(config: RunConfig, out_dir: str | os.PathLike[str]) -> None:
    """Before a sweep takes up ``out_dir`` (an earlier sweep's folder): every run folder there
    is checked (:func:`run_state`), so a different configuration is refused before anything
    in the folder changes."""
    out = Path(out_dir)
    if not (out / "bench.json").is_file():
        return
    for s in bench_runs(config, out_dir):
        run_state(s, out / world_label(s.config.sim.world) / f"seed_{s.config.sim.seed}")


@contextmanager
def sweep_folder(out_dir: str | os.PathLike[str], *, overwrite: bool = False) -> Iterator[Path]:
    """The folder of a sweep (``bench``, ``study``): filled in place and resumable
    (:func:`~slamstop.io.atomic.resumable_dir`: absent, empty, or an earlier sweep's folder
    with ``bench.json``); with ``overwrite``, a new sweep written whole in a staged folder that
    replaces ``out_dir`` when complete (:func:`~slamstop.io.atomic.staged_dir`)."""
    from ..io.atomic import resumable_dir, staged_dir

    if overwrite:
        with staged_dir(out_dir, overwrite=True, keep_partial=has_runs, marker="bench.json") as folder:
            yield folder
        return
    with resumable_dir(out_dir, marker="bench.json") as (folder, _):
        yield folder


def run_bench(config: RunConfig, out_dir: str | os.PathLike[str], *,
              progress: Callable[[RunSummary], None] | None = None, overwrite: bool = False,
              skipped: Callable[[list[RunSummary]], None] | None = None,
              executor: Executor | None = None) -> list[dict[str, Any]]:
    """Run the whole experiment; returns the result rows (one per world, seed and criterion).

    Every run monitors ``stopping.monitored()`` (at least one criterion is needed). Criteria
    and worlds are checked before anything runs. ``progress(summary)`` is called as each run
    finishes (``skipped(summaries)`` once for the runs an earlier sweep completed).
    ``OUT/bench.json`` holds the configuration and the run summaries. The runs are done by
    ``executor`` (default: the one ``bench.executor`` names), entered before the folder is
    touched (a Ray cluster that cannot be reached leaves no folder).

    The bench folder is :func:`sweep_folder`: filled in place, each run folder whole or
    partial-marked; the same call again takes it up (complete runs kept, the others done,
    the tables rebuilt); a run folder of a different configuration is refused. ``bench.json``
    says ``"complete": true`` once the tables are written; interrupted, ``false`` and the
    reason. ``overwrite`` replaces ``out_dir`` whole with a new sweep.
    """
    from .executors import make_executor

    criteria = check_bench(config)
    if not overwrite:
        check_resume(config, out_dir)
    with (executor if executor is not None else make_executor(config.bench)) as ex, \
            sweep_folder(out_dir, overwrite=overwrite) as folder:
        return bench_into(config, folder, out_dir, criteria, progress=progress, skipped=skipped, executor=ex)
    raise AssertionError("unreachable")  # pragma: no cover (mypy: a context manager may swallow)
