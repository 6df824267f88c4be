import math

import numpy as np
import pytest

from slamstop import Candidate, GraphError, PoseGraph, SpanningTreeTracker, evaluate_candidates
from slamstop.graph import manhattan_graph, revisit_graph
from slamstop.graph.spanning import log_t_from_edges
from slamstop.graph.sparse import available_backends

from _graphs import dense_log_t, random_connected, random_info


def _grow(tracker, rng, steps, n_existing):
    """Random growth: new leaves (sometimes from the anchor) and loop closures (some repeated,
    some to the anchor); returns the edge list of everything added."""
    edges = []
    for _ in range(steps):
        n = tracker.n_nodes
        if rng.random() < 0.6 or n < 3:
            parent = int(rng.integers(0, n)) if rng.random() < 0.3 else n - 1
            w = float(rng.uniform(0.5, 50.0))
            v = tracker.add_node(parent, w)
            edges.append((parent, v, w))
        else:
            i, j = (int(x) for x in rng.choice(n, size=2, replace=False))
            if rng.random() < 0.2:
                i = 0
                j = max(j, 1)
            w = float(rng.uniform(0.5, 50.0))
            tracker.add_edge(i, j, w)
            edges.append((i, j, w))
    return edges


@pytest.mark.parametrize("refactor_every,max_active", [(256, 160), (7, 5), (1000, 4)])
@pytest.mark.parametrize("backend", [None, pytest.param("cholmod", marks=pytest.mark.skipif(
    "cholmod" not in available_backends(), reason="CHOLMOD needs the cvxopt wheel"))])
def test_tracker_matches_dense_recompute(refactor_every, max_active, backend):
    rng = np.random.default_rng(refactor_every)
    t = SpanningTreeTracker(refactor_every=refactor_every, max_active=max_active, backend=backend)
    edges = []
    for _ in range(20):
        edges += _grow(t, rng, 10, t.n_nodes)
        ei, ej, w = (np.array(x) for x in zip(*edges, strict=True))
        expected = dense_log_t(t.n_nodes, ei, ej, w)
        assert t.log_t == pytest.approx(expected, rel=1e-9)
    assert t.full_log_t() == pytest.approx(t.log_t, rel=1e-9)
    if refactor_every == 7:
        assert t.refactorizations > 5


@pytest.mark.parametrize("backend", ["qdldl", pytest.param("cholmod", marks=pytest.mark.skipif(
    "cholmod" not in available_backends(), reason="CHOLMOD needs the cvxopt wheel"))])
def test_tracker_active_set_grows_past_its_first_capacity(backend):
    # leaves hung from many old nodes without a refactorisation: the active set's old part
    # outgrows max_active + 2 (its buffers grow); an edge then refactorises
    rng = np.random.default_rng(9)
    g = random_connected(60, 30, rng)
    t = SpanningTreeTracker.from_graph(g, refactor_every=1000, max_active=4, backend=backend)
    edges = list(zip(g.edge_i.tolist(), g.edge_j.tolist(), g.weights.tolist(), strict=True))
    for parent in rng.choice(np.arange(1, 60), size=25, replace=False).tolist():
        w = float(rng.uniform(0.5, 50.0))
        edges.append((parent, t.add_node(parent, w), w))
    assert len(t._old) == 25 and t.refactorizations == 1
    ei, ej, w = (np.array(x) for x in zip(*edges, strict=True))
    assert t.log_t == pytest.approx(dense_log_t(t.n_nodes, ei, ej, w), rel=1e-10)
    t.add_edge(61, 70, 3.0)  # past max_active: refactorises
    assert t.refactorizations == 2
    assert t.log_t == pytest.approx(dense_log_t(t.n_nodes, np.r_[ei, 61], np.r_[ej, 70], np.r_[w, 3.0]), rel=1e-10)


def test_tracker_from_graph_then_grow():
    rng = np.random.default_rng(4)
    g = random_connected(80, 40, rng)
    t = SpanningTreeTracker.from_graph(g, refactor_every=50, max_active=30)
    assert t.log_t == pytest.approx(dense_log_t(g.n_nodes, g.edge_i, g.edge_j, g.weights), rel=1e-10)
    edges = list(zip(g.edge_i.tolist(), g.edge_j.tolist(), g.weights.tolist(), strict=True))
    edges += _grow(t, rng, 150, t.n_nodes)
    ei, ej, w = (np.array(x) for x in zip(*edges, strict=True))
    assert t.log_t == pytest.approx(dense_log_t(t.n_nodes, ei, ej, w), rel=1e-9)
    n = t.n_nodes
    assert t.d_opt == pytest.approx(math.exp((math.log(n) + t.log_t) / n), rel=1e-12)


