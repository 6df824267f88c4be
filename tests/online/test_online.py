"""The online core: message by message equals the log pipeline; step rules; monitor; bad input."""

from __future__ import annotations

import ast
import math
import sys
from pathlib import Path

import numpy as np
import pytest

import slamstop
from slamstop.errors import SlamstopError
from slamstop.io import read_carmen
from slamstop.io.bags import interpolate_se2
from slamstop.online import OnlineSlam, StepRule
from slamstop.sim import Laser
from slamstop.slam import SlamConfig, run_slam
from slamstop.stopping import replay

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "slam"))
from _drive import drive, loop_path, ring_world

SRC = Path(slamstop.__file__).resolve().parent
ROS = ("rclpy", "rospy", "rosbag", "rosbags", "std_msgs", "sensor_msgs", "nav_msgs", "geometry_msgs",
       "tf2_ros", "tf2_msgs", "actionlib", "actionlib_msgs", "builtin_interfaces", "rosgraph", "roslib")


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    """A CARMEN log of a simulated drive (180 beams), read as ``slamstop slam`` reads it."""
    laser = Laser(fov_deg=180.0, beams=181, max_range=5.0, noise_std=0.01)
    _T, odo, R, _H, _ang = drive(ring_world(), loop_path(1.15), np.random.default_rng(5), laser=laser)
    path = tmp_path_factory.mktemp("log") / "sim.clf"
    t0 = 1000.0
    with open(path, "w") as fh:
        fh.write("# simulated\nPARAM robot_frontlaser_offset 0.0 nohost 0\n")
        for k in range(len(R)):
            r = " ".join(f"{v:.3f}" for v in R[k, :180])
            o = odo[k]
            # a little clock jitter (0.03 s back now and then): allowed, record times never go back
            t = t0 + 0.1 * k - (0.13 if k % 37 == 5 else 0.0)
            fh.write(f"FLASER 180 {r} {o[0]:.6f} {o[1]:.6f} {o[2]:.6f} {o[0]:.6f} {o[1]:.6f} {o[2]:.6f} "
                     f"{t:.6f} nohost {0.1 * k:.6f}\n")
    return read_carmen(path, max_range=5.0)


def _feed(log, core: OnlineSlam, odometry_buffer: bool = False) -> list:
    out = []
    for s in range(log.n_scans):
        t = float(log.timestamps[s])
        if odometry_buffer and core.odometry_covers(t):  # a jittered stamp: its pose given
            rec = core.add_scan(t, log.ranges[s], log.hits[s], log.odometry[s])
        elif odometry_buffer:
            core.add_odometry(t, log.odometry[s])
            rec = core.add_scan(t, log.ranges[s].tolist(), log.hits[s].tolist())
        else:
            rec = core.add_scan(t, log.ranges[s], log.hits[s], log.odometry[s])
        if rec is not None:
            out.append(rec)
    return out


def test_no_ros_import_in_online() -> None:
    files = sorted((SRC / "online").rglob("*.py"))
    assert len(files) >= 2
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import)
                    else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for mod in mods:
                top = mod.split(".")[0]
                assert top not in ROS and "ros" not in mod.split("."), f"{f.name} imports {mod}"
                assert getattr(node, "level", 0) > 0 or top in sys.stdlib_module_names \
                    or top in ("numpy", "__future__"), f"{f.name} imports {mod}"


def test_message_by_message_equals_run_slam(sim_log) -> None:
    run = run_slam(sim_log)
    assert len(run.steps) >= 8
    core = OnlineSlam(sim_log.angles)
    returned = _feed(sim_log, core)
    assert [r.to_dict() for r in returned] == [r.to_dict() for r in core.records] == [r.to_dict() for r in run.steps]
    times = [r.time_s for r in core.records]
    assert times == sorted(times)
    core.finish()
    np.testing.assert_array_equal(core.slam.graph.poses, run.graph.poses)
    # the odometry buffer (poses given at the scan stamps) gives the same, from lists too
    core2 = OnlineSlam(sim_log.angles)
    _feed(sim_log, core2, odometry_buffer=True)
    assert [r.to_dict() for r in core2.records] == [r.to_dict() for r in run.steps]


