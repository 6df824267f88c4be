import math

import numpy as np
import pytest

from slamstop import GraphError, PoseGraph, graph_d_optimality, log_spanning_trees
from slamstop.graph import d_optimality, manhattan_graph, revisit_graph
from slamstop.graph.reduce import contract_low_degree
from slamstop.graph.spanning import log_t_from_edges
from slamstop.graph.sparse import available_backends, default_backend, reduced_laplacian

from _graphs import brute_force_t, dense_log_t, random_connected


@pytest.mark.parametrize("seed", range(12))
def test_kirchhoff_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    g = random_connected(n, int(rng.integers(0, 5)), rng)
    expected = math.log(brute_force_t(n, g.edge_i, g.edge_j, g.weights))
    assert log_spanning_trees(g) == pytest.approx(expected, rel=1e-10, abs=1e-10)
    assert log_spanning_trees(g, reduce=False) == pytest.approx(expected, rel=1e-10, abs=1e-10)
    if "cholmod" in available_backends():
        assert log_spanning_trees(g, reduce=False, backend="cholmod") == pytest.approx(expected, rel=1e-10, abs=1e-10)


def test_weights_are_d_optimality_of_information():
    rng = np.random.default_rng(3)
    g = random_connected(5, 3, rng)
    np.testing.assert_allclose(g.weights, [d_optimality(m) for m in g.information], rtol=1e-12)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("backend", ["qdldl", "splu", pytest.param("cholmod", marks=pytest.mark.skipif(
    "cholmod" not in available_backends(), reason="CHOLMOD needs the cvxopt wheel (pip install 'slamstop[sparse]')"))])
def test_dense_cross_check(seed, backend):
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(20, 120))
    g = random_connected(n, int(rng.integers(0, n)), rng)
    expected = dense_log_t(n, g.edge_i, g.edge_j, g.weights)
    for reduce in (True, False):
        got = log_spanning_trees(g, reduce=reduce, backend=backend)
        assert got == pytest.approx(expected, rel=1e-10)


def test_manhattan_graph_dense_cross_check():
    g = manhattan_graph(400, seed=5, loop_probability=0.5)
    assert g.n_loop_closures > 20
    assert log_spanning_trees(g) == pytest.approx(dense_log_t(g.n_nodes, g.edge_i, g.edge_j, g.weights), rel=1e-10)


def test_revisit_graph_against_dense_and_every_backend():
    g = revisit_graph(1200, seed=3)
    expected = dense_log_t(g.n_nodes, g.edge_i, g.edge_j, g.weights)
    for backend in available_backends():
        assert log_spanning_trees(g, backend=backend) == pytest.approx(expected, rel=1e-11)


@pytest.mark.skipif("cholmod" not in available_backends(), reason="CHOLMOD needs the cvxopt wheel")
def test_large_revisit_graph_goes_to_cholmod_and_agrees_with_qdldl():
    # 6000 nodes, d ≈ 5.2: above the default switch; QDLDL is the code path of earlier releases
    g = revisit_graph(6000, seed=1)
    _, n_core, ci, cj, cw, _ = contract_low_degree(g.n_nodes, g.edge_i, g.edge_j, g.weights)
    lap = reduced_laplacian(n_core, ci, cj, cw)
    assert default_backend(lap.shape[0], lap.nnz) == "cholmod"
    assert log_spanning_trees(g) == pytest.approx(log_spanning_trees(g, backend="qdldl"), rel=1e-13)
    assert log_spanning_trees(g) == log_spanning_trees(g, backend="cholmod")


def test_chain_like_graphs_keep_the_qdldl_path_bit_for_bit():
    g = manhattan_graph(12_000, seed=0, loop_probability=0.3)  # mean degree 2.5
    assert log_spanning_trees(g) == log_spanning_trees(g, backend="qdldl")


def test_graph_d_optimality_formula():
    g = random_connected(30, 20, np.random.default_rng(7))
    n = g.n_nodes
    expected = math.exp((math.log(n) + dense_log_t(n, g.edge_i, g.edge_j, g.weights)) / n)
    assert graph_d_optimality(g) == pytest.approx(expected, rel=1e-10)


