"""`slamstop replay`: JSON and text output, and one-line errors with exit code 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from slamstop.cli import main
from slamstop.io.steplog import write_steps

from _stopping_records import run_from_changes


@pytest.fixture
def log(tmp_path: Path) -> Path:
    # time 10 s per step. Γ: 110, 1.5, 0.5, 0.5, 10 -> gamma fires at step 4 (low at 2, 3, 4)
    path = tmp_path / "steps.jsonl"
    write_steps(path, run_from_changes([(50, 60), (1, 0.5), (0.5, 0), (0.2, 0.3), (5, 5)]))
    return path


def test_replay_json(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["replay", str(log), "--criterion", "gamma:threshold=2,window=3",
               "temporal:limit_s=25", "--criterion", "dopt:target=1e9", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0 and err == ""
    assert json.loads(out) == [
        {"criterion": "gamma:threshold=2,window=3", "step": 4, "time_s": 40.0},
        {"criterion": "temporal:limit_s=25", "step": 3, "time_s": 30.0},
        {"criterion": "dopt:target=1e9", "step": None, "time_s": None},
    ]


def test_replay_default_is_gamma_and_text_output(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(log)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("gamma  step 4 at 40.0 s: ")
    assert main(["replay", str(log), "-c", "dopt:target=1e9"]) == 0
    assert "never fired (6 records, last step 5 at 50.0 s)" in capsys.readouterr().out


def _error(capsys: pytest.CaptureFixture[str]) -> str:
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_replay_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["replay", str(tmp_path / "none.jsonl"), "--json"])
    assert rc == 2
    line = _error(capsys)
    assert line.startswith("slamstop replay: error: ")
    assert line.endswith("none.jsonl: cannot read step log: No such file or directory")


def test_replay_malformed_file(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with log.open("a") as f:
        f.write('{"step": 6, "time_s": 60.0\n')
    assert main(["replay", str(log), "--json"]) == 2
    line = _error(capsys)
    assert line.startswith("slamstop replay: error: ") and "steps.jsonl:7: invalid JSON" in line


def test_replay_bad_spec_and_missing_truth(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(log), "-c", "gamma:window=0"]) == 2
    assert "window must be an integer >= 1, got 0" in _error(capsys)
    assert main(["replay", str(log), "-c", "coverage:fraction=0.9"]) == 2
    assert "coverage criterion needs ground truth" in _error(capsys)
    # a bad spec is reported even when the file is missing too (specs are checked first)
    assert main(["replay", "/nonexistent/steps.jsonl", "-c", "nope"]) == 2
    assert "unknown criterion 'nope'" in _error(capsys)


def test_replay_empty_log_never_fires(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "steps.jsonl"
    empty.write_text("")
    assert main(["replay", str(empty), "-c", "gamma", "temporal:limit_s=1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == [
        {"criterion": "gamma", "step": None, "time_s": None},
        {"criterion": "temporal:limit_s=1", "step": None, "time_s": None},
    ]
    assert main(["replay", str(empty)]) == 0
    assert capsys.readouterr().out.strip() == "gamma  never fired (0 records, empty log)"
