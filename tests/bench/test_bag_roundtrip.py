"""Simulate, record a ROS 2 MCAP bag while running (`explore --bag`), run `slamstop slam` on the
bag, and compare with the run's own SLAM.

What is comparable, and how precisely:

* The bag holds a scan every ``scan_period``; the explorer takes one only when a node is due.
  At the explorer's node times the bag has a scan with the explorer's ranges (to float32, the
  LaserScan's type), the same hits, and the same laser odometry (the explorer's composition of
  the odometry increments, to 1e-12: the quaternion round trip).
* The front end makes a node from the odometry alone (``node_distance`` / ``node_angle``), so
  ``slamstop slam BAG`` makes its nodes at exactly the explorer's node scans: same count.
* The node poses are not bit-identical: LaserScan stores float32 angles and ranges, and the
  scan matcher's discrete steps (point decimation cells, search grid) turn perturbations of
  1e-7 into different matches (measured on this run: nodes up to 1.2 cm / 0.037 rad apart, ATE
  2.1 cm from the bag vs 1.8 cm in the run). So the node positions are compared to 5 cm, and
  both estimates with the truth: the bag's ATE stays within 5 cm of the run's.
* Recording does not change the run: the same step records with and without ``--bag``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

try:
    import mcap_ros2  # noqa: F401
    import rosbags  # noqa: F401
except ImportError:  # the `bags` extra is absent: CI (CI=true) installs it, so there this fails
    if os.environ.get("CI"):
        raise
    pytest.skip("the 'bags' extra (rosbags, mcap-ros2-support) is not installed: pip install -e '.[bags]'",
                allow_module_level=True)

from slamstop.bench.run import ExplorationResult, explore_to_dir
from slamstop.cli import main
from slamstop.graph import read_graph
from slamstop.io import read_bag
from slamstop.io.steplog import read_steps
from slamstop.io.tum import read_tum
from slamstop.stopping import REQUIRED_KEYS, StepRecord

SECONDS = 30.0


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ExplorationResult]:
    tmp = tmp_path_factory.mktemp("roundtrip")
    res = explore_to_dir("room", tmp / "run", seed=1, max_time=SECONDS, bag=tmp / "run.mcap")
    return tmp, res


def test_the_bag_holds_the_explorers_inputs(recorded: tuple[Path, ExplorationResult]) -> None:
    tmp, res = recorded
    log = read_bag(tmp / "run.mcap")
    sim = res.sim
    # a scan every scan_period (the explorer's and the recorder's own), stamps = simulated time
    assert log.n_scans >= SECONDS / sim.scan_period
    assert np.diff(log.timestamps).max() <= sim.scan_period + 1e-6 and log.timestamps[0] == 0.0
    assert log.max_range == sim.laser.max_range and log.n_beams == sim.laser.beams
    np.testing.assert_allclose(log.angles, sim.laser.angles, atol=1e-7)
    nodes = res.agent.slam.nodes
    t_nodes = np.array([n.time for n in nodes])
    k = np.searchsorted(log.timestamps, t_nodes - 1e-9)
    np.testing.assert_allclose(log.timestamps[k], t_nodes, atol=1e-9)
    np.testing.assert_allclose(log.odometry[k], [n.odom for n in nodes], atol=1e-12)
    np.testing.assert_allclose(log.ranges[k], [n.ranges for n in nodes], rtol=2**-23, atol=0)
    np.testing.assert_array_equal(log.hits[k], [n.hits for n in nodes])


def test_slam_on_the_bag_matches_the_runs_own_slam(recorded: tuple[Path, ExplorationResult], capsys) -> None:
    tmp, _ = recorded
    out = tmp / "slam"
    assert main(["slam", str(tmp / "run.mcap"), "--out", str(out), "--set", "slam.final_batch=false",
                 "stopping.step_distance=0.5"]) == 0
    assert "nodes=" in capsys.readouterr().out
    for name in ("map.yaml", "map.pgm", "graph.g2o", "trajectory.tum", "steps.jsonl", "map.png", "run.json",
                 "config.yaml"):
        assert (out / name).is_file(), name
    mine, theirs = read_graph(out / "graph.g2o"), read_graph(tmp / "run" / "graph.g2o")
    assert mine.n_nodes == theirs.n_nodes and mine.n_edges == theirs.n_edges
    # both estimates against the truth at the node times (truth.tum: the start frame, as both graphs)
    _, truth = read_tum(tmp / "run" / "truth.tum")

    def ate(p: np.ndarray) -> float:
        return math.sqrt(float(np.mean(np.sum((p[:, :2] - truth[:, :2]) ** 2, axis=1))))

    print(f"ATE bag {ate(mine.poses):.4f} m, run {ate(theirs.poses):.4f} m, max node difference "
          f"{np.abs(mine.poses - theirs.poses).max(axis=0)}")
    assert ate(mine.poses) < ate(theirs.poses) + 0.05
    np.testing.assert_allclose(mine.poses[:, :2], theirs.poses[:, :2], atol=0.05)
    # the step records of a log run: the same schema as the explorer's
    steps = read_steps(out / "steps.jsonl", StepRecord.from_dict)
    assert steps and all(set(REQUIRED_KEYS) <= set(s.to_dict()) for s in steps)


def test_recording_changes_nothing_of_the_run(recorded: tuple[Path, ExplorationResult], tmp_path: Path) -> None:
    tmp, _ = recorded
    explore_to_dir("room", tmp_path / "plain", seed=1, max_time=SECONDS)
    for name in ("steps.jsonl", "graph.g2o", "trajectory.tum", "truth.tum"):
        assert (tmp_path / "plain" / name).read_bytes() == (tmp / "run" / name).read_bytes(), name


def test_the_bag_decodes_with_the_reference_ros2_decoder(recorded: tuple[Path, ExplorationResult]) -> None:
    """mcap-ros2-support (the decoder behind Foxglove's ROS 2 support) reads every message."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    tmp, res = recorded
    counts: dict[str, int] = {}
    schemas: dict[str, str] = {}
    last_truth = None
    with open(tmp / "run.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, msg in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            schemas[channel.topic] = schema.name
            header = msg.transforms[0].header if channel.topic.startswith("/tf") else msg.header
            assert message.log_time == header.stamp.sec * 10**9 + header.stamp.nanosec  # logged at the stamp
            if channel.topic == "/truth":
                last_truth = msg.pose
    assert schemas == {"/scan": "sensor_msgs/msg/LaserScan", "/odom": "nav_msgs/msg/Odometry",
                       "/tf": "tf2_msgs/msg/TFMessage", "/tf_static": "tf2_msgs/msg/TFMessage",
                       "/truth": "geometry_msgs/msg/PoseStamped"}
    sim = res.sim
    assert counts["/odom"] == counts["/tf"] == counts["/truth"] == sim.steps + 1 and counts["/tf_static"] == 1
    x, y, th = sim.pose
    assert (last_truth.position.x, last_truth.position.y) == pytest.approx((x, y), abs=1e-12)
    assert 2 * math.atan2(last_truth.orientation.z, last_truth.orientation.w) == pytest.approx(th, abs=1e-12)


def test_bag_errors_one_line_exit_2_nothing_written(tmp_path: Path, capsys) -> None:
    assert main(["explore", "--world", "room", "--max-time", "5", "--out", str(tmp_path / "r"),
                 "--bag", str(tmp_path / "run.bag")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "the bag must be a .mcap file" in err
    assert not (tmp_path / "r").exists()
    assert main(["explore", "--world", "room", "--max-time", "5", "--out", str(tmp_path / "r"),
                 "--bag", str(tmp_path / "no" / "run.mcap")]) == 2
    assert "folder" in capsys.readouterr().err and not (tmp_path / "r").exists()
    # a bag without scans, through `slamstop slam`
    from slamstop.io.mcap_writer import McapBagWriter

    with McapBagWriter(tmp_path / "odom.mcap") as w:
        w.odometry("/odom", 0, "odom", "base_link", (0.0, 0.0, 0.0))
    assert main(["slam", str(tmp_path / "odom.mcap"), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no sensor_msgs/LaserScan topic; topics: /odom (nav_msgs/Odometry)" in err
    assert not (tmp_path / "s").exists()
    # bag options with a CARMEN log; a bad --laser-mount
    clf = tmp_path / "x.clf"
    clf.write_text("FLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 1.0 host 1.0\n")
    assert main(["slam", str(clf), "--out", str(tmp_path / "s"), "--scan-topic", "/scan"]) == 2
    assert "--scan-topic: for bags only" in capsys.readouterr().err
    assert main(["slam", str(tmp_path / "odom.mcap"), "--out", str(tmp_path / "s"), "--laser-mount", "1,2"]) == 2
    assert "--laser-mount X,Y,YAW: expected 3 numbers" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()
