"""Adaptive loop search (slam/loops.py and GraphSlam's adaptive mode): the relative-pose
uncertainty against GTSAM's marginals and hand computations, the search region, the
Mahalanobis gate, pairwise consistency, a false closure rejected, and a loop whose drift
only the uncertainty-sized search closes."""

from __future__ import annotations

import copy
import dataclasses
import math
import sys
from pathlib import Path

import gtsam
import numpy as np
import pytest

from slamstop.errors import ConfigError, SlamstopError
from slamstop.graph.se2 import adjoint, between, compose, inverse
from slamstop.slam import GraphSlam, SlamConfig, interpolate_trajectory, thin_indices
from slamstop.slam.frontend import REJECTION_REASONS, _Hypothesis
from slamstop.slam.loops import (
    EdgeCovariances,
    _dijkstra,
    chi2_quantile,
    corrects,
    far_from_a_near_fit,
    innovation_chi2,
    max_consistent_set,
    n_independent,
    pair_agrees,
    pair_chi2,
    share_fate,
)

sys.path.insert(0, str(Path(__file__).parent))
from _drive import ate_rmse, dark_hall_world, drive, loop_path, ring_world
from _worlds import raycast


def _chain(n: int, step: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, EdgeCovariances]:
    """Poses of a chain of n nodes with constant increment ``step`` and its edge store."""
    P = [np.zeros(3)]
    for _ in range(n - 1):
        P.append(compose(P[-1], step))
    store = EdgeCovariances()
    for a in range(n - 1):
        store.add(a, a + 1, step, np.linalg.inv(cov))
    return np.array(P), store


def test_path_covariance_is_gtsams_relative_marginal() -> None:
    # a curved chain with correlated edge noise: the propagated covariance of T_ik equals the
    # covariance of between(x_i, x_k) from GTSAM's joint marginal (first order, a tree)
    step = np.array([0.4, 0.05, 0.12])
    L = np.array([[0.03, 0.0, 0.0], [0.01, 0.02, 0.0], [0.004, -0.002, 0.01]])
    cov = L @ L.T
    n = 12
    P, store = _chain(n, step, cov)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    graph.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(0, 0, 0), gtsam.noiseModel.Diagonal.Sigmas(np.full(3, 1e-4))))
    for a in range(n - 1):
        graph.add(gtsam.BetweenFactorPose2(a, a + 1, gtsam.Pose2(*step), gtsam.noiseModel.Gaussian.Covariance(cov)))
    for a in range(n):
        values.insert(a, gtsam.Pose2(*P[a]))
    marg = gtsam.Marginals(graph, values)
    for i, k in [(2, 9), (0, 11), (5, 6)]:
        J = marg.jointMarginalCovariance([i, k]).fullMatrix()
        T = between(P[i], P[k])
        H = np.hstack([-adjoint(inverse(T)), np.eye(3)])
        expect = H @ J @ H.T
        t, got = store.relative(i, k, P)
        np.testing.assert_allclose(t, T, atol=1e-12)
        np.testing.assert_allclose(got, expect, rtol=1e-6, atol=1e-12)
        # the reverse direction: the inverse pose's covariance
        _, back = store.relative(k, i, P)
        A = adjoint(T)
        np.testing.assert_allclose(back, A @ expect @ A.T, rtol=1e-6, atol=1e-12)


def test_translation_bound_by_hand_and_as_a_bound() -> None:
    # a straight chain along x, edges 1 m, cov diag(st^2, st^2, sth^2): from source k the
    # bound at node i is sum over edges (a, a+1) of st^2 + (k - (a+1))^2 sth^2
    st, sth, n = 0.05, 0.02, 10
    P, store = _chain(n, np.array([1.0, 0.0, 0.0]), np.diag([st**2, st**2, sth**2]))
    k = n - 1
    var, pred = store.translation_bound(k, P)
    for i in range(n):
        expect = sum(st**2 + (k - (a + 1)) ** 2 * sth**2 for a in range(i, k))
        assert var[i] == pytest.approx(expect, rel=1e-9, abs=1e-12)
    assert list(pred[:k]) == list(range(1, k + 1))
    # it bounds the largest eigenvalue of the exact translational covariance (here: the
    # lateral variance st^2 (k - i) + sth^2 sum d^2 is the largest; equal up to rounding)
    for i in range(k):
        _, C = store.relative(i, k, P, pred)
        assert np.linalg.eigvalsh(C[:2, :2])[-1] <= var[i] * (1 + 1e-9)
    # a loop closure gives a shorter path: the far end of a closed ring is certain again
    store.add(0, k, between(P[0], P[k]), np.linalg.inv(np.diag([1e-4, 1e-4, 1e-6])))
    var2, _ = store.translation_bound(k, P)
    assert var2[0] < 1e-3 < var[0] and var2[1] < var[1]
    # drift floor: per metre of each edge
    floor = EdgeCovariances(drift_xy=0.01, drift_theta=0.0)
    floor.add(0, 1, np.array([2.0, 0.0, 0.0]), np.linalg.inv(np.diag([1e-4, 1e-4, 1e-6])))
    v, _ = floor.translation_bound(1, P[:2])
    assert v[0] == pytest.approx(1e-4 + 0.02, rel=1e-6)
    with pytest.raises(SlamstopError, match="no edge between nodes 0 and 5"):
        store.path_covariance([0, 5], P)
    with pytest.raises(SlamstopError, match="drift_xy and drift_theta must be >= 0"):
        EdgeCovariances(drift_xy=-1.0)


def test_search_region_and_window_grow_with_the_uncertainty() -> None:
    cfg = SlamConfig(loop_search="adaptive")
    s = GraphSlam(np.linspace(-math.pi / 2, math.pi / 2, 5), cfg)
    # hand-made covariance (tangent space of the new node at heading 90 deg): sigma 0.5 m
    # along its own x (the world's y), 0.1 m across, 2 deg: the window is 3 sigma per world axis
    cov = np.diag([0.5**2, 0.1**2, math.radians(2.0) ** 2])
    wx, wy, wth = s._adaptive_window(cov, math.pi / 2)
    assert wx == pytest.approx(max(0.3, cfg.loop_near_window_xy)) and wy == pytest.approx(1.5)
    assert wth == pytest.approx(max(math.radians(6.0), cfg.loop_near_window_theta))
    # the caps
    wx, wy, wth = s._adaptive_window(np.diag([100.0, 100.0, 4.0]), 0.0)
    assert (wx, wy, wth) == (cfg.loop_max_window_xy, cfg.loop_max_window_xy, cfg.loop_max_window_theta)
    # at least the near window
    wx, wy, wth = s._adaptive_window(np.zeros((3, 3)), 0.3)
    assert (wx, wy, wth) == (cfg.loop_near_window_xy, cfg.loop_near_window_xy, cfg.loop_near_window_theta)


def test_mahalanobis_gate_by_hand() -> None:
    assert chi2_quantile(0.99, 3) == pytest.approx(11.3449, abs=1e-3)
    assert chi2_quantile(0.95, 1) == pytest.approx(3.8415, abs=1e-3)
    S = np.diag([0.1**2, 0.2**2, math.radians(1.0) ** 2])
    pred = np.array([2.0, 1.0, 0.5])
    # innovation (0.3, 0, 0) in the frame of the predicted pose: (0.3 / 0.1)^2 = 9
    assert innovation_chi2(pred, compose(pred, np.array([0.3, 0.0, 0.0])), S) == pytest.approx(9.0, rel=1e-9)
    # 2 deg of rotation with 1 deg sigma: 4 (+ the small translation of the SE(2) log)
    d = innovation_chi2(pred, compose(pred, np.array([0.0, 0.0, math.radians(2.0)])), S)
    assert d == pytest.approx(4.0, rel=1e-6)
    assert innovation_chi2(pred, compose(pred, np.array([0.2, 0.4, 0.0])), S) == pytest.approx(8.0, rel=1e-9)
    with pytest.raises(SlamstopError, match=r"confidence must be in \(0, 1\)"):
        chi2_quantile(1.0)


