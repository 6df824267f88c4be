"""Which criterion, which threshold: the quality of each criterion's stop over many runs.

For one simulated run (its step records, each with ``truth.coverage``) and one criterion:

* ``time_s``, ``coverage`` (a fraction), ``map_rmse_m``, ``ate_rmse_m`` at the record where
  the criterion first fires (NaN if it never fires);
* ``final_coverage``: the coverage of the run's last record; ``t95_s``: the time of the first
  record whose coverage reaches ``0.95 × final_coverage``;
* ``waste_s = max(0, stop time − t95_s)``: time spent after the run had 95 % of what it would
  ever cover (a criterion that never fires runs to the hard limit: its waste is counted up to
  the last record);
* ``premature``: the coverage at the stop is below ``0.9 × final_coverage``.

:func:`aggregate_stops` summarises them per world and overall, with 95 % bootstrap
confidence intervals over runs; :func:`sensitivity` replays a grid of Γ_th × w on the recorded
runs (no new runs: the criteria are pure functions of the records); :func:`plot_tradeoff`
draws premature rate against waste. :func:`run_study` runs the explorations (as ``bench``
does) and writes it all (``slamstop study``).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import RunConfig
from ..errors import ConfigError
from ..io.atomic import save_figure, write_text_atomic
from ..stopping import StepRecord, replay
from .run import RunSummary

if TYPE_CHECKING:
    from .executors import Executor

__all__ = [
    "StopQuality", "Estimate", "StopAggregate", "RecordedRun", "stop_quality", "evaluate_runs", "aggregate_stops",
    "bootstrap_mean", "sensitivity", "SensitivityRow", "plot_tradeoff", "write_stops_csv", "format_study_markdown",
    "run_study", "WASTE_FRACTION", "PREMATURE_FRACTION",
]

#: waste counts from the first record with coverage >= this fraction of the final coverage
WASTE_FRACTION = 0.95
#: a stop is premature when its coverage is below this fraction of the final coverage
PREMATURE_FRACTION = 0.9


@dataclass(frozen=True)
class RecordedRun:
    """One run's records, with its world label and seed."""

    world: str
    seed: int
    records: Sequence[StepRecord]


@dataclass(frozen=True)
class StopQuality:
    """One criterion on one run (a row of ``stops.csv``)."""

    world: str
    seed: int
    criterion: str
    fired: bool
    step: int | None
    time_s: float
    coverage: float
    waste_s: float
    premature: bool
    map_rmse_m: float
    ate_rmse_m: float
    final_coverage: float
    final_time_s: float
    t95_s: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _coverage(rec: StepRecord, world: str, seed: int) -> float:
    truth = rec.truth or {}
    value = truth.get("coverage")
    if not isinstance(value, (int, float)):
        raise ConfigError(f"{world} seed {seed} step {rec.step}: the stop quality needs truth.coverage "
                          "(simulated runs only)")
    return float(value)


def _truth(rec: StepRecord, key: str) -> float:
    value = (rec.truth or {}).get(key)
    return float(value) if isinstance(value, (int, float)) else math.nan


def stop_quality(run: RecordedRun, specs: Sequence[str]) -> list[StopQuality]:
    """The stop quality of every criterion in ``specs`` on ``run`` (criteria replayed)."""
    recs = list(run.records)
    if not recs:
        raise ConfigError(f"{run.world} seed {run.seed}: no step records")
    cov = [_coverage(r, run.world, run.seed) for r in recs]
    final, end = cov[-1], recs[-1].time_s
    t95 = next(r.time_s for r, c in zip(recs, cov, strict=True) if c >= WASTE_FRACTION * final)
    by_step = {r.step: (r, c) for r, c in zip(recs, cov, strict=True)}
    out = []
    for trig in replay(recs, list(specs)):
        if trig.fired and trig.step is not None:
            rec, c = by_step[trig.step]
            out.append(StopQuality(run.world, run.seed, trig.criterion, True, trig.step, rec.time_s, c,
                                   max(0.0, rec.time_s - t95), c < PREMATURE_FRACTION * final,
                                   _truth(rec, "map_rmse_m"), _truth(rec, "ate_rmse_m"), final, end, t95))
        else:
            out.append(StopQuality(run.world, run.seed, trig.criterion, False, None, math.nan, math.nan,
                                   max(0.0, end - t95), False, math.nan, math.nan, final, end, t95))
    return out


