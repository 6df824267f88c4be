"""Composition, the Monitor, and replay of a written log equal to online evaluation."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from slamstop.errors import ConfigError, FormatError
from slamstop.io.steplog import StepLogWriter, read_steps
from slamstop.stopping import (
    AllOf,
    AnyOf,
    DOpt,
    Gamma,
    Monitor,
    StepRecord,
    Temporal,
    format_criterion,
    parse_criterion,
    replay,
)

from _stopping_records import first_stop, record, run_from_changes


def test_any_fires_at_the_first_child() -> None:
    # time 10 s per step: temporal:limit_s=30 holds from step 3; dopt 10 reached at step 2
    recs = [record(k, d_opt=u) for k, u in enumerate([1.0, 5.0, 10.0, 1.0, 1.0])]
    assert first_stop(AnyOf(Temporal(30), DOpt(10)), recs) == 2
    assert first_stop(AnyOf(Temporal(30), DOpt(100)), recs) == 3
    assert first_stop(AnyOf(Temporal(300), DOpt(100)), recs) is None


def test_all_needs_every_child_at_the_same_record() -> None:
    # dopt >= 10 only at step 2; temporal:limit_s=30 from step 3: never together
    recs = [record(k, d_opt=u) for k, u in enumerate([1.0, 5.0, 10.0, 1.0, 12.0])]
    assert first_stop(AllOf(Temporal(30), DOpt(10)), recs) == 4
    assert first_stop(AllOf(Temporal(30), DOpt(11), DOpt(12)), recs) == 4
    assert first_stop(AllOf(Temporal(30), DOpt(13)), recs) is None
    v = AllOf(Temporal(0.5), DOpt(10)).update(recs[4])
    assert v.stop and v.value == 2.0 and "2/2 criteria hold" in v.reason


def test_composites_feed_every_record_to_every_child() -> None:
    # Γ is below 2 from step 1 on; time reaches 30 s at step 3. all(temporal, gamma:window=2):
    # gamma's streak is 3 at step 3, so all fires at step 3. A short-circuiting `all` that
    # skipped gamma while temporal was false would only fire at step 5.
    recs = run_from_changes([(0.5, 0.5)] * 6)
    assert first_stop(AllOf(Temporal(30), Gamma(window=2)), recs) == 3
    # same for any: a child that fires late must still have seen all records
    assert first_stop(AnyOf(Temporal(1000), Gamma(window=2)), recs) == 2


def test_composite_errors() -> None:
    with pytest.raises(ConfigError, match=r"any\(\.\.\.\) needs at least one criterion"):
        AnyOf()
    with pytest.raises(ConfigError, match=r"is not a criterion"):
        AllOf("gamma")  # type: ignore[arg-type]


def _run() -> list[StepRecord]:
    # time 10 s per step. Γ: 110, 1.5, 0.5, 0.5, 10, 0.5 -> gamma fires at step 4 (low at 2,3,4)
    # coverage: truth 0.5 + 0.1 k -> 0.9 at step 4 (0.5 + 0.4); frontiers: 3,2,1,0,.. at step 3
    recs = run_from_changes([(50, 60), (1, 0.5), (0.5, 0), (0.2, 0.3), (5, 5), (0.5, 0)])
    return [replace(r, frontiers=max(0, 3 - r.step), truth={"coverage": round(0.5 + 0.1 * r.step, 6)})
            for r in recs]


SPECS = ["gamma", "temporal:limit_s=25", "coverage:fraction=0.9", "frontiers", "dopt:target=1e9"]


def test_monitor_latches_first_firing_with_a_snapshot() -> None:
    recs = _run()
    m = Monitor(SPECS)
    fired_at: dict[str, int] = {}
    for r in recs:
        for t in m.update(r):
            fired_at[t.criterion] = r.step
    assert fired_at == {"gamma": 4, "temporal:limit_s=25": 3, "coverage:fraction=0.9": 4,
                        "frontiers": 3}
    assert not m.done
    g = m.trigger("gamma")
    assert g.fired and g.step == 4 and g.time_s == 40.0
    assert g.snapshot == recs[4]
    assert g.value == pytest.approx(0.5)
    never = m.trigger("dopt:target=1e9")
    assert not never.fired and never.step is None and never.snapshot is None
    assert [t.criterion for t in m.triggers] == SPECS
    assert m.requires_truth
    d = g.to_dict()
    assert d["snapshot"]["d_opt"] == recs[4].d_opt and d["step"] == 4


def test_monitor_done_and_reset() -> None:
    recs = _run()
    m = Monitor(["temporal:limit_s=20", "frontiers"])
    for r in recs[:3]:
        m.update(r)
    assert not m.done  # frontiers == 0 only at step 3
    m.update(recs[3])
    assert m.done
    m.reset()
    assert not m.done and all(not t.fired for t in m.triggers)


def test_monitor_labels_and_errors() -> None:
    m = Monitor({"paper": Gamma(), "ten minutes": Temporal(600)})
    assert [t.criterion for t in m.triggers] == ["paper", "ten minutes"]
    m2 = Monitor([Gamma(window=4)])
    assert m2.triggers[0].criterion == format_criterion(Gamma(window=4))
    with pytest.raises(ConfigError, match=r"criterion given twice: gamma"):
        Monitor(["gamma", "gamma"])
    with pytest.raises(ConfigError, match=r"at least one criterion"):
        Monitor([])
    with pytest.raises(ConfigError, match=r"no criterion 'x' in this monitor"):
        m.trigger("x")
    m.update(record(2))
    with pytest.raises(FormatError, match=r"step records out of order: step 2 after step 2"):
        m.update(record(2))
    with pytest.raises(FormatError, match=r"step 3: time_s 1.0 goes back"):
        m.update(record(3, time_s=1.0))


def test_replay_of_written_log_equals_online(tmp_path: Path) -> None:
    recs = _run()
    specs = [*SPECS, "any(gamma:window=2,dopt:target=1e9)", "gamma:mode=mean"]
    online = Monitor(specs)
    path = tmp_path / "steps.jsonl"
    with StepLogWriter(path) as writer:
        for r in recs:
            writer.write(r)
            online.update(r)
    back = read_steps(path, StepRecord.from_dict)
    assert back == recs
    assert replay(back, specs) == online.triggers
    # and by independent derivation: any(gamma:window=2, ...) fires at step 3 (low at 2, 3)
    assert [t.step for t in replay(back, specs)] == [4, 3, 4, 3, None, 3, 4]


def test_replay_stops_at_done_and_accepts_objects() -> None:
    recs = _run()
    triggers = replay(iter(recs), [parse_criterion("temporal:limit_s=10")])
    assert triggers[0].step == 1
