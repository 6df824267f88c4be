"""Front end on a simulated loop: drift removed by loop closures; settings validated."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from slamstop.errors import ConfigError, SlamstopError
from slamstop.slam import GraphSlam, SlamConfig, interpolate_trajectory

sys.path.insert(0, str(Path(__file__).parent))
from _drive import ate_rmse, drive, loop_path, ring_world


def _run(T, odom, R, H, ang, config):
    s = GraphSlam(ang, config)
    scan_node = []
    for k in range(len(T)):
        s.add_scan(odom[k], R[k], H[k], time=0.1 * k)
        scan_node.append(s.n_nodes - 1)
    s.finish()
    est = interpolate_trajectory(s.graph.poses, s.node_odometry, np.array(scan_node), odom)
    return s, est


@pytest.fixture(scope="module")
def loop_drive():
    world = ring_world()
    truth = loop_path(1.4)            # 1.4 laps of a 40 m loop
    return drive(world, truth, np.random.default_rng(2))


def test_loop_closure_removes_drift(loop_drive) -> None:
    T, odom, R, H, ang = loop_drive
    s, est = _run(T, odom, R, H, ang, SlamConfig())
    odo = ate_rmse(odom, T)
    ate = ate_rmse(est, T)
    assert odo > 1.0                            # odometry alone drifts by metres
    assert ate < 0.10 and ate < odo / 20        # ... SLAM stays within centimetres
    assert s.graph.n_loop_closures >= 10 and s.n_optimizations >= 5
    # closures join the end of the drive to its start (more than loop_exclude_distance apart)
    lc = s.graph.is_loop_closure
    gap = np.array([s.nodes[j].distance - s.nodes[i].distance
                    for i, j in zip(s.graph.edge_i[lc], s.graph.edge_j[lc], strict=True)])
    assert np.all(gap > s.config.loop_exclude_distance) and gap.max() > 35.0
    # the graph the optimality code reads: odometry chain plus closures, poses = estimate
    assert s.graph.n_edges == s.graph.n_nodes - 1 + s.graph.n_loop_closures
    nodes_truth = T[[np.flatnonzero(np.abs(odom - s.nodes[k].odom).sum(axis=1) < 1e-12)[0] for k in range(s.n_nodes)]]
    assert np.sqrt(np.mean(np.sum((s.graph.poses[:, :2] - nodes_truth[:, :2]) ** 2, axis=1))) < 0.1
    # new node every 0.3 m or 0.3 rad of odometry
    d = np.hypot(*np.diff(s.node_odometry[:, :2], axis=0).T)
    dth = np.abs(np.angle(np.exp(1j * np.diff(s.node_odometry[:, 2]))))
    assert np.all((d >= 0.3 - 1e-9) | (dth >= 0.3 - 1e-9))


def test_without_loop_closures_the_drift_stays(loop_drive) -> None:
    T, odom, R, H, ang = loop_drive
    # the fixed search with a 6-node local map (the defaults), which drifts by 0.15 m at the end
    # of this drive; a 20-node one drifts by only 0.12 m, too little to tell the closures' pull
    # from the match noise (the adaptive search on this drive: test_loops.py)
    old = SlamConfig(loop_search="fixed", local_map_nodes=6)
    s, est = _run(T, odom, R, H, ang, dataclasses.replace(old, loop_max_per_node=0))
    _, est_lc = _run(T, odom, R, H, ang, old)
    assert s.graph.n_loop_closures == 0 and s.n_optimizations == 0
    assert ate_rmse(est_lc, T) < ate_rmse(est, T)
    # the end of the drive: closures pull it back onto the truth
    assert np.hypot(*(est_lc[-1, :2] - T[-1, :2])) < 0.5 * np.hypot(*(est[-1, :2] - T[-1, :2]))


def test_world_points_and_node_distances_equal_a_fresh_computation(loop_drive) -> None:
    """After every scan (optimisations move part of the graph) the world points and normals of
    any set of nodes, in the order asked, equal each node's own points and normals moved to its
    current pose by numpy, and ``node_distances`` lists ``nodes[k].distance``; the flat store
    grows past its first size."""
    T, odom, R, H, ang = loop_drive
    s = GraphSlam(ang, SlamConfig())
    rng = np.random.default_rng(0)
    for k in range(0, len(T), 2):
        s.add_scan(odom[k], R[k], H[k], time=0.1 * k)
        P = s.graph.poses
        want_p, want_n = [], []
        for i in range(s.n_nodes):
            c, sn = math.cos(P[i, 2]), math.sin(P[i, 2])
            p, n = s.node_points(i), s.node_normals(i)
            assert p.shape == n.shape and not p.flags.writeable and not n.flags.writeable
            want_p.append(np.column_stack([P[i, 0] + c * p[:, 0] - sn * p[:, 1], P[i, 1] + sn * p[:, 0] + c * p[:, 1]]))
            want_n.append(np.column_stack([c * n[:, 0] - sn * n[:, 1], sn * n[:, 0] + c * n[:, 1]]))
            assert np.array_equal(s.node_points_world(i), want_p[i])
        some = rng.permutation(s.n_nodes)[: rng.integers(1, s.n_nodes + 1)]
        got_p, got_n = s._reference(some)
        assert np.array_equal(got_p, np.vstack([want_p[i] for i in some]))
        assert np.array_equal(got_n, np.vstack([want_n[i] for i in some]))
        got_p, _ = s._reference(range(max(0, s.n_nodes - 3), s.n_nodes))
        assert np.array_equal(got_p, np.vstack(want_p[-3:]))
    assert s.n_optimizations >= 3
    assert len(s._scans._points) > 4096 and len(s._scans._starts) > 65  # (grown)
    with pytest.raises(IndexError, match=rf"^node {s.n_nodes} of {s.n_nodes}$"):
        s.node_points(s.n_nodes)
    with pytest.raises(IndexError, match=rf"^nodes 0\.\.{s.n_nodes} of {s.n_nodes}$"):
        s._reference(np.array([0, s.n_nodes]))
    np.testing.assert_array_equal(s.node_distances, [nd.distance for nd in s.nodes])
    assert len(s.node_distances) == s.n_nodes > 64 and not s.node_distances.flags.writeable


def test_information_matrices_are_symmetric_positive_definite(loop_drive) -> None:
    T, odom, R, H, ang = loop_drive
    s, _ = _run(T[:200], odom[:200], R[:200], H[:200], ang, SlamConfig())
    info = s.graph.information
    np.testing.assert_allclose(info, np.transpose(info, (0, 2, 1)))
    assert np.all(np.linalg.eigvalsh(info) > 0)


def test_config_and_input_errors() -> None:
    with pytest.raises(ConfigError, match=r"slam.node_distance must be a finite number > 0, got 0"):
        SlamConfig(node_distance=0)
    with pytest.raises(ConfigError, match=r"slam.loop_exclude_distance must be a finite number >= 0, got -1"):
        SlamConfig(loop_exclude_distance=-1)
    with pytest.raises(ConfigError, match=r"slam.loop_chain_min must be an integer >= 1, got 0"):
        SlamConfig(loop_chain_min=0)
    with pytest.raises(ConfigError, match=r"slam.loop_near_window_xy must be a finite number >= 0, got -0.1"):
        SlamConfig(loop_near_window_xy=-0.1)
    with pytest.raises(ConfigError, match=r"slam.match_max_range must be a finite number > 0, got 0.0"):
        SlamConfig(match_max_range=0.0)
    s = GraphSlam(np.linspace(-math.pi / 2, math.pi / 2, 10))
    with pytest.raises(SlamstopError, match="scan has 3 ranges, the laser has 10 beams"):
        s.add_scan(np.zeros(3), np.ones(3))
    with pytest.raises(SlamstopError, match="at least one beam"):
        GraphSlam(np.zeros(0))


def test_loop_closures_the_back_end_drops_are_counted_and_not_kept(loop_drive, monkeypatch) -> None:
    """A back end that cannot solve the graph with a new loop closure (it rebuilds the
    smoother without it, GtsamBackend.update) leaves the closure out of the graph, counted as
    ``solver``; the run goes on."""
    from slamstop.slam.backend import GtsamBackend

    T, odom, R, H, ang = loop_drive
    real_update = GtsamBackend.update
    dropped: list[int] = []
    batches: list[int] = []

    def update(self: GtsamBackend) -> list[int]:
        ids = real_update(self)
        if ids and len(batches) < 3:       # the first three batches with closures "fail"
            batches.append(len(ids))
            dropped.extend(ids)
            self.remove_factors(ids)
            self.dropped_loops.extend(ids)
            return []
        return ids

    monkeypatch.setattr(GtsamBackend, "update", update)
    s, est = _run(T, odom, R, H, ang, SlamConfig())
    # (a batch holds one closure, or with the adaptive search's consistency check the two or
    # more of a consistent set accepted together)
    assert len(batches) == 3 and s.loop_rejections["solver"] == len(dropped) >= 3
    assert s.n_rejected_loops == sum(s.loop_rejections.values())
    assert s.graph.n_loop_closures == len(s.loop_closures) >= 10
    assert ate_rmse(est, T) < 0.10


def test_the_prior_gate_keeps_a_genuine_drift_closure_and_counts_what_it_rejects(loop_drive) -> None:
    """``loop_prior_gate`` (the default): full-window matches are tested against the graph's own relative
    pose and covariance. With the near window off, every match is a full-window one: the
    drive's real closures pass the 99 % gate; at 1 % confidence the gate rejects some, as
    ``innovation``, and without the gate nothing is."""
    T, odom, R, H, ang = loop_drive
    wide = SlamConfig(loop_near_window_xy=0.0)
    s, est = _run(T, odom, R, H, ang, dataclasses.replace(wide, loop_prior_gate=True))
    assert ate_rmse(est, T) < 0.10 and s.graph.n_loop_closures >= 10
    strict, _ = _run(T, odom, R, H, ang, dataclasses.replace(wide, loop_prior_gate=True, loop_gate_confidence=0.01))
    off, _ = _run(T, odom, R, H, ang, dataclasses.replace(wide, loop_prior_gate=False, loop_gate_confidence=0.01))
    assert strict.loop_rejections["innovation"] > 0 and strict.graph.n_loop_closures < s.graph.n_loop_closures
    assert off.loop_rejections["innovation"] == 0 and off.graph.n_loop_closures >= s.graph.n_loop_closures


@pytest.mark.parametrize("field", ["loop_prior_gate", "odom_rotation_auto"])
@pytest.mark.parametrize("value", ["yes", 1, None])
def test_the_prior_gate_and_odometry_rotation_settings_are_bools(field: str, value: object) -> None:
    from slamstop.errors import ConfigError

    with pytest.raises(ConfigError, match=rf"slam\.{field} must be true or false"):
        SlamConfig(**{field: value})


def test_the_prior_gate_is_on_by_default() -> None:
    assert SlamConfig().loop_prior_gate is True and SlamConfig().loop_search == "fixed"


def _odometry_drive(noise):
    from slamstop.sim import Laser

    laser = Laser(fov_deg=180.0, beams=91, max_range=5.0, noise_std=0.03)  # matches of a few degrees' sigma
    return drive(ring_world(), loop_path(1.6), np.random.default_rng(4), noise=noise, laser=laser)


def _sequential_heading_errors(s: GraphSlam, T: np.ndarray, nodes: list[int]) -> np.ndarray:
    from slamstop.graph.se2 import between

    g, Tn = s.graph, T[nodes]
    ei, ej = np.asarray(g.edge_i), np.asarray(g.edge_j)
    return np.array([math.remainder(g.measurements[e][2] - between(Tn[ei[e]], Tn[ej[e]])[2], 2 * math.pi)
                     for e in np.flatnonzero(ej == ei + 1)])


def _no_loops(T, odom, R, H, ang, auto: bool) -> tuple[GraphSlam, list[int]]:
    s = GraphSlam(ang, SlamConfig(odom_rotation_auto=auto, loop_chain_min=10**6))
    nodes = [k for k in range(len(T)) if s.add_scan(odom[k], R[k], H[k], time=0.1 * k)]
    return s, nodes


def test_the_odometrys_rotation_is_fused_where_the_data_show_it_the_more_precise() -> None:
    """``odom_rotation_auto``: with odometry whose rotation is nearly exact the sequential
    edges take it once the statistics are in (from the 50th match), and their heading error
    drops by an order of magnitude; with the usual noisy odometry it is never fused and the
    graph is bit for bit the one without the option. (No loop closures: the sequential
    edges alone.)"""
    from slamstop.sim.robot import OdometryNoise

    T, odom, R, H, ang = _odometry_drive(OdometryNoise(alpha1=1e-5, alpha2=1e-6, alpha3=0.01, alpha4=0.001))
    off, nodes = _no_loops(T, odom, R, H, ang, auto=False)
    on, nodes_on = _no_loops(T, odom, R, H, ang, auto=True)
    assert nodes == nodes_on and off.n_odometry_rotation_fusions == 0
    assert on.n_odometry_rotation_fusions == on.n_nodes - 1 - 49    # every match from the 50th on
    e_off = _sequential_heading_errors(off, T, nodes)[50:]
    e_on = _sequential_heading_errors(on, T, nodes)[50:]
    assert np.sqrt(np.mean(e_on**2)) < 0.2 * np.sqrt(np.mean(e_off**2))

    T, odom, R, H, ang = _odometry_drive(None)   # the drives' default noise: rotation errors of degrees
    off, _ = _no_loops(T, odom, R, H, ang, auto=False)
    on, _ = _no_loops(T, odom, R, H, ang, auto=True)
    assert on.n_odometry_rotation_fusions == 0
    np.testing.assert_array_equal(on.graph.poses, off.graph.poses)
    np.testing.assert_array_equal(np.asarray(on.graph.information), np.asarray(off.graph.information))


def test_the_fused_rotation_variance_is_the_squared_robust_deviation_of_the_disagreement() -> None:
    """The rule of ``odom_rotation_auto`` by hand: s = 1.4826 median |match - odometry| over the
    last 200 matches, fused (variance s^2) while s is below the matches' median claimed sigma,
    from the 50th match on."""
    from slamstop.slam.scanmatch import MatchResult

    s = GraphSlam(np.linspace(-1.5, 1.5, 31), SlamConfig(odom_rotation_auto=True))
    rng = np.random.default_rng(1)
    n = 400
    d = rng.normal(0.0, 0.002, n)                 # disagreement (rad)
    sig = np.full(n, 0.004)                       # claimed sigma of each match (rad)
    sig[200:] = 0.0005                            # the matches claim more than the odometry shows
    guess = np.array([1.0, 2.0, 3.1])
    got = []
    for k in range(n):
        cov = np.diag([1e-4, 1e-4, sig[k] ** 2])
        m = MatchResult(pose=np.array([1.0, 2.0, math.remainder(3.1 + d[k], 2 * math.pi)]), score=0.9,
                        covariance=cov, n_points=50)
        got.append(s._odometry_rotation_variance(m, guess))
    for k in range(n):
        lo = max(0, k - 199)
        rob = 1.4826 * np.median(np.abs(d[lo:k + 1]))
        fused = k >= 49 and rob < np.median(sig[lo:k + 1])
        assert got[k] == (pytest.approx(rob**2, rel=1e-9) if fused else 1e6), k
    assert s.n_odometry_rotation_fusions == sum(v < 1e6 for v in got) and 200 < s.n_odometry_rotation_fusions < 300
    assert got[48] == 1e6 and got[49] < 1e6 and got[-50:] == [1e6] * 50
    assert GraphSlam(np.linspace(-1.5, 1.5, 31))._odometry_rotation_variance(m, guess) == 1e6   # off by default