def evaluate_runs(runs: Iterable[RecordedRun], specs: Sequence[str]) -> list[StopQuality]:
    """:func:`stop_quality` of every run, in order."""
    return [q for run in runs for q in stop_quality(run, specs)]


@dataclass(frozen=True)
class Estimate:
    """A mean with its 95 % bootstrap confidence interval (NaN where there is no value)."""

    mean: float
    lo: float
    hi: float
    n: int

    def format(self, scale: float = 1.0, decimals: int = 1) -> str:
        if self.n == 0 or not math.isfinite(self.mean):
            return "–"
        m, lo, hi = (scale * v for v in (self.mean, self.lo, self.hi))
        return f"{m:.{decimals}f} [{lo:.{decimals}f}, {hi:.{decimals}f}]"


def bootstrap_mean(values: Sequence[float], rng: np.random.Generator, n_boot: int = 2000,
                   level: float = 0.95) -> Estimate:
    """Mean and percentile bootstrap interval of the finite values."""
    x = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if len(x) == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    means = x[rng.integers(0, len(x), size=(n_boot, len(x)))].mean(axis=1)
    a = (1.0 - level) / 2.0
    return Estimate(float(x.mean()), float(np.quantile(means, a)), float(np.quantile(means, 1.0 - a)), len(x))


@dataclass(frozen=True)
class StopAggregate:
    """One criterion over the runs of one world (or ``all``)."""

    world: str
    criterion: str
    runs: int
    fired: Estimate          # fraction of runs in which it fired
    premature: Estimate      # fraction of runs with a premature stop
    waste_s: Estimate
    coverage: Estimate       # at the stop (fired runs)
    time_s: Estimate         # of the stop (fired runs)
    ate_rmse_m: Estimate


def aggregate_stops(stops: Sequence[StopQuality], *, seed: int = 0, n_boot: int = 2000) -> list[StopAggregate]:
    """Per (world, criterion) and per (``all``, criterion), in the order first seen; the
    intervals resample runs (seeds) with replacement (``seed`` fixes the resampling)."""
    rng = np.random.default_rng(seed)
    worlds = list(dict.fromkeys(s.world for s in stops))
    criteria = list(dict.fromkeys(s.criterion for s in stops))
    out = []
    for world in [*worlds, "all"] if len(worlds) > 1 else worlds:
        for crit in criteria:
            sel = [s for s in stops if s.criterion == crit and (world == "all" or s.world == world)]
            if not sel:
                continue

            def est(values: Iterable[float]) -> Estimate:
                return bootstrap_mean(list(values), rng, n_boot)

            out.append(StopAggregate(
                world, crit, len(sel), est(float(s.fired) for s in sel), est(float(s.premature) for s in sel),
                est(s.waste_s for s in sel), est(s.coverage for s in sel if s.fired),
                est(s.time_s for s in sel if s.fired), est(s.ate_rmse_m for s in sel if s.fired)))
    return out


_CSV = [f.name for f in fields(StopQuality)]