def test_tracker_leaf_is_exactly_log_w():
    t = SpanningTreeTracker()
    t.add_node(0, 3.0)
    before = t.log_t
    t.add_node(1, 4.5)
    assert t.log_t - before == pytest.approx(math.log(4.5), abs=1e-15)


def test_tracker_accepts_information_matrices():
    info = random_info(np.random.default_rng(0))
    t = SpanningTreeTracker()
    t.add_node(0, info)
    from slamstop import d_optimality

    assert t.log_t == pytest.approx(math.log(d_optimality(info)), rel=1e-12)


def test_tracker_follows_a_manhattan_graph():
    g = manhattan_graph(600, seed=2, loop_probability=0.5)
    t = SpanningTreeTracker(refactor_every=100, max_active=60)
    for k in range(g.n_edges):  # edges come in node order: odometry then that node's closures
        i, j, w = int(g.edge_i[k]), int(g.edge_j[k]), float(g.weights[k])
        if j == t.n_nodes:
            t.add_node(i, w)
        else:
            t.add_edge(i, j, w)
    assert t.log_t == pytest.approx(dense_log_t(g.n_nodes, g.edge_i, g.edge_j, g.weights), rel=1e-9)


def _follow(t: SpanningTreeTracker, g: PoseGraph, upto: int) -> None:
    """Feed the tracker the graph's edges after the ones it has (a prefix: the generators list
    edges in arrival order), up to node ``upto``."""
    start = t.n_edges
    for i, j, w in zip(g.edge_i[start:].tolist(), g.edge_j[start:].tolist(), g.weights[start:].tolist(), strict=True):
        if max(i, j) >= upto:
            return
        if j == t.n_nodes:
            t.add_node(i, w)
        else:
            t.add_edge(i, j, w)


needs_cholmod = pytest.mark.skipif("cholmod" not in available_backends(), reason="CHOLMOD needs the cvxopt wheel")


@needs_cholmod
@pytest.mark.parametrize("reorder_after", [0, 40, 10_000])
def test_reused_ordering_equals_a_fresh_factorisation_as_the_graph_grows(reorder_after):
    g = revisit_graph(900, seed=6)
    t = SpanningTreeTracker(backend="cholmod", reorder_after=reorder_after, refactor_every=50, max_active=30)
    checked = 0
    for upto in range(100, 901, 100):
        _follow(t, g, upto)
        t.refactor()  # a refactorisation with the cached ordering, extended by the nodes since
        fresh = log_t_from_edges(t.n_nodes, t._ei.view, t._ej.view, np.log(t._w.view), reduce=False, backend="qdldl")
        assert t.log_t == pytest.approx(fresh, rel=1e-12)
        assert len(t._ordering) == t.n_nodes - 1
        checked += 1
    ei, ej, w = t._ei.view, t._ej.view, t._w.view
    assert t.log_t == pytest.approx(dense_log_t(t.n_nodes, ei, ej, w), rel=1e-10)
    if reorder_after == 0:  # every refactorisation after growth computes a new ordering
        assert 9 <= t.orderings <= t.refactorizations
    elif reorder_after == 10_000:  # one ordering, extended ever since
        assert t.orderings == 1
    else:
        assert 1 < t.orderings < t.refactorizations - 1
    assert checked == 9


@needs_cholmod
def test_tracker_on_a_large_revisit_graph_takes_the_cholmod_path():
    g = revisit_graph(4500, seed=2)  # mean degree ≈ 4.9 above 4000 nodes: CHOLMOD by default
    head = PoseGraph.from_arrays(g.poses[:4100], *_edges_below(g, 4100))
    t = SpanningTreeTracker.from_graph(head)
    assert t.orderings == 1
    _follow(t, g, 4500)
    assert t.n_nodes == 4500 and t.n_edges == g.n_edges
    assert t.refactorizations > 2 and t.orderings >= 2
    assert t.log_t == pytest.approx(t.full_log_t(), rel=1e-12)
    fresh = log_t_from_edges(4500, g.edge_i, g.edge_j, g.log_weights, backend="qdldl")
    assert t.log_t == pytest.approx(fresh, rel=1e-12)


