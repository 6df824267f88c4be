"""JSON Lines step logs: write -> read round trips, flushing, and errors with file:line."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from slamstop.errors import ConfigError, FormatError
from slamstop.io.steplog import StepLogWriter, iter_steps, read_steps, write_steps
from slamstop.stopping import StepRecord


def _line(step: int, **over: Any) -> dict[str, Any]:
    d: dict[str, Any] = {
        "step": step, "time_s": 10.0 * step, "distance_m": 1.5 * step, "nodes": step + 1,
        "edges": step, "loop_closures": 0, "optimizations": 0, "log_spanning_trees": 0.5 * step,
        "d_opt": 100.0 + step, "known_area_m2": 20.0 + step, "entropy": 500.0 - step,
    }
    d.update(over)
    return d


def test_round_trip_of_dicts_and_records(tmp_path: Path) -> None:
    p = tmp_path / "steps.jsonl"
    lines = [_line(0), _line(1, frontiers=3, truth={"coverage": 0.25}), _line(2, best_utility=7.5)]
    write_steps(p, lines)
    assert read_steps(p) == lines
    recs = read_steps(p, StepRecord.from_dict)
    assert [r.step for r in recs] == [0, 1, 2]
    assert recs[1].truth == {"coverage": 0.25} and recs[2].best_utility == 7.5
    q = tmp_path / "again.jsonl"
    write_steps(q, recs)  # objects with to_dict()
    assert read_steps(q, StepRecord.from_dict) == recs
    assert [json.loads(s) for s in q.read_text().splitlines()] == lines


def test_writer_flushes_every_record(tmp_path: Path) -> None:
    p = tmp_path / "steps.jsonl"
    with StepLogWriter(p) as w:
        w.write(_line(0))
        w.write(StepRecord.from_dict(_line(1)))
        # still open: another reader already sees both records
        assert [d["step"] for d in read_steps(p)] == [0, 1]
        assert w.count == 2
    with StepLogWriter(p, append=True) as w:
        w.write(_line(2))
    assert [d["step"] for d in read_steps(p)] == [0, 1, 2]
    with pytest.raises(FormatError, match=r"step log is closed"):
        w.write(_line(3))


def test_writer_refuses_non_finite_numbers_without_writing(tmp_path: Path) -> None:
    p = tmp_path / "steps.jsonl"
    with StepLogWriter(p) as w:
        w.write(_line(0))
        with pytest.raises(FormatError, match=r"steps.jsonl: step record 1 has a NaN or infinite value"):
            w.write(_line(1, log_spanning_trees=-math.inf))
        with pytest.raises(FormatError, match=r"cannot write int to a step log"):
            w.write(5)  # type: ignore[arg-type]
    assert p.read_text().count("\n") == 1


def test_write_steps_is_atomic(tmp_path: Path) -> None:
    p = tmp_path / "steps.jsonl"
    with pytest.raises(FormatError, match=r"has a NaN or infinite value"):
        write_steps(p, [_line(0), _line(1, d_opt=math.nan)])
    assert not p.exists() and list(tmp_path.iterdir()) == []
    with pytest.raises(FormatError, match=r"cannot write step log"):
        write_steps(tmp_path / "no" / "dir.jsonl", [_line(0)])


def test_reader_skips_blank_lines_and_accepts_nan_tokens(tmp_path: Path) -> None:
    p = tmp_path / "steps.jsonl"
    p.write_text(json.dumps(_line(0)) + "\n\n   \n" + json.dumps(_line(1)).replace("0.5", "NaN") + "\n")
    out = read_steps(p)
    assert [d["step"] for d in out] == [0, 1]
    assert math.isnan(out[1]["log_spanning_trees"])
    assert next(iter_steps(p, StepRecord.from_dict)).step == 0


def test_malformed_json_names_file_and_line(tmp_path: Path) -> None:
    p = tmp_path / "steps.jsonl"
    p.write_text(json.dumps(_line(0)) + "\n\n" + '{"step": 2, "time_s": \n')
    with pytest.raises(FormatError, match=r"steps.jsonl:3: invalid JSON: Expecting value") as info:
        read_steps(p)
    assert info.value.line == 3 and info.value.path == str(p)


def test_non_object_line(tmp_path: Path) -> None:
    p = tmp_path / "steps.jsonl"
    p.write_text(json.dumps(_line(0)) + "\n[1, 2]\n")
    with pytest.raises(FormatError, match=r"steps.jsonl:2: expected a JSON object, got list"):
        read_steps(p)


def test_converter_errors_get_file_and_line(tmp_path: Path) -> None:
    p = tmp_path / "steps.jsonl"
    bad = _line(1)
    del bad["d_opt"]
    p.write_text(json.dumps(_line(0)) + "\n" + json.dumps(bad) + "\n")
    with pytest.raises(FormatError, match=r"steps.jsonl:2: step record lacks key\(s\) 'd_opt'$"):
        read_steps(p, StepRecord.from_dict)

    def strict(d: dict[str, Any]) -> int:
        raise ConfigError(f"no step {d['step']}")

    with pytest.raises(FormatError, match=r"steps.jsonl:1: no step 0"):
        read_steps(p, strict)


def test_missing_file_and_bad_encoding(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match=r"nope.jsonl: cannot read step log: No such file"):
        read_steps(tmp_path / "nope.jsonl")
    p = tmp_path / "latin.jsonl"
    p.write_bytes(json.dumps(_line(0)).encode() + b"\n\xff\xfe\n")
    with pytest.raises(FormatError, match=r"latin.jsonl:2: not UTF-8 text"):
        read_steps(p)