def write_stops_csv(path: str | os.PathLike[str], stops: Iterable[StopQuality]) -> None:
    """``stops.csv``: one row per run and criterion (NaN and None as empty cells)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=_CSV, lineterminator="\n")
    w.writeheader()
    for s in stops:
        w.writerow({k: ("" if v is None or (isinstance(v, float) and math.isnan(v)) else v)
                    for k, v in s.to_dict().items()})
    write_text_atomic(path, buf.getvalue())


def format_study_markdown(aggs: Sequence[StopAggregate]) -> str:
    """A docs-ready table: fired, premature, waste, coverage, time and ATE at the stop."""
    head = ("| world | criterion | runs | fired % | premature % | waste (s) | coverage at stop % | stop time (s) "
            "| ATE at stop (m) |\n|---|---|---|---|---|---|---|---|---|\n")
    rows = [f"| {a.world} | `{a.criterion}` | {a.runs} | {a.fired.format(100, 0)} | {a.premature.format(100, 0)} | "
            f"{a.waste_s.format(1, 0)} | {a.coverage.format(100, 1)} | {a.time_s.format(1, 0)} | "
            f"{a.ate_rmse_m.format(1, 3)} |" for a in aggs]
    return head + "\n".join(rows) + "\n"


@dataclass(frozen=True)
class SensitivityRow:
    """One (Γ_th, w) of the paper's criterion over all runs."""

    threshold: float
    window: int
    fired: float
    premature: float
    waste_s: float
    coverage: float
    time_s: float


def sensitivity(runs: Sequence[RecordedRun], thresholds: Sequence[float], windows: Sequence[int],
                template: str = "gamma:threshold={threshold},window={window}") -> list[SensitivityRow]:
    """Replay ``template`` for every (threshold, window) on every run; means over runs
    (``coverage`` and ``time_s`` over the runs where it fired)."""
    out = []
    for th in thresholds:
        for w in windows:
            spec = template.format(threshold=th, window=w)
            q = evaluate_runs(runs, [spec])
            fired = [s for s in q if s.fired]
            out.append(SensitivityRow(
                float(th), int(w), len(fired) / len(q), sum(s.premature for s in q) / len(q),
                float(np.mean([s.waste_s for s in q])),
                float(np.mean([s.coverage for s in fired])) if fired else math.nan,
                float(np.mean([s.time_s for s in fired])) if fired else math.nan))
    return out


