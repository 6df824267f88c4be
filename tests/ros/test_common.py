"""The middleware-free node logic: a bag's messages give the records of ``slamstop slam BAG``,
the stop fires where ``slamstop replay`` says, options, and bad input that never raises."""

from __future__ import annotations

import argparse
import ast
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import slamstop
from slamstop.errors import ConfigError
from slamstop.ros.common import (
    DEFAULT_STOP,
    PARAMETERS,
    MonitorLogic,
    MonitorOptions,
    Sinks,
    add_monitor_arguments,
    options_from_args,
    status_json,
)
from slamstop.slam import SlamConfig
from slamstop.stopping import gamma_series, replay

pytest.importorskip("rosbags", reason="the bags extra (rosbags) is not installed")
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bagdata import MOUNT, bag_messages, make_bag

STOP = "gamma:threshold=5,window=2"
CRITERIA = ("temporal:limit_s=20", DEFAULT_STOP)


class Recorder:
    """Sinks that keep everything."""

    def __init__(self) -> None:
        self.statuses: list[dict[str, Any]] = []
        self.stops: list[tuple[bool, dict[str, Any]]] = []
        self.resumes = 0
        self.logs: list[tuple[str, str]] = []

    def sinks(self) -> Sinks:
        return Sinks(status=self.statuses.append, stop=lambda v, info: self.stops.append((v, info)),
                     resume=self._resume, log=lambda level, text: self.logs.append((level, text)))

    def _resume(self) -> None:
        self.resumes += 1

    def steps(self) -> list[dict[str, Any]]:
        return [s for s in self.statuses if s["event"] == "step"]


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    return make_bag(tmp_path_factory.mktemp("bag") / "drive.mcap")


@pytest.fixture(scope="module")
def messages(bag):
    return bag_messages(bag)


@pytest.fixture(scope="module")
def offline(bag):
    """The records of ``slamstop slam BAG --set stopping.step_distance=1``."""
    from slamstop.io.bags import read_bag
    from slamstop.slam import run_slam

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a last scan after the last odometry
        log = read_bag(bag)
    return run_slam(log, SlamConfig(), step_distance=1.0).steps


def _options(**kw: Any) -> MonitorOptions:
    base: dict[str, Any] = {"stop": STOP, "criteria": CRITERIA, "step_distance": 1.0, "laser_mount": MOUNT}
    base.update(kw)
    return MonitorOptions(**base)


def _feed(logic: MonitorLogic, messages, scans_early: bool = False) -> None:
    """The messages in bag order; ``scans_early``: each scan delivered before the odometry
    message that precedes it (as a live scan that overtakes the odometry would be)."""
    msgs = list(messages)
    if scans_early:
        for k in range(1, len(msgs)):
            if msgs[k][0] == "scan" and msgs[k - 1][0] == "odom":
                msgs[k - 1], msgs[k] = msgs[k], msgs[k - 1]
    for kind, stamp, f in msgs:
        if kind == "scan":
            logic.on_scan(stamp, f["angle_min"], f["angle_increment"], f["ranges"], f["range_min"], f["range_max"],
                          angle_max=f["angle_max"])
        else:
            logic.on_odometry(stamp, f["x"], f["y"], f["yaw"])


def _assert_records_equal(got: list[dict[str, Any]], want: list[dict[str, Any]]) -> None:
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            if isinstance(b[k], float):
                assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12), (a["step"], k)
            else:
                assert a[k] == b[k], (a["step"], k)


def test_no_middleware_import_in_common() -> None:
    src = Path(slamstop.__file__).resolve().parent / "ros"
    for f in (src / "__init__.py", src / "common.py"):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import)
                    else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for mod in mods:
                assert getattr(node, "level", 0) > 0 or mod.split(".")[0] in sys.stdlib_module_names \
                    or mod.split(".")[0] in ("numpy", "__future__"), f"{f.name} imports {mod}"


