import numpy as np
import pytest

from slamstop import GraphError, PoseGraph


def _two_nodes():
    g = PoseGraph()
    g.add_node((0, 0, 0))
    g.add_node((1, 0, 0))
    return g


def test_add_nodes_and_edges():
    g = _two_nodes()
    assert g.add_edge(0, 1, (1, 0, 0), np.eye(3) * 8.0) == 0
    assert g.add_edge(1, 0, (-1, 0, 0), np.eye(3) * 27.0) == 1  # repeated pair allowed
    assert (g.n_nodes, g.n_edges) == (2, 2)
    np.testing.assert_allclose(g.weights, [8.0, 27.0])
    assert g.n_loop_closures == 0 and g.average_degree == 2.0
    edges = list(g.edges())
    assert edges[1].i == 1 and edges[1].weight == pytest.approx(27.0)


def test_growth_keeps_data():
    g = PoseGraph()
    for k in range(1000):
        g.add_node((k, 0, 0))
        if k:
            g.add_edge(k - 1, k, (1, 0, 0), np.eye(3))
    assert g.poses[-1, 0] == 999 and g.n_edges == 999
    np.testing.assert_array_equal(g.edge_j, np.arange(1, 1000))
    c = g.copy()
    c.set_poses(np.zeros((1000, 3)))
    assert g.poses[-1, 0] == 999  # the copy is independent


@pytest.mark.parametrize(
    "info,match",
    [
        (np.diag([1.0, -1.0, 1.0]), "not positive definite"),
        (np.diag([1.0, 0.0, 1.0]), "not positive definite"),
        (np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]), "not symmetric"),
        (np.diag([1.0, np.nan, 1.0]), "non-finite"),
        (np.diag([1.0, np.inf, 1.0]), "non-finite"),
        (np.eye(2), "must be 3x3"),
    ],
)
def test_bad_information_rejected(info, match):
    g = _two_nodes()
    with pytest.raises(GraphError, match=match):
        g.add_edge(0, 1, (1, 0, 0), info)
    assert g.n_edges == 0  # nothing half-added


def test_bad_ids_and_values():
    g = _two_nodes()
    with pytest.raises(GraphError, match="names a node that does not exist"):
        g.add_edge(0, 5, (1, 0, 0), np.eye(3))
    with pytest.raises(GraphError, match="names a node that does not exist"):
        g.add_edge(-1, 1, (1, 0, 0), np.eye(3))
    with pytest.raises(GraphError, match="joins a node to itself"):
        g.add_edge(1, 1, (1, 0, 0), np.eye(3))
    with pytest.raises(GraphError, match="measurement"):
        g.add_edge(0, 1, (1, np.nan, 0), np.eye(3))
    with pytest.raises(GraphError, match="three finite numbers"):
        g.add_node((1, 2))
    with pytest.raises(GraphError, match="finite poses"):
        g.set_poses(np.zeros((3, 3)))


def test_from_arrays_validates_in_bulk():
    poses = np.zeros((3, 3))
    info = np.stack([np.eye(3), np.diag([1.0, 1.0, -2.0])])
    with pytest.raises(GraphError, match="not positive definite"):
        PoseGraph.from_arrays(poses, [0, 1], [1, 2], np.zeros((2, 3)), info)
    with pytest.raises(GraphError, match="different lengths"):
        PoseGraph.from_arrays(poses, [0, 1], [1], np.zeros((2, 3)), info)
