"""`slamstop export RUN_DIR --out run.mcap`: a run folder as Foxglove-ready ROS 2 messages.

The exports are decoded with ``mcap_ros2`` (the decoder family Foxglove uses) and checked
against the folder's own files: the status of every step against ``steps.jsonl`` (ΔU, ΔA and Γ
recomputed here), the known area of every ``/map`` against the step's ``known_area_m2``, the
last ``/map`` cell by cell against ``map.yaml``, the graph markers against the step's node,
edge and loop-closure counts, the scans against the bag the run recorded with ``--bag``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from slamstop.bench.export import (
    LOOP_CLOSURE_COLOUR,
    NODE_COLOUR,
    ODOMETRY_COLOUR,
    ExportError,
    export_run,
)
from slamstop.bench.run import explore_to_dir
from slamstop.cli import main
from slamstop.io.mapserver import read_map_yaml
from slamstop.io.steplog import read_steps
from slamstop.io.tum import read_tum

CRITERIA = ["gamma:threshold=2,window=3", "coverage:fraction=0.2"]
NS = 1_000_000_000


@dataclass(frozen=True)
class Msg:
    topic: str
    schema: str
    log_time_ns: int
    ros_msg: Any


def decode(path: Path) -> list[Msg]:
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        items = reader.iter_decoded_messages(log_time_order=False)  # the file's order
        return [Msg(c.topic, s.name, m.log_time, d) for s, c, m, d in items]


def on(msgs: list[Msg], topic: str) -> list[Msg]:
    return [m for m in msgs if m.topic == topic]


def ns(stamp: Any) -> int:
    return int(stamp.sec) * NS + int(stamp.nanosec)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A 50 s exploration of the house (10 steps, loop closures, one criterion fires), recorded
    with --bag, and its export."""
    tmp = tmp_path_factory.mktemp("export")
    res = explore_to_dir("house", tmp / "run", seed=1, max_time=50.0, criteria=CRITERIA, bag=tmp / "run.bag.mcap")
    assert res.agent.slam.graph.n_loop_closures > 0
    summary = export_run(tmp / "run", tmp / "run.mcap")
    return {"tmp": tmp, "dir": tmp / "run", "mcap": tmp / "run.mcap", "summary": summary,
            "msgs": decode(tmp / "run.mcap"), "steps": read_steps(tmp / "run" / "steps.jsonl"),
            "nodes": res.agent.slam.graph.n_nodes}


def test_every_step_has_its_messages_on_the_runs_clock(run: dict[str, Any]) -> None:
    msgs, steps = run["msgs"], run["steps"]
    counts = Counter(m.topic for m in msgs)
    n = len(steps)
    assert counts["/map"] == counts["/slamstop/graph"] == counts["/slamstop/trajectory"] == n
    assert counts["/slamstop/status"] == n
    assert counts["/scan"] == counts["/tf"] == run["nodes"]  # every node's scan, once
    assert counts["/tf_static"] == 1
    assert dict(counts) == run["summary"].messages and run["summary"].rerun and run["summary"].steps == n
    assert {m.schema for m in on(msgs, "/map")} == {"nav_msgs/msg/OccupancyGrid"}
    assert {m.schema for m in on(msgs, "/slamstop/graph")} == {"visualization_msgs/msg/MarkerArray"}
    want = [round(s["time_s"] * NS) for s in steps]
    for topic in ("/map", "/slamstop/trajectory"):
        assert [m.log_time_ns for m in on(msgs, topic)] == want
        assert [ns(m.ros_msg.header.stamp) for m in on(msgs, topic)] == want
    assert [m.log_time_ns for m in on(msgs, "/slamstop/status")] == want
    log_times = [m.log_time_ns for m in msgs]
    assert log_times == sorted(log_times)  # playback order is the run's order
    scans = on(msgs, "/scan")
    assert [m.log_time_ns for m in scans] == [ns(m.ros_msg.header.stamp) for m in scans]
    paths = on(msgs, "/slamstop/trajectory")
    assert len(paths[-1].ros_msg.poses) == run["nodes"]
    t_tum, poses = read_tum(run["dir"] / "trajectory.tum")
    got = np.array([[p.pose.position.x, p.pose.position.y] for p in paths[-1].ros_msg.poses])
    np.testing.assert_allclose(got, poses[:, :2], atol=1e-6)  # the TUM file's precision
    assert [ns(p.header.stamp) for p in paths[-1].ros_msg.poses] == [round(t * NS) for t in t_tum]


def grid_of(msg: Any) -> np.ndarray:
    return np.asarray(msg.data, dtype=np.int8).reshape(msg.info.height, msg.info.width)