@pytest.mark.parametrize("scans_early", [False, True])
def test_bag_messages_give_the_records_of_slamstop_slam(messages, offline, scans_early: bool) -> None:
    rec = Recorder()
    logic = MonitorLogic(_options(), rec.sinks())
    _feed(logic, messages, scans_early)
    want = [r.to_dict() for r in offline]
    assert len(want) >= 30
    steps = rec.steps()
    _assert_records_equal([s["record"] for s in steps], want)   # one status per step, in order
    assert [s["step"] for s in steps] == list(range(len(want)))
    # scans after the last odometry wait (read_bag drops them)
    last_odom = max(t for k, t, _ in messages if k == "odom")
    late = sum(1 for k, t, _ in messages if k == "scan" and t > last_odom)
    n_scans = sum(1 for m in messages if m[0] == "scan")
    assert logic.counts["processed"] == n_scans - late and len(logic.pending) == late
    assert not any(level == "error" for level, _ in rec.logs)
    # ΔU, ΔA, Γ of the status are those of the offline records
    series = gamma_series(offline)
    assert steps[0]["dU_pct"] is None and steps[0]["gamma_pct"] is None
    for s, g in zip(steps[1:], series, strict=True):
        assert s["dU_pct"] == pytest.approx(g.delta_u, rel=1e-9, abs=1e-12)
        assert s["dA_pct"] == pytest.approx(g.delta_a, rel=1e-9, abs=1e-12)
        assert s["gamma_pct"] == pytest.approx(g.gamma, rel=1e-9, abs=1e-12)
        assert s["U"] == s["record"]["d_opt"] and s["area_m2"] == s["record"]["known_area_m2"]
        assert s["nodes"] == s["record"]["nodes"] and s["loop_closures"] == s["record"]["loop_closures"]
    assert steps[-1]["loop_closures"] > 0
    # the stop fires at the step replay says, once; every criterion's state is reported
    triggers = replay(offline, [STOP, *CRITERIA])
    assert all(t.fired for t in triggers)
    at = triggers[0].step
    assert rec.stops == [(True, {"criterion": STOP, "step": at, "time_s": triggers[0].time_s,
                                 "value": triggers[0].value, "reason": triggers[0].reason})]
    assert [s["stopped"] for s in steps] == [s["step"] >= at for s in steps]
    assert rec.resumes == 1
    for trig in triggers:
        fired_now = [s["step"] for s in steps for c in s["criteria"] if c["criterion"] == trig.criterion
                     and c["fired_now"]]
        assert fired_now == [trig.step]
        last = next(c for c in steps[-1]["criteria"] if c["criterion"] == trig.criterion)
        assert last["fired"] and last["step"] == trig.step and last["stop"] == (trig.criterion == STOP)
    before = next(c for c in steps[1]["criteria"] if c["criterion"] == STOP)
    assert not before["fired"] and before["value"] == pytest.approx(steps[1]["gamma_pct"])
    # the status is strict JSON (Γ of a step after a zero area is inf -> null)
    text = status_json({**steps[-1], "gamma_pct": math.inf})
    assert '"gamma_pct":null' in text and "NaN" not in text


def test_clockwise_and_upside_down_lasers_give_the_same_records(messages, offline) -> None:
    """A scan given clockwise (negative increment, ranges reversed) is turned round, as read_bag
    does; an upside-down laser (mirrored) with mirrored ranges sees the same world."""
    sub = messages[:200]
    rec_a, rec_b, rec_c = Recorder(), Recorder(), Recorder()
    _feed(MonitorLogic(_options(), rec_a.sinks()), sub)
    flipped = [(k, t, {**f, "angle_min": f["angle_max"], "angle_max": f["angle_min"],
                       "angle_increment": -f["angle_increment"], "ranges": f["ranges"][::-1]})
               if k == "scan" else (k, t, f) for k, t, f in sub]
    _feed(MonitorLogic(_options(), rec_b.sinks()), flipped)
    # upside down: beam i at -a_i; its ranges in the scan's order are the level laser's reversed
    up = MonitorLogic(_options(), rec_c.sinks())
    assert up.set_mount(MOUNT, mirrored=True)
    _feed(up, [(k, t, {**f, "ranges": f["ranges"][::-1]}) if k == "scan" else (k, t, f) for k, t, f in sub])
    want = [s["record"] for s in rec_a.steps()]
    assert len(want) >= 5
    _assert_records_equal([s["record"] for s in rec_b.steps()], want)
    _assert_records_equal([s["record"] for s in rec_c.steps()], want)
    assert not up.set_mount((0.0, 0.0, 0.0)) and "after the first scan" in rec_c.logs[-1][1]
    fresh = MonitorLogic(_options(), rec_c.sinks())
    assert not fresh.set_mount(("a", 0, 0)) and not fresh.set_mount((0.0, math.nan, 0.0))
    assert not fresh.set_mount((0.0, 0.0)) and fresh.mount == MOUNT


