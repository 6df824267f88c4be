"""GTSAM back end: exact chains, a loop against a dense Gauss-Newton, robust loop closures."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from slamstop.errors import SlamstopError
from slamstop.graph.se2 import between, compose, wrap_angle
from slamstop.slam import GtsamBackend
from slamstop.slam.backend import edge_chi2


def _logmap(d: np.ndarray) -> np.ndarray:
    """SE(2) log (x, y, theta) -> tangent (vx, vy, w), the local coordinates GTSAM uses."""
    x, y, t = d
    if abs(t) < 1e-10:
        return np.array([x, y, t])
    a = t / 2.0
    half = a / math.tan(a)
    V_inv = np.array([[half, a], [-a, half]])
    return np.array([*(V_inv @ np.array([x, y])), t])


def _dense_gauss_newton(poses, edges, prior_info, iters=30):
    """Plain numpy Gauss-Newton on the same cost, numerical Jacobians."""
    x = np.array(poses, dtype=float)
    n = len(x)

    def residuals(v):
        X = v.reshape(n, 3)
        r = [np.linalg.cholesky(prior_info).T @ _logmap(between(poses[0], X[0]))]
        for i, j, z, info in edges:
            e = _logmap(between(z, between(X[i], X[j])))
            r.append(np.linalg.cholesky(info).T @ e)
        return np.concatenate(r)

    v = x.ravel()
    for _ in range(iters):
        r0 = residuals(v)
        J = np.empty((len(r0), len(v)))
        for k in range(len(v)):
            dv = np.zeros(len(v))
            dv[k] = 1e-7
            J[:, k] = (residuals(v + dv) - r0) / 1e-7
        step = np.linalg.lstsq(J, -r0, rcond=None)[0]
        v = v + step
        if np.max(np.abs(step)) < 1e-10:
            break
    out = v.reshape(n, 3)
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def test_chain_is_the_composition_of_its_measurements() -> None:
    b = GtsamBackend()
    rng = np.random.default_rng(0)
    p = np.array([1.0, -2.0, 0.3])
    b.add_node(p)
    expected = [p]
    for k in range(1, 20):
        z = np.array([rng.uniform(0.2, 0.5), rng.normal(0, 0.05), rng.normal(0, 0.2)])
        expected.append(compose(expected[-1], z))
        b.add_node(expected[-1] + rng.normal(0, 0.1, 3))   # a poor initial guess
        b.add_edge(k - 1, k, z, np.diag([400.0, 400.0, 2500.0]))
        b.update()
    b.optimize_batch()
    np.testing.assert_allclose(b.poses(), np.array(expected), atol=1e-6)
    assert b.n_optimizations == 1   # no loop closure: only the final batch counts


def test_loop_matches_dense_gauss_newton_and_counts_optimisations() -> None:
    rng = np.random.default_rng(1)
    truth = [np.zeros(3)]
    for _ in range(1, 12):
        truth.append(compose(truth[-1], np.array([1.0, 0.0, math.pi / 6])))
    truth = np.array(truth)
    info = np.array([[300.0, 20.0, 0.0], [20.0, 200.0, 5.0], [0.0, 5.0, 900.0]])
    edges = []
    for k in range(1, 12):
        z = between(truth[k - 1], truth[k]) + rng.normal(0, [0.05, 0.05, 0.02])
        edges.append((k - 1, k, z, info))
    edges.append((0, 11, between(truth[0], truth[11]) + rng.normal(0, [0.03, 0.03, 0.01]), info * 2))
    b = GtsamBackend(robust=None)
    init = [truth[0]]
    for k in range(12):
        if k:
            init.append(compose(init[-1], edges[k - 1][2]))
        b.add_node(init[k])
        if k:
            i, j, z, inf = edges[k - 1]
            b.add_edge(i, j, z, inf)
        b.update()
    i, j, z, inf = edges[-1]
    b.add_edge(i, j, z, inf, loop=True)
    ids = b.update()
    assert len(ids) == 1 and b.n_optimizations == 1
    ref = _dense_gauss_newton(np.array(init), edges, np.diag([1e6, 1e6, 1e8]))
    np.testing.assert_allclose(b.optimize_batch(), ref, atol=1e-5)
    # the estimate as an array: extracted once, handed out as copies
    P = b.poses()
    np.testing.assert_array_equal(P, gtsam.utilities.extractPose2(b._current()))
    P[:] = 0.0
    assert np.array_equal(b.poses(), gtsam.utilities.extractPose2(b._current())) and np.any(b.poses() != 0)
    # chi2 of an edge: e' Phi e with e the Logmap residual
    P = b.poses()
    e = _logmap(between(z, between(P[i], P[j])))
    assert edge_chi2(P[i], P[j], z, inf) == pytest.approx(e @ inf @ e, rel=1e-6)


def test_robust_kernel_resists_a_false_loop_closure_and_it_can_be_removed() -> None:
    info = np.diag([100.0, 100.0, 400.0])
    truth = np.array([[k * 0.5, 0.0, 0.0] for k in range(10)])
    results = {}
    for robust in ("cauchy", None):
        b = GtsamBackend(robust=robust, robust_k=1.0)
        for k in range(10):
            b.add_node(truth[k])
            if k:
                b.add_edge(k - 1, k, (0.5, 0.0, 0.0), info)
        b.update()
        b.add_edge(0, 9, (2.0, 1.0, 0.5), info, loop=True)   # wrong: truth is (4.5, 0, 0)
        ids = b.update()
        results[robust] = b.poses()
        if robust == "cauchy":
            b.remove_factors(ids)
            np.testing.assert_allclose(b.poses(), truth, atol=1e-6)
    err_robust = np.abs(results["cauchy"] - truth).max()
    err_plain = np.abs(results[None] - truth).max()
    assert err_plain > 1.0 and err_robust < 0.3 * err_plain


def test_errors() -> None:
    with pytest.raises(SlamstopError, match="robust kernel must be"):
        GtsamBackend(robust="tukey")
    b = GtsamBackend()
    b.add_node(np.zeros(3))
    with pytest.raises(SlamstopError, match="edge 0->1: unknown node"):
        b.add_edge(0, 1, np.zeros(3), np.eye(3))


def _weak_chain(n: int = 100) -> list[tuple[int, int, np.ndarray, np.ndarray]]:
    """fr-clinic's failure in miniature: a straight 1 m-step chain with stiff scan-match edges
    (sigma 4.5 mm, 0.26 deg) where every fifth match failed and fell back to odometry with a
    weak rotation (sigma 0.32 rad): far from the anchor the accumulated heading uncertainty
    times the lever arm makes the system nearly indeterminate for Cholesky."""
    return [(k - 1, k, np.array([1.0, 0.0, 0.01]),
             np.diag([5e4, 5e4, 10.0 if k % 5 == 1 else 5e4])) for k in range(1, n)]


def test_nearly_indeterminate_chain_recovers_with_qr() -> None:
    import gtsam

    edges = _weak_chain()
    # the failure itself: GTSAM's ISAM2 (Cholesky) on the same factors, one node at a time
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(0.01)
    isam = gtsam.ISAM2(params)
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    v.insert(0, gtsam.Pose2())
    g.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(), gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-3, 1e-3, 1e-4]))))
    isam.update(g, v)
    truth = [np.zeros(3)]
    with pytest.raises(RuntimeError, match="Indeterminate linear system"):
        for i, j, z, info in edges:
            truth.append(compose(truth[-1], z))
            g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
            v.insert(j, gtsam.Pose2(*truth[-1]))
            g.add(gtsam.BetweenFactorPose2(i, j, gtsam.Pose2(*z), gtsam.noiseModel.Gaussian.Information(info)))
            isam.update(g, v)
    # the back end rebuilds the smoother (QR) once and goes on, exactly
    b = GtsamBackend()
    b.add_node(np.zeros(3))
    truth = [np.zeros(3)]
    b.update()
    for i, j, z, info in edges:
        truth.append(compose(truth[-1], z))
        b.add_node(truth[-1] + np.array([0.01, -0.01, 0.001]))
        b.add_edge(i, j, z, info)
        b.update()
    assert b.n_rebuilds == 1 and b.uses_qr and b.dropped_loops == []
    np.testing.assert_allclose(b.poses(), np.array(truth), atol=1e-6)
    # a loop closure on the rebuilt (QR) smoother, then the final batch
    ids = [b.add_edge(0, 99, between(truth[0], truth[99]), np.diag([1e3, 1e3, 1e4]), loop=True)]
    assert b.update() == ids and b.n_optimizations == 1
    np.testing.assert_allclose(b.optimize_batch(), np.array(truth), atol=1e-6)
    assert b.n_optimizations == 2


def test_unsolvable_graph_is_a_one_line_slamstop_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import gtsam

    from slamstop.slam import backend as backend_module
    from slamstop.slam.backend import BackendError

    message = ("\nIndeterminate linear system detected while working near variable\n7 (Symbol: 7).\n\n"
               "Thrown when a linear system is ill-posed.  The most common cause ...")

    class Failing:
        def __init__(self, params: object) -> None:
            pass

        def update(self, *args: object) -> None:
            raise RuntimeError(message)

    b = GtsamBackend()
    b.add_node(np.zeros(3))
    b.add_node(np.array([1.0, 0.0, 0.0]))
    b.add_edge(0, 1, np.array([1.0, 0.0, 0.0]), np.eye(3))
    b.update()
    b.add_node(np.array([2.0, 0.0, 0.0]))
    b.add_edge(1, 2, np.array([1.0, 0.0, 0.0]), np.eye(3))
    fid = b.add_edge(0, 2, np.array([2.0, 0.0, 0.0]), np.eye(3), loop=True)
    monkeypatch.setattr(b, "_isam", Failing(None))
    monkeypatch.setattr(backend_module.gtsam, "ISAM2", Failing)
    with pytest.raises(BackendError, match=r"^the pose graph cannot be solved: Indeterminate linear system "
                                           r"detected while working near variable 7 \(Symbol: 7\)\.; without the new "
                                           r"loop closures: Indeterminate") as e:
        b.update()
    assert "\n" not in str(e.value) and isinstance(e.value, SlamstopError)
    assert b.dropped_loops == [fid] and b.uses_qr
    # only the loop closure was the problem: the smoother is rebuilt without it
    monkeypatch.undo()
    isam2 = gtsam.ISAM2
    b2 = GtsamBackend()
    for k in range(3):
        b2.add_node(np.array([float(k), 0.0, 0.0]))
    b2.add_edge(0, 1, np.array([1.0, 0.0, 0.0]), np.eye(3))
    b2.add_edge(1, 2, np.array([1.0, 0.0, 0.0]), np.eye(3))
    b2.update()
    fid = b2.add_edge(0, 2, np.array([2.5, 0.0, 0.0]), np.eye(3), loop=True)
    monkeypatch.setattr(b2, "_isam", Failing(None))
    calls: list[int] = []

    def isam_failing_with_the_loop(params: object) -> object:
        calls.append(1)
        return Failing(None) if len(calls) == 1 else isam2(params)

    monkeypatch.setattr(backend_module.gtsam, "ISAM2", isam_failing_with_the_loop)
    assert b2.update() == [] and b2.dropped_loops == [fid] and b2.n_rebuilds == 1
    np.testing.assert_allclose(b2.poses(), [[0, 0, 0], [1, 0, 0], [2, 0, 0]], atol=1e-6)


def test_information_is_validated_and_conditioned() -> None:
    from slamstop.slam.backend import condition_information

    good = np.array([[300.0, 20.0, 0.0], [20.0, 200.0, 5.0], [0.0, 5.0, 900.0]])
    assert condition_information(good).tobytes() == (0.5 * (good + good.T)).tobytes()   # untouched
    bad = np.diag([1e6, 1e6, 1e-9])              # condition 1e15: the smallest eigenvalue is raised
    out = condition_information(bad, max_condition=1e8)
    np.testing.assert_allclose(np.linalg.eigvalsh(out), [1e-2, 1e6, 1e6])
    with pytest.raises(SlamstopError, match="edge 3->4 information: not finite"):
        condition_information(np.diag([1.0, np.nan, 1.0]), what="edge 3->4 information")
    with pytest.raises(SlamstopError, match="not positive semi-definite"):
        condition_information(np.diag([1.0, -5.0, 1.0]))
    with pytest.raises(SlamstopError, match="not positive definite"):
        condition_information(np.zeros((3, 3)))
    with pytest.raises(SlamstopError, match="expected a 3x3 matrix"):
        condition_information(np.eye(2))
    b = GtsamBackend()
    b.add_node(np.zeros(3))
    b.add_node(np.ones(3))
    with pytest.raises(SlamstopError, match=r"edge 0->1: measurement not finite"):
        b.add_edge(0, 1, np.array([np.inf, 0.0, 0.0]), np.eye(3))
    with pytest.raises(SlamstopError, match=r"edge 0->1 information: not finite"):
        b.add_edge(0, 1, np.zeros(3), np.full((3, 3), np.nan))
    with pytest.raises(SlamstopError, match=r"node 2: initial pose not finite"):
        b.add_node(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(SlamstopError, match="max_condition must be > 1"):
        GtsamBackend(max_condition=1.0)