def test_monitor_fires_where_replay_fires(sim_log) -> None:
    cfg = SlamConfig()
    stop = "gamma:threshold=2,window=3"
    criteria = ["temporal:limit_s=20", "gamma:threshold=5,window=2", "entropy:threshold=0.5,window=2"]
    run = run_slam(sim_log, cfg, step_distance=1.0)
    want = replay(run.steps, [stop, *criteria])
    core = OnlineSlam(sim_log.angles, cfg, rule=StepRule.distance(1.0), stop=stop, criteria=criteria)
    fired_at: dict[str, int] = {}
    for s in range(sim_log.n_scans):
        rec = core.add_scan(float(sim_log.timestamps[s]), sim_log.ranges[s], sim_log.hits[s], sim_log.odometry[s])
        if rec is not None:
            for trig in core.new_triggers:
                fired_at[trig.criterion] = rec.step
    assert core.monitor is not None
    got = core.monitor.triggers
    assert [t.to_dict() for t in got] == [t.to_dict() for t in want]
    assert any(t.fired for t in want)
    assert fired_at == {t.criterion: t.step for t in want if t.fired}
    assert core.stop_fired == want[0].fired
    assert core.stop_trigger == want[0]


def _scans(log, stamps):
    """Scans of the sim log at other stamps (the SLAM content does not matter here)."""
    for k, t in enumerate(stamps):
        yield t, log.ranges[k], log.hits[k], log.odometry[k]


def test_time_rule_boundaries(sim_log) -> None:
    # steps every 2 s from the first scan (t = 100): the first scan at or after 102, 104, ...;
    # a 3.4 s gap crosses two boundaries and cuts one step; jitter 0.2 s back is allowed
    stamps = [100.0, 100.7, 101.4, 102.1, 102.8, 103.5, 103.3, 104.0, 107.4, 107.9, 108.0, 109.99, 110.0]
    core = OnlineSlam(sim_log.angles, rule=StepRule.time(2.0))
    cut = [t for t, r, h, o in _scans(sim_log, stamps) if core.add_scan(t, r, h, o) is not None]
    assert cut == [102.1, 104.0, 107.4, 108.0, 110.0]
    assert [r.time_s for r in core.records] == [2.1, 4.0, 7.4, 8.0, 10.0]
    assert [r.step for r in core.records] == [0, 1, 2, 3, 4]


def test_goal_rule_boundaries(sim_log) -> None:
    core = OnlineSlam(sim_log.angles, rule=StepRule.goals(), stop="temporal:limit_s=0.5")
    assert core.new_goal(5.0) is None                       # no scan yet: nothing to record
    scans = list(_scans(sim_log, [10.0 + 0.1 * k for k in range(30)]))
    for t, r, h, o in scans[:10]:
        assert core.add_scan(t, r, h, o) is None           # scans never cut a step under this rule
    rec = core.goal_reached(11.05)
    assert rec is not None and rec.step == 0 and rec.time_s == pytest.approx(1.05)
    assert core.stop_fired and [t.criterion for t in core.new_triggers] == ["temporal:limit_s=0.5"]
    assert core.new_goal(11.06) is None                     # reached + new goal: one step
    for t, r, h, o in scans[10:20]:
        core.add_scan(t, r, h, o)
    rec = core.new_goal(12.0)
    assert rec is not None and rec.step == 1 and rec.time_s == pytest.approx(2.0)
    assert rec.nodes >= core.records[0].nodes and len(core.records) == 2
    # an event stamped before the latest record keeps times from going back
    core.add_scan(*scans[20])
    assert core.goal_reached(11.5).time_s == pytest.approx(2.0)
    # goal events do not cut steps under the other rules
    other = OnlineSlam(sim_log.angles, rule=StepRule.time(100.0))
    other.add_scan(*scans[0])
    assert other.goal_reached(10.5) is None and other.records == []


def test_odometry_buffer_interpolates_with_the_mount(sim_log) -> None:
    mount = (0.2, -0.05, 0.1)
    core = OnlineSlam(sim_log.angles, laser_mount=mount)
    with pytest.raises(SlamstopError, match="no odometry received yet"):
        core.add_scan(0.0, sim_log.ranges[0], sim_log.hits[0])
    times = np.array([0.0, 0.1, 0.2])
    poses = np.array([[0.0, 0.0, 3.1], [0.1, 0.0, -3.1], [0.2, 0.1, -3.0]])
    for t, p in zip(times, poses, strict=True):
        core.add_odometry(t, p)
    assert core.odometry_covers(0.2) and not core.odometry_covers(0.21)
    from slamstop.graph.se2 import compose
    want = compose(interpolate_se2(times, poses, np.array([0.05]))[0], np.array(mount))
    np.testing.assert_allclose(core.odometry_at(0.05), want, atol=1e-12)
    with pytest.raises(SlamstopError, match=r"odometry stamp 0\.100000 goes back 0\.100 s"):
        core.add_odometry(0.1, poses[2])