def test_pairwise_consistency_by_hand() -> None:
    # true poses: old nodes i1, i2, new nodes k1, k2 (the same place, revisited)
    xi1, xi2 = np.array([0.0, 0.0, 0.0]), np.array([0.5, 0.1, 0.2])
    xk1, xk2 = np.array([0.2, 0.3, 1.0]), np.array([0.6, 0.5, 1.3])
    m1, m2 = between(xi1, xk1), between(xi2, xk2)
    c_m = np.diag([0.01**2, 0.01**2, math.radians(0.5) ** 2])
    c_path = np.diag([0.02**2, 0.02**2, math.radians(1.0) ** 2])
    t_new, t_old = between(xk1, xk2), between(xi1, xi2)
    assert pair_chi2(m1, c_m, m2, c_m, t_new, c_path, t_old, c_path) == pytest.approx(0.0, abs=1e-18)
    gate = chi2_quantile(0.99, 3)
    # the second match 0.3 m off (a wrong match): inconsistent; 1 cm off: consistent
    wrong = compose(m2, np.array([0.3, 0.0, 0.0]))
    assert pair_chi2(m1, c_m, wrong, c_m, t_new, c_path, t_old, c_path) > 5 * gate
    near = compose(m2, np.array([0.01, 0.0, 0.0]))
    assert pair_chi2(m1, c_m, near, c_m, t_new, c_path, t_old, c_path) < 1.0
    # maximum clique of a hand-made consistency graph: {0, 2, 3} (1 and 4 are each
    # consistent with one member only)
    C = np.eye(5, dtype=bool)
    for a, b in [(0, 2), (0, 3), (2, 3), (1, 0), (4, 3)]:
        C[a, b] = C[b, a] = True
    assert max_consistent_set(C) == [0, 2, 3]
    assert max_consistent_set(np.eye(3, dtype=bool)) == [0]
    assert max_consistent_set(np.ones((4, 4), dtype=bool)) == [0, 1, 2, 3]


@pytest.mark.parametrize("key, value, message", [
    ("loop_search", "wide", r"slam.loop_search must be one of"),
    ("loop_gate_confidence", 1.0, r"slam.loop_gate_confidence must be a number in \(0, 1\), got 1"),
    ("loop_pcm_min", 0, r"slam.loop_pcm_min must be an integer >= 1, got 0"),
    ("loop_drift_xy", -1e-3, r"slam.loop_drift_xy must be a finite number >= 0"),
    ("loop_alias_ratio", 1.5, r"slam.loop_alias_ratio must be a number in \[0, 1\], got 1.5"),
    ("loop_pcm_separation", -1, r"slam.loop_pcm_separation must be a finite number >= 0, got -1"),
    ("loop_alias_radius", 0, r"slam.loop_alias_radius must be a finite number > 0, got 0"),
    ("loop_max_sigma_theta", 0, r"slam.loop_max_sigma_theta must be a finite number > 0, got 0"),
    ("loop_alias_window", -1, r"slam.loop_alias_window must be a finite number >= 0, got -1"),
    ("loop_wide_ratio", 1.5, r"slam.loop_wide_ratio must be a number in \[0, 1\], got 1.5"),
    ("loop_pcm_fixed", "yes", r"slam.loop_pcm_fixed must be true or false, got 'yes'"),
    ("loop_confirm", "yes", r"slam.loop_confirm must be true or false, got 'yes'"),
    ("loop_confirm_xy", 0, r"slam.loop_confirm_xy must be a finite number > 0, got 0"),
    ("loop_confirm_theta", -0.1, r"slam.loop_confirm_theta must be a finite number > 0, got -0.1"),
    ("loop_anchor_heading", "yes", r"slam.loop_anchor_heading must be true or false, got 'yes'"),
    ("loop_refine_nodes", -1, r"slam.loop_refine_nodes must be an integer >= 0, got -1"),
    ("loop_confirm_view", 3.5, r"slam.loop_confirm_view must be a number in \[0, 3.141592653589793\], got 3.5"),
    ("loop_informative_ratio", -1, r"slam.loop_informative_ratio must be a finite number >= 0, got -1"),
    ("loop_informative_sigma", float("nan"), r"slam.loop_informative_sigma must be a finite number >= 0, got nan"),
    ("loop_informative_radius", 0, r"slam.loop_informative_radius must be a finite number > 0, got 0"),
    ("loop_reference_max_points", -1, r"slam.loop_reference_max_points must be an integer >= 0, got -1"),
])
def test_adaptive_settings_are_validated(key, value, message) -> None:
    with pytest.raises(ConfigError, match=message):
        SlamConfig(**{key: value})


def _run(T, odom, R, H, ang, config, stop_at=None):
    s = GraphSlam(ang, config)
    scan_node = []
    for k in range(len(T) if stop_at is None else stop_at):
        s.add_scan(odom[k], R[k], H[k], time=0.1 * k)
        scan_node.append(s.n_nodes - 1)
    if stop_at is None:
        s.finish()
    est = interpolate_trajectory(s.graph.poses, s.node_odometry, np.array(scan_node), odom[: len(scan_node)])
    return s, est


def _node_truth(s: GraphSlam, odom: np.ndarray, T: np.ndarray) -> np.ndarray:
    return T[[int(np.flatnonzero(np.abs(odom - s.nodes[k].odom).sum(axis=1) < 1e-12)[0]) for k in range(s.n_nodes)]]


