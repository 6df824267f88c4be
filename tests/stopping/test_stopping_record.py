"""StepRecord: JSON round trips, tolerance of extra keys, clear errors on bad keys."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from slamstop.errors import FormatError
from slamstop.stopping import OPTIONAL_KEYS, REQUIRED_KEYS, Gamma, StepRecord

SLAM_LINE = {
    "step": 3, "time_s": 120.5, "distance_m": 15.0, "nodes": 40, "edges": 45,
    "loop_closures": 5, "optimizations": 2, "log_spanning_trees": 210.25, "d_opt": 3372.58,
    "known_area_m2": 155.04, "entropy": 12345.5,
}


def test_keys_are_exactly_the_step_record_keys() -> None:
    assert REQUIRED_KEYS == ("step", "time_s", "distance_m", "nodes", "edges", "loop_closures",
                             "optimizations", "log_spanning_trees", "d_opt", "known_area_m2",
                             "entropy")
    assert OPTIONAL_KEYS == ("frontiers", "best_utility", "truth")


def test_slam_record_round_trip_without_optional_keys() -> None:
    r = StepRecord.from_dict(SLAM_LINE)
    assert r.frontiers is None and r.best_utility is None and r.truth is None
    assert r.nodes == 40 and r.d_opt == 3372.58
    assert r.to_dict() == SLAM_LINE
    assert StepRecord.from_dict(json.loads(json.dumps(r.to_dict()))) == r


def test_explorer_record_round_trip_and_extra_keys() -> None:
    line = {**SLAM_LINE, "frontiers": 4, "best_utility": 3400.0,
            "truth": {"coverage": 0.86, "ate_rmse_m": 0.05, "map_error_m": 0.1},
            "future_key": [1, 2]}
    r = StepRecord.from_dict(line)
    assert r.frontiers == 4 and r.truth == {"coverage": 0.86, "ate_rmse_m": 0.05, "map_error_m": 0.1}
    out = r.to_dict()
    assert "future_key" not in out
    assert out == {k: v for k, v in line.items() if k != "future_key"}
    assert json.loads(json.dumps(out)) == out
    # ints are accepted for floats and stay equal after the round trip
    assert StepRecord.from_dict({**SLAM_LINE, "time_s": 120}).time_s == 120.0
    # null optional keys are the same as absent ones
    assert StepRecord.from_dict({**SLAM_LINE, "frontiers": None, "truth": None}) == StepRecord.from_dict(SLAM_LINE)


def test_records_are_frozen_and_hashable() -> None:
    r = StepRecord.from_dict({**SLAM_LINE, "truth": {"coverage": 0.5}})
    with pytest.raises(AttributeError):
        r.step = 4  # type: ignore[misc]
    assert hash(r) == hash(StepRecord.from_dict({**SLAM_LINE, "truth": {"coverage": 0.5}}))


@pytest.mark.parametrize("change, message", [
    ({"d_opt": None}, r"key 'd_opt' must be a number, got null None"),
    ({"nodes": "40"}, r"key 'nodes' must be an integer, got str '40'"),
    ({"nodes": 40.0}, r"key 'nodes' must be an integer, got float 40.0"),
    ({"edges": True}, r"key 'edges' must be an integer, got bool True"),
    ({"step": -1}, r"key 'step' must be >= 0, got -1"),
    ({"time_s": "late"}, r"key 'time_s' must be a number, got str 'late'"),
    ({"frontiers": 1.5}, r"key 'frontiers' must be an integer"),
    ({"best_utility": "x"}, r"key 'best_utility' must be a number"),
    ({"truth": [0.9]}, r"key 'truth' must be an object, got list"),
])
def test_wrong_types_name_the_key(change: dict[str, Any], message: str) -> None:
    with pytest.raises(FormatError, match=message):
        StepRecord.from_dict({**SLAM_LINE, **change})


def test_missing_keys_are_named() -> None:
    line = {k: v for k, v in SLAM_LINE.items() if k not in ("d_opt", "entropy")}
    with pytest.raises(FormatError, match=r"step record lacks key\(s\) 'd_opt', 'entropy'"):
        StepRecord.from_dict(line)
    with pytest.raises(FormatError, match=r"a step record must be a JSON object, got list"):
        StepRecord.from_dict([1, 2])  # type: ignore[arg-type]


def test_direct_construction_normalises_numpy_scalars() -> None:
    r = StepRecord(step=np.int64(2), time_s=np.float32(1.5), distance_m=0, nodes=np.int32(3),
                   edges=2, loop_closures=0, optimizations=0, log_spanning_trees=np.float64(0.5),
                   d_opt=7, known_area_m2=1.0, entropy=2.0, frontiers=np.int64(4),
                   truth={"coverage": np.float32(0.5), "cells": np.int64(9)})
    assert type(r.step) is int and type(r.time_s) is float and type(r.d_opt) is float
    assert type(r.frontiers) is int and type(r.truth["cells"]) is int  # type: ignore[index]
    assert StepRecord.from_dict(json.loads(json.dumps(r.to_dict()))) == r
    with pytest.raises(FormatError, match=r"key 'nodes' must be an integer, got float 3.5"):
        StepRecord(**{**SLAM_LINE, "nodes": 3.5})


def test_criterion_parameters_accept_numpy_numbers() -> None:
    assert Gamma(threshold=np.float32(1.5), window=np.int64(4)) == Gamma(1.5, 4)