def plot_tradeoff(ax: Any, rows: Sequence[SensitivityRow], *, mark: tuple[float, int] | None = (2.0, 3)) -> None:
    """Premature-stop rate (y) against mean waste (x), one line per window w through the
    thresholds (labelled), the paper's (Γ_th, w) marked."""
    windows = sorted({r.window for r in rows})
    for w in windows:
        sel = sorted((r for r in rows if r.window == w), key=lambda r: r.threshold)
        ax.plot([r.waste_s for r in sel], [100 * r.premature for r in sel], "o-", ms=3, label=f"w = {w}")
        for r in sel:
            ax.annotate(f"{r.threshold:g}", (r.waste_s, 100 * r.premature), fontsize=6,
                        textcoords="offset points", xytext=(2, 2))
    if mark is not None:
        hit = [r for r in rows if r.threshold == mark[0] and r.window == mark[1]]
        if hit:
            ax.plot([hit[0].waste_s], [100 * hit[0].premature], "k*", ms=12,
                    label=f"paper (Γ_th = {mark[0]:g} %, w = {mark[1]})")
    ax.set_xlabel("mean waste after 95 % of the final coverage (s)")
    ax.set_ylabel("premature stops (% of runs)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


#: the Γ_th × w grid of the sensitivity study (the paper's (2, 3) is in it)
THRESHOLDS = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
WINDOWS = (1, 2, 3, 4, 5)


def run_study(config: RunConfig, out_dir: str | os.PathLike[str], *,
              progress: Callable[[RunSummary], None] | None = None, overwrite: bool = False,
              skipped: Callable[[list[RunSummary]], None] | None = None,
              executor: Executor | None = None) -> list[StopAggregate]:
    """Run the explorations as ``bench`` does (``OUT/<world>/seed_<k>/`` and its tables), then
    the evaluation: ``OUT/stops.csv``, ``OUT/study.md`` (per-world and overall table, the
    sensitivity table) and ``OUT/figures/tradeoff.{png,svg}``.

    The study folder is a sweep folder as :func:`~slamstop.bench.sweep.run_bench`'s (filled in
    place and resumable: the same call again keeps the complete runs; ``overwrite`` replaces
    ``out_dir`` whole); ``progress``, ``skipped`` and ``executor`` as there."""
    from .executors import make_executor
    from .sweep import check_bench, check_resume, sweep_folder

    criteria = check_bench(config)
    if not overwrite:
        check_resume(config, out_dir)
    with (executor if executor is not None else make_executor(config.bench)) as ex, \
            sweep_folder(out_dir, overwrite=overwrite) as folder:
        return _study_into(config, folder, out_dir, criteria, progress=progress, skipped=skipped, executor=ex)
    raise AssertionError("unreachable")  # pragma: no cover (mypy: a context manager may swallow)


def _study_into(config: RunConfig, out: Path, name: str | os.PathLike[str], criteria: tuple[str, ...], *,
                progress: Callable[[RunSummary], None] | None = None,
                skipped: Callable[[list[RunSummary]], None] | None = None,
                executor: Executor | None = None) -> list[StopAggregate]:
    from matplotlib.figure import Figure

    from ..io.atomic import mark_run_json
    from ..io.steplog import read_steps
    from .sweep import bench_into, bench_runs

    bench_into(config, out, name, criteria, progress=progress, skipped=skipped, executor=executor)
    mark_run_json(out, False, "evaluating the stops", name="bench.json")  # complete again at the end
    runs = [RecordedRun(s.label, s.config.sim.seed, read_steps(out / Path(s.out_dir).relative_to(Path(name))
                                                               / "steps.jsonl", StepRecord.from_dict))
            for s in bench_runs(config, name)]
    specs = config.stopping.monitored()
    stops = evaluate_runs(runs, specs)
    write_stops_csv(out / "stops.csv", stops)
    aggs = aggregate_stops(stops)
    rows = sensitivity(runs, THRESHOLDS, WINDOWS)
    sens = ("| Γ_th (%) | w | fired % | premature % | waste (s) | coverage at stop % | stop time (s) |\n"
            "|---|---|---|---|---|---|---|\n" + "\n".join(
                f"| {r.threshold:g} | {r.window} | {100 * r.fired:.0f} | {100 * r.premature:.0f} | {r.waste_s:.0f} | "
                f"{100 * r.coverage:.1f} | {r.time_s:.0f} |" for r in rows) + "\n")
    write_text_atomic(out / "study.md", "## Stops\n\n" + format_study_markdown(aggs)
                      + "\n## Γ_th × w (all runs)\n\n" + sens)
    (out / "figures").mkdir(exist_ok=True)
    fig = Figure(figsize=(6.5, 4.5))
    plot_tradeoff(fig.subplots(), rows)
    fig.tight_layout()
    save_figure(fig, out / "figures" / "tradeoff", formats=("png", "svg"))
    mark_run_json(out, True, name="bench.json")
    return aggs


@dataclass(frozen=True)
class SwitchGain:
    """"Stop or switch": the state when the switch criterion fired against the run's end
    (after active loop closing until the stop criterion or the time limit)."""

    world: str
    seed: int
    switch_time_s: float
    end_time_s: float
    ate_at_switch_m: float
    ate_at_end_m: float
    map_rmse_at_switch_m: float
    map_rmse_at_end_m: float
    d_opt_at_switch: float
    d_opt_at_end: float
    coverage_at_switch: float
    coverage_at_end: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def switch_gain(run: RecordedRun, switch: str) -> SwitchGain | None:
    """What the time after the switch bought (``None`` if the switch never fired)."""
    recs = list(run.records)
    trig = replay(recs, [switch])[0]
    if not trig.fired or trig.step is None or not recs:
        return None
    at = next(r for r in recs if r.step == trig.step)
    end = recs[-1]
    return SwitchGain(run.world, run.seed, at.time_s, end.time_s, _truth(at, "ate_rmse_m"), _truth(end, "ate_rmse_m"),
                      _truth(at, "map_rmse_m"), _truth(end, "map_rmse_m"), at.d_opt, end.d_opt,
                      _truth(at, "coverage"), _truth(end, "coverage"))
