"""The synthetic pose-graph generators."""

import numpy as np
import pytest

from slamstop.graph import revisit_graph


def test_revisit_graph_is_seeded_and_revisit_heavy():
    g = revisit_graph(3000, seed=4)
    h = revisit_graph(3000, seed=4)
    np.testing.assert_array_equal(g.edge_i, h.edge_i)
    np.testing.assert_array_equal(g.poses, h.poses)
    assert not np.array_equal(revisit_graph(3000, seed=5).edge_j, g.edge_j)
    ei, ej = g.edge_i, g.edge_j
    odometry = ej - ei == 1
    assert np.array_equal(ej[odometry], np.arange(1, 3000))  # one odometry edge into each node
    loops = ~odometry
    assert np.all(ei[loops] < ej[loops] - 9)  # to older nodes at least min_gap = 10 back
    assert np.bincount(ej[loops], minlength=3000).max() == 2  # at most two per node, and some have two
    # the measured offsets of loop closures are within the radius (0.6 m), up to the noise (σ = 5 cm)
    assert np.hypot(g.measurements[loops, 0], g.measurements[loops, 1]).max() < 0.6 + 5 * 0.05
    assert 4.4 < g.average_degree < 5.0


def test_revisit_graph_reaches_the_degree_of_long_explorations():
    g = revisit_graph(10_000, seed=0)
    assert g.average_degree == pytest.approx(5.5, abs=0.1)


def test_revisit_graph_rejects_bad_sizes():
    with pytest.raises(ValueError, match="n must be >= 1"):
        revisit_graph(0)
    with pytest.raises(ValueError, match="radius must be > 0"):
        revisit_graph(10, radius=0.0)
    assert revisit_graph(1).n_nodes == 1
