"""The ROS 1 node (``slamstop ros1 monitor``, rospy) against offline ``slamstop slam`` + ``replay``.

The integration tests run one ROS 1 session in a private network namespace (``_harness.Netns``):
its own roscore, the player (``_ros1_player.py``: the drive on ``/clock`` at 20x, recording what
the node publishes) and the node, with ROS 1's Python (``make ros1``'s ``.venv-ros1``). They
skip with the reason when ROS 1 is not installed, and fail instead when
``SLAMSTOP_REQUIRE_ROS=1`` (CI).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _harness import Netns, ros_env, skip_or_fail

from slamstop import cli
from slamstop.ros.ros1 import static_mount

ROOT = Path(__file__).resolve().parents[2]
PLAYER = Path(__file__).resolve().parent / "_ros1_player.py"
ROS1_PYTHON = Path(os.environ.get("SLAMSTOP_ROS1_PYTHON", ROOT / ".venv-ros1" / "bin" / "python"))
STOP = "gamma:threshold=2,window=3"
STEP = 1.0  # m: the ring drive (44 m) has 44 steps; the paper's criterion fires in the middle


def _ros1_missing() -> str | None:
    """Why ROS 1 cannot run here (None: it can)."""
    if not ROS1_PYTHON.exists():
        return f"ROS 1 is not installed: no {ROS1_PYTHON} (run `make ros1`)"
    if shutil.which("roscore") is None:
        return "ROS 1 is not installed: no roscore on PATH (run `make ros1`)"
    probe = subprocess.run([str(ROS1_PYTHON), "-c", "import rospy, rosgraph, slamstop"], capture_output=True,
                           text=True, timeout=60)
    if probe.returncode != 0:
        return f"ROS 1's Python cannot import rospy and slamstop: {probe.stderr.strip().splitlines()[-1:]}"
    return None


@pytest.fixture(scope="module")
def ros1() -> Path:
    why = _ros1_missing()
    if why is not None:
        skip_or_fail(why)
    return ROS1_PYTHON


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> dict:
    """The simulated ring drive as a bag, its messages as arrays for the player, and what the
    offline pipeline says: ``slamstop slam BAG`` records and ``slamstop replay``'s trigger."""
    pytest.importorskip("rosbags", reason="the bags extra (rosbags) is not installed")
    from _bagdata import MOUNT, make_bag
    from _ros1_data import write_messages

    d = tmp_path_factory.mktemp("ros1")
    bag = make_bag(d / "drive.mcap")
    links = write_messages(bag, d / "messages.npz")
    assert links == [["base_link", "laser", *MOUNT]]
    out = d / "offline"
    assert cli.main(["slam", str(bag), "--out", str(out), "--set", f"stopping.step_distance={STEP}"]) == 0
    records = [json.loads(line) for line in (out / "steps.jsonl").read_text().splitlines()]
    return {"dir": d, "bag": bag, "npz": d / "messages.npz", "records": records, "steps": out / "steps.jsonl",
            "tf_static": links}


def _monitor(python: Path, *args: str) -> list[str]:
    return [str(python), "-m", "slamstop", "ros1", "monitor", *args]