def test_path_graph_closed_form():
    # a path is its own spanning tree: t = product of weights
    g = PoseGraph()
    g.add_node()
    w = [2.0, 3.0, 5.0]
    for k, x in enumerate(w):
        g.add_node()
        g.add_edge(k, k + 1, (1, 0, 0), np.eye(3) * x)
    assert log_spanning_trees(g) == pytest.approx(math.log(30.0), rel=1e-12)
    # closing the cycle: t = sum over the edges left out = w1w2w3 (1/w1 + 1/w2 + 1/w3 + 1/w4)
    g.add_edge(3, 0, (1, 0, 0), np.eye(3) * 7.0)
    expected = 2 * 3 * 5 * 7 * (1 / 2 + 1 / 3 + 1 / 5 + 1 / 7)
    assert log_spanning_trees(g) == pytest.approx(math.log(expected), rel=1e-12)


def test_single_node_graph():
    g = PoseGraph()
    g.add_node()
    assert log_spanning_trees(g) == 0.0
    assert graph_d_optimality(g) == pytest.approx(1.0)


def test_disconnected_names_components():
    g = PoseGraph()
    for _ in range(6):
        g.add_node()
    g.add_edge(0, 1, (1, 0, 0), np.eye(3))
    g.add_edge(1, 2, (1, 0, 0), np.eye(3))
    g.add_edge(3, 4, (1, 0, 0), np.eye(3))
    expected = r"disconnected: 3 components: \[0-2\] \(3 nodes\); \[3-4\] \(2 nodes\); \[5\]"
    with pytest.raises(GraphError, match=expected):
        log_spanning_trees(g)
    with pytest.raises(GraphError, match="no nodes"):
        log_spanning_trees(PoseGraph())


def test_contraction_keeps_requested_nodes_and_is_exact():
    rng = np.random.default_rng(11)
    g = random_connected(60, 10, rng)
    keep = [5, 17, 42]
    off, k, ci, cj, cw, core_id = contract_low_degree(g.n_nodes, g.edge_i, g.edge_j, g.weights, keep=keep)
    assert all(core_id[v] >= 0 for v in [*keep, 0])
    assert core_id[0] == 0
    assert k < g.n_nodes
    full = dense_log_t(g.n_nodes, g.edge_i, g.edge_j, g.weights)
    core = dense_log_t(k, ci, cj, cw) if k > 1 else 0.0
    assert off + core == pytest.approx(full, rel=1e-11)
    # the core preserves the inverse Laplacian among kept nodes (Kron reduction)
    from _graphs import dense_laplacian

    x_full = np.linalg.inv(dense_laplacian(g.n_nodes, g.edge_i, g.edge_j, g.weights)[1:, 1:])
    x_core = np.linalg.inv(dense_laplacian(k, ci, cj, cw)[1:, 1:])
    rows_full = np.array(keep) - 1
    rows_core = core_id[np.array(keep)] - 1
    np.testing.assert_allclose(x_core[np.ix_(rows_core, rows_core)], x_full[np.ix_(rows_full, rows_full)], rtol=1e-10)


def test_log_t_from_edges_handles_parallel_edges():
    # two nodes joined by parallel edges of weight 2 and 3: t = 5
    assert log_t_from_edges(2, np.array([0, 1]), np.array([1, 0]), np.log([2.0, 3.0])) == pytest.approx(math.log(5.0))
    # a triangle with a doubled edge, reduce on and off agree with brute force
    ei, ej, w = np.array([0, 1, 2, 1]), np.array([1, 2, 0, 2]), np.array([2.0, 3.0, 5.0, 7.0])
    expected = math.log(brute_force_t(3, ei, ej, w))
    for reduce in (True, False):
        assert log_t_from_edges(3, ei, ej, np.log(w), reduce=reduce) == pytest.approx(expected, rel=1e-12)