def _closure_errors(s: GraphSlam, odom: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(n, 2) error of every accepted closure against the truth: metres, degrees."""
    NT = _node_truth(s, odom, T)
    g = s.graph
    out = []
    for e in np.flatnonzero(g.is_loop_closure):
        d = between(between(NT[g.edge_i[e]], NT[g.edge_j[e]]), g.measurements[e])
        out.append((math.hypot(d[0], d[1]), abs(math.degrees(d[2]))))
    return np.array(out).reshape(-1, 2)


@pytest.fixture(scope="module")
def dark_drive():
    # 1.3 laps of a 40 m ring; the odometry turns 20 % too far (wheel-base error) and the
    # robot crosses a dark hall, where the scans see nothing, at the first corner
    world = dark_hall_world()
    truth = loop_path(1.3, corners=((-6.0, -4.0), (6.0, -4.0), (6.0, 4.0), (-6.0, 4.0)))
    return drive(world, truth, np.random.default_rng(3), turn_scale=1.2)


def test_drift_beyond_the_fixed_window_is_closed_by_the_adaptive_search(dark_drive) -> None:
    T, odom, R, H, ang = dark_drive
    assert np.count_nonzero(~H.any(axis=1)) > 100          # the dark hall: scans without a return
    # the drift at the first revisit of the start, before any closure: measured 3.69 m (3.49 m
    # with a 20-node local map)
    back = next(k for k in range(len(T) // 2, len(T)) if np.hypot(*(T[k, :2] - T[0, :2])) < 0.5)
    _, est0 = _run(T, odom, R, H, ang, SlamConfig(loop_max_per_node=0), stop_at=back + 1)
    drift = float(np.hypot(*(est0[-1, :2] - T[back, :2])))
    assert drift > 3.0 and drift == pytest.approx(3.69, abs=0.05)
    # today's fixed window (1.5 m, 15 deg) does not close it
    sf, estf = _run(T, odom, R, H, ang, SlamConfig(loop_search="fixed"))
    assert sf.graph.n_loop_closures == 0 and ate_rmse(estf, T) > 1.0
    # the uncertainty-sized search does, and every accepted closure is right
    sa, esta = _run(T, odom, R, H, ang, SlamConfig(loop_search="adaptive"))
    assert ate_rmse(esta, T) <= 0.10
    assert sa.graph.n_loop_closures >= 10 and sa.n_wide_searches > 0
    err = _closure_errors(sa, odom, T)
    assert np.all(err[:, 0] <= 0.2) and np.all(err[:, 1] <= 3.0)
    assert set(sa.loop_rejections) == set(REJECTION_REASONS)
    assert sa.n_rejected_loops == sum(sa.loop_rejections.values())


@pytest.fixture(scope="module")
def ring_drive():
    return drive(ring_world(), loop_path(1.4), np.random.default_rng(2))


def test_adaptive_search_on_the_ordinary_loop(ring_drive) -> None:
    T, odom, R, H, ang = ring_drive
    s, est = _run(T, odom, R, H, ang, SlamConfig(loop_search="adaptive"))
    assert ate_rmse(est, T) < 0.10 and s.graph.n_loop_closures >= 10
    err = _closure_errors(s, odom, T)
    assert np.all(err[:, 0] <= 0.2) and np.all(err[:, 1] <= 3.0)


def test_fixed_search_through_the_consistency_check(ring_drive) -> None:
    """``loop_pcm_fixed``: the fixed search's matches wait for a consistent, independent partner
    (the adaptive search's check). It closes the ordinary loop with closures true to 0.2 m /
    3 deg; the first closure is not taken alone, as the plain fixed search takes it, but later,
    together with closures at least ``loop_pcm_separation`` of travel away; with a set size no
    window can hold, nothing is accepted and every match leaves the window ``inconsistent``;
    without the option no match is held back."""
    T, odom, R, H, ang = ring_drive
    cfg = SlamConfig(loop_pcm_fixed=True)
    s, est = _run(T, odom, R, H, ang, cfg)
    assert ate_rmse(est, T) < 0.10 and s.graph.n_loop_closures >= 10
    err = _closure_errors(s, odom, T)
    assert np.all(err[:, 0] <= 0.2) and np.all(err[:, 1] <= 3.0)

    def first_closures(config: SlamConfig) -> tuple[int, float]:
        """The scan at which the first closures entered the graph, and their new nodes' spread
        in travel (m)."""
        g = GraphSlam(ang, config)
        for k in range(len(T)):
            g.add_scan(odom[k], R[k], H[k], time=0.1 * k)
            if g.graph.n_loop_closures:
                d = [g.nodes[int(j)].distance for j in g.graph.edge_j[g.graph.is_loop_closure]]
                return k, max(d) - min(d)
        raise AssertionError("no closure")

    k_plain, spread_plain = first_closures(SlamConfig(loop_confirm=False))
    k_pcm, spread_pcm = first_closures(cfg)
    assert spread_plain == 0.0 and k_pcm > k_plain and spread_pcm >= cfg.loop_pcm_separation
    never, _ = _run(T, odom, R, H, ang, SlamConfig(loop_pcm_fixed=True, loop_pcm_min=50))
    assert never.graph.n_loop_closures == 0
    assert never.loop_rejections["inconsistent"] >= 10
    plain, _ = _run(T, odom, R, H, ang, SlamConfig(loop_confirm=False))
    assert plain.loop_rejections["inconsistent"] == 0 and plain.graph.n_loop_closures >= 10


def test_a_plausible_wrong_match_during_a_turn_on_the_spot_is_rejected(ring_drive) -> None:
    """A wrong match that looks good (offset 0.6 m and 8 deg, within the window and the gate
    of a large uncertainty) arrives between right ones, as in a turn on the spot; and alone,
    without partners. It is never accepted; the right ones are."""
    T, odom, R, H, ang = ring_drive
    cfg = SlamConfig(loop_search="adaptive")
    s, _ = _run(T, odom, R, H, ang, cfg, stop_at=300)
    NT = _node_truth(s, odom, T)
    k0 = s.n_nodes - 1
    c_m = np.diag([0.01**2, 0.01**2, math.radians(0.3) ** 2])

    def hyp(i: int, k: int, offset: np.ndarray | None = None) -> _Hypothesis:
        meas = between(NT[i], NT[k])
        if offset is not None:
            meas = compose(meas, offset)
        return _Hypothesis(i, k, meas, np.linalg.inv(c_m), c_m, 0.8)

    bad = np.array([0.6, 0.0, math.radians(8.0)])
    s._hyps = []
    got = s._consistent(k0, [hyp(10, k0 - 4)], np.zeros(0, np.int64))
    assert got == []                                      # one closure waits for a partner
    got = s._consistent(k0, [hyp(11, k0 - 2, bad)], np.zeros(0, np.int64))
    assert got == []                                      # the wrong one is not that partner
    # (new ends 1 m of travel or more apart: independent evidence, see the aliasing tests below)
    assert s.nodes[k0].distance - s.nodes[k0 - 4].distance >= 1.0
    got = s._consistent(k0, [hyp(15, k0)], np.zeros(0, np.int64))
    assert sorted((h.i, h.k) for h in got) == [(10, k0 - 4), (15, k0)]
    got = s._consistent(k0, [hyp(13, k0)], np.zeros(0, np.int64))
    assert [(h.i, h.k) for h in got] == [(13, k0)]
    # the wrong one leaves the window unaccepted: counted as inconsistent
    before = s.loop_rejections["inconsistent"]
    s._consistent(k0 + cfg.loop_pcm_window, [], np.zeros(0, np.int64))
    assert s.loop_rejections["inconsistent"] == before + 1
    # alone (no right closure nearby) a wrong match is never accepted either
    s._hyps = []
    assert s._consistent(k0, [hyp(40, k0, bad)], np.zeros(0, np.int64)) == []
    before = s.loop_rejections["inconsistent"]
    s._consistent(k0 + cfg.loop_pcm_window, [], np.zeros(0, np.int64))
    assert s.loop_rejections["inconsistent"] == before + 1


def test_independent_evidence_by_hand() -> None:
    # a turn on the spot: one piece of evidence
    assert n_independent([5.0, 5.0, 5.0, 5.01], 1.0) == 1
    # ... whatever old nodes it was matched against (two passes of one aliased place agree)
    # a drive along an old corridor, a closure every 0.3 m: members 1 m apart are independent
    # (0-3 and 4; not a chain of near pairs, which would join everything)
    assert n_independent([5.0, 5.3, 5.6, 5.9, 6.2], 1.0) == 2
    assert n_independent(5.0 + 0.3 * np.arange(11), 1.0) == 3
    # separation 0: every closure counts
    assert n_independent([5.0, 5.0, 5.0], 0.0) == 3
    assert n_independent([], 1.0) == 0
    # with the old ends: a drive matched against one old node is one piece (an aisle seen from
    # its end), against successive old nodes 1 m apart two; a turn against two old passes one
    drive = [5.0, 5.3, 5.6, 5.9, 6.2]
    assert n_independent(drive, 1.0, [2.0] * 5) == 1
    assert n_independent(drive, 1.0, [2.0, 2.3, 2.6, 2.9, 3.2]) == 2
    assert n_independent([5.0, 5.0, 5.01], 1.0, [2.0, 40.0, 80.0]) == 1
    with pytest.raises(ValueError, match="3 new distances, 2 old"):
        n_independent([1.0, 2.0, 3.0], 1.0, [1.0, 2.0])


def test_share_fate_by_hand() -> None:
    # a batch: a turn on the spot at 5.0 m (three closures), a drive at 6.2 and 6.5 m
    d = [5.0, 5.0, 5.01, 6.2, 6.5]
    # nothing failed: nothing falls
    assert share_fate(d, [False] * 5, 1.0).tolist() == [False] * 5
    # one closure of the turn failed: the whole turn falls, the drive stays (1.19 m away)
    assert share_fate(d, [False, True, False, False, False], 1.0).tolist() == [True, True, True, False, False]
    # the drive's first closure failed: the second (0.3 m on) falls with it; the turn (1.2 m back) stays
    assert share_fate(d, [False, False, False, True, False], 1.0).tolist() == [False, False, False, True, True]
    # separation 0: only the failed ones
    assert share_fate(d, [True, False, False, False, False], 0.0).tolist() == [True, False, False, False, False]
    assert share_fate([], [], 1.0).tolist() == []
    with pytest.raises(ValueError, match="2 distances, 1 flags"):
        share_fate([1.0, 2.0], [True], 1.0)


def test_a_confirmed_correction_needs_two_old_views(ring_drive) -> None:
    """The fixed search's confirmation counts a set's evidence at the new ends, and, for a
    correction as large as an alias (``loop_alias_radius``, a distinct peak), at the old ends
    too: a drive of closures 1.2 m long that all match one old node (one view of the old place,
    as an aisle seen from its end, which can be one shelf off at every node alike) is not
    confirmed; the same drive against successive old nodes is, at the node 1 m on; and a small
    correction against one old node (a short old view, the start) is confirmed 1 m on. (The
    old nodes look the other way: the direct-view condition, ``loop_confirm_view``, is off
    here; it has its own test below.)"""
    T, odom, R, H, ang = ring_drive
    s, _ = _run(T, odom, R, H, ang, SlamConfig(loop_confirm_view=math.pi), stop_at=300)
    NT = _node_truth(s, odom, T)
    k0 = s.n_nodes - 1
    c_m = np.diag([0.01**2, 0.01**2, math.radians(0.3) ** 2])
    drive = [k for k in range(k0 - 8, k0 + 1) if s.nodes[k0].distance - s.nodes[k].distance <= 1.25]
    assert s.nodes[drive[-1]].distance - s.nodes[drive[0]].distance >= 1.0
    shelf, small = 0.59, 0.07
    assert small < s.config.loop_alias_radius <= shelf

    def hyp(i: int, k: int, shift: float) -> _Hypothesis:
        return _Hypothesis(i, k, between(NT[i], NT[k]), np.linalg.inv(c_m), c_m, 0.8, shift=shift)

    def confirmed(olds: list[int], shift: float) -> list[list[_Hypothesis]]:
        s._hyps = []
        return [s._consistent(k, [hyp(i, k, shift)], np.zeros(0, np.int64)) for i, k in zip(olds, drive, strict=True)]

    assert all(got == [] for got in confirmed([20] * len(drive), shelf))
    for olds, shift in (([20 + 2 * n for n in range(len(drive))], shelf), ([20] * len(drive), small)):
        got = confirmed(olds, shift)
        first = next(n for n, g in enumerate(got) if g)
        assert s.nodes[drive[first]].distance - s.nodes[drive[0]].distance >= 1.0
        assert sorted(h.k for h in got[first]) == drive[: first + 1]


def test_a_confirmed_correction_needs_a_direct_view(ring_drive) -> None:
    """``loop_confirm_view``: a confirmed set needs a member whose old node looked within the
    limit of the new scan's heading (``|meas[2]|``, the relative heading of the closure). The
    drive of the test above (8 nodes, 2.6 m, heading pi) with true closures against the old
    corner's nodes (headings 0 to pi/2, so 180 deg down to 90 deg from the drive's): at pi (no
    condition) the set is confirmed 1 m on; with the limit below every member's
    difference it never is; with a limit that only the last member meets, when that member
    comes."""
    T, odom, R, H, ang = ring_drive
    base, _ = _run(T, odom, R, H, ang, SlamConfig(), stop_at=300)
    NT = _node_truth(base, odom, T)
    k0 = base.n_nodes - 1
    c_m = np.diag([0.01**2, 0.01**2, math.radians(0.3) ** 2])
    drive = list(range(k0 - 7, k0 + 1))  # 8 nodes, 2.6 m (the consistency window holds 10)
    olds = list(range(27, 35))
    turn = [abs(between(NT[i], NT[k])[2]) for i, k in zip(olds, drive, strict=True)]
    assert turn[0] > 3.0 and turn[-1] < 1.7 and np.all(np.diff(turn) < 1e-9) and turn[-2] > turn[-1] + 1e-3

    def first_confirmed(view: float) -> tuple[int | None, list[int]]:
        s = copy.copy(base)
        s.config = dataclasses.replace(base.config, loop_confirm_view=view)
        s._hyps, s._pair_cache = [], {}
        for n, (i, k) in enumerate(zip(olds, drive, strict=True)):
            got = s._consistent(k, [_Hypothesis(i, k, between(NT[i], NT[k]), np.linalg.inv(c_m), c_m, 0.8,
                                                shift=0.07)], np.zeros(0, np.int64))
            if got:
                return n, sorted(h.k for h in got)
        return None, []

    off, members = first_confirmed(math.pi)
    assert off is not None and off < len(drive) - 1 and members == drive[: off + 1]
    assert base.nodes[drive[off]].distance - base.nodes[drive[0]].distance >= 1.0
    assert first_confirmed(0.999 * turn[-1]) == (None, [])
    assert first_confirmed(turn[-1] + 1e-9) == (len(drive) - 1, drive)


def test_corrects_by_hand() -> None:
    """A closure corrects the estimate when its relative pose differs from the estimate's by
    more than the limits: the difference is taken in the frame of the prediction (i's end)."""
    pred = np.array([2.0, 1.0, math.pi / 2])
    lim = (0.05, math.radians(1.0))
    assert not corrects(pred, pred, *lim)
    # 4 cm along the prediction's own x axis (the world's y here) and 0.9 deg: agrees
    assert not corrects(pred, compose(pred, np.array([0.04, 0.0, math.radians(0.9)])), *lim)
    # 6 cm (3.6 + 4.8): corrects; 1.1 deg: corrects
    assert corrects(pred, compose(pred, np.array([0.036, 0.048, 0.0])), *lim)
    assert corrects(pred, compose(pred, np.array([0.0, 0.0, math.radians(-1.1)])), *lim)
    # headings either side of +-pi are 0.4 deg apart, not 359.6
    a = np.array([1.0, 0.0, math.pi - math.radians(0.2)])
    b = np.array([1.0, 0.0, -math.pi + math.radians(0.2)])
    assert not corrects(a, b, *lim) and corrects(a, b, 0.05, math.radians(0.3))
    # the translation is compared in the prediction's frame: a pose 5 m away whose heading
    # differs by 1 deg differs in position only by what the rotation of the relative pose moves
    far = np.array([5.0, 0.0, 0.0])
    assert corrects(far, np.array([5.0, 0.0, math.radians(1.5)]), *lim)
    assert not corrects(far, np.array([5.0, 0.03, 0.0]), *lim)


def test_pair_agreement_by_hand() -> None:
    """Two closures confirm each other when the pose of k2 in the frame of i1, through closure 1
    and the estimate k1 -> k2, and through the estimate i1 -> i2 and closure 2, agrees to the
    limits; by hand on a drive along an old corridor, 1.2 m on, the old pass at a heading of 90 deg."""
    lim = (0.05, math.radians(1.0))
    t_new = np.array([1.2, 0.0, 0.0])             # k1 -> k2: 1.2 m straight on
    t_old = np.array([0.0, 1.2, 0.0])             # i1 -> i2: the old pass drove along +y of i1
    z1 = np.array([0.5, 0.2, math.pi / 2])         # k1 seen from i1 (rotated by 90 deg)
    # the true z2 follows: k2 in i1 is z1 ⊕ t_new = (0.5, 1.4, 90 deg), in i2 that is (0.5, 0.2, 90 deg)
    z2 = between(t_old, compose(z1, t_new))
    assert np.allclose(z2, [0.5, 0.2, math.pi / 2])
    assert pair_agrees(z1, z2, t_new, t_old, *lim)
    # closure 2 one shelf (0.3 m) further along the old corridor: they disagree
    assert not pair_agrees(z1, compose(np.array([0.0, 0.3, 0.0]), z2), t_new, t_old, *lim)
    # 4 cm or 0.8 deg apart: within the limits; 1.5 deg: not
    assert pair_agrees(z1, compose(np.array([0.04, 0.0, 0.0]), z2), t_new, t_old, *lim)
    assert pair_agrees(z1, compose(z2, np.array([0.0, 0.0, math.radians(0.8)])), t_new, t_old, *lim)
    assert not pair_agrees(z1, compose(z2, np.array([0.0, 0.0, math.radians(1.5)])), t_new, t_old, *lim)
    # the chi-square test of the adaptive search with loose chains (0.2 m per axis) lets the
    # shelf-off pair agree: why the fixed search's confirmation uses the fixed limits
    loose, tight = np.diag([0.04, 0.04, 1e-4]), np.diag([1e-4, 1e-4, 1e-6])
    shelf = compose(np.array([0.0, 0.3, 0.0]), z2)
    assert pair_chi2(z1, tight, shelf, tight, t_new, loose, t_old, loose) <= chi2_quantile(0.99, 3)


def _shifted_loop_matches(s: GraphSlam, nodes: set[int], offset: np.ndarray) -> None:
    """Make the loop matches of ``nodes`` wrong: the matcher's pose for them is moved by
    ``offset`` (world x, y, heading), its response and covariance kept (a plausible match)."""
    match = s.matcher.match

    def wrong(*args, **kwargs):
        m = match(*args, **kwargs)
        if m is not None and not kwargs.get("penalize") and s.n_nodes - 1 in nodes:
            m = dataclasses.replace(m, pose=m.pose + offset)
        return m

    s.matcher.match = wrong


def test_a_correcting_match_waits_for_confirmation(ring_drive) -> None:
    """``loop_confirm`` (the fixed search's default): a match that agrees with the estimate is
    added at once, one that would move it by more than 5 cm / 1 deg only with an independent
    partner (1 m of travel away) that implies the same correction (:func:`pair_agrees`). On
    the ordinary loop the closures are the same kind (true to 0.2 m / 3 deg, ATE < 0.10 m). A
    wrong match that moves the estimate by 0.25 m along the corridor at two nodes 0.3 m apart
    (overlapping scans: one piece of evidence), during the revisit while the true matches
    correct the drift too, is accepted without the rule and never with it (with the
    chi-square pair test of ``loop_pcm_fixed`` instead of the fixed limits it was: the chain
    covariances along the corridor let the wrong and the true corrections agree)."""
    T, odom, R, H, ang = ring_drive
    s, est = _run(T, odom, R, H, ang, SlamConfig())
    assert ate_rmse(est, T) < 0.10 and s.graph.n_loop_closures >= 10 and s.n_confirmation_waits > 0
    err = _closure_errors(s, odom, T)
    assert np.all(err[:, 0] <= 0.2) and np.all(err[:, 1] <= 3.0)
    plain, _ = _run(T, odom, R, H, ang, SlamConfig(loop_confirm=False))
    assert plain.n_confirmation_waits == 0 and plain.loop_rejections["inconsistent"] == 0
    # the nodes whose closures confirm the estimate: pick two consecutive ones well into the revisit
    closers = sorted({int(j) for j in plain.graph.edge_j[plain.graph.is_loop_closure]})
    k1 = next(k for k in closers[5:] if k + 1 in closers)
    offset = np.array([0.25, 0.0, 0.0])
    results = {}
    for confirm in (False, True):
        g = GraphSlam(ang, SlamConfig(loop_confirm=confirm))
        _shifted_loop_matches(g, {k1, k1 + 1}, offset)
        for k in range(len(T)):
            g.add_scan(odom[k], R[k], H[k], time=0.1 * k)
        NT = _node_truth(g, odom, T)
        bad = []
        for e in np.flatnonzero(g.graph.is_loop_closure):
            d = between(between(NT[g.graph.edge_i[e]], NT[g.graph.edge_j[e]]), g.graph.measurements[e])
            if math.hypot(d[0], d[1]) > 0.2:
                bad.append(int(g.graph.edge_j[e]))
        results[confirm] = (bad, g)
    assert results[False][0]                     # without the rule a wrong closure gets in
    bad, g = results[True]
    assert bad == [] and g.loop_rejections["inconsistent"] >= 1


def test_a_far_optimum_where_the_prediction_fits_nearly_as_well_is_aliased() -> None:
    # bookstore seed 9 (measured): near the prediction 0.39 at the truth, the wide window's
    # optimum 0.59 a shelf (0.59 m) away: 0.66 < 0.75, kept; 0.50 against 0.64 (seed 4): 0.78, aliased
    z = np.zeros(3)
    shelf = np.array([0.0, 0.59, 0.0])
    assert not far_from_a_near_fit(0.39, z, 0.59, shelf, 0.75, 0.2)
    assert far_from_a_near_fit(0.50, z, 0.64, shelf, 0.75, 0.2)
    # the near window's best on the flank of the far peak (0.1 m from it): the same peak, kept
    assert not far_from_a_near_fit(0.60, shelf - [0, 0.1, 0], 0.64, shelf, 0.75, 0.2)
    # the distance is along x or y (a box), as the ambiguity test's exclusion
    assert far_from_a_near_fit(0.60, np.array([0.2, 0.0, 0.0]), 0.64, z, 0.75, 0.2)
    # ratio 1: no test
    assert not far_from_a_near_fit(0.64, z, 0.64, shelf, 1.0, 0.2)


def test_rotationally_uncertain_matches_are_ambiguous(ring_drive) -> None:
    """A match whose heading sigma exceeds ``loop_max_sigma_theta`` is rejected as ambiguous:
    with a cap below every match's sigma nothing is closed; the default keeps the loop."""
    T, odom, R, H, ang = ring_drive
    s, _ = _run(T, odom, R, H, ang, SlamConfig(loop_search="adaptive", loop_max_sigma_theta=1e-6))
    assert s.graph.n_loop_closures == 0 and s.loop_rejections["ambiguous"] >= 10
    s0, _ = _run(T, odom, R, H, ang, SlamConfig(loop_search="adaptive"))
    assert s0.graph.n_loop_closures >= 10
    assert s0.loop_rejections["ambiguous"] < s.loop_rejections["ambiguous"]


@pytest.fixture(scope="module")
def spin_drive():
    """1.1 laps of the ring, then a full turn on the spot where the first lap passed."""
    lap = loop_path(1.1)
    end = lap[-1]
    spin = np.array([(end[0], end[1], end[2] + 0.05 * a) for a in range(1, 127)])
    T, odom, R, H, ang = drive(ring_world(), np.vstack([lap, spin]), np.random.default_rng(5))
    s, _ = _run(T, odom, R, H, ang, SlamConfig(loop_search="adaptive", loop_max_per_node=0), stop_at=len(T))
    scan_of = [int(np.flatnonzero(np.abs(odom - s.nodes[k].odom).sum(axis=1) < 1e-12)[0]) for k in range(s.n_nodes)]
    spin_nodes = [k for k in range(s.n_nodes) if scan_of[k] * 2 >= len(lap)]
    return s, T[scan_of], spin_nodes


def _fresh(s: GraphSlam, **changes: float) -> GraphSlam:
    """``s`` with an empty consistency window (and changed settings)."""
    s._hyps, s._pair_cache = [], {}
    s.config = dataclasses.replace(s.config, **changes)
    s.loop_rejections = dict.fromkeys(REJECTION_REASONS, 0)
    return s


def _feed(s: GraphSlam, hyps: list[_Hypothesis]) -> list[list[tuple[int, int]]]:
    """Each hypothesis into the window at its new node, as the front end does; what each
    call accepted."""
    return [[(g.i, g.k) for g in s._consistent(h.k, [h], np.zeros(0, np.int64))] for h in hyps]


def test_an_aliased_chain_from_a_turn_on_the_spot_is_not_accepted(spin_drive) -> None:
    """The mechanism of the false closures in the paper experiment: the nodes of a turn on the
    spot all matched against one old node, all shifted the same 0.6 m along the corridor.
    They agree with each other exactly, so plain PCM accepts them; counted as the one piece of
    evidence they are, they wait for an independent closure, none comes, and they are
    rejected."""
    s, NT, spin_nodes = spin_drive
    assert len(spin_nodes) >= 15
    assert s.nodes[spin_nodes[-1]].distance - s.nodes[spin_nodes[0]].distance < 0.2
    first_lap = [k for k in range(s.n_nodes) if s.nodes[k].distance < 15.0]
    i = first_lap[int(np.argmin(np.hypot(*(NT[first_lap, :2] - NT[spin_nodes[0], :2]).T)))]
    assert np.hypot(*(NT[i, :2] - NT[spin_nodes[0], :2])) < 0.3
    c_m = np.diag([0.01**2, 0.01**2, math.radians(0.3) ** 2])
    shift = np.array([0.6, 0.0, 0.0])   # along the corridor (the ring's bottom side runs along x)

    def aliased(k: int) -> _Hypothesis:
        return _Hypothesis(i, k, between(NT[i], NT[k] + shift), np.linalg.inv(c_m), c_m, 0.8)

    # plain PCM (every closure independent) takes them at the second one
    got = _feed(_fresh(s, loop_pcm_separation=0.0), [aliased(k) for k in spin_nodes])
    assert got[0] == [] and got[1] == [(i, spin_nodes[0]), (i, spin_nodes[1])]
    # counted as one piece of evidence: never accepted, all rejected once out of the window
    s = _fresh(s, loop_pcm_separation=1.0)
    assert _feed(s, [aliased(k) for k in spin_nodes]) == [[]] * len(spin_nodes)
    s._consistent(spin_nodes[-1] + s.config.loop_pcm_window, [], np.zeros(0, np.int64))
    assert s.loop_rejections["inconsistent"] == len(spin_nodes)


def test_a_true_chain_along_an_old_corridor_is_accepted(spin_drive) -> None:
    """Closures of the second lap against the first, one a node: accepted as soon as the
    window holds two closures 1 m of travel apart, and every later one with them."""
    s, NT, spin_nodes = spin_drive
    s = _fresh(s, loop_pcm_separation=1.0)
    first_lap = [k for k in range(s.n_nodes) if s.nodes[k].distance < 15.0]
    c_m = np.diag([0.01**2, 0.01**2, math.radians(0.3) ** 2])
    news = list(range(spin_nodes[0] - 9, spin_nodes[0]))
    hyps = []
    for k in news:
        i = first_lap[int(np.argmin(np.hypot(*(NT[first_lap, :2] - NT[k, :2]).T)))]
        hyps.append(_Hypothesis(i, k, between(NT[i], NT[k]), np.linalg.inv(c_m), c_m, 0.8))
    got = _feed(s, hyps)
    d = np.array([s.nodes[k].distance for k in news])
    first = int(np.flatnonzero(d - d[0] >= 1.0)[0])
    assert all(g == [] for g in got[:first])
    assert got[first] == [(h.i, h.k) for h in hyps[: first + 1]]
    assert all(g == [(h.i, h.k)] for g, h in zip(got[first + 1:], hyps[first + 1:], strict=True))
    assert all(h.accepted for h in hyps)


def _posts_corridor(period: float) -> np.ndarray:
    """A 20 m corridor along x whose walls are zigzags of ``period`` m: seen from inside, every
    place looks the same one period further along."""
    segs = []
    for x in np.arange(-10.0, 10.0, period):
        h = period / 2
        segs += [(x, 1.0, x + h, 0.8), (x + h, 0.8, x + period, 1.0)]
        segs += [(x, -1.0, x + h, -0.8), (x + h, -0.8, x + period, -1.0)]
    return np.array(segs, dtype=float)


def test_matches_in_a_periodic_corridor_are_rejected_as_aliased() -> None:
    """Out along the corridor, a turn on the spot, back: every match of the way back against
    the way out has a second peak one period (0.35 m: beyond the ±0.3 m of the covariance's
    lattice, so the match looks certain, and inside the ±0.4 m near window) away that scores
    as well."""
    ang = np.linspace(-math.pi / 2, math.pi / 2, 361)
    out = [(x, 0.0, 0.0) for x in np.arange(-4.0, 4.0, 0.1)]
    turn = [(4.0, 0.0, 0.1 * a) for a in range(1, 32)]
    back = [(x, 0.0, math.pi) for x in np.arange(4.0, -4.0, -0.1)]
    T = np.array(out + turn + back)
    rng = np.random.default_rng(0)
    segs = _posts_corridor(0.35)
    odom = T + np.column_stack([np.cumsum(rng.normal(0, 0.003, len(T))), np.zeros(len(T)), np.zeros(len(T))])

    def run(cfg: SlamConfig) -> GraphSlam:
        s = GraphSlam(ang, cfg)
        for k in range(len(T)):
            r = raycast(segs, T[k], ang, 5.0) + rng.normal(0, 0.005, len(ang))
            s.add_scan(odom[k], np.minimum(r, 5.0), r < 4.99, time=0.1 * k)
        return s

    s = run(SlamConfig(loop_search="adaptive"))
    assert s.loop_rejections["aliased"] >= 5
    assert s.graph.n_loop_closures == 0
    # without it, the matches of the drive back agree with each other (one period off, 1 m
    # and more apart: independent evidence), so PCM takes them: every one is false
    # (measured: 8, off by 0.33-1.05 m, one to three periods)
    s0 = run(SlamConfig(loop_search="adaptive", loop_alias_ratio=1.0))
    assert s0.loop_rejections["aliased"] == 0 and s0.graph.n_loop_closures >= 5
    assert np.all(_closure_errors(s0, odom, T)[:, 0] > 0.3)


def _chain_graph(rng: np.random.Generator, n: int):
    from slamstop.graph import PoseGraph

    g = PoseGraph()
    g.add_node((0.0, 0.0, 0.0))
    pose = np.zeros(3)
    covs = []
    for _ in range(n - 1):
        z = np.array([rng.uniform(0.2, 0.6), rng.uniform(-0.1, 0.1), rng.uniform(-0.4, 0.4)])
        a = rng.normal(size=(3, 3)) * np.array([0.02, 0.02, 0.01])
        cov = a @ a.T + np.diag([1e-4, 1e-4, 4e-5])
        pose = compose(pose[None], z[None])[0]
        g.add_node(pose)
        g.add_edge(g.n_nodes - 2, g.n_nodes - 1, z, np.linalg.inv(cov))
        covs.append(cov)
    return g, covs


@pytest.mark.parametrize("i, k", [(0, 5), (2, 5), (1, 2)])
def test_relative_covariance_of_a_chain_is_the_chain_composed(i: int, k: int) -> None:
    """Without loops, the relative pose of two nodes depends only on the edges between them:
    the graph's joint marginal mapped to the relative pose equals the covariances composed
    along the chain (``propagate``), whatever the anchor."""
    from slamstop.slam.loops import propagate, relative_covariance

    g, covs = _chain_graph(np.random.default_rng(7), 6)
    want = covs[i]
    for j in range(i + 1, k):
        want = propagate(want, g.measurements[j], covs[j])
    np.testing.assert_allclose(relative_covariance(g, i, k), want, rtol=1e-9, atol=1e-15)


def test_relative_covariance_matches_gtsam_marginals_with_a_loop() -> None:
    """With a loop closure, against GTSAM's joint marginal of the two poses (the same body
    perturbations), mapped to the relative pose by hand."""
    from slamstop.slam.loops import relative_covariance

    g, _ = _chain_graph(np.random.default_rng(3), 6)
    z = between(g.poses[1][None], g.poses[5][None])[0] + np.array([0.01, -0.02, 0.005])
    g.add_edge(1, 5, z, np.diag([400.0, 400.0, 900.0]))
    fg = gtsam.NonlinearFactorGraph()
    fg.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(*g.poses[0]), gtsam.noiseModel.Constrained.All(3)))
    for a, b, m, info in zip(g.edge_i, g.edge_j, g.measurements, g.information, strict=True):
        fg.add(gtsam.BetweenFactorPose2(int(a), int(b), gtsam.Pose2(*m), gtsam.noiseModel.Gaussian.Information(info)))
    values = gtsam.Values()
    for v, p in enumerate(g.poses):
        values.insert(v, gtsam.Pose2(*p))
    joint = gtsam.Marginals(fg, values).jointMarginalCovariance([2, 4]).fullMatrix()
    ad = adjoint(inverse(between(g.poses[2][None], g.poses[4][None])))[0]
    J = np.hstack([-ad, np.eye(3)])
    np.testing.assert_allclose(relative_covariance(g, 2, 4), J @ joint @ J.T, rtol=1e-6, atol=1e-12)
    with pytest.raises(SlamstopError, match="relative_covariance needs nodes"):
        relative_covariance(g, 4, 2)
    # one factor for every pair of the graph: the same covariances as a factorisation each
    from slamstop.slam.loops import information_factor

    factor = information_factor(g)
    for i, k in ((0, 5), (1, 5), (2, 4), (3, 4)):
        np.testing.assert_allclose(relative_covariance(g, i, k, factor), relative_covariance(g, i, k),
                                   rtol=1e-12, atol=1e-15)