def _session(python: Path, drive: dict, d: Path, node_args: list[str], bad_starts: list[list[str]],
             **player: object) -> dict:
    """roscore, the player, then the node, in one namespace; afterwards each of ``bad_starts`` on
    the same master (each must exit by itself). Everything started here is stopped here."""
    d.mkdir()
    env = ros_env(d, ROS_MASTER_URI="http://127.0.0.1:11311", ROS_IP="127.0.0.1")
    cfg = {"messages": str(drive["npz"]), "tf_static": drive["tf_static"], "rate": 20.0, "out": str(d / "out.json"),
           "ready": str(d / "ready"), "cancel": "--cancel-move-base" in node_args, **player}
    (d / "player.json").write_text(json.dumps(cfg))
    res: dict = {"bad_starts": []}
    with Netns(d) as ns:
        ns.spawn(["roscore", "-p", "11311"], env, "roscore")
        player_proc = ns.spawn([str(python), str(PLAYER), str(d / "player.json")], env, "player")
        end = time.monotonic() + 40
        while not (d / "ready").exists() and player_proc.poll() is None and time.monotonic() < end:
            time.sleep(0.05)
        assert (d / "ready").exists(), ns.log("player")[-3000:] + ns.log("roscore")[-2000:]
        node = ns.spawn(_monitor(python, *node_args), env, "node")
        try:
            player_proc.wait(timeout=90)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the player did not finish in 90 s: {ns.log('player')[-2000:]}")
        res["node_alive"] = node.poll() is None
        res["node_exit"] = ns.stop(node)  # SIGINT
        for i, args in enumerate(bad_starts):
            bad = ns.spawn(_monitor(python, *args), env, f"bad{i}")
            try:
                code = bad.wait(timeout=40)
            except subprocess.TimeoutExpired:
                code = None
            res["bad_starts"].append({"args": args, "exit": code, "output": ns.log(f"bad{i}")})
        res["node_log"], res["player_log"] = ns.log("node"), ns.log("player")
    out = json.loads((d / "out.json").read_text())
    assert "error" not in out, (out["error"], res["player_log"][-2000:], res["node_log"][-3000:])
    return {**res, **out}


@pytest.fixture(scope="module")
def played(ros1: Path, drive: dict) -> dict:
    """One session: the drive played at 20x real time on /clock to the node (with move_base
    cancelling on and bad messages among the good ones), then a node with a bad private
    parameter on the same master."""
    res = _session(ros1, drive, drive["dir"] / "session",
                   ["--stop", STOP, "--step-distance", str(STEP), "--cancel-move-base", "--scan-timeout-s", "30",
                    "_map_topic:=slamstop/map", "_map_period_s:=0.5", "__name:=monitor_under_test"],
                   bad_starts=[["_stop:=nonsense:x=1"]], inject=True, inject_at=0.3, settle_s=1.0)
    assert res["node_alive"], res["node_log"][-3000:]
    statuses = [json.loads(r["data"]) for r in res["received"] if r["topic"] == "status"]
    return {**res, "statuses": statuses}


@pytest.mark.slow
def test_one_status_per_step_with_the_offline_records(played: dict, drive: dict) -> None:
    """One status per step, no other event, each with the record offline computes."""
    want, status = drive["records"], played["statuses"]
    steps = [s for s in status if s["event"] == "step"]
    assert len(steps) == len(status) == len(want)
    assert [s["step"] for s in steps] == list(range(len(want)))
    for s, w in zip(steps, want, strict=True):  # `slamstop slam BAG`'s records, floats to 1e-9
        assert s["record"].keys() == w.keys()
        for key, value in w.items():
            if isinstance(value, float):
                assert s["record"][key] == pytest.approx(value, rel=1e-9, abs=1e-12), (s["step"], key)
            else:
                assert s["record"][key] == value, (s["step"], key)
    assert "laser mount base_link -> laser from /tf_static: (0.1, 0.0, 0.0)" in played["node_log"]
    assert "sim time (/clock)" in played["node_log"]


@pytest.mark.slow
def test_stop_resume_and_cancel_at_the_step_replay_fires(played: dict, drive: dict, capsys) -> None:
    """The node stops at step k, the step where offline ``slamstop replay`` of ``slamstop slam
    BAG``'s steps says the criterion fires: its statuses say so from step k on (fired at k), and
    slamstop/stop True (once, latched; False from the start), explore/resume False and a
    cancel-all GoalID arrive, not before step k's scan was played; statuses carry the node's
    ROS time, /clock's."""
    assert cli.main(["replay", str(drive["steps"]), "--json", "-c", STOP]) == 0
    (trigger,) = json.loads(capsys.readouterr().out)
    want, k = drive["records"], trigger["step"]
    assert k is not None and 5 < k < len(want) - 5  # fires in the middle of the drive
    steps = [s for s in played["statuses"] if s["event"] == "step"]
    assert [s["stopped"] for s in steps] == [i >= k for i in range(len(want))]
    stop_state = [c for c in steps[k]["criteria"] if c["stop"]]
    assert stop_state and stop_state[0]["fired_now"] and stop_state[0]["step"] == k
    assert all(s["node_time"] > 1000.0 for s in steps)  # the node's clock is /clock (the drive starts at 1000 s)
    t0 = min(np.load(drive["npz"])["scan_ns"]) * 1e-9
    t_k = want[k]["time_s"]
    got = {topic: [r for r in played["received"] if r["topic"] == topic] for topic in ("stop", "resume", "cancel")}
    assert [r["data"] for r in got["stop"]] == [False, True]  # latched False at the start, True once
    assert got["resume"] and all(r["data"] is False for r in got["resume"])
    assert [r["data"] for r in got["cancel"]] == [{"id": "", "stamp": 0.0}]  # empty id, zero stamp: cancel all
    firsts = {"stop": got["stop"][1], "resume": got["resume"][0], "cancel": got["cancel"][0]}
    for topic, msg in firsts.items():  # not before step k's scan was played (how much later is load, not logic)
        assert msg["played"] - t0 >= t_k - 1e-6, (topic, msg["played"] - t0, t_k)


