"""The sparse factorisations of slamstop.graph.sparse against dense linear algebra."""

import numpy as np
import pytest
import scipy.sparse as sp

from slamstop import GraphError
from slamstop.graph import sparse
from slamstop.graph.sparse import Cholesky, amd_ordering, available_backends, default_backend, reduced_laplacian

from _graphs import dense_laplacian, random_connected

needs_cholmod = pytest.mark.skipif(
    "cholmod" not in available_backends(), reason="CHOLMOD needs the cvxopt wheel (pip install 'slamstop[sparse]')"
)
BACKENDS = ["qdldl", "splu", pytest.param("cholmod", marks=needs_cholmod)]


def _laplacian(seed: int, n: int = 0) -> tuple[sp.csc_matrix, np.ndarray]:
    """A random anchored Laplacian (upper triangle) and the same matrix dense."""
    rng = np.random.default_rng(seed)
    n = n or int(rng.integers(10, 150))
    g = random_connected(n, int(rng.integers(0, 2 * n)), rng)
    dense = dense_laplacian(n, g.edge_i, g.edge_j, g.weights)[1:, 1:]
    return reduced_laplacian(n, g.edge_i, g.edge_j, g.weights), dense


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("backend", BACKENDS)
def test_logdet_and_solve_match_dense(seed, backend):
    upper, dense = _laplacian(seed)
    expected = np.linalg.slogdet(dense)[1]
    b = np.random.default_rng(seed).normal(size=(dense.shape[0], 3))
    for A, is_upper in ((upper, True), (sp.csc_matrix(dense), False)):
        f = Cholesky(A, upper=is_upper, backend=backend)
        assert f.backend == backend
        assert f.logdet == pytest.approx(expected, rel=1e-11)
        np.testing.assert_allclose(f.solve(b), np.linalg.solve(dense, b), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(f.solve(b[:, 1]), np.linalg.solve(dense, b[:, 1]), rtol=1e-9, atol=1e-12)


@needs_cholmod
def test_cholmod_given_orderings_change_only_rounding():
    upper, dense = _laplacian(7, n=120)
    expected = np.linalg.slogdet(dense)[1]
    b = np.random.default_rng(1).normal(size=dense.shape[0])
    m = dense.shape[0]
    for p in (np.arange(m), np.arange(m)[::-1], np.random.default_rng(2).permutation(m), amd_ordering(upper)):
        f = Cholesky(upper, ordering=p)  # a given ordering selects CHOLMOD
        assert f.backend == "cholmod"
        assert f.logdet == pytest.approx(expected, rel=1e-12)
        np.testing.assert_allclose(f.solve(b), np.linalg.solve(dense, b), rtol=1e-9)


@needs_cholmod
def test_amd_ordering_is_a_permutation_of_upper_or_full_input():
    upper, dense = _laplacian(3, n=90)
    p = amd_ordering(upper)
    assert sorted(p.tolist()) == list(range(dense.shape[0]))
    np.testing.assert_array_equal(amd_ordering(sp.csc_matrix(dense), upper=False), p)
    assert amd_ordering(sp.csc_matrix((0, 0))).size == 0


@needs_cholmod
def test_cholmod_leaves_the_callers_options_alone():
    import cvxopt.cholmod

    upper, _ = _laplacian(5)
    cvxopt.cholmod.options["supernodal"] = 0
    try:
        Cholesky(upper, backend="cholmod")
        Cholesky(upper, ordering=np.arange(upper.shape[0]))
        assert cvxopt.cholmod.options == {"supernodal": 0}
    finally:
        cvxopt.cholmod.options.clear()


@pytest.mark.parametrize("backend", BACKENDS)
def test_singular_and_non_finite_matrices_are_graph_errors(backend):
    g = random_connected(12, 6, np.random.default_rng(0))
    full = sp.csc_matrix(dense_laplacian(12, g.edge_i, g.edge_j, g.weights))  # no anchor removed: singular
    with pytest.raises(GraphError, match="not positive definite"):
        Cholesky(full, upper=False, backend=backend)
    with pytest.raises(GraphError, match="infinite or NaN entries"):
        Cholesky(sp.csc_matrix(np.diag([1.0, np.inf])), backend=backend)
    with pytest.raises(GraphError, match="not positive definite"):  # indefinite: [[1, 2], [2, 1]]
        Cholesky(sp.csc_matrix(np.array([[1.0, 2.0], [0.0, 1.0]])), backend=backend)


def test_ordering_errors():
    upper, _ = _laplacian(1, n=20)
    with pytest.raises(GraphError, match="needs the cholmod backend, not 'qdldl'"):
        Cholesky(upper, backend="qdldl", ordering=np.arange(upper.shape[0]))
    with pytest.raises(GraphError, match="unknown or unavailable Cholesky backend 'mumps'"):
        Cholesky(upper, backend="mumps")
    if "cholmod" in available_backends():
        for bad in (np.arange(upper.shape[0] - 1), np.zeros(upper.shape[0], dtype=int)):
            with pytest.raises(GraphError, match=r"the ordering must be a permutation of 0\.\.18"):
                Cholesky(upper, ordering=bad)


def test_default_backend_by_order_and_degree(monkeypatch):
    n = sparse.CHOLMOD_MIN_ORDER
    sparse_enough = n + int(sparse.CHOLMOD_MIN_DEGREE * n / 2) - 1  # mean degree just below the bound
    if "cholmod" in available_backends():
        assert default_backend(n, n + int(sparse.CHOLMOD_MIN_DEGREE * n / 2)) == "cholmod"
    assert default_backend(n, sparse_enough) == "qdldl"
    assert default_backend(n - 1, 10 * n) == "qdldl"
    monkeypatch.setattr(sparse, "_HAVE_CHOLMOD", False)
    assert default_backend(n, 10 * n) == "qdldl"
    assert "cholmod" not in available_backends()
    monkeypatch.setattr(sparse, "_qdldl", None)
    assert default_backend(10, 10) == "splu"
    with pytest.raises(GraphError, match="needs the cvxopt wheel"):
        amd_ordering(sp.eye(3, format="csc"))


@pytest.mark.parametrize("backend", BACKENDS)
def test_inverse_block_matches_the_dense_inverse(backend):
    upper, dense = _laplacian(11, n=80)
    idx = np.array([5, 0, 40, 78, 13])
    f = Cholesky(upper, backend=backend)
    expected = np.linalg.inv(dense)[np.ix_(idx, idx)]
    np.testing.assert_allclose(f.inverse_block(idx), expected, rtol=1e-9)
    if backend == "cholmod":  # whitened vectors: b^T A^-1 c = y(b) . y(c)
        b, c = np.random.default_rng(0).normal(size=(2, dense.shape[0]))
        assert f.whiten(b) @ f.whiten(c) == pytest.approx(b @ np.linalg.solve(dense, c), rel=1e-10)
    else:
        with pytest.raises(GraphError, match=f"whiten needs a non-empty cholmod factor, not '{backend}'"):
            f.whiten(np.ones(dense.shape[0]))
