"""Stop or switch: the first criterion switches the explorer to active loop closing."""

from __future__ import annotations

import pytest

from slamstop.bench.run import run_exploration
from slamstop.bench.study import RecordedRun, switch_gain
from slamstop.config import RunConfig


def _cfg(**values: object) -> RunConfig:
    return RunConfig().with_values({"sim.world": "house", "sim.seed": 1, "sim.max_time": 90.0, **values})


def test_after_the_switch_only_revisits() -> None:
    plain = run_exploration(_cfg())
    switched = run_exploration(_cfg(**{"stopping.switch": "temporal:limit_s=30"}))
    k = switched.agent.monitor.trigger("temporal:limit_s=30").step
    assert k is not None and switched.agent.exploiting
    after = switched.agent.outcomes[k + 1:]
    assert after and all(o.kind in ("revisit", "recovery") for o in after)
    # the same run without the switch keeps exploring frontiers after 30 s (so the test can fail)
    assert any(o.kind == "frontier" and o.start_time > 30.0 for o in plain.agent.outcomes)
    # identical up to the switch (the switch acts from the next step on)
    assert [r.to_dict() for r in switched.records[: k + 1]] == [r.to_dict() for r in plain.records[: k + 1]]
    gain = switch_gain(RecordedRun("house", 1, switched.records), "temporal:limit_s=30")
    assert gain is not None and gain.switch_time_s == switched.records[k].time_s
    assert gain.end_time_s == switched.records[-1].time_s
    assert gain.ate_at_end_m == pytest.approx(switched.records[-1].truth["ate_rmse_m"])
    assert switch_gain(RecordedRun("house", 1, switched.records), "temporal:limit_s=1e6") is None


def test_switch_then_stop_ends_the_run() -> None:
    res = run_exploration(_cfg(**{"stopping.switch": "temporal:limit_s=20", "stopping.stop": "temporal:limit_s=45"}))
    assert res.records[-1].time_s >= 45.0 and all(r.time_s < 45.0 for r in res.records[:-1])
    assert res.config.stopping.monitored() == ("temporal:limit_s=20", "temporal:limit_s=45")
