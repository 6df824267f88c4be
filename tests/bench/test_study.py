"""Stop quality against hand-made runs with known answers, and the study end to end."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from slamstop.bench.study import (
    RecordedRun,
    aggregate_stops,
    bootstrap_mean,
    evaluate_runs,
    plot_tradeoff,
    run_study,
    sensitivity,
    stop_quality,
)
from slamstop.config import RunConfig
from slamstop.errors import ConfigError
from slamstop.stopping import StepRecord

COVERAGE = [0.1, 0.3, 0.5, 0.7, 0.85, 0.9, 0.95, 0.97, 0.98, 0.98, 0.98]


def _run(coverage: list[float] = COVERAGE, world: str = "w", seed: int = 0, ate: float = 0.01) -> RecordedRun:
    recs = [StepRecord(step=k, time_s=10.0 * k, distance_m=2.0 * k, nodes=k + 1, edges=k, loop_closures=0,
                       optimizations=0, log_spanning_trees=float(k), d_opt=100.0 * (1 + k),
                       known_area_m2=10.0 * (1 + k), entropy=1.0,
                       truth={"coverage": c, "ate_rmse_m": ate * (k + 1), "map_rmse_m": 0.02})
            for k, c in enumerate(coverage)]
    return RecordedRun(world, seed, recs)


def test_stop_quality_by_hand() -> None:
    # final coverage 0.98; 0.95 x 0.98 = 0.931 is first reached at t = 60 s (0.95)
    early, late, never = stop_quality(_run(), ["temporal:limit_s=30", "temporal:limit_s=90", "coverage:fraction=0.999"])
    assert early.fired and early.time_s == 30.0 and early.coverage == 0.7 and early.waste_s == 0.0
    assert early.premature  # 0.7 < 0.9 x 0.98
    assert early.ate_rmse_m == pytest.approx(0.04) and early.t95_s == 60.0 and early.final_coverage == 0.98
    assert late.fired and late.waste_s == 30.0 and not late.premature and late.coverage == 0.98
    # never fired: the run went on to its last record (100 s): 40 s wasted, not premature
    assert not never.fired and math.isnan(never.time_s) and never.waste_s == 40.0 and not never.premature
    # the premature boundary: 0.9 x 0.98 = 0.882; 0.9 at 50 s is not premature, 0.85 at 40 s is
    at50, at40 = stop_quality(_run(), ["temporal:limit_s=50", "temporal:limit_s=40"])
    assert not at50.premature and at40.premature


def test_stop_quality_needs_truth() -> None:
    run = _run()
    bare = RecordedRun("w", 0, [StepRecord(**{**r.to_dict(), "truth": None}) for r in run.records])
    with pytest.raises(ConfigError, match=r"w seed 0 step 0: the stop quality needs truth\.coverage"):
        stop_quality(bare, ["temporal:limit_s=30"])
    with pytest.raises(ConfigError, match="no step records"):
        stop_quality(RecordedRun("w", 1, []), ["temporal:limit_s=30"])


def test_bootstrap_against_a_loop() -> None:
    values = [1.0, 2.0, 4.0, math.nan, 8.0]
    est = bootstrap_mean(values, np.random.default_rng(5), n_boot=500)
    rng = np.random.default_rng(5)
    x = np.array([1.0, 2.0, 4.0, 8.0])
    idx = rng.integers(0, 4, size=(500, 4))
    means = sorted(float(np.mean(x[row])) for row in idx)
    assert est.mean == 3.75 and est.n == 4
    assert est.lo == pytest.approx(np.quantile(means, 0.025)) and est.hi == pytest.approx(np.quantile(means, 0.975))
    assert bootstrap_mean([2.0, 2.0], np.random.default_rng(0)).lo == 2.0
    assert bootstrap_mean([math.nan], np.random.default_rng(0)).n == 0


def test_aggregate_per_world_and_overall() -> None:
    runs = [_run(world="a", seed=0), _run(world="a", seed=1, coverage=[0.5] * 4 + [0.99] * 7), _run(world="b")]
    stops = evaluate_runs(runs, ["temporal:limit_s=30"])
    aggs = {(g.world, g.criterion): g for g in aggregate_stops(stops, n_boot=200)}
    a = aggs[("a", "temporal:limit_s=30")]
    assert a.runs == 2 and a.fired.mean == 1.0 and a.premature.mean == 1.0   # 0.7 and 0.5 at 30 s
    assert a.coverage.mean == pytest.approx(0.6) and a.time_s.mean == 30.0
    assert aggs[("all", "temporal:limit_s=30")].runs == 3


def test_sensitivity_equals_replay_of_each_spec() -> None:
    runs = [_run(seed=s, coverage=[c * (1 - 0.01 * s) for c in COVERAGE]) for s in range(3)]
    rows = sensitivity(runs, [1.0, 50.0], [1, 2])
    assert [(r.threshold, r.window) for r in rows] == [(1.0, 1), (1.0, 2), (50.0, 1), (50.0, 2)]
    for r in rows:
        q = evaluate_runs(runs, [f"gamma:threshold={r.threshold},window={r.window}"])
        assert r.fired == sum(s.fired for s in q) / 3 and r.premature == sum(s.premature for s in q) / 3
        assert r.waste_s == pytest.approx(np.mean([s.waste_s for s in q]))
    from matplotlib.figure import Figure

    ax = Figure().subplots()
    plot_tradeoff(ax, rows, mark=(50.0, 1))
    assert len(ax.lines) == 3  # one line per window and the mark


def test_run_study_writes_stops_csv(tmp_path) -> None:
    cfg = RunConfig().with_values({"bench.worlds": ["room"], "bench.seeds": 2, "bench.jobs": 2, "sim.max_time": 40.0,
                                   "stopping.criteria": ["temporal:limit_s=20", "gamma", "gamma_smooth"],
                                   "stopping.stop_when_done": False})
    aggs = run_study(cfg, tmp_path)
    with (tmp_path / "stops.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * 3
    assert {"world", "seed", "criterion", "fired", "time_s", "coverage", "waste_s", "premature"} <= set(rows[0])
    temporal = [r for r in rows if r["criterion"] == "temporal:limit_s=20"]
    assert all(r["fired"] == "True" and 20.0 <= float(r["time_s"]) < 40.0 for r in temporal)
    assert {a.criterion for a in aggs} == {"temporal:limit_s=20", "gamma", "gamma_smooth"}
    assert "| room | `gamma` | 2 |" in (tmp_path / "study.md").read_text()
    assert (tmp_path / "figures" / "tradeoff.svg").stat().st_size > 1000

    # the same study again is resumed: every run is kept, the evaluation is rebuilt
    class NoRuns:
        def __enter__(self):
            return self

        def __exit__(self, *exc):
            pass

        def run(self, tasks):
            assert not tasks, "a complete study's runs were run again"
            yield from ()

    before = (tmp_path / "stops.csv").read_bytes()
    (tmp_path / "stops.csv").unlink()
    kept: list = []
    run_study(cfg, tmp_path, executor=NoRuns(), skipped=kept.extend)
    assert (tmp_path / "stops.csv").read_bytes() == before and len(kept) == 2
    assert json.loads((tmp_path / "bench.json").read_text())["complete"] is True


def test_study_cli_and_preset(tmp_path, capsys) -> None:
    from slamstop.cli import main
    from slamstop.config import STUDY_CRITERIA, get_preset

    study = get_preset("study")
    assert study.stopping.criteria == STUDY_CRITERIA and not study.stopping.stop_when_done  # runs go to the end
    assert study.bench.seeds >= 20 and len(study.bench.worlds) in (2, 4)
    out = tmp_path / "s"
    assert main(["study", "--world", "room", "--seeds", "1", "--max-time", "25", "--jobs", "1",
                 "--criteria", "temporal:limit_s=10", "--out", str(out)]) == 0
    assert "| room | `temporal:limit_s=10` | 1 |" in capsys.readouterr().out
    assert (out / "stops.csv").read_text().count("\n") == 2
    assert main(["study", "--seeds", "0", "--out", str(tmp_path / "bad")]) == 2
    assert "bench.seeds must be an integer in [1, 100000], got 0" in capsys.readouterr().err