def test_each_map_is_its_steps_map(run: dict[str, Any]) -> None:
    maps, steps = on(run["msgs"], "/map"), run["steps"]
    for m, s in zip(maps, steps, strict=True):
        g = grid_of(m.ros_msg)
        assert g.min() >= -1 and g.max() <= 100
        res = m.ros_msg.info.resolution
        assert np.count_nonzero(g >= 0) * res**2 == pytest.approx(s["known_area_m2"], rel=1e-6)
    # the last one is the folder's map.yaml, cell for cell (the PGM is trinary at its thresholds)
    last = maps[-1].ros_msg
    ref = read_map_yaml(run["dir"] / "map.yaml")
    g = grid_of(last)
    assert g.shape == ref.grid.shape and last.info.resolution == pytest.approx(ref.resolution)
    assert (last.info.origin.position.x, last.info.origin.position.y) == pytest.approx(ref.origin[:2])
    trinary = np.where(g > 100 * ref.occupied_thresh, 100, np.where((g >= 0) & (g < 100 * ref.free_thresh), 0, -1))
    np.testing.assert_array_equal(trinary, ref.grid)
    r, c = np.argwhere(ref.grid == 100)[0]  # one wall cell: data[row * width + col], row 0 at the smallest y
    assert last.data[r * last.info.width + c] > 65


def test_graph_markers_colour_each_edge_kind(run: dict[str, Any]) -> None:
    for m, s in zip(on(run["msgs"], "/slamstop/graph"), run["steps"], strict=True):
        markers = {mk.ns: mk for mk in m.ros_msg.markers}
        assert set(markers) == {"nodes", "odometry", "loop_closures"}
        for ns_, colour in (("nodes", NODE_COLOUR), ("odometry", ODOMETRY_COLOUR),
                            ("loop_closures", LOOP_CLOSURE_COLOUR)):
            c = markers[ns_].color
            assert (c.r, c.g, c.b, c.a) == pytest.approx(colour, abs=1e-6)
        assert markers["nodes"].type == 7 and markers["odometry"].type == markers["loop_closures"].type == 5
        assert len(markers["nodes"].points) == s["nodes"]
        assert len(markers["loop_closures"].points) == 2 * s["loop_closures"]
        assert len(markers["odometry"].points) == 2 * (s["edges"] - s["loop_closures"])
    last = {mk.ns: mk for mk in on(run["msgs"], "/slamstop/graph")[-1].ros_msg.markers}
    assert len(last["loop_closures"].points) > 0
    # a loop closure joins two nodes that are not consecutive
    nodes = [(p.x, p.y) for p in last["nodes"].points]
    a, b = last["loop_closures"].points[0], last["loop_closures"].points[1]
    assert abs(nodes.index((a.x, a.y)) - nodes.index((b.x, b.y))) > 1


def test_status_is_the_step_log_with_gamma_and_the_criteria(run: dict[str, Any]) -> None:
    status = [json.loads(m.ros_msg.data) for m in on(run["msgs"], "/slamstop/status")]
    steps = run["steps"]
    triggers = {t["criterion"]: t["step"] for t in json.loads((run["dir"] / "run.json").read_text())["triggers"]}
    assert triggers["coverage:fraction=0.2"] is not None and triggers["gamma:threshold=2,window=3"] is None
    for k, (st, rec) in enumerate(zip(status, steps, strict=True)):
        assert st["step"] == rec["step"] and st["stamp"] == rec["time_s"]
        assert st["U"] == rec["d_opt"] and st["area_m2"] == rec["known_area_m2"]
        assert (st["nodes"], st["loop_closures"]) == (rec["nodes"], rec["loop_closures"])
        assert st["coverage"] == rec["truth"]["coverage"]
        if k == 0:
            assert st["dU_pct"] is None and st["gamma_pct"] is None
        else:
            du = 100 * (rec["d_opt"] - steps[k - 1]["d_opt"]) / steps[k - 1]["d_opt"]
            da = 100 * (rec["known_area_m2"] - steps[k - 1]["known_area_m2"]) / steps[k - 1]["known_area_m2"]
            assert st["dU_pct"] == pytest.approx(du) and st["dA_pct"] == pytest.approx(da)
            assert st["gamma_pct"] == pytest.approx(du + abs(da))
        assert st["fired"] == [c for c, step in triggers.items() if step is not None and step <= rec["step"]]
    fired = [json.loads(m.ros_msg.data) for m in on(run["msgs"], "/slamstop/trigger")]
    assert [(f["criterion"], f["step"]) for f in fired] == [(c, s) for c, s in triggers.items() if s is not None]