def test_the_anchor_by_position_and_by_heading_by_hand() -> None:
    """A chain that turns on the spot at (2, 0): the nearest node to a match there is whichever
    of the turn's nodes is a few mm closer; with ``loop_anchor_heading`` the turn's node that
    looked the matched way (within ``loop_alias_radius`` of the nearest distance)."""
    ang = np.linspace(-math.pi / 2, math.pi / 2, 5)
    poses = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0), (2.005, 0.0, 1.0), (2.01, 0.0, 2.0),
             (2.0, 0.003, 3.0), (2.0, 1.0, 1.0)]
    chain = np.arange(len(poses))
    for flag in (False, True):
        s = GraphSlam(ang, SlamConfig(loop_anchor_heading=flag))
        for p in poses:
            s.graph.add_node(p)
        match = np.array([2.002, 0.001, 2.1])
        want = 4 if flag else 2  # the heading 2.0 node; else the node 2.2 mm away (node 5: 3.6 mm)
        assert s._anchor(chain, match, flag) == want
        # the heading wraps: -3.1 is 0.18 from node 5's 3.0 (and 5.1 without the wrap)
        assert s._anchor(chain, np.array([2.002, 0.001, -3.1]), flag) == (5 if flag else 2)
        # a far node never wins on heading: node 6 (1 m away) has the matched heading 1.3 - 0.3
        assert s._anchor(chain, np.array([2.002, 0.001, 1.3]), flag) == (3 if flag else 2)
        assert s._anchor(chain, np.array([2.0, 0.99, 1.3]), flag) == 6  # at node 6: node 6 either way