def test_goal_and_time_rules(messages) -> None:
    sub = messages[:120]
    rec = Recorder()
    logic = MonitorLogic(_options(step_goal_topic="goal_pose", stop="temporal:limit_s=4", criteria=()), rec.sinks())
    logic.on_goal(999.0)                          # before any scan: nothing
    _feed(logic, sub[:60])
    assert rec.steps() == []                      # scans never end a step under the goal rule
    logic.on_goal(1003.0)
    _feed(logic, sub[60:])
    logic.on_goal(1006.0, reached=True)
    logic.on_goal(1006.1)                         # reached + new goal: one step
    steps = rec.steps()
    assert [s["step"] for s in steps] == [0, 1] and [s["stamp"] for s in steps] == [1003.0, 1006.0]
    assert rec.stops and rec.stops[0][1]["step"] == 1  # 5.87 s since the first scan >= 4 s
    rec2 = Recorder()
    _feed(MonitorLogic(_options(step_time=2.0), rec2.sinks()), sub)
    times = [s["record"]["time_s"] for s in rec2.steps()]
    assert times == pytest.approx([2.0, 4.0, 6.0])    # the first scans 2, 4, 6 s after the first one


def test_options_defaults_and_errors() -> None:
    o = MonitorOptions()
    assert o.stop == DEFAULT_STOP and o.specs == [DEFAULT_STOP] and o.rule().kind == "distance"
    assert o.rule().value == 5.0 and o.scan_topic == "scan" and o.resume_topic == "explore/resume"
    assert MonitorOptions(step_time=3.0).rule().kind == "time"
    assert MonitorOptions(step_goal_topic="goal_pose").rule().kind == "goal"
    assert MonitorOptions(step_goal_action="navigate_to_pose").rule().kind == "goal"
    assert MonitorOptions(criteria=(" coverage:fraction=0.9 ", DEFAULT_STOP)).specs == ["coverage:fraction=0.9",
                                                                                       DEFAULT_STOP]
    assert MonitorOptions(criteria=("coverage:fraction=0.9",)).specs == [DEFAULT_STOP, "coverage:fraction=0.9"]
    bad = [({"stop": "gamma:treshold=2"}, "gamma: unknown parameter 'treshold'"),
           ({"stop": "nonsense"}, "unknown criterion 'nonsense'"),
           ({"criteria": ("temporal:limit_s=-1",)}, "limit_s"),
           ({"stop": None}, "nothing to monitor"),
           ({"step_distance": 0.0}, "step_distance must be a finite number > 0, got 0.0"),
           ({"step_time": math.nan}, "step_time must be a finite number > 0"),
           ({"step_time": 2.0, "step_goal_topic": "goal"}, "give one step rule"),
           ({"step_time": 2.0, "step_goal_action": "navigate_to_pose"}, "give one step rule"),
           ({"queue_size": 0}, "queue_size must be an integer >= 1"),
           ({"scan_topic": " "}, "scan_topic must be a topic name"),
           ({"laser_mount": (0.0, 1.0)}, r"laser_mount must be three finite numbers"),
           ({"laser_mount": (0.0, 1.0, math.inf)}, r"laser_mount must be three finite numbers")]
    for kw, msg in bad:
        with pytest.raises(ConfigError, match=msg):
            MonitorOptions(**kw)


