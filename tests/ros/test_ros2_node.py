"""The ROS 2 node end to end: a player publishes a simulated drive (bag) at 10x real time with
/clock into ``slamstop ros2 monitor`` (use_sim_time), each test in a private network namespace.

Runs .venv-ros2's python (``make ros2``); skips without it, fails instead under
``SLAMSTOP_REQUIRE_ROS=1`` (CI).
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import pytest

from slamstop.stopping import replay

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bagdata import MOUNT, T0, bag_messages, make_bag
from _harness import ROOT, Netns, ros_env, skip_or_fail

PY = ROOT / ".venv-ros2" / "bin" / "python"
PLAYER = Path(__file__).resolve().parent / "_ros2_player.py"
STOP = "gamma:threshold=5,window=2"
CRITERIA = "temporal:limit_s=20"


@pytest.fixture()
def ros2_python() -> str:
    if not PY.exists():
        skip_or_fail(f"ROS 2 (rclpy) is not installed: no {PY.relative_to(ROOT)} (make ros2 builds it)")
    return str(PY)


def _env(tmp_path: Path, domain: str) -> dict[str, str]:
    """DDS over UDP only: Fast DDS's shared-memory transport (/dev/shm) would cross the network
    namespace of the test."""
    return ros_env(tmp_path, ROS_DOMAIN_ID=domain, FASTDDS_BUILTIN_TRANSPORTS="UDPv4")


def _monitor(py: str, *flags: str) -> list[str]:
    return [py, "-m", "slamstop.cli", "ros2", "monitor", *flags]


@pytest.mark.slow
def test_node_stops_the_explorer_at_the_step_replay_says(ros2_python: str, tmp_path: Path) -> None:
    pytest.importorskip("rosbags", reason="the bags extra (rosbags) is not installed")
    from slamstop.config import get_preset
    from slamstop.io.bags import read_bag
    from slamstop.slam import run_slam

    bag = make_bag(tmp_path / "drive.mcap")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a last scan after the last odometry
        # the node's SLAM settings without --config: the logs preset, as `slamstop slam`'s
        want = [r.to_dict() for r in run_slam(read_bag(bag), get_preset("logs").slam, step_distance=1.0).steps]
    at = replay([_record(d) for d in want], [STOP])[0].step
    assert at is not None and 3 <= at < len(want) - 3

    out = tmp_path / "out.jsonl"
    env = _env(tmp_path, "41")
    with Netns(tmp_path) as ns:
        node = ns.spawn(_monitor(ros2_python, "--stop", STOP, "--criteria", CRITERIA, "--step-distance", "1",
                                 "--laser-mount", ",".join(map(str, MOUNT)),
                                 "--ros-args", "-p", "use_sim_time:=true", "-p", "resume_publish_s:=1.5",
                                 "-p", "map_topic:=slamstop/map", "-p", "map_period_s:=1.0"),
                        env, "node")
        player = ns.spawn([ros2_python, str(PLAYER), str(bag), str(out), "--rate", "10", "--settle", "2",
                           "--map-topic", "slamstop/map"], env, "player")
        try:
            rc = player.wait(timeout=60)
        except Exception:
            rc = None
        assert node.poll() is None, ns.log("node")
        node_rc = ns.stop(node)
        assert rc == 0, ns.log("player") + ns.log("node")
    assert node_rc == 0, ns.log("node")
    events = [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()]
    statuses = [e["data"] for e in events if e["topic"] == "status" and e["data"]["event"] == "step"]
    # every message arrived; one status per step, the records of `slamstop slam BAG` (field by
    # field, floats to 1e-9)
    counts = statuses[-1]["counts"]
    assert counts.get("scans") == counts.get("processed") and set(counts) == {"scans", "odometry", "processed"}
    assert [s["step"] for s in statuses] == list(range(len(want)))
    for s, w in zip(statuses, want, strict=True):
        assert s["record"].keys() == w.keys()
        for k, v in w.items():
            assert s["record"][k] == (pytest.approx(v, rel=1e-9) if isinstance(v, float) else v), (s["step"], k)
    assert [s["stopped"] for s in statuses] == [s["step"] >= at for s in statuses]
    # explore/resume False arrives after the status of the stop step and before the next one's
    order = [(e["topic"], e["data"]["step"] if e["topic"] == "status" else e["data"]) for e in events
             if e["topic"] in ("status", "resume") and (e["topic"] == "resume" or e["data"]["event"] == "step")]
    first = next(i for i, (topic, _) in enumerate(order) if topic == "resume")
    before = [v for topic, v in order[:first] if topic == "status"]
    after = [v for topic, v in order[first:] if topic == "status"]
    assert before[-1] == at and after[:1] in ([at + 1], [])   # (re-published resumes may come in between)
    assert all(value is False for topic, value in order if topic == "resume")
    assert [e["data"] for e in events if e["topic"] == "stop"] in ([False, True], [True])
    # use_sim_time: the node's clock is the bag's (/clock), not the wall clock
    assert all(T0 <= s["node_time"] <= T0 + 200 for s in statuses)
    assert not [s for s in statuses if s["counts"].get("dropped_scan") or s["counts"].get("errors")]
    # the shadow map: in the odometry's frame, at the SLAM's resolution, each the map of a step
    maps = [e["data"] for e in events if e["topic"] == "map"]
    assert len(maps) >= 3, "a map every second of a ~10 s playback"
    assert {m["frame_id"] for m in maps} == {"odom"} and all(m["resolution"] == pytest.approx(0.05) for m in maps)
    areas = [w["known_area_m2"] for w in want]
    for m in maps:
        assert any(m["known"] * 0.05**2 == pytest.approx(a, rel=1e-9) for a in areas), m
    assert maps[-1]["known"] * 0.05**2 == pytest.approx(areas[-1], rel=1e-9)
    assert all(T0 <= m["stamp"] <= T0 + 200 for m in maps)


@pytest.mark.slow
@pytest.mark.parametrize("source", ["topic", "action"])
def test_goals_end_one_step_each(ros2_python: str, tmp_path: Path, source: str) -> None:
    """``--step-goal-topic``: each geometry_msgs/PoseStamped goal ends a step at its stamp;
    ``--step-goal-action``: each goal of the action (its status topic, as nav2's
    navigate_to_pose) ends one: the first when accepted, the others when they finish."""
    pytest.importorskip("rosbags", reason="the bags extra (rosbags) is not installed")
    bag = make_bag(tmp_path / "drive.mcap")
    out = tmp_path / "out.jsonl"
    env = _env(tmp_path, "44" if source == "topic" else "45")
    flag, value = (("--step-goal-topic", "goal_pose") if source == "topic"
                   else ("--step-goal-action", "navigate_to_pose"))
    with Netns(tmp_path) as ns:
        node = ns.spawn(_monitor(ros2_python, flag, value, "--stop", "temporal:limit_s=10",
                                 "--laser-mount", ",".join(map(str, MOUNT)), "--ros-args", "-p", "use_sim_time:=true"),
                        env, "node")
        player = ns.spawn([ros2_python, str(PLAYER), str(bag), str(out), "--rate", "10", "--settle", "2",
                           "--goal-" + source, value, "--goal-every", "40", "--max-messages", "400"], env, "player")
        rc = player.wait(timeout=60)
        ns.stop(node)
        assert rc == 0, ns.log("player") + ns.log("node")
    events = [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()]
    goals = next(e["data"]["goals"] for e in events if e["topic"] == "player")
    steps = [e["data"] for e in events if e["topic"] == "status" and e["data"]["event"] == "step"]
    n_odom = sum(1 for kind, _t, _f in bag_messages(bag)[:400] if kind == "odom")
    assert len(goals) == n_odom // 40 >= 5
    # one step per goal event (scans come between them); times from the first scan
    assert [s["step"] for s in steps] == list(range(len(goals)))
    first_scan = T0 + 0.13  # the first scan: at odometry 1 + 0.03 s
    stamps = [s["stamp"] for s in steps]
    if source == "topic":  # stamped as the goal
        assert stamps == pytest.approx([g / 1e9 for g in goals], abs=1e-9)
        assert [s["time_s"] for s in steps] == pytest.approx([round(g / 1e9 - first_scan, 6) for g in goals],
                                                             abs=1e-6)
    else:  # the first at the goal's acceptance stamp, the others when done: the node's (sim) clock
        assert stamps[0] == pytest.approx(goals[0] / 1e9, abs=1e-9)
        for s, g in zip(stamps[1:], goals[1:], strict=True):  # the clock when the callback ran (10x)
            assert g / 1e9 - 0.5 <= s <= g / 1e9 + 10.0
        assert stamps == sorted(stamps)
    fired = [s["step"] for s in steps if s["stopped"]]
    assert fired and steps[fired[0]]["time_s"] >= 10.0 and steps[fired[0] - 1]["time_s"] < 10.0


@pytest.mark.parametrize("argv, line", [
    (["--ros-args", "-p", "stop:=gamma:treshold=2"],
     "bad criterion spec 'gamma:treshold=2': gamma: unknown parameter 'treshold'; parameters: threshold, window, mode"),
    (["--ros-args", "-p", "set:=[slam.loop_min_scor=0.6]"], "unknown key slam.loop_min_scor; did you mean"),
    (["--ros-args", "-p", "step_distance:=-1.0"], "step_distance must be a finite number > 0, got -1.0"),
])
def test_bad_options_exit_at_start_with_one_line(ros2_python: str, tmp_path: Path, argv: list[str],
                                                 line: str) -> None:
    """A bad flag, or a bad ROS parameter (read after rclpy started): exit 2, one line, no traceback."""
    env = _env(tmp_path, "42")
    with Netns(tmp_path) as ns:
        node = ns.spawn(_monitor(ros2_python, *argv), env, "node")
        rc = node.wait(timeout=30)
        log = ns.log("node").strip().splitlines()
    assert rc == 2, log
    assert log[-1].startswith("slamstop ros2: error: ") and line in log[-1], log
    assert not any("Traceback" in text for text in log)


def _record(d: dict):
    from slamstop.stopping import StepRecord

    return StepRecord(**d)