def test_refinement_measures_from_the_anchors_own_scans(ring_drive) -> None:
    """A chain whose estimate is bent at the anchor (every node but the anchor and its
    neighbours turned by 4 deg about it, as a turn's heading step does): the chain
    match follows the bulk of the chain and errs in heading from the anchor; matched again
    against the anchor and its neighbours only (``_refine``), it does not."""
    T, odom, R, H, ang = ring_drive
    s, _ = _run(T, odom, R, H, ang, SlamConfig(loop_refine_nodes=1))
    NT = _node_truth(s, odom, T)
    k = next(k for k in range(s.n_nodes - 1, 0, -1) if s._candidate_chains(k))
    chain = s._candidate_chains(k)[0]
    P = s.graph.poses.copy()
    i = s._anchor(chain, P[k], True)
    j = int(np.searchsorted(chain, i))
    bent = P.copy()
    for part, turn in ((chain[j + 2:], math.radians(4.0)), (chain[: max(j - 1, 0)], math.radians(4.0))):
        c, s_ = math.cos(turn), math.sin(turn)
        d = bent[part, :2] - P[i, :2]
        bent[part, :2] = P[i, :2] + d @ np.array([[c, s_], [-s_, c]])
        bent[part, 2] += turn
    s.graph.set_poses(bent)
    cfg = s.config
    ref, nrm = s._reference(chain)
    m = s.matcher.match(ref, s.node_points(k), bent[k], cfg.loop_window_xy, cfg.loop_window_theta,
                        min_score=cfg.loop_min_score, reference_normals=nrm)
    assert m is not None
    refined = s._refine(chain, i, k, m.pose)
    assert refined is not None
    truth = between(NT[i], NT[k])

    def heading_error(pose: np.ndarray) -> float:
        return abs(math.degrees(between(between(bent[i], pose), truth)[2]))

    assert heading_error(refined.pose) < 1.0 < heading_error(m.pose)