def test_options_as_ros_parameters_round_trip() -> None:
    o = MonitorOptions(criteria=("temporal:limit_s=60",), step_time=4.0, laser_mount=(0.2, 0.0, 0.1),
                       map_topic="slamstop/map", slam=SlamConfig(max_range=4.0))
    params = o.parameters()
    assert set(params) == set(PARAMETERS)
    assert params["step_goal_topic"] == "" and params["map_topic"] == "slamstop/map"
    assert params["laser_mount"] == [0.2, 0.0, 0.1] and params["step_time"] == 4.0
    assert MonitorOptions.from_values({**params, "slam": o.slam}) == o
    empty = MonitorOptions().parameters()
    assert empty["laser_mount"] == [] and empty["step_time"] == 0.0 and empty["map_topic"] == ""
    assert MonitorOptions.from_values(empty) == MonitorOptions()
    assert MonitorOptions.from_values({"stop": "", "criteria": ["temporal:limit_s=5"]}).specs == ["temporal:limit_s=5"]
    assert MonitorOptions.from_values({"criteria": "temporal:limit_s=5 coverage:fraction=0.9"}).criteria == (
        "temporal:limit_s=5", "coverage:fraction=0.9")
    assert MonitorOptions.from_values({"laser_mount": "0.1,0,0"}).laser_mount == (0.1, 0.0, 0.0)
    for values, msg in (({"stpo": "x"}, "unknown option"), ({"step_distance": "far"}, "step_distance must be a number"),
                        ({"step_distance": True}, "step_distance must be a number"),
                        ({"queue_size": 2.5}, "queue_size must be an integer"),
                        ({"laser_mount": ["a", "b", "c"]}, "laser_mount must be a list of numbers"),
                        ({"scan_topic": 3}, "scan_topic must be a string")):
        with pytest.raises(ConfigError, match=msg):
            MonitorOptions.from_values(values)


def test_options_from_the_command_line(tmp_path: Path) -> None:
    p = argparse.ArgumentParser()
    add_monitor_arguments(p)
    o = options_from_args(p.parse_args(["--criteria", "temporal:limit_s=60", "coverage:fraction=0.9",
                                        "--step-distance", "2", "--laser-mount", "0.1,0,0", "--max-range", "4",
                                        "--set", "slam.loop_min_score=0.7", "--scan-topic", "/front/scan"]))
    assert o.stop == DEFAULT_STOP and o.criteria == ("temporal:limit_s=60", "coverage:fraction=0.9")
    assert o.step_distance == 2.0 and o.laser_mount == (0.1, 0.0, 0.0) and o.scan_topic == "/front/scan"
    assert o.slam.max_range == 4.0 and o.slam.loop_min_score == 0.7
    # a real robot's SLAM: the logs preset, as `slamstop slam` (the adaptive loop search)
    assert o.slam.loop_search == "adaptive" and o.slam.local_map_nodes == 20 and o.slam.match_max_range == 40.0
    assert o.slam.odom_rotation_auto
    # a config file's stopping section: its stop and step distance, unless flags say otherwise
    cfg = tmp_path / "config.yaml"
    cfg.write_text("stopping:\n  stop: temporal:limit_s=100\n  step_distance: 3.0\n", encoding="utf-8")
    o = options_from_args(p.parse_args(["--config", str(cfg)]))
    assert o.stop == "temporal:limit_s=100" and o.step_distance == 3.0
    assert o.slam.loop_search == "fixed"  # the file's (here: the defaults'), not the preset's
    o = options_from_args(p.parse_args(["--config", str(cfg)]), {"stop": DEFAULT_STOP})  # e.g. a ROS parameter
    assert o.stop == DEFAULT_STOP
    with pytest.raises(ConfigError, match="unknown criterion 'gama'"):
        options_from_args(p.parse_args(["--stop", "gama:threshold=2"]))
    with pytest.raises(ConfigError, match="no_such_key"):
        options_from_args(p.parse_args(["--set", "slam.no_such_key=1"]))


def _scan(logic: MonitorLogic, t: float, n: int = 181, value: float = 2.0, **kw: Any) -> None:
    inc = math.pi / (n - 1)
    logic.on_scan(t, kw.pop("angle_min", -math.pi / 2), kw.pop("angle_increment", inc), kw.pop("ranges", [value] * n),
                  kw.pop("range_min", 0.0), kw.pop("range_max", 5.0), **kw)


def test_no_scans_and_no_odometry_are_reported_after_the_timeout() -> None:
    rec = Recorder()
    logic = MonitorLogic(MonitorOptions(scan_timeout_s=2.0), rec.sinks())
    for now in (100.0, 101.0, 101.9):
        logic.on_timer(now)
    assert rec.statuses == []
    logic.on_timer(102.0)
    logic.on_timer(103.0)                                     # said once per silence
    assert [s["event"] for s in rec.statuses] == ["no_scans"]
    assert rec.statuses[0]["message"] == "no scans yet on scan for 2.0 s"
    _scan(logic, 5.0)                                          # scans, but no odometry
    _scan(logic, 5.1)
    logic.on_timer(104.0)
    assert len(logic.pending) == 2 and [s["event"] for s in rec.statuses] == ["no_scans", "no_odometry"]
    assert rec.statuses[1]["message"] == "2 scans wait for odometry on odom (none for 4.0 s)"
    logic.on_timer(105.0)
    logic.on_timer(106.5)
    assert [s["event"] for s in rec.statuses] == ["no_scans", "no_odometry", "no_scans"]
    assert rec.statuses[2]["message"] == "no scans on scan for 2.5 s"
    assert all(level == "warn" for level, _ in rec.logs) and len(rec.logs) == 3


