import numpy as np
import pytest

from slamstop import GraphError, a_optimality, d_optimality, e_optimality


def _spd(rng, d):
    a = rng.normal(size=(d, d))
    return a @ a.T + 0.1 * np.eye(d)


@pytest.mark.parametrize("d", [1, 3, 6])
def test_criteria_match_eigenvalues(d):
    rng = np.random.default_rng(d)
    m = _spd(rng, d)
    eig = np.linalg.eigvalsh(m)
    assert d_optimality(m) == pytest.approx(np.prod(eig) ** (1.0 / d), rel=1e-12)
    assert a_optimality(m) == pytest.approx(d / np.sum(1.0 / eig), rel=1e-12)
    assert e_optimality(m) == pytest.approx(eig.min(), rel=1e-12)


def test_criteria_batched():
    rng = np.random.default_rng(0)
    stack = np.array([_spd(rng, 3) for _ in range(5)])
    np.testing.assert_allclose(d_optimality(stack), [d_optimality(m) for m in stack], rtol=1e-12)
    np.testing.assert_allclose(a_optimality(stack), [a_optimality(m) for m in stack], rtol=1e-12)


def test_d_optimality_in_log_space_does_not_overflow():
    m = np.diag([1e200, 1e200, 1e200])  # det = 1e600 overflows, D-opt does not
    assert d_optimality(m) == pytest.approx(1e200, rel=1e-12)


def test_scaling_property():
    m = _spd(np.random.default_rng(1), 3)
    for f in (d_optimality, a_optimality, e_optimality):
        assert f(7.0 * m) == pytest.approx(7.0 * f(m), rel=1e-12)


def test_non_spd_rejected():
    with pytest.raises(GraphError, match="positive definite"):
        d_optimality(np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(GraphError, match="positive definite"):
        a_optimality(np.diag([1.0, 0.0, 1.0]))
    with pytest.raises(GraphError, match="non-finite"):
        e_optimality(np.diag([1.0, np.nan, 1.0]))
    with pytest.raises(GraphError, match="square"):
        d_optimality(np.ones((2, 3)))