def test_scans_are_the_runs_scans(run: dict[str, Any]) -> None:
    """Each exported scan is the recorded bag's scan at that stamp (the explorer's ranges);
    no-return beams are +inf; /tf puts base_link at the node's estimate."""
    recorded = {m.log_time_ns: m.ros_msg for m in on(decode(run["tmp"] / "run.bag.mcap"), "/scan")}
    scans = on(run["msgs"], "/scan")
    for m in scans[:: max(1, len(scans) // 10)]:
        got, ref = m.ros_msg, recorded[m.log_time_ns]
        r, r_ref = np.asarray(got.ranges), np.asarray(ref.ranges)
        hit = r_ref < ref.range_max
        np.testing.assert_array_equal(r[hit], r_ref[hit])
        assert np.all(np.isinf(r[~hit])) and got.header.frame_id == "laser"
        assert (got.angle_min, got.angle_max, got.range_max) == pytest.approx((ref.angle_min, ref.angle_max,
                                                                               ref.range_max))
    tf = on(run["msgs"], "/tf")[0].ros_msg.transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("map", "base_link")
    assert (tf.transform.translation.x, tf.transform.translation.y) == (0.0, 0.0)  # node 0 is the origin


def test_no_rerun_exports_the_folders_files(run: dict[str, Any], tmp_path: Path) -> None:
    summary = export_run(run["dir"], tmp_path / "files.mcap", rerun=False)
    msgs = decode(tmp_path / "files.mcap")
    counts = Counter(m.topic for m in msgs)
    assert not summary.rerun and counts["/slamstop/status"] == len(run["steps"])
    assert counts["/map"] == counts["/slamstop/graph"] == counts["/slamstop/trajectory"] == 1 and "/scan" not in counts
    # the same status as the re-run's (its triggers replayed from config.yaml's criteria)
    assert [m.ros_msg.data for m in on(msgs, "/slamstop/status")] == \
        [m.ros_msg.data for m in on(run["msgs"], "/slamstop/status")]
    assert [m.ros_msg.data for m in on(msgs, "/slamstop/trigger")] == \
        [m.ros_msg.data for m in on(run["msgs"], "/slamstop/trigger")]
    ref = read_map_yaml(run["dir"] / "map.yaml")
    np.testing.assert_array_equal(grid_of(on(msgs, "/map")[0].ros_msg), ref.grid)


def test_a_slam_folder_exports_its_files(run: dict[str, Any], tmp_path: Path) -> None:
    out = tmp_path / "slam"
    assert main(["slam", str(run["tmp"] / "run.bag.mcap"), "--out", str(out), "--set", "stopping.step_distance=0.5",
                 "stopping.criteria=[gamma]"]) == 0
    assert main(["export", str(out), "--out", str(tmp_path / "slam.mcap")]) == 0
    msgs = decode(tmp_path / "slam.mcap")
    steps = read_steps(out / "steps.jsonl")
    status = [json.loads(m.ros_msg.data) for m in on(msgs, "/slamstop/status")]
    assert len(steps) > 2 and [s["step"] for s in status] == [s["step"] for s in steps]
    t_tum, _ = read_tum(out / "trajectory.tum")
    path = on(msgs, "/slamstop/trajectory")[0]
    assert len(path.ros_msg.poses) == len(t_tum)
    # the slam run's clock: seconds since the first scan, as the steps' time_s
    assert ns(path.ros_msg.poses[0].header.stamp) == 0
    assert path.log_time_ns >= round(steps[-1]["time_s"] * NS)


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(argv)
    return code, capsys.readouterr().err


def test_bad_folders_are_one_line_exit_2_and_no_file(run: dict[str, Any], tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x.mcap"
    cases: list[tuple[Path, str]] = [(tmp_path / "nope", "not a run folder \\(no such folder\\)")]
    empty = tmp_path / "empty"
    empty.mkdir()
    cases.append((empty, "no run.json, config.yaml, steps.jsonl"))
    edited = tmp_path / "edited"
    shutil.copytree(run["dir"], edited)
    lines = (edited / "steps.jsonl").read_text().splitlines(keepends=True)
    rec = json.loads(lines[2])
    rec["d_opt"] *= 1.0001
    lines[2] = json.dumps(rec) + "\n"
    (edited / "steps.jsonl").write_text("".join(lines))
    cases.append((edited, "steps.jsonl: line 3 differs from the re-run of .*config.yaml \\(d_opt: .*"
                          "made by other code"))
    for folder, message in cases:
        code, err = run_cli(["export", str(folder), "--out", str(out)], capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert err.startswith("slamstop export: error: ")
        assert re.search(message, err), err
        assert not out.exists() and list(tmp_path.glob("*.mcap*")) == []
    code, err = run_cli(["export", str(run["dir"]), "--out", str(tmp_path / "x.bag")], capsys)
    assert code == 2 and "must be a .mcap file" in err
    code, err = run_cli(["export", str(run["dir"]), "--out", str(run["dir"] / "x.mcap")], capsys)
    assert code == 2 and "outside the run folder" in err and not (run["dir"] / "x.mcap").exists()


def test_a_step_log_shorter_than_the_rerun_is_refused(run: dict[str, Any], tmp_path: Path) -> None:
    short = tmp_path / "short"
    shutil.copytree(run["dir"], short)
    lines = (short / "steps.jsonl").read_text().splitlines(keepends=True)
    (short / "steps.jsonl").write_text("".join(lines[:-1]))
    with pytest.raises(ExportError, match=f"makes more steps than the file's {len(lines) - 1}: the folder was made"):
        export_run(short, tmp_path / "short.mcap")
    assert not (tmp_path / "short.mcap").exists()