@pytest.mark.slow
def test_shadow_map_is_published(played: dict) -> None:
    """With ~map_topic: the latched OccupancyGrid of a step (at most every 0.5 s), stamped with
    the step's scan, in the odometry's frame, -1 unknown else 0..100, with the step's known area
    (and publishing it did not change the records: they equal the offline ones)."""
    maps = [r["data"] for r in played["received"] if r["topic"] == "map"]
    assert len(maps) >= 2
    by_stamp = {round(s["stamp"], 6): s for s in played["statuses"]}
    for m in maps:
        assert m["frame"] == "odom" and m["resolution"] == pytest.approx(0.05) and m["n"] == m["width"] * m["height"]
        assert m["min"] == -1 and 0 <= m["max"] <= 100 and m["occupied"] > 10
        step = by_stamp[round(m["stamp"], 6)]
        assert m["known"] * 0.05**2 == pytest.approx(step["area_m2"], rel=1e-9), step["step"]


@pytest.mark.slow
def test_bad_messages_are_dropped_and_the_node_goes_on(played: dict) -> None:
    """A scan of another beam count, an odometry with a zero quaternion and one 50 s back: each
    dropped and counted; the node keeps running and exits cleanly on SIGINT."""
    counts = played["statuses"][-1]["counts"]
    dropped = {k: v for k, v in counts.items() if k.startswith("dropped_")}
    assert dropped == {"dropped_scan": 1, "dropped_odometry": 1, "dropped_odometry_back": 1}, counts
    assert "errors" not in counts and played["statuses"][-1]["resets"] == 0
    # (no good scan was lost at 20x: the records equal the offline ones, every scan counts there)
    assert played["node_exit"] == 0


@pytest.mark.slow
def test_bad_private_parameter_exits_at_start(played: dict) -> None:
    """A bad criterion spec given as a private parameter: the one-line spec error, exit 2."""
    (bad,) = played["bad_starts"]
    assert bad["exit"] == 2, bad["output"]
    errors = [line for line in bad["output"].splitlines() if "error" in line]
    assert len(errors) == 1 and errors[0].startswith("slamstop ros1: error: bad criterion spec 'nonsense:x=1': "
                                                     "unknown criterion 'nonsense'"), bad["output"]
    assert "Traceback" not in bad["output"]


def test_ros1_python_has_no_ros2(ros1: Path) -> None:
    """ROS 1's interpreter sees ROS 1's messages and none of the ROS 2 wheels."""
    code = ("import importlib.util as u, std_msgs.msg as m; "
            "print(u.find_spec('rclpy') is None, hasattr(m.String, '_md5sum'))")
    out = subprocess.run([str(ros1), "-c", code], capture_output=True, text=True, timeout=60, check=True).stdout
    assert out.split() == ["True", "True"]


