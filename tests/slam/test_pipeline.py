"""Offline pipeline and ``slamstop slam``: outputs, their formats and their consistency."""

from __future__ import annotations

import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from slamstop.cli import main
from slamstop.graph import PoseGraph, log_spanning_trees, read_graph
from slamstop.graph.se2 import compose
from slamstop.io import read_carmen, read_map_yaml, read_tum
from slamstop.io.steplog import read_steps
from slamstop.sim import Laser
from slamstop.slam import SlamConfig, interpolate_trajectory, run_slam, write_outputs
from slamstop.stopping import REQUIRED_KEYS, StepRecord

sys.path.insert(0, str(Path(__file__).parent))
from _drive import ate_rmse, drive, loop_path, ring_world, write_flaser_log

INTEL = Path(__file__).resolve().parents[3] / "shared" / "data" / "logs" / "intel.clf.bz2"
FR_CLINIC = INTEL.with_name("fr-clinic_robotlaser.clf.bz2")


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory) -> tuple[Path, np.ndarray]:
    """A CARMEN log of a simulated drive (180 beams over -90..89 deg, like the Intel log)."""
    laser = Laser(fov_deg=180.0, beams=181, max_range=5.0, noise_std=0.01)
    T, odo, R, _H, _ang = drive(ring_world(), loop_path(1.15), np.random.default_rng(5), laser=laser)
    path = tmp_path_factory.mktemp("log") / "sim.clf"
    write_flaser_log(path, odo, R)
    return path, T


def test_interpolation_passes_through_nodes_and_spreads_the_correction() -> None:
    # truth: a straight line; odometry overestimates the distance by 10 %; the optimised
    # nodes are the truth: scans between nodes must be moved linearly onto the truth
    s = np.linspace(0.0, 3.0, 31)
    truth = np.column_stack([s, np.zeros_like(s), np.zeros_like(s)])
    odom = truth * [1.1, 0.0, 0.0]
    nodes = np.arange(0, 31, 5)
    scan_node = np.repeat(np.arange(len(nodes)), 5)[:31]
    scan_node[-1] = len(nodes) - 1
    est = interpolate_trajectory(truth[nodes], odom[nodes], scan_node, odom)
    np.testing.assert_allclose(est, truth, atol=1e-12)
    # a rotated, shifted node frame carries the odometry increment with it
    P = compose(np.array([2.0, 1.0, math.pi / 2]), truth[nodes])
    est = interpolate_trajectory(P, odom[nodes], scan_node, odom)
    np.testing.assert_allclose(est, compose(np.array([2.0, 1.0, math.pi / 2]), truth), atol=1e-12)