def _edges_below(g: PoseGraph, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    keep = np.maximum(g.edge_i, g.edge_j) < n
    return g.edge_i[keep], g.edge_j[keep], g.measurements[keep], g.information[keep]


def test_tracker_errors():
    t = SpanningTreeTracker()
    with pytest.raises(GraphError, match="node 3 does not exist"):
        t.add_node(3, 1.0)
    t.add_node(0, 1.0)
    with pytest.raises(GraphError, match="itself"):
        t.add_edge(1, 1, 1.0)
    with pytest.raises(GraphError, match="positive number"):
        t.add_edge(0, 1, -2.0)
    with pytest.raises(GraphError, match="refactor_every"):
        SpanningTreeTracker(refactor_every=0)
    with pytest.raises(GraphError, match="reorder_after >= 0"):
        SpanningTreeTracker(reorder_after=-1)


def _rebuilt_log_t(g: PoseGraph, c: Candidate) -> float:
    n = g.n_nodes
    ei, ej, w = list(g.edge_i), list(g.edge_j), list(g.weights)
    prev = c.attach
    for k, x in enumerate(c.weights):
        ei.append(prev)
        ej.append(n + k)
        w.append(x)
        prev = n + k
    for k, target, x in c.loop_closures:
        ei.append(n + k)
        ej.append(target)
        w.append(x)
    return dense_log_t(n + c.n_new, ei, ej, w)


def _random_candidates(g, rng, count):
    out = []
    for _ in range(count):
        k = int(rng.integers(1, 21))
        attach = int(rng.integers(0, g.n_nodes))
        lcs = [
            (int(rng.integers(0, k)), int(rng.integers(0, g.n_nodes)), float(rng.uniform(1, 100)))
            for _ in range(int(rng.integers(0, 4)))
        ]
        out.append(Candidate(attach, rng.uniform(1, 100, k).tolist(), lcs))
    out.append(Candidate(0, [5.0], [(0, 0, 2.0)]))  # touches only the anchor
    return out


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("backend", [None, pytest.param("cholmod", marks=needs_cholmod)])
def test_candidates_equal_rebuilt_graphs(seed, backend):
    rng = np.random.default_rng(seed)
    g = random_connected(int(rng.integers(30, 200)), int(rng.integers(5, 60)), rng)
    cands = _random_candidates(g, rng, 15)
    got = evaluate_candidates(g, cands, backend=backend)  # cholmod: the touched block from whitened vectors
    for c, u in zip(cands, got, strict=True):
        n = g.n_nodes + c.n_new
        expected = math.exp((math.log(n) + _rebuilt_log_t(g, c)) / n)
        assert u == pytest.approx(expected, rel=1e-9)


def test_candidate_closing_a_loop_beats_open_chain():
    g = manhattan_graph(200, seed=1)
    open_chain = Candidate(g.n_nodes - 1, [100.0] * 10)
    closing = Candidate(g.n_nodes - 1, [100.0] * 10, [(9, 50, 100.0)])
    u_open, u_close = evaluate_candidates(g, [open_chain, closing])
    assert u_close > u_open


def test_candidate_errors():
    g = random_connected(5, 0, np.random.default_rng(0))
    with pytest.raises(GraphError, match="node 9"):
        evaluate_candidates(g, [Candidate(9, [1.0])])
    with pytest.raises(GraphError, match="chain has 1 nodes"):
        evaluate_candidates(g, [Candidate(1, [1.0], [(3, 2, 1.0)])])
    with pytest.raises(GraphError, match="positive"):
        evaluate_candidates(g, [Candidate(1, [0.0])])


def test_long_candidates_on_one_blas_thread_equal_the_threaded_computation():
    # chains of 130-260 new nodes with loop closures: dense matrices past OpenBLAS's
    # 128-row threading threshold, factorised on one thread inside log_t_candidates
    from threadpoolctl import threadpool_info

    from slamstop.graph.incremental import _candidate_log_ts, log_t_candidates
    from slamstop.graph.reduce import contract_low_degree
    from slamstop.graph.sparse import Cholesky, reduced_laplacian

    rng = np.random.default_rng(7)
    g = random_connected(300, 120, rng)
    cands = []
    for k in (130, 180, 260):
        lcs = [(int(rng.integers(0, k)), int(rng.integers(1, g.n_nodes)), float(rng.uniform(1, 100)))
               for _ in range(60)]
        cands.append(Candidate(int(rng.integers(1, g.n_nodes)), rng.uniform(1, 100, k).tolist(), lcs))
    before = [p["num_threads"] for p in threadpool_info()]
    _, got = log_t_candidates(g.n_nodes, g.edge_i, g.edge_j, g.weights, cands)
    assert [p["num_threads"] for p in threadpool_info()] == before  # the limit is undone
    # the old computation: the same dense algebra with the process's own BLAS threads
    touched = sorted({c.attach for c in cands} | {t for c in cands for _, t, _ in c.loop_closures})
    offset, n_core, ci, cj, cw, core_id = contract_low_degree(g.n_nodes, g.edge_i, g.edge_j, g.weights,
                                                              keep=touched)
    factor = Cholesky(reduced_laplacian(n_core, ci, cj, cw))
    block = factor.inverse_block(core_id[np.array(touched)] - 1)
    old = _candidate_log_ts(offset + factor.logdet, block, {v: k for k, v in enumerate(touched)}, cands)
    np.testing.assert_allclose(got, old, rtol=1e-13, atol=0)
    for c, lt in zip(cands, got, strict=True):  # and an independent dense determinant
        assert lt == pytest.approx(_rebuilt_log_t(g, c), rel=1e-9)