@pytest.mark.slow
def test_goal_action_steps(ros1: Path, drive: dict) -> None:
    """``--step-goal-action move_base``: a step when a goal appears on move_base/status (at the
    goal's stamp) and when it finishes (succeeded or aborted; at the node's ROS time, /clock's),
    here on the first 24 s of the drive; then, /clock standing still, a ``no_scans`` status
    from the wall-clock watchdog."""
    t0 = int(min(np.load(drive["npz"])["odom_ns"]))
    s = 10**9
    # events 3 s apart, played at 5x: 0.6 s of wall time between them, so the scans between two
    # events reach the node first (ROS 1 orders the messages of a topic, not across topics)
    goals = [[t0 + 4 * s, "g1", 1], [t0 + 8 * s, "g1", 3], [t0 + 11 * s, "g2", 0], [t0 + 12 * s, "g2", 1],
             [t0 + 15 * s, "g2", 4], [t0 + 18 * s, "g3", 1], [t0 + 22 * s, "g3", 3]]
    res = _session(ros1, drive, drive["dir"] / "goals", ["--step-goal-action", "move_base", "--scan-timeout-s", "1.5"],
                   bad_starts=[], goal_events=goals, limit_s=24.0, rate=5.0, settle_s=3.0)
    status = [json.loads(r["data"]) for r in res["received"] if r["topic"] == "status"]
    steps = [st for st in status if st["event"] == "step"]
    assert [st["step"] for st in steps] == list(range(6))
    # after the playback /clock stands still (a paused bag): the wall-clock watchdog says so
    assert status[-1]["event"] == "no_scans" and "no scans on scan for" in status[-1]["message"], status[-1]
    d = np.load(drive["npz"])
    last_odom = max(t for t in d["odom_ns"] if t - t0 <= 24 * s)
    assert status[-1]["counts"]["processed"] == sum(1 for t in d["scan_ns"] if t <= last_odom)  # every scan
    t_first = min(np.load(drive["npz"])["scan_ns"]) * 1e-9
    events = [goals[0], goals[1], goals[2], goals[4], goals[5], goals[6]]  # g2 active (12 s): no event
    for st, (t_ns, _goal, status) in zip(steps, events, strict=True):
        when = t_ns * 1e-9 - t_first
        if status in (0, 1):  # a new goal: at its stamp
            assert st["time_s"] == pytest.approx(when, abs=1e-6), st["step"]
        else:  # finished: when the node heard of it (its /clock), a little later at most
            assert when - 1e-6 <= st["time_s"] <= when + 2.0, (st["step"], st["time_s"], when)
    assert [st["nodes"] for st in steps] == sorted(st["nodes"] for st in steps)