def test_bad_messages_are_dropped_logged_and_never_raise() -> None:
    rec = Recorder()
    logic = MonitorLogic(MonitorOptions(stop="temporal:limit_s=1000", queue_size=3), rec.sinks())
    logic.on_odometry(1.0, 0.0, 0.0, 0.0)
    _scan(logic, 1.0)
    assert logic.counts["processed"] == 1
    garbage = [
        lambda: _scan(logic, math.nan),
        lambda: _scan(logic, "noon"),
        lambda: _scan(logic, 1.1, n=180),                        # another beam count
        lambda: _scan(logic, 1.1, angle_min=-1.0),               # another first angle
        lambda: _scan(logic, 1.1, ranges=["far"] * 181),
        lambda: _scan(logic, 1.1, ranges=None),
        lambda: logic.on_odometry(1.1, math.inf, 0.0, 0.0),
        lambda: logic.on_odometry(None, 0.0, 0.0, 0.0),
        lambda: logic.on_odometry(0.95, 0.0, 0.0, 0.0),          # back 0.05 s: the core refuses it
        lambda: logic.on_goal(math.nan),
        lambda: logic.on_timer("soon"),
    ]
    for call in garbage:
        call()
    assert logic.counts["processed"] == 1 and logic.resets == 0
    texts = " | ".join(text for _, text in rec.logs)
    for part in ("scan stamp must be finite", "scan stamp must be a number", "beam geometry changed (180 beams",
                 "scan at 1.100000: ranges and angles must be numbers", "odometry at 1.100000 is not finite",
                 "odometry stamp must be a number", "odometry stamp 0.950000 goes back 0.050 s",
                 "goal stamp must be finite", "timer time must be a number of seconds, got 'soon'"):
        assert part in texts
    assert all(level == "warn" for level, _ in rec.logs)
    # an unexpected error inside the SLAM: logged as an error, the run reset, and the node goes on
    assert logic.core is not None

    def broken(*_args: Any) -> None:
        raise RuntimeError("solver exploded")

    logic.core.add_scan = broken  # type: ignore[method-assign]
    logic.on_odometry(1.2, 0.0, 0.0, 0.0)
    _scan(logic, 1.2)
    assert logic.resets == 1 and logic.core is None and logic.counts["errors"] == 1
    assert ("error", "internal error (RuntimeError: solver exploded); the run is reset") in rec.logs
    logic.on_odometry(1.3, 0.0, 0.0, 0.0)
    _scan(logic, 1.3)
    assert logic.core is not None and logic.core.n_scans == 1


def test_beam_count_changes_are_rejected_and_the_scans_after_go_on() -> None:
    rec = Recorder()
    logic = MonitorLogic(MonitorOptions(stop="temporal:limit_s=1000"), rec.sinks())
    for k in range(5):
        logic.on_odometry(10.0 + k * 0.1, 0.01 * k, 0.0, 0.0)
    for k in range(5):
        _scan(logic, 10.0 + k * 0.1, n=181 if k != 2 else 360)
    assert logic.counts["processed"] == 4 and logic.counts["dropped_scan"] == 1
    assert "beam geometry changed (360 beams" in rec.logs[0][1]


def test_odometry_jump_is_rebased() -> None:
    rec = Recorder()
    logic = MonitorLogic(MonitorOptions(stop="temporal:limit_s=1000", odom_jump_m=0.5), rec.sinks())
    logic.on_odometry(0.0, 1.0, 2.0, 0.5)
    _scan(logic, 0.0)
    logic.on_odometry(0.1, 1.1, 2.0, 0.5)
    logic.on_odometry(0.2, 7.0, -3.0, 2.0)                   # a reset of the robot's odometry: a jump
    logic.on_odometry(0.3, 7.0 + 0.1 * math.cos(2.0), -3.0 + 0.1 * math.sin(2.0), 2.0)  # 0.1 m ahead
    assert logic.counts["odometry_jumps"] == 1 and "odometry jumped 7.73 m, 86 deg at 0.200000" in rec.logs[0][1]
    core = logic.core
    assert core is not None
    np.testing.assert_allclose(logic.laser_odometry(200_000_000), [1.1, 2.0, 0.5], atol=1e-12)  # no motion
    # after it, motion continues from there, in the old frame: 0.1 m along the heading 0.5
    np.testing.assert_allclose(logic.laser_odometry(300_000_000),
                               [1.1 + 0.1 * math.cos(0.5), 2.0 + 0.1 * math.sin(0.5), 0.5], atol=1e-12)


