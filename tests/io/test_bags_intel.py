"""The Intel Research Lab log converted to a ROS 1 .bag and a ROS 2 MCAP bag reads back as the
CARMEN log (both store scans as a LaserScan does, in float32) and gives the same SLAM run.

The converter (:func:`slamstop.io.bagconvert.carmen_to_bag`, shared with
``benchmarks/bench_bags.py``) writes ``/scan`` and ``/odom`` at each FLASER line's timestamp (made
strictly increasing: the Intel log's ipc timestamps go back by up to 0.9 s at 631 places) and an
identity ``base_link -> laser`` in ``/tf_static`` (CARMEN's FLASER odometry is the laser's).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

try:
    import rosbags  # noqa: F401
except ImportError:  # the `bags` extra is absent: CI (CI=true) installs it, so there this fails
    if os.environ.get("CI"):
        raise
    pytest.skip("the 'bags' extra (rosbags) is not installed: pip install -e '.[bags]'", allow_module_level=True)

from slamstop.io import read_bag, read_carmen
from slamstop.io.bagconvert import carmen_to_bag
from slamstop.slam import SlamConfig
from slamstop.slam.pipeline import run_slam

N_SCANS = 300


@pytest.mark.parametrize("kind, name", [("ros1", "intel.bag"), ("mcap", "intel.mcap")])
def test_intel_as_a_bag(tmp_path: Path, data_file, kind: str, name: str) -> None:
    log = read_carmen(data_file("logs", "intel.clf.bz2")).head(N_SCANS)
    bag = read_bag(carmen_to_bag(log, tmp_path / name, kind))
    assert bag.n_scans == log.n_scans and bag.max_range == log.max_range
    # the CARMEN reader stores scans as a LaserScan does (float32), so the inputs are the same
    np.testing.assert_array_equal(bag.angles, log.angles)
    np.testing.assert_array_equal(bag.ranges, log.ranges)
    np.testing.assert_array_equal(bag.hits, log.hits)
    np.testing.assert_allclose(bag.odometry, log.odometry, atol=1e-12)  # yaw through a quaternion
    cfg = SlamConfig()
    a, b = run_slam(log, cfg, step_distance=1.0), run_slam(bag, cfg, step_distance=1.0)
    assert b.graph.n_nodes == a.graph.n_nodes and b.graph.n_loop_closures == a.graph.n_loop_closures
    # the odometry differs by up to 1e-12 (yaw through a quaternion), and the scan matcher's
    # choices are not continuous in it: on an Intel host the runs were equal to 1e-9, on an AMD
    # EPYC host (other SIMD paths) they drift apart by 0.2 mm over the 300 scans
    np.testing.assert_allclose(b.trajectory()[1], a.trajectory()[1], atol=1e-3)
    assert a.steps and len(b.steps) == len(a.steps) and set(b.steps[0].to_dict()) == set(a.steps[0].to_dict())


@pytest.mark.parametrize("kind, name", [("ros1", "twice.bag"), ("mcap", "twice.mcap")])
def test_a_repeated_log_follows_itself_in_time(tmp_path: Path, data_file, kind: str, name: str) -> None:
    log = read_carmen(data_file("logs", "intel.clf.bz2")).head(20)
    bag = read_bag(carmen_to_bag(log, tmp_path / name, kind, repeat=3))
    assert bag.n_scans == 3 * log.n_scans
    span = bag.timestamps[log.n_scans - 1] - bag.timestamps[0] + 1.0
    np.testing.assert_allclose(bag.timestamps[log.n_scans:2 * log.n_scans], bag.timestamps[:log.n_scans] + span,
                               atol=1e-6)
    np.testing.assert_allclose(bag.odometry[2 * log.n_scans:], log.odometry, atol=1e-12)
    np.testing.assert_array_equal(bag.hits[log.n_scans:2 * log.n_scans], log.hits)
