import math

import pytest

from slamstop.bench.table import aggregate, format_latex, format_markdown, read_csv, rows_from_records, write_csv
from slamstop.stopping import StepRecord


def _records(times, d_opts, areas, coverages):
    out = []
    for k, (t, u, a, c) in enumerate(zip(times, d_opts, areas, coverages, strict=True)):
        out.append(StepRecord.from_dict({
            "step": k, "time_s": t, "distance_m": t * 0.1, "nodes": 10 * (k + 1), "edges": 12 * (k + 1),
            "loop_closures": k, "optimizations": k // 2, "log_spanning_trees": 1.0, "d_opt": u,
            "known_area_m2": a, "entropy": 1.0,
            "truth": {"coverage": c, "ate_rmse_m": 0.01 * k, "map_rmse_m": 0.1, "map_max_m": 0.3},
        }))
    return out


CRITERIA = ["temporal:limit_s=300", "coverage:fraction=0.9", "gamma:threshold=2,window=2"]


def _two_seeds():
    # seed 0: U grows 10 % per step then flattens; area as well; coverage reaches 0.95 at step 4
    r0 = _records([100, 200, 300, 400, 500, 600], [100, 110, 121, 121.5, 121.6, 121.7],
                  [50, 60, 70, 70.2, 70.3, 70.3], [0.5, 0.6, 0.8, 0.85, 0.95, 0.96])
    # seed 1: never reaches 90 % coverage
    r1 = _records([150, 250, 350, 450, 550, 650], [100, 130, 131, 131.5, 131.6, 131.6],
                  [50, 60, 61, 61.1, 61.1, 61.1], [0.5, 0.6, 0.7, 0.8, 0.85, 0.86])
    return rows_from_records("room", 0, r0, CRITERIA) + rows_from_records("room", 1, r1, CRITERIA)


def test_rows_hold_the_metrics_at_the_trigger():
    rows = _two_seeds()
    by = {(r["seed"], r["criterion"]): r for r in rows}
    t0 = by[(0, "temporal:limit_s=300")]
    assert (t0["step"], t0["time_s"], t0["area_m2"], t0["nodes"]) == (2, 300, 70, 30)
    assert t0["coverage_pct"] == pytest.approx(80.0)
    assert t0["degree"] == pytest.approx(2 * 36 / 30)
    # gamma, seed 0: Γ_3 = 100*(0.5/121) + 100*(0.2/70) = 0.699 < 2, Γ_4 = 0.0826 + 0.1425 < 2 -> fires at step 4
    assert by[(0, "gamma:threshold=2,window=2")]["step"] == 4
    # seed 1: Γ_2 = 100/130 + 100/60 = 2.44 >= 2; Γ_3 = 0.38 + 0.16, Γ_4 < 2 -> step 4
    assert by[(1, "gamma:threshold=2,window=2")]["step"] == 4
    assert by[(0, "coverage:fraction=0.9")]["step"] == 4
    never = by[(1, "coverage:fraction=0.9")]
    assert never["fired"] is False and math.isnan(never["time_s"])


def test_aggregate_orders_by_time_and_marks_never_fired():
    table = aggregate(_two_seeds())
    # mean trigger times: temporal (300 + 350)/2, coverage 500 (one seed), gamma (500 + 550)/2
    assert [a.criterion for a in table] == [
        "temporal:limit_s=300", "coverage:fraction=0.9", "gamma:threshold=2,window=2",
    ]
    temporal = table[0]
    assert temporal.fired == 2 and temporal.mean["time_s"] == pytest.approx(325.0)  # 300 and 350
    assert temporal.std["time_s"] == pytest.approx(math.sqrt(2 * 25.0**2))
    cov = table[1]
    assert (cov.fired, cov.runs) == (1, 2)
    md = format_markdown(table)
    assert "| room | `coverage:fraction=0.9` | 1/2 | 500 |" in md
    assert "325 ± 35" in md


def test_never_fired_anywhere_shows_infinity():
    r = _records([100, 200], [100, 200], [10, 20], [0.1, 0.2])
    table = aggregate(rows_from_records("house", 0, r, ["coverage:fraction=0.99"]))
    md = format_markdown(table)
    assert "| house | `coverage:fraction=0.99` | 0/1 | ∞ | — |" in md
    tex = format_latex(table)
    assert r"$\infty$" in tex and r"\texttt{coverage:fraction=0.99}" in tex


def test_csv_round_trip(tmp_path):
    rows = _two_seeds()
    write_csv(tmp_path / "results.csv", rows)
    back = read_csv(tmp_path / "results.csv")
    assert len(back) == len(rows)
    for a, b in zip(rows, back, strict=True):
        for k, v in a.items():
            if isinstance(v, float) and math.isnan(v):
                assert math.isnan(b[k])
            else:
                assert b[k] == pytest.approx(v) if isinstance(v, float) else b[k] == v
    assert format_markdown(aggregate(back)) == format_markdown(aggregate(rows))