def _passes_graph(cfg: SlamConfig) -> tuple[GraphSlam, int]:
    """A hand-made graph for the informative try: node k = 90 at the origin; old nodes 0-29
    (pass A) walk along y = 0.5 from x = -3 to 3 (0.2 m apart), nodes 30-59 are 20 m away,
    nodes 60-79 (pass B) walk along y = 0.1, and nodes 80-89 are the recent chain (within
    ``loop_exclude_distance`` of travel). Node distances are 0.3 m per node."""
    ang = np.linspace(-math.pi / 2, math.pi / 2, 5)
    s = GraphSlam(ang, cfg)
    P = np.zeros((91, 3))
    P[:30, 0] = np.linspace(-3.0, 2.8, 30)
    P[:30, 1] = 0.5
    P[30:60, 0] = 20.0
    P[60:80, 0] = np.linspace(-2.0, 1.8, 20)
    P[60:80, 1] = 0.1
    P[80:90, 0] = np.linspace(-4.0, -0.4, 10)
    for p in P:
        s.graph.add_node(p)
    s._distances = 0.3 * np.arange(91, dtype=float)
    return s, 90


def test_the_informative_chain_by_hand() -> None:
    """``_informative_chain``: the old node within ``loop_informative_radius`` whose bound is
    largest (here pass A's node 15 at (0, 0.5)) is chosen when its sigma is at least
    ``loop_informative_sigma`` and ``loop_informative_ratio`` times the nearest old node's
    (pass B's node 70 at (0, 0.1)), and the chain is its run of near old nodes cut to
    ``loop_chain_min`` either side."""
    cfg = SlamConfig()
    s, k = _passes_graph(cfg)
    var = np.full(91, 0.02**2)
    var[:30] = np.linspace(0.05, 0.25, 30) ** 2   # pass A: weakly tied; larger towards its end
    var[15] = 0.3**2                              # ... the largest within 2 m: node 15
    var[30:60] = 1.0                              # far away: never a candidate
    P = s.graph.poses
    d = np.hypot(P[:, 0], P[:, 1])
    inner = np.flatnonzero(d[:80] <= cfg.loop_informative_radius)
    assert 15 in inner and int(inner[np.argmax(var[inner])]) == 15
    nearest = int(np.argmin(d[:80]))
    assert nearest == 70 and math.sqrt(var[15]) >= cfg.loop_informative_ratio * math.sqrt(var[nearest])
    # the run of old nodes within loop_radius (4 m) around node 15 is 0-29 (all of pass A is
    # within 4 m of the origin: x up to 3, y = 0.5), cut to 15 either side: 0-29 (15 - 15 = 0,
    # 15 + 15 = 30 is beyond the run's end 29)
    got = s._informative_chain(k, var, [np.arange(60, 80)])
    np.testing.assert_array_equal(got, np.arange(0, 30))
    assert s.n_informative_tries == 1
    # cut by loop_chain_min: 5 either side
    s5, _ = _passes_graph(dataclasses.replace(cfg, loop_chain_min=5))
    np.testing.assert_array_equal(s5._informative_chain(k, var, []), np.arange(10, 21))
    # the ratio: sigmas 0.3 / 0.02 = 15, so a ratio of 14.9 qualifies, 15.1 does not
    for ratio, want in ((14.9, True), (15.1, False)):
        sr, _ = _passes_graph(dataclasses.replace(cfg, loop_informative_ratio=ratio))
        assert (sr._informative_chain(k, var, []) is not None) is want
    # the floor: the chosen sigma 0.3 m qualifies at loop_informative_sigma 0.29, not at 0.31
    for floor, want in ((0.29, True), (0.31, False)):
        sf, _ = _passes_graph(dataclasses.replace(cfg, loop_informative_sigma=floor))
        assert (sf._informative_chain(k, var, []) is not None) is want
    # a chain already tried is not tried again
    assert s._informative_chain(k, var, [np.arange(0, 30)]) is None
    # no old node within the radius: nothing (node 70 is 0.1 m away; a radius of 0.05 m)
    sn, _ = _passes_graph(dataclasses.replace(cfg, loop_informative_radius=0.05))
    assert sn._informative_chain(k, var, []) is None
    # the largest bound at the nearest node itself (pass B the weak one): the chosen node is
    # within the radius but not more uncertain than the nearest, so nothing
    flat = np.full(91, 0.02**2)
    flat[70] = 0.3**2
    assert s._informative_chain(k, flat, []) is None
    # a run shorter than loop_chain_min: pass A broken into pieces of 10 by far nodes
    sb, _ = _passes_graph(cfg)
    Pb = sb.graph.poses.copy()
    Pb[[9, 19], 0] = 50.0
    sb.graph.set_poses(Pb)
    assert sb._informative_chain(k, var, []) is None


