import json

import yaml

from slamstop.cli import main
from slamstop.io.steplog import read_steps
from slamstop.stopping import StepRecord


def test_explore_stop_ends_the_run_when_the_criterion_fires(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["explore", "--world", "room", "--max-time", "200", "--stop", "frontiers",
                 "--criteria", "temporal:limit_s=10", "--out", str(out)]) == 0
    records = read_steps(out / "steps.jsonl", StepRecord.from_dict)
    first_exhausted = next(r.step for r in records if r.frontiers == 0)
    assert records[-1].step == first_exhausted  # nothing after the stop
    run = json.loads((out / "run.json").read_text())
    assert "frontiers" in json.dumps(run) and "temporal:limit_s=10" in capsys.readouterr().out


def test_explore_bad_stop_spec_is_one_line_exit_2(tmp_path, capsys):
    assert main(["explore", "--world", "room", "--stop", "gamma:window=0", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "window" in err
    assert not (tmp_path / "r" / "steps.jsonl").exists()


def test_bench_cli_small(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--preset", "smoke", "--seeds", "1", "--first-seed", "3", "--jobs", "1", "--max-time",
                 "30", "--criteria", "temporal:limit_s=15", "coverage:fraction=0.9999", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| room | `coverage:fraction=0.9999` | 0/1 | ∞ |" in printed
    assert (out / "results.csv").exists() and (out / "table.tex").exists()
    assert [p.name for p in (out / "room").iterdir() if p.is_dir()] == ["seed_3"]
    assert json.loads((out / "room" / "seed_3" / "run.json").read_text())["summary"]["seed"] == 3


def test_bench_cli_errors(tmp_path, capsys):
    assert main(["bench", "--preset", "nope", "--out", str(tmp_path)]) == 2
    assert "unknown preset 'nope'" in capsys.readouterr().err
    assert main(["bench", "--preset", "smoke", "--seeds", "0", "--out", str(tmp_path)]) == 2
    assert "bench.seeds must be an integer in [1, 100000], got 0" in capsys.readouterr().err
    assert main(["bench", "--preset", "smoke", "--first-seed", "-1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bench.first_seed must be an integer >= 0, got -1" in err


def test_config_dump(capsys):
    assert main(["config", "dump", "--preset", "paper"]) == 0
    doc = yaml.safe_load(capsys.readouterr().out)
    assert doc["stopping"]["criteria"] == ["temporal:limit_s=600", "coverage:fraction=0.9", "coverage:fraction=0.99",
                                        "gamma:threshold=2,window=3"]
    assert doc["explore"]["max_v"] == 0.2
    assert isinstance(doc["slam"], dict) and len(doc["slam"]) > 5


def test_config_dump_unknown_preset_is_one_line_exit_2(capsys):
    assert main(["config", "dump", "--preset", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown preset 'nope' (have: default, paper" in err
