"""The sparse factorisations of slamstop.graph.sparse against dense linear algebra."""

import numpy as np
import pytest
import scipy.sparse as sp

from slamstop import GraphError
from slamstop.graph import sparse
from slamstop.graph.sparse import (
    Cholesky,
    amd_ordering,
    available_backends,
    default_backend,
    laplacian_factor,
    reduced_laplacian,
)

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
    cvxopt.cholmod.options.update({"supernodal": 0, "nmethods": 1})  # nmethods = 1 without an ordering fails
    try:
        Cholesky(upper, backend="cholmod")
        Cholesky(upper, ordering=np.arange(upper.shape[0]))
        assert cvxopt.cholmod.options == {"supernodal": 0, "nmethods": 1}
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


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_pivot_within_its_rounding_error_is_singular_and_a_small_clear_one_is_not(backend):
    # SPD in exact arithmetic, but the last pivot, a22 - 1/3, is one ulp (5.6e-17), below the
    # bound of its rounding error (2 eps a22 = 1.5e-16): singular to working precision
    a22 = np.nextafter(1.0 / 3.0, 1.0)
    with pytest.raises(GraphError, match="not positive definite"):
        Cholesky(sp.csc_matrix(np.array([[3.0, 1.0], [1.0, a22]])), upper=False, backend=backend)
    # a pivot 1e-17 of the largest diagonal entry but its own diagonal entry exactly: resolved
    wide = np.diag([1e5, 1e-12, 3.0])
    wide[0, 2] = wide[2, 0] = 1.0
    f = Cholesky(sp.csc_matrix(wide), upper=False, backend=backend)
    assert f.logdet == pytest.approx(np.linalg.slogdet(wide)[1], rel=1e-12)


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


def _edges(seed: int, n: int) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A random multigraph (repeated edges, some edges at the anchor) and its dense anchored Laplacian."""
    rng = np.random.default_rng(seed)
    g = random_connected(n, 2 * n, rng)
    ei, ej, w = g.edge_i, g.edge_j, g.weights
    # repeat a third of the edges, some reversed, so that entries are sums of several edges
    rep = rng.choice(len(ei), size=len(ei) // 3)
    ei, ej, w = np.r_[ei, ej[rep]], np.r_[ej, ei[rep]], np.r_[w, rng.uniform(0.1, 10.0, len(rep))]
    return n, ei, ej, w, dense_laplacian(n, ei, ej, w)[1:, 1:]


@pytest.mark.parametrize("backend", [None, *BACKENDS])
def test_laplacian_factor_matches_dense_and_the_scipy_matrix(backend):
    for seed, n in ((0, 30), (1, 200)):
        n, ei, ej, w, dense = _edges(seed, n)
        f = laplacian_factor(n, ei, ej, w, backend=backend)
        assert f.backend == (backend or default_backend(n - 1, reduced_laplacian(n, ei, ej, w).nnz))
        assert f.logdet == pytest.approx(np.linalg.slogdet(dense)[1], rel=1e-12)
        b = np.random.default_rng(seed).normal(size=(n - 1, 2))
        np.testing.assert_allclose(f.solve(b), np.linalg.solve(dense, b), rtol=1e-9, atol=1e-12)
        ref = Cholesky(reduced_laplacian(n, ei, ej, w), backend=backend)
        assert f.logdet == pytest.approx(ref.logdet, rel=1e-14)


@needs_cholmod
def test_laplacian_factor_builds_cholmods_matrix_from_the_edges(monkeypatch):
    n, ei, ej, w, dense = _edges(2, 60)
    expected = np.linalg.slogdet(dense)[1]
    calls = []

    def spy(mat):
        calls.append(mat)
        return amd_ordering(mat)

    # large enough for the default switch (monkeypatched bounds): CHOLMOD, the matrix straight from the edges
    monkeypatch.setattr(sparse, "CHOLMOD_MIN_ORDER", 10)
    monkeypatch.setattr(sparse, "CHOLMOD_MIN_DEGREE", 1.0)
    monkeypatch.setattr(sparse, "reduced_laplacian", None)  # never built on the CHOLMOD path
    f = laplacian_factor(n, ei, ej, w, ordering=spy)
    assert f.backend == "cholmod" and len(calls) == 1
    assert not isinstance(calls[0], sp.spmatrix)  # the cvxopt matrix itself
    import cvxopt

    np.testing.assert_allclose(np.array(cvxopt.matrix(calls[0])), np.triu(dense), rtol=1e-15)  # repeats summed
    assert f.logdet == pytest.approx(expected, rel=1e-12)
    p = np.random.default_rng(0).permutation(n - 1)
    assert laplacian_factor(n, ei, ej, w, ordering=p).logdet == pytest.approx(expected, rel=1e-12)
    # below the switch: QDLDL, and a function ordering is not called
    monkeypatch.undo()
    calls.clear()
    f = laplacian_factor(n, ei, ej, w, ordering=spy)
    assert f.backend == "qdldl" and not calls
    assert laplacian_factor(n, ei, ej, w, backend="cholmod", ordering=spy).backend == "cholmod" and len(calls) == 1


@needs_cholmod
def test_laplacian_factor_errors_on_the_cholmod_path():
    n, ei, ej, w, _ = _edges(3, 20)
    with pytest.raises(GraphError, match="infinite or NaN entries"):
        laplacian_factor(n, ei, ej, np.r_[w[:-1], np.inf], backend="cholmod")
    with pytest.raises(GraphError, match="not positive definite"):  # node 19 cut off: singular
        keep = (ei != 19) & (ej != 19)
        laplacian_factor(n, ei[keep], ej[keep], w[keep], backend="cholmod")
    with pytest.raises(GraphError, match=r"the ordering must be a permutation of 0\.\.18"):
        laplacian_factor(n, ei, ej, w, ordering=np.zeros(n - 1, dtype=np.int64))
    assert laplacian_factor(1, ei[:0], ej[:0], w[:0], backend="cholmod").logdet == 0.0