def test_stamps_going_back_are_rejected_then_reset_the_run() -> None:
    rec = Recorder()
    logic = MonitorLogic(MonitorOptions(stop="temporal:limit_s=0.5", step_distance=0.05), rec.sinks())
    for k in range(12):
        logic.on_odometry(100.0 + 0.1 * k, 0.02 * k, 0.0, 0.0)
        _scan(logic, 100.0 + 0.1 * k)
    assert logic.stopped and rec.stops[0][0] is True
    first = logic.core
    _scan(logic, 99.0)                                        # 2.1 s back: rejected, once
    logic.on_odometry(98.0, 0.0, 0.0, 0.0)
    _scan(logic, 101.2)                                       # a good one in between
    assert logic.core is first and logic.counts["dropped_scan_back"] == 1
    assert logic.counts["dropped_odometry_back"] == 1
    _scan(logic, 10.0)                                        # the clock restarted: 3 in a row
    _scan(logic, 10.1)
    assert logic.resets == 0
    _scan(logic, 10.2)
    assert logic.resets == 1 and logic.core is not first and not logic.stopped
    assert rec.statuses[-1]["event"] == "reset" and "scan stamps went back" in rec.statuses[-1]["reason"]
    assert rec.stops[-1][0] is False                          # slamstop/stop False again
    # the new run: odometry from the new clock on, then steps from 0 again
    for k in range(12):
        logic.on_odometry(10.2 + 0.1 * k, 0.02 * k, 0.0, 0.0)
        _scan(logic, 10.3 + 0.1 * k)
    assert logic.stopped and rec.steps()[-1]["step"] < 12 and rec.steps()[-1]["resets"] == 1


def test_queue_drops_the_oldest_scan() -> None:
    rec = Recorder()
    logic = MonitorLogic(MonitorOptions(stop="temporal:limit_s=1000", queue_size=3), rec.sinks())
    logic.on_odometry(0.0, 0.0, 0.0, 0.0)
    for k in range(1, 6):
        _scan(logic, 0.1 * k)
    assert [s.stamp for s in logic.pending] == pytest.approx([0.3, 0.4, 0.5])
    assert logic.counts["dropped_queue_full"] == 2
    logic.on_odometry(1.0, 0.1, 0.0, 0.0)
    assert logic.counts["processed"] == 3 and not logic.pending
    _scan(logic, -0.4)                                    # before the first odometry (back < 1 s: not rejected)
    assert logic.counts["dropped_before_odometry"] == 1 and logic.counts["processed"] == 3


def test_resume_is_published_again_for_a_while() -> None:
    rec = Recorder()
    logic = MonitorLogic(MonitorOptions(stop="temporal:limit_s=0.1", step_distance=0.01, resume_publish_s=2.0),
                         rec.sinks())
    logic.on_timer(50.0)
    assert rec.resumes == 0
    for k in range(4):
        logic.on_odometry(0.1 * k, 0.02 * k, 0.0, 0.0)
        _scan(logic, 0.1 * k)
    assert rec.resumes == 1 and len(rec.stops) == 1          # at the stop
    for now in (50.5, 51.0, 52.0, 52.5, 53.0, 60.0):
        logic.on_timer(now)
    assert rec.resumes == 5                                  # and at 50.5, 51, 52, 52.5 (until 50.5 + 2 s)
    assert len(rec.stops) == 1


