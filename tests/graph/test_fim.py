import math

import numpy as np
import pytest

from slamstop import fim_d_optimality, graph_d_optimality, read_graph
from slamstop.graph import fim_log_det, fisher_information

from _graphs import random_connected

gtsam = pytest.importorskip("gtsam")


def _gtsam_hessian(g):
    fg = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for k, p in enumerate(g.poses):
        values.insert(k, gtsam.Pose2(*p))
    fg.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(*g.poses[0]), gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
    for i, j, z, info in zip(g.edge_i, g.edge_j, g.measurements, g.information, strict=True):
        noise = gtsam.noiseModel.Gaussian.Information(info)
        fg.add(gtsam.BetweenFactorPose2(int(i), int(j), gtsam.Pose2(*z), noise))
    ordering = gtsam.Ordering()
    for k in range(g.n_nodes):
        ordering.push_back(k)
    linear = fg.linearize(values)
    a, _ = linear.jacobian(ordering)  # whitened Jacobian, columns in node order
    return a.T @ a


@pytest.mark.parametrize("seed", range(4))
def test_fim_equals_gtsam_linearisation(seed):
    rng = np.random.default_rng(seed)
    g = random_connected(int(rng.integers(3, 15)), int(rng.integers(0, 10)), rng)  # inconsistent poses: residuals != 0
    h = _gtsam_hessian(g)[3:, 3:]  # anchor node 0: drop its block (the prior only touches it)
    y = fisher_information(g).toarray()
    np.testing.assert_allclose(y, h, rtol=1e-9, atol=1e-9 * np.abs(h).max())
    sign, logdet = np.linalg.slogdet(h)
    assert sign > 0
    assert fim_log_det(g) == pytest.approx(logdet, rel=1e-9)
    assert fim_d_optimality(g) == pytest.approx(math.exp(logdet / (3 * (g.n_nodes - 1))), rel=1e-9)


def test_fim_upper_triangle_matches_full():
    g = random_connected(10, 5, np.random.default_rng(9))
    full = fisher_information(g).toarray()
    upper = fisher_information(g, upper=True).toarray()
    np.testing.assert_allclose(np.triu(full), upper, rtol=1e-14)


def test_graph_estimate_close_to_exact_on_intel(data_file):
    """Reported in docs/benchmarks.md; asserted only loosely: the graph D-optimality is an
    approximation of the FIM D-optimality (Khosoussi et al.), within 10 % on this real graph."""
    g = read_graph(data_file("posegraphs", "intel.g2o"))
    u, exact = graph_d_optimality(g), fim_d_optimality(g)
    assert 0.9 < u / exact < 1.1
