"""run_exploration / explore_to_dir outputs and `slamstop explore`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from slamstop.bench.run import explore_to_dir
from slamstop.cli import main
from slamstop.graph import read_graph
from slamstop.io.steplog import read_steps
from slamstop.io.tum import read_tum
from slamstop.stopping import StepRecord


def test_explore_to_dir_writes_every_output(tmp_path) -> None:
    out = tmp_path / "run"
    res = explore_to_dir("room", out, seed=1, max_time=25.0)
    for name in ("steps.jsonl", "config.yaml", "graph.g2o", "map.yaml", "map.pgm", "trajectory.tum", "truth.tum",
                 "run.json", "figures/map_graph.png", "figures/utility_area.png"):
        assert (out / name).is_file(), name
    recs = read_steps(out / "steps.jsonl", StepRecord.from_dict)
    assert [r.to_dict() for r in recs] == [r.to_dict() for r in res.records]
    assert recs[-1].truth is not None and 0.0 < recs[-1].truth["coverage"] <= 1.0
    g = read_graph(out / "graph.g2o")
    assert g.n_nodes == recs[-1].nodes and g.n_edges == recs[-1].edges
    t_e, est = read_tum(out / "trajectory.tum")
    t_t, tru = read_tum(out / "truth.tum")
    assert len(est) == len(tru) == g.n_nodes and np.array_equal(t_e, t_t)
    # the ATE of the last record, recomputed from the written trajectories
    e = np.hypot(*(est[:, :2] - tru[:, :2]).T)
    assert math.sqrt(np.mean(e**2)) == pytest.approx(recs[-1].truth["ate_rmse_m"], abs=1e-6)
    run = json.loads((out / "run.json").read_text())
    assert run["seed"] == 1 and run["world"] == "room"
    assert run["sim_time_s"] == pytest.approx(25.0)
    assert run["wall_time_s"] > 0 and run["config"]["explore"]["utility"] == "per_metre"
    assert len(run["outcomes"]) == len(recs)
    # the start pose in the world frame: the first scan was taken there
    assert run["start_pose_world"] == pytest.approx(list(res.robot.scan_truth[0]))
    assert run["summary"] == res.summary(str(out)).to_dict()
    # false loop closures, recounted from the written graph and truth
    from slamstop.bench.metrics import false_closures

    assert run["summary"]["false_closures"] == recs[-1].truth["false_closures"] == false_closures(g, tru)
    from slamstop.config import load_config

    conf = load_config(out / "config.yaml")
    assert conf == res.config and conf.explore == res.agent.cfg and conf.slam == res.agent.slam.config
    assert conf.sim.world == "room" and conf.sim.seed == 1 and conf.sim.max_time == 25.0


def test_cli_explore(tmp_path, capsys) -> None:
    out = tmp_path / "cli"
    assert main(["explore", "--world", "room", "--seed", "2", "--max-time", "10", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "room seed 2" in text and "coverage" in text
    assert (out / "steps.jsonl").stat().st_size > 0


@pytest.mark.parametrize("args, match", [
    (["--world", "nowhere"], "unknown world"),
    (["--seed", "-1"], "--seed"),
    (["--max-time", "0"], "--max-time"),
])
def test_cli_explore_errors_one_line_exit_2(tmp_path, capsys, args, match) -> None:
    assert main(["explore", *args, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err
    assert not (tmp_path / "x" / "steps.jsonl").exists()


def test_criteria_are_monitored_and_can_end_the_run(tmp_path) -> None:
    out = tmp_path / "crit"
    res = explore_to_dir("room", out, seed=0, max_time=60.0, criteria=["temporal:limit_s=8"], stop_when_done=True)
    trig = res.agent.monitor.triggers[0]
    assert trig.fired
    # the run ended at the step the temporal criterion fired (the first at or after 8 s)
    assert res.records[-1].step == trig.step and res.records[-1].time_s >= 8.0
    assert all(r.time_s < 8.0 for r in res.records[:-1])
    run = json.loads((out / "run.json").read_text())
    assert run["triggers"][0]["criterion"] == "temporal:limit_s=8" and run["triggers"][0]["step"] == trig.step
    from slamstop.errors import ConfigError

    with pytest.raises(ConfigError):
        explore_to_dir("room", tmp_path / "bad", criteria=["nonsense:x=1"])
    assert not (tmp_path / "bad").exists()