def test_bad_input_is_refused_and_changes_nothing(sim_log) -> None:
    core = OnlineSlam(sim_log.angles)
    r, h, o = sim_log.ranges[0], sim_log.hits[0], sim_log.odometry[0]
    core.add_scan(50.0, r, h, o)
    bad = [
        ((math.nan, r, h, o), "scan stamp must be finite, got nan"),
        ((math.inf, r, h, o), "scan stamp must be finite"),
        (("noon", r, h, o), "scan stamp must be a number"),
        ((48.5, r, h, o), r"scan stamp 48.500000 goes back 1.500 s \(latest 50.000000; at most 1 s allowed\)"),
        ((51.0, r[:-1], h[:-1], o), "scan at 51.000000 has 179 ranges, the laser has 180 beams"),
        ((51.0, np.where(np.arange(180) == 3, np.nan, r), h, o), "ranges must be finite and >= 0"),
        ((51.0, r, h[:10], o), "has 10 hit flags for 180 ranges"),
        ((51.0, r, h, (0.0, math.nan, 0.0)), "scan odometry must be finite"),
        ((51.0, r, h, (0.0, 0.0)), r"scan odometry must be a planar pose \(x, y, yaw\), got shape \(2,\)"),
    ]
    for args, msg in bad:
        with pytest.raises(SlamstopError, match=msg):
            core.add_scan(*args)
    assert core.n_scans == 1 and core.slam.n_nodes == 1 and core.t_latest == 50.0
    core.add_scan(49.2, r, h, o)  # 0.8 s back: clock jitter, accepted
    with pytest.raises(SlamstopError, match="goal event stamp must be finite"):
        core.goal_reached(math.nan)
    for rule, msg in ((("distance", 0.0), "step_distance must be a finite number > 0, got 0.0"),
                      (("time", math.inf), "step_time must be a finite number > 0, got inf"),
                      (("speed", 1.0), "step rule must be one of distance, time, goal, got 'speed'")):
        with pytest.raises(SlamstopError, match=msg):
            StepRule(*rule)
    with pytest.raises(SlamstopError, match="unknown criterion 'nonsense'"):
        OnlineSlam(sim_log.angles, stop="nonsense:x=1")


def test_bag_messages_give_the_records_of_slamstop_slam_bag(sim_log, tmp_path: Path) -> None:
    """The raw messages of a bag (LaserScan, Odometry) fed one by one, converted as a node
    would, give exactly the records ``slamstop slam BAG`` computes (read_bag + run_slam)."""
    pytest.importorskip("rosbags", reason="the bags extra (rosbags) is not installed")
    from rosbags.highlevel import AnyReader

    from slamstop.io.bagconvert import carmen_to_bag
    from slamstop.io.bags import read_bag, scan_ranges, yaw_of_quaternion

    bag = carmen_to_bag(sim_log, tmp_path / "sim.bag", "ros1")
    log = read_bag(bag, max_range=5.0)
    want = [r.to_dict() for r in run_slam(log).steps]
    assert len(want) >= 8
    core = OnlineSlam(log.angles, laser_mount=(0.0, 0.0, 0.0))
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/scan", "/odom")]
        msgs = []
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            msgs.append((stamp, conn.topic != "/odom", msg))  # at a stamp: the odometry first
    for stamp, is_scan, msg in sorted(msgs, key=lambda m: (m[0], m[1])):
        if not is_scan:
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            core.add_odometry(stamp, (p.x, p.y, yaw_of_quaternion(q.x, q.y, q.z, q.w)))
        else:
            assert core.odometry_covers(stamp)
            r, h = scan_ranges(msg.ranges, msg.range_min, msg.range_max, 5.0)
            core.add_scan(stamp, r, h)
    got = [r.to_dict() for r in core.records]
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            if isinstance(a[k], float):
                assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-9), k
            else:
                assert a[k] == b[k], k