# ---------------------------------------------------------------------------- without ROS
def test_bad_flag_spec_is_one_line_without_ros(capsys) -> None:
    """The flags are checked before rospy is touched: a bad spec is the one-line error, exit 2."""
    assert cli.main(["ros1", "monitor", "--stop", "gamma:threshold=2,window=0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("slamstop ros1: error: ") and "window" in err


def test_help_lists_the_ros1_options_without_ros(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["ros1", "monitor", "--help"])
    out = capsys.readouterr().out
    assert exc.value.code == 0
    for flag in ("--cancel-move-base", "--cancel-topic", "--scan-queue", "--base-frame", "--laser-frame",
                 "--step-goal-action", "--map-topic", "NAME:=VALUE"):
        assert flag in out, flag
    assert "--ros-args" not in out  # ROS 2's; ROS 1 takes NAME:=VALUE words


def test_remappings_after_criteria_are_not_specs(capsys) -> None:
    """``--criteria SPEC... scan:=/x``: the remapping is not parsed as a criterion spec."""
    try:
        import rospy  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("rospy is importable here")
    assert cli.main(["ros1", "monitor", "--criteria", "temporal:limit_s=5", "scan:=/base_scan", "_x:=1"]) == 2
    assert "ROS 1 is not importable here" in capsys.readouterr().err  # past the specs' check


def test_missing_rospy_is_one_line(capsys) -> None:
    try:
        import rospy  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("rospy is importable here")
    assert cli.main(["ros1", "monitor"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ROS 1 is not importable here" in err and "make ros1" in err


def _tf(x: float, y: float, z: float, roll: float, yaw: float) -> np.ndarray:
    cr, sr, cy, sy = math.cos(roll), math.sin(roll), math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    m = np.eye(4)
    m[:3, :3] = rz @ rx
    m[:3, 3] = (x, y, z)
    return m


def test_static_mount_composes_the_chain() -> None:
    """base_footprint -> base_link -> laser: the planar composition of level links (SE(2) by
    hand), an upside-down laser flagged, a broken or cyclic chain None."""
    from slamstop.graph.se2 import compose

    links = {"base_link": ("base_footprint", _tf(0.05, -0.02, 0.1, 0.0, 0.3)),
             "laser": ("base_link", _tf(0.2, 0.1, 0.3, 0.0, -1.0))}
    (x, y, yaw), mirrored = static_mount(links, "base_footprint", "laser")
    want = compose(np.array([0.05, -0.02, 0.3]), np.array([0.2, 0.1, -1.0]))
    assert (x, y, yaw) == pytest.approx(tuple(want), abs=1e-12) and not mirrored
    assert static_mount(links, "base_link", "laser")[0] == pytest.approx((0.2, 0.1, -1.0), abs=1e-12)
    flipped = {"laser": ("base_link", _tf(0.1, 0.0, 0.2, math.pi, 0.0))}
    assert static_mount(flipped, "base_link", "laser")[1] is True
    assert static_mount(links, "odom", "laser") is None
    assert static_mount({"a": ("b", np.eye(4)), "b": ("a", np.eye(4))}, "base_link", "a") is None
    assert static_mount({}, "laser", "laser") == ((0.0, 0.0, 0.0), False)


def test_a_finished_goal_is_never_stepped_before_its_status_stamp() -> None:
    """ROS 1 orders messages within a topic, not across topics: the status array stamped at the
    next /clock tick can arrive while the node's clock still reads the previous one. The finished
    goal's step is at the later of the two; a new goal is at its own stamp (no ROS needed)."""
    from types import SimpleNamespace as NS

    from slamstop.ros.common import GoalTracker
    from slamstop.ros.ros1 import Ros1Monitor

    events: list[tuple[int, bool]] = []
    fake = NS(goals=GoalTracker.ros1(), _now=lambda: 14_800_000_000,
              inbox=NS(goal=lambda t, reached=False: events.append((t, reached))))

    def array(stamp_ns: int, goal: str, status: int, goal_stamp_ns: int = 0) -> NS:
        def t(ns: int) -> NS:
            return NS(secs=ns // 10**9, nsecs=ns % 10**9)
        return NS(header=NS(stamp=t(stamp_ns)),
                  status_list=[NS(goal_id=NS(id=goal, stamp=t(goal_stamp_ns)), status=status)])

    Ros1Monitor._on_goal_status(fake, array(11_000_000_000, "g1", 1, goal_stamp_ns=10_000_000_000))
    Ros1Monitor._on_goal_status(fake, array(14_870_000_000, "g1", 3))  # clock behind the stamp
    Ros1Monitor._on_goal_status(fake, array(14_870_000_000, "g1", 3))  # the same status again: no event
    Ros1Monitor._on_goal_status(fake, array(13_000_000_000, "g2", 1))  # unstamped goal: the node's time
    Ros1Monitor._on_goal_status(fake, array(12_000_000_000, "g2", 4))  # clock ahead of the stamp
    assert events == [(10_000_000_000, False), (14_870_000_000, True), (14_800_000_000, False),
                      (14_800_000_000, True)]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))


@pytest.mark.parametrize(("values", "match"), [
    ({"cancel_move_base": "yes"}, "cancel_move_base must be true or false"),
    ({"cancel_topic": " "}, "cancel_topic must be a topic name"),
    ({"base_frame": 3}, "base_frame must be a frame name"),
    ({"scan_queue": 0}, r"scan_queue must be an integer >= 1"),
    ({"scan_queue": True}, r"scan_queue must be an integer >= 1"),
])
def test_ros1_options_are_checked(values: dict, match: str) -> None:
    from slamstop.errors import ConfigError
    from slamstop.ros.ros1 import Ros1Options

    with pytest.raises(ConfigError, match=match):
        Ros1Options.from_values(values)
    assert Ros1Options.from_values({"laser_frame": ""}).laser_frame is None
