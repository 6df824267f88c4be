import numpy as np
import pytest

from slamstop.graph.se2 import (
    adjoint,
    between,
    between_one,
    compose,
    compose_one,
    inverse,
    log_map,
    right_jacobian,
    wrap_angle,
)

gtsam = pytest.importorskip("gtsam")


def test_against_gtsam_pose2():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.normal(size=3) * 2, rng.normal(size=3) * 2
        pa, pb = gtsam.Pose2(*a), gtsam.Pose2(*b)
        ref = pa.compose(pb)
        np.testing.assert_allclose(compose(a, b), [ref.x(), ref.y(), ref.theta()], atol=1e-12)
        ref = pa.between(pb)
        np.testing.assert_allclose(between(a, b), [ref.x(), ref.y(), ref.theta()], atol=1e-12)
        np.testing.assert_allclose(adjoint(a), pa.AdjointMap(), atol=1e-12)
        np.testing.assert_allclose(log_map(a), gtsam.Pose2.Logmap(pa), atol=1e-12)
        xi = rng.normal(size=3)
        np.testing.assert_allclose(right_jacobian(xi), gtsam.Pose2.ExpmapDerivative(xi), atol=1e-12)


def test_inverse_and_vectorised():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(10, 3))
    np.testing.assert_allclose(compose(a, inverse(a)), np.zeros((10, 3)), atol=1e-12)
    assert np.all(np.abs(wrap_angle(np.linspace(-10, 10, 101))) <= np.pi)


@pytest.mark.parametrize("scale", [1e-2, 1e-4, 1e-6, 0.0])
def test_right_jacobian_small_angles_by_finite_differences(scale):
    rng = np.random.default_rng(2)
    xi = rng.normal(size=3) * scale

    def exp(v):
        return gtsam.Pose2.Expmap(v)

    h = 1e-6
    num = np.zeros((3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        fwd = gtsam.Pose2.Logmap(exp(xi).between(exp(xi + d)))
        bwd = gtsam.Pose2.Logmap(exp(xi).between(exp(xi - d)))
        num[:, k] = (fwd - bwd) / (2 * h)
    np.testing.assert_allclose(right_jacobian(xi), num, atol=1e-8)


def test_scalar_versions_equal_the_vectorised_ones():
    rng = np.random.default_rng(3)
    for _ in range(50):
        a, b = rng.normal(size=3) * 3, rng.normal(size=3) * 3
        np.testing.assert_allclose(compose_one(a, b), compose(a, b), atol=1e-12)
        np.testing.assert_allclose(between_one(a, b), between(a, b), atol=1e-12)