def test_inbox_hands_the_messages_over_in_order_on_one_thread(messages, offline) -> None:
    """Callbacks on several threads put, one worker runs the logic: the records are those of
    the messages fed directly (the same order), and the worker never runs two at once."""
    import threading

    from slamstop.ros.common import Inbox

    rec = Recorder()
    logic = MonitorLogic(_options(), rec.sinks())
    inbox = Inbox(logic)
    workers: set[str] = set()
    inbox.call(lambda: workers.add(threading.current_thread().name))
    for kind, stamp, f in messages:
        if kind == "scan":
            inbox.scan(stamp, f["angle_min"], f["angle_increment"], f["ranges"], f["range_min"], f["range_max"],
                       angle_max=f["angle_max"])
        else:
            inbox.odometry(stamp, f["x"], f["y"], f["yaw"])
    assert inbox.wait_idle(timeout=60)
    inbox.close()
    assert workers == {"slamstop-monitor"}
    _assert_records_equal([s["record"] for s in rec.steps()], [r.to_dict() for r in offline])
    inbox.scan(0.0, 0.0, 0.1, [1.0, 1.0], 0.0, 5.0)         # after close: ignored
    assert inbox.wait_idle(timeout=1)


def test_inbox_drops_the_oldest_when_full_and_says_so() -> None:
    import threading

    from slamstop.ros.common import Inbox

    rec = Recorder()
    logic = MonitorLogic(MonitorOptions(stop="temporal:limit_s=1000"), rec.sinks())
    inbox = Inbox(logic, maxsize=3)
    gate = threading.Event()
    inbox.call(gate.wait)                                    # the worker is busy until the gate opens
    time.sleep(0.05)
    for k in range(6):
        inbox.odometry(float(k), 0.0, 0.0, 0.0)
    gate.set()
    assert inbox.wait_idle(timeout=10)
    inbox.close()
    assert logic.counts["odometry"] == 3 and logic.odom_first == 3 * 10**9   # 0, 1, 2 dropped
    assert logic.counts["dropped_inbox_full"] == 3
    assert rec.logs == [("warn", "dropped: 3 messages waiting: the oldest dropped")]


def test_a_failing_sink_is_counted_not_fatal() -> None:
    def broken(_status: dict) -> None:
        raise OSError("publisher gone")

    logic = MonitorLogic(MonitorOptions(stop="temporal:limit_s=0.1", step_distance=0.01), Sinks(status=broken))
    for k in range(4):
        logic.on_odometry(0.1 * k, 0.02 * k, 0.0, 0.0)
        _scan(logic, 0.1 * k)
    assert logic.counts["sink_errors"] >= 3 and logic.resets == 0 and logic.stopped


def test_intel_log_bag_messages_give_the_records_of_slamstop_slam(tmp_path: Path, data_file) -> None:
    """Real data at a real epoch (stamps ~1e9 s, where float seconds lose the nanoseconds):
    the first 600 scans of the Intel log as a bag, fed message by message."""
    from slamstop.io import read_bag, read_carmen
    from slamstop.io.bagconvert import carmen_to_bag
    from slamstop.slam import run_slam

    bag = carmen_to_bag(read_carmen(data_file("logs", "intel.clf.bz2")).head(600), tmp_path / "intel.mcap", "mcap")
    want = [r.to_dict() for r in run_slam(read_bag(bag), step_distance=1.0).steps]
    assert len(want) >= 10
    rec = Recorder()
    _feed(MonitorLogic(MonitorOptions(stop=DEFAULT_STOP, step_distance=1.0), rec.sinks()), bag_messages(bag))
    assert rec.steps()[0]["stamp"] > 9e8  # 2000-12-03
    _assert_records_equal([s["record"] for s in rec.steps()], want)


def test_goal_tracker_events() -> None:
    from slamstop.ros.common import GoalTracker

    g = GoalTracker.ros2()
    seq = [(b"a", 1), (b"a", 2), (b"a", 2), (b"b", 0), (b"a", 4), (b"a", 4), (b"b", 2), (b"b", 3), (b"b", 6),
           (b"c", 5)]                                    # c: first seen already cancelled
    assert [g.update(i, s) for i, s in seq] == ["new", None, None, None, "done", None, "new", None, "done", "done"]
    r1 = GoalTracker.ros1()                             # actionlib: pending 0, active 1, succeeded 3, preempted 2
    assert [r1.update(i, s) for i, s in [("x", 0), ("x", 1), ("x", 3), ("y", 1), ("y", 2)]] == \
        ["new", None, "done", "new", "done"]
    small = GoalTracker.ros2()
    small.keep = 2
    for k in range(3):
        small.update(bytes([k]), 2)
    assert small.update(bytes([0]), 2) == "new"        # forgotten: seen as new again