def test_run_and_outputs(sim_log, tmp_path: Path) -> None:
    path, T = sim_log
    log = read_carmen(path, max_range=5.0)
    run = run_slam(log)
    paths = write_outputs(run, tmp_path / "out")
    g = run.graph
    assert g.n_loop_closures > 0 and run.slam.n_optimizations > 0
    # trajectory.tum: one line per scan, the scans' timestamps, close to the truth
    t, poses = read_tum(paths["trajectory"])
    np.testing.assert_allclose(t, log.timestamps, atol=1e-6)
    assert ate_rmse(poses, T) < 0.1 < ate_rmse(log.odometry, T) / 10
    # graph.g2o is the graph
    g2 = read_graph(paths["graph"])
    assert (g2.n_nodes, g2.n_edges, g2.n_loop_closures) == (g.n_nodes, g.n_edges, g.n_loop_closures)
    np.testing.assert_allclose(g2.poses, g.poses, atol=1e-5)
    # map.yaml / map.pgm: the grid, readable by map_server readers
    m = read_map_yaml(paths["map"])
    assert m.grid.shape == run.grid.shape and m.resolution == 0.05
    np.testing.assert_array_equal(m.occupied, run.grid.occupied)
    # the final grid is the one rebuilt from the final poses
    from slamstop.slam import OccupancyGrid

    fresh = OccupancyGrid(resolution=0.05)
    r = np.array(run.slam.node_ranges)
    h = np.array(run.slam.node_hits)
    fresh.rebuild(g.poses, np.where(h, r, np.minimum(r, 5.0)), log.angles, h)
    np.testing.assert_array_equal(fresh.log_odds, run.grid.log_odds)
    # the ring corridor (3 m wide around a 40 m loop) is mapped: ~120 m2 of free space
    assert 90.0 < run.grid.known_area < 200.0
    # steps.jsonl: a record every 5 m with the explorer's keys
    recs = [json.loads(line) for line in paths["steps"].read_text().splitlines()]
    assert [list(r) for r in recs] == [list(REQUIRED_KEYS)] * len(recs)
    assert all(isinstance(s, StepRecord) for s in run.steps) and [s.to_dict() for s in run.steps] == recs
    assert all(r["time_s"] == round(r["time_s"], 6) and r["distance_m"] == round(r["distance_m"], 6) for r in recs)
    dist = np.array([r["distance_m"] for r in recs])
    assert len(recs) == int(run.slam.distance // 5.0)
    assert np.all(np.diff(dist) > 4.5) and 5.0 <= dist[0] < 5.3
    assert [r["step"] for r in recs] == list(range(len(recs)))
    # log t(G) of a record = that of the graph of its first nodes and edges (weights only)
    r = recs[-1]
    sub = PoseGraph.from_arrays(g.poses[: r["nodes"]], g.edge_i[: r["edges"]], g.edge_j[: r["edges"]],
                                g.measurements[: r["edges"]], g.information[: r["edges"]])
    assert r["log_spanning_trees"] == pytest.approx(log_spanning_trees(sub), rel=1e-9)
    assert r["loop_closures"] == sub.n_loop_closures
    log_u = (math.log(r["nodes"]) + r["log_spanning_trees"]) / r["nodes"]
    assert r["d_opt"] == pytest.approx(math.exp(log_u), rel=1e-9)
    assert all(recs[k]["known_area_m2"] <= recs[k + 1]["known_area_m2"] * 1.05 for k in range(len(recs) - 1))
    # map.png with the graph drawn
    from PIL import Image

    with Image.open(paths["png"]) as im:
        arr = np.asarray(im.convert("RGB")).astype(int)
    red = (arr[..., 0] > 200) & (arr[..., 1] < 80) & (arr[..., 2] < 80)
    blue = (arr[..., 2] > 150) & (arr[..., 0] < 120) & (arr[..., 1] < 120)
    assert red.sum() > 100 and blue.sum() > 20


def test_cli_slam(sim_log, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = sim_log
    out = tmp_path / "cli"
    assert main(["slam", str(path), "--out", str(out), "--max-range", "5", "--json"]) == 0
    res = capsys.readouterr()
    summary = json.loads(res.out)
    assert res.err == ""            # no progress bar when stderr is not a terminal
    assert summary["max_range_m"] == 5.0 and summary["loop_closures"] > 0
    # the fixed search's confirmation waits are counted; the logs preset's adaptive search has none
    assert summary["confirmation_waits"] == 0 and summary["wide_loop_searches"] >= 0
    # the logs preset leaves the informative try off
    assert summary["informative_tries"] == 0
    for name in ("map.yaml", "map.pgm", "graph.g2o", "trajectory.tum", "steps.jsonl", "map.png", "config.yaml"):
        assert (out / name).is_file(), name
    import dataclasses

    from slamstop.config import get_preset, load_config

    cfg = load_config(out / "config.yaml")      # the run's complete configuration (the CLI writes it)
    # `slamstop slam` starts from the logs preset (the adaptive loop search)
    assert cfg.slam == dataclasses.replace(get_preset("logs").slam, max_range=5.0)
    assert cfg.slam.loop_search == "adaptive" and cfg.stopping.step_distance == 5.0
    run_doc = json.loads((out / "run.json").read_text())
    assert run_doc["log"] == str(path) and run_doc["summary"]["beams"] == 180
    assert {k: v for k, v in run_doc["summary"].items() if k != "elapsed_s"} == \
        {k: v for k, v in summary.items() if k not in ("elapsed_s", "outputs")}
    # the config file repeats the run byte for byte; a changed key changes it
    again, other = tmp_path / "again", tmp_path / "other"
    assert main(["slam", str(path), "--config", str(out / "config.yaml"), "--out", str(again)]) == 0
    assert main(["slam", str(path), "--config", str(out), "--set", "stopping.step_distance=2.5",
                 "--out", str(other)]) == 0
    capsys.readouterr()
    for name in ("steps.jsonl", "trajectory.tum", "graph.g2o", "config.yaml"):
        assert (out / name).read_bytes() == (again / name).read_bytes(), name
    assert len(read_steps(other / "steps.jsonl")) > len(read_steps(out / "steps.jsonl"))
    # --preset default: the library's defaults (the fixed search), the rest as before
    fixed = tmp_path / "fixed"
    assert main(["slam", str(path), "--preset", "default", "--max-range", "5", "--out", str(fixed)]) == 0
    capsys.readouterr()
    assert load_config(fixed).slam == dataclasses.replace(SlamConfig(), max_range=5.0)
    assert main(["slam", str(tmp_path / "missing.clf"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("slamstop slam: error: ") and "no such file" in err and err.count("\n") == 1
    # a bad value of a setting: one line, exit 2, nothing written
    bad = tmp_path / "bad"
    assert main(["slam", str(path), "--out", str(bad), "--set", "slam.odom_rotation_auto=maybe"]) == 2
    assert capsys.readouterr().err == \
        "slamstop slam: error: slam.odom_rotation_auto must be true or false, got 'maybe'\n"
    assert not bad.exists()
    assert main(["slam", str(path), "--out", str(bad), "--set", "slam.loop_informative_ratio=-1"]) == 2
    assert capsys.readouterr().err == \
        "slamstop slam: error: slam.loop_informative_ratio must be a finite number >= 0, got -1\n"
    assert not bad.exists()
    assert main(["slam", str(path), "--out", str(bad), "--set", "slam.loop_reference_max_points=2.5"]) == 2
    assert capsys.readouterr().err == \
        "slamstop slam: error: slam.loop_reference_max_points must be an integer, got 2.5\n"
    assert not bad.exists()


@pytest.mark.skipif(not INTEL.is_file(), reason=f"real data not present: {INTEL}")
def test_intel_prefix(tmp_path: Path) -> None:
    log = read_carmen(INTEL, max_range=5.0).head(2600)   # the first loop around the building
    run = run_slam(log)
    g = run.graph
    assert g.n_loop_closures >= 40 and run.slam.n_optimizations >= 20
    assert run.slam.n_sequential_fallbacks == 0
    assert run.slam.loop_rejections["residual"] <= 0.1 * g.n_loop_closures
    # every accepted closure agrees with the optimised graph (consistency)
    from slamstop.slam.backend import edge_chi2

    P = g.poses
    lc = np.flatnonzero(g.is_loop_closure)
    chi2 = [edge_chi2(P[g.edge_i[k]], P[g.edge_j[k]], g.measurements[k], g.information[k]) for k in lc]
    assert np.median(chi2) < 10.0
    # the loop around the building closes: the first loop closure to the start region
    far = [k for k in lc if run.slam.nodes[g.edge_j[k]].distance - run.slam.nodes[g.edge_i[k]].distance > 50]
    assert far, "the big loop was not closed"


@pytest.mark.skipif(not (INTEL.is_file() and FR_CLINIC.is_file()), reason=f"real data not present: {INTEL.parent}")
def test_the_logs_preset_fuses_the_odometrys_rotation_where_the_log_shows_it_the_more_precise() -> None:
    """``odom_rotation_auto`` decides from each log's own data: fr-clinic's odometry disagrees
    with the matches by less than they claim (its rotation fused from the 50th match on),
    Intel's by far more (never fused; docs/slam.md, "Twelfth round")."""
    from slamstop.config import get_preset

    cfg = get_preset("logs").slam
    clinic = run_slam(read_carmen(FR_CLINIC, max_range=40.0).head(500), cfg).slam
    assert clinic.n_odometry_rotation_fusions == clinic.n_nodes - 1 - 49 - clinic.n_sequential_fallbacks
    intel = run_slam(read_carmen(INTEL).head(1500), cfg).slam
    assert intel.n_nodes > 150 and intel.n_odometry_rotation_fusions == 0


def test_record_times_never_go_back(tmp_path: Path) -> None:
    """Clock jitter (a scan stamped up to 1 s before an earlier one) is kept as logged, but the
    step records' time_s is non-decreasing, so replay accepts every log the reader accepts."""
    beams = 180
    lines = []
    t = 100.0
    for k in range(80):
        t += 0.2
        stamp = t - 0.9 if k % 7 == 3 else t         # every seventh scan 0.9 s early
        ranges = " ".join(["2.0"] * beams)
        x = 0.1 * k
        lines.append(f"FLASER {beams} {ranges} {x} 0 0 {x} 0 0 {stamp:.3f} host {stamp:.3f}")
    path = tmp_path / "jitter.clf"
    path.write_text("\n".join(lines) + "\n")
    log = read_carmen(path)
    assert np.any(np.diff(log.timestamps) < 0)                    # the jitter is in the log
    run = run_slam(log, step_distance=0.099)             # a record at (almost) every scan
    times = [r.time_s for r in run.steps]
    assert len(times) > 5 and all(b >= a for a, b in itertools.pairwise(times))


def test_trajectory_heading_is_the_physical_lasers_for_interlaced_scans(tmp_path: Path) -> None:
    # a standing robot whose interlaced laser starts its scans at -90, -89.75, -89.5, -89.25 deg:
    # the reader rotates each scan's frame by that offset to put the beams on one grid; the
    # written trajectory must be the physical laser's, so one heading for every scan
    res = math.radians(1.0)
    robot = (3.0, 1.0, 0.4)
    laser = (3.0 + 0.22 * math.cos(0.4), 1.0 + 0.22 * math.sin(0.4), 0.4)
    lines = []
    for s in range(8):
        q = s % 4
        n = 181 if q == 0 else 180
        r = " ".join(f"{2.0 + 0.3 * math.sin(0.05 * i):.3f}" for i in range(n))
        pose = " ".join(f"{v:.6f}" for v in (*laser, *robot))
        lines.append(f"ROBOTLASER1 0 {-math.pi / 2 + q * math.radians(0.25):.6f} {math.pi:.6f} {res:.6f} 81.9 0.01 0 "
                     f"{n} {r} 0 {pose} 0.0 0.0 0.5 0.3 0.0 {10.0 + 0.1 * s:.6f} nohost {0.1 * s:.6f}\n")
    path = tmp_path / "interlaced.clf"
    path.write_text("".join(lines))
    log = read_carmen(path)
    assert log.angle_offsets is not None and np.ptp(log.angle_offsets) == pytest.approx(math.radians(0.75), abs=1e-6)
    _, poses = run_slam(log).trajectory()
    assert np.ptp(poses[:, 0]) < 1e-9 and np.ptp(poses[:, 1]) < 1e-9
    assert np.ptp(poses[:, 2]) < 1e-6  # the frames' headings differ by the offsets (0.75 deg)
    write_outputs(run_slam(log), tmp_path / "out")
    _, written = read_tum(tmp_path / "out" / "trajectory.tum")
    assert np.ptp(written[:, 2]) < 1e-5


def test_cli_slam_fov_places_a_flaser_lasers_beams(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A FLASER log of a 270-degree laser (271 beams, 1 degree apart): with ``--fov 270`` the
    beams are where the laser measured them and the trajectory follows the truth; read as the
    default 180-degree laser the scans are squeezed and it does not."""
    laser = Laser(fov_deg=270.0, beams=271, max_range=5.0, noise_std=0.01)
    T, odo, R, _H, _ang = drive(ring_world(), loop_path(1.15), np.random.default_rng(5), laser=laser)
    path = tmp_path / "wide.clf"
    write_flaser_log(path, odo, R, beams=271)
    assert np.degrees(read_carmen(path, fov_deg=270.0).angles[[0, -1]]) == pytest.approx([-135.0, 135.0], abs=1e-4)
    ate = {}
    for name, extra in (("right", ["--fov", "270"]), ("default", [])):
        out = tmp_path / name
        assert main(["slam", str(path), "--max-range", "5", "--out", str(out), *extra]) == 0
        _, poses = read_tum(out / "trajectory.tum")
        ate[name] = ate_rmse(poses, T)
    capsys.readouterr()
    assert ate["right"] < 0.1 and ate["default"] > 3 * ate["right"], ate