def test_the_informative_try_on_the_ordinary_loop(ring_drive) -> None:
    """On the ring's 1.4 laps the informative try fires (measured: twice, at 49 m of travel,
    against the first lap's nodes 22-43 where the nearest chain was 18-43 or 19-43, bound
    sigma 0.25 m), and what it adds is true: every accepted closure within 0.2 m / 3 deg of
    the truth, more closures than without it, and the ATE no worse; with
    ``loop_informative_ratio`` 0 it never fires."""
    T, odom, R, H, ang = ring_drive
    on, est_on = _run(T, odom, R, H, ang, SlamConfig())
    off, est_off = _run(T, odom, R, H, ang, SlamConfig(loop_informative_ratio=0.0))
    assert on.n_informative_tries >= 1 and off.n_informative_tries == 0
    assert on.graph.n_loop_closures > off.graph.n_loop_closures
    err = _closure_errors(on, odom, T)
    assert np.all(err[:, 0] <= 0.2) and np.all(err[:, 1] <= 3.0)
    assert ate_rmse(est_on, T) <= ate_rmse(est_off, T) + 1e-3 and ate_rmse(est_on, T) < 0.10


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_dijkstra_equals_scipys(seed: int) -> None:
    """``_dijkstra`` (the bound's shortest paths) against scipy's csgraph on random graphs: a
    chain with gaps plus random chords over the first 380 of 400 nodes (the last 20 are
    unreachable), edges in random order and direction. Distances equal exactly; predecessors
    too (continuous weights: no ties), -9999 at the source and where unreachable."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    rng = np.random.default_rng(seed)
    n = 400
    pairs = {(v - 1, v) for v in range(1, n - 20) if rng.random() < 0.97}
    for _ in range(300):
        x, y = (int(t) for t in rng.integers(0, n - 20, 2))
        if x != y:
            pairs.add((min(x, y), max(x, y)))
    ab = np.array(sorted(pairs), np.int64)
    rng.shuffle(ab)
    flip = rng.random(len(ab)) < 0.5
    ab[flip] = ab[flip][:, ::-1]
    w = rng.random(len(ab)) + 1e-15
    src = int(rng.integers(0, n - 20))
    G = csr_matrix((w, (ab[:, 0], ab[:, 1])), shape=(n, n))
    d0, p0 = dijkstra(G, directed=False, indices=np.array([src]), return_predecessors=True)
    d1, p1 = _dijkstra(n, ab[:, 0], ab[:, 1], w, src)
    np.testing.assert_array_equal(d1, d0[0])
    np.testing.assert_array_equal(p1, p0[0])
    assert p1[src] == -9999 and d1[src] == 0.0
    assert np.all(np.isinf(d1[-20:])) and np.all(p1[np.isinf(d1)] == -9999)


def _first_per_cell_by_dict(pts: np.ndarray, cell: float) -> list[int]:
    first: dict[tuple[int, int], int] = {}
    for k, p in enumerate(pts):
        first.setdefault((math.floor(p[0] / cell), math.floor(p[1] / cell)), k)
    return sorted(first.values())


def test_thin_indices_against_a_dictionary() -> None:
    """``thin_indices``: the first point of each cell (exact cell keys), in ascending order;
    dense clusters (many points a cell: the hash table's probing), far coordinates and
    negative ones, an empty set and a cell of 0 (nothing thinned)."""
    rng = np.random.default_rng(3)
    pts = np.vstack([rng.uniform(-2.0, 2.0, (3000, 2)),
                     np.repeat(rng.uniform(-1.0, 1.0, (40, 2)), 25, axis=0) + rng.normal(0, 1e-3, (1000, 2)),
                     rng.uniform(-1e5, 1e5, (200, 2))])
    pts = pts[rng.permutation(len(pts))]
    for cell in (0.02, 0.1, 0.7):
        got = thin_indices(pts, cell)
        assert got.tolist() == _first_per_cell_by_dict(pts, cell)
    assert len(thin_indices(pts, 0.02)) < len(pts)
    assert thin_indices(np.empty((0, 2)), 0.02).tolist() == []
    assert thin_indices(pts[:5], 0.0).tolist() == [0, 1, 2, 3, 4]


def test_a_big_chain_reference_is_thinned() -> None:
    """``_chain_reference``: a chain whose scans hold more points than
    ``loop_reference_max_points`` is matched against the first point (and its normal) of each
    matcher cell; one at or below the limit, or with the limit 0, as it is."""
    ang = np.linspace(-math.pi / 2, math.pi / 2, 5)
    rng = np.random.default_rng(5)
    wall = np.column_stack([np.linspace(0.0, 3.0, 300), np.full(300, 1.0)])

    def slam(limit: int) -> GraphSlam:
        s = GraphSlam(ang, SlamConfig(loop_reference_max_points=limit))
        for k in range(10):  # ten visits of the same wall, 3000 points in all
            pts = wall + rng.normal(0.0, 0.003, wall.shape)
            s._new_node(np.array([0.01 * k, 0.0, 0.0]), np.zeros(3), np.ones(5), np.ones(5, dtype=bool), 0.0,
                        pts)
        return s

    chain = np.arange(10)
    s = slam(1000)
    full, full_n = s._reference(chain)
    assert len(full) == 3000
    ref, nrm = s._chain_reference(chain)
    keep = _first_per_cell_by_dict(full, s.matcher.resolution)
    np.testing.assert_array_equal(ref, full[keep])
    np.testing.assert_array_equal(nrm, full_n[keep])
    assert len(ref) < len(full) / 3 and s.n_thinned_references == 1
    for limit in (3000, 0):
        s = slam(limit)
        ref, nrm = s._chain_reference(chain)
        full, full_n = s._reference(chain)
        np.testing.assert_array_equal(ref, full)
        np.testing.assert_array_equal(nrm, full_n)
        assert s.n_thinned_references == 0