def test_reading_the_map_between_steps_changes_no_record(messages) -> None:
    """The map is that of the latest step, read only: asking for it after every message (as a
    map timer may) leaves every record as it is."""
    sub = messages[:300]
    plain, reading = Recorder(), Recorder()
    _feed(MonitorLogic(_options(), plain.sinks()), sub)
    logic = MonitorLogic(_options(), reading.sinks())
    assert logic.map() is None
    shapes = []
    for m in sub:
        _feed(logic, [m])
        grid = logic.map()
        if grid is not None:
            shapes.append(grid.to_occupancy().shape)
    want = [s["record"] for s in plain.steps()]
    assert len(want) >= 5 and [s["record"] for s in reading.steps()] == want
    assert logic.core is not None and logic.map() is logic.core.grid and len(shapes) > 100
    assert logic.map().known_area == pytest.approx(want[-1]["known_area_m2"], rel=1e-12)


def test_cli_checks_the_flags_before_loading_rclpy(capsys) -> None:
    """``slamstop ros2 monitor``: a bad flag is one line and exit 2 whether or not rclpy is
    there; without rclpy (the main venv), one line saying how to get it."""
    import importlib.util

    from slamstop.cli import main

    assert main(["ros2", "monitor", "--stop", "gama:threshold=2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("slamstop ros2: error: bad criterion spec 'gama:threshold=2': "
                                               "unknown criterion 'gama'; known: ")
    assert main(["ros2", "monitor", "--laser-mount", "0,0"]) == 2
    assert "laser_mount must be three finite numbers" in capsys.readouterr().err
    if importlib.util.find_spec("rclpy") is None:
        assert main(["ros2", "monitor"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("slamstop ros2: error: slamstop ros2 needs rclpy") \
            and "make ros2" in err[0]


class _FakeRclpy:
    """Just enough of rclpy for ``slamstop.ros.ros2.run``: ``spin`` shuts the context down the
    way Ctrl-C's handler does and then raises what the executor raises (``error``)."""

    def __init__(self, error: BaseException, shut_down: bool) -> None:
        self.error, self.shut_down, self.up, self.calls = error, shut_down, False, []
        self.executors = type(sys)("rclpy.executors")
        self.executors.ExternalShutdownException = type("ExternalShutdownException", (Exception,), {})

    def init(self, args: list[str]) -> None:
        self.up = True
        self.calls.append("init")

    def ok(self) -> bool:
        return self.up

    def spin(self, node: Any) -> None:
        self.calls.append("spin")
        if self.shut_down:
            self.up = False
        raise self.error

    def try_shutdown(self) -> None:
        self.up = False
        self.calls.append("try_shutdown")


class _FakeNode:
    def __init__(self) -> None:
        self.closed = self.destroyed = False
        self.inbox = self

    def close(self, drain: bool, timeout: float) -> None:
        self.closed = True

    def destroy_node(self) -> None:
        self.destroyed = True


@pytest.mark.parametrize("shut_down, exits", [(True, True), (False, False)])
def test_ros2_run_takes_rclpys_shutdown_race_for_the_shutdown(monkeypatch, shut_down: bool, exits: bool) -> None:
    """rclpy's Ctrl-C race (ros2/rclpy#398): the handler shuts the context down while the
    executor builds its next wait set, which raises RCLError (a RuntimeError) "the given
    context is not valid". With the context down that is the shutdown: ``run`` returns 0,
    the node closed and destroyed; the same error with the context still up is a real one
    and propagates (the node cleaned up all the same)."""
    from slamstop.ros import ros2

    error = RuntimeError("failed to initialize wait set: the given context is not valid, either rcl_init() "
                         "was not called or rcl_shutdown() was called.")
    fake = _FakeRclpy(error, shut_down)
    node = _FakeNode()
    monkeypatch.setitem(sys.modules, "rclpy", fake)
    monkeypatch.setitem(sys.modules, "rclpy.executors", fake.executors)
    monkeypatch.setattr(ros2, "_make_node", lambda args: node)
    p = argparse.ArgumentParser()
    add_monitor_arguments(p)
    args = p.parse_args([])
    if exits:
        assert ros2.run(args) == 0
    else:
        with pytest.raises(RuntimeError, match="context is not valid"):
            ros2.run(args)
    assert fake.calls == ["init", "spin", "try_shutdown"] and node.closed and node.destroyed
