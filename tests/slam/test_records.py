"""step_record: the StepRecord of a SLAM state, against a dense spanning-tree count."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamstop.graph import PoseGraph, graph_d_optimality, log_spanning_trees
from slamstop.slam import OccupancyGrid
from slamstop.slam.records import graph_optimality, step_record
from slamstop.stopping import StepRecord


class FakeSlam:
    def __init__(self, graph: PoseGraph, distance: float = 12.3456789, optimizations: int = 4) -> None:
        self.graph = graph
        self.distance = distance
        self.n_optimizations = optimizations


def _graph(n: int, loops: list[tuple[int, int]]) -> PoseGraph:
    rng = np.random.default_rng(n)
    g = PoseGraph()
    for k in range(n):
        g.add_node((0.3 * k, 0.0, 0.0))
    for k in range(1, n):
        g.add_edge(k - 1, k, (0.3, 0.0, 0.0), np.diag(rng.uniform(50.0, 500.0, 3)))
    for i, j in loops:
        g.add_edge(i, j, (0.3 * (j - i), 0.0, 0.0), np.diag(rng.uniform(10.0, 100.0, 3)))
    return g


def _dense_log_t(g: PoseGraph) -> float:
    L = np.zeros((g.n_nodes, g.n_nodes))
    for i, j, w in zip(g.edge_i, g.edge_j, g.weights, strict=True):
        L[i, i] += w
        L[j, j] += w
        L[i, j] -= w
        L[j, i] -= w
    sign, logdet = np.linalg.slogdet(L[1:, 1:])
    assert sign > 0
    return float(logdet)


def _grid() -> OccupancyGrid:
    grid = OccupancyGrid(resolution=0.05)
    angles = np.linspace(-math.pi / 2, math.pi / 2, 91)
    grid.integrate(np.zeros(3), np.full(91, 2.0), angles)
    return grid


def test_record_of_a_graph_with_loop_closures() -> None:
    g = _graph(12, [(0, 6), (2, 11)])
    grid = _grid()
    rec = step_record(FakeSlam(g), grid, step=3, time_s=41.1234567)
    assert isinstance(rec, StepRecord)
    assert (rec.step, rec.nodes, rec.edges, rec.optimizations) == (3, 12, 13, 4)
    assert rec.log_spanning_trees == pytest.approx(_dense_log_t(g), rel=1e-10)
    n = g.n_nodes
    assert rec.d_opt == pytest.approx(math.exp((math.log(n) + _dense_log_t(g)) / n), rel=1e-10)
    # the numbers of the two-factorisation code, bit for bit
    assert rec.log_spanning_trees == float(log_spanning_trees(g))
    assert rec.d_opt == float(graph_d_optimality(g))
    assert graph_optimality(FakeSlam(g)) == (rec.log_spanning_trees, rec.d_opt)  # type: ignore[arg-type]
    assert rec.time_s == 41.1234567 and rec.distance_m == 12.3456789
    assert rec.known_area_m2 == grid.known_area > 0 and rec.entropy == grid.entropy()
    assert rec.frontiers is None and rec.best_utility is None and rec.truth is None


def test_rounding_optional_fields_and_small_graphs() -> None:
    g = _graph(1, [])
    truth = {"coverage": np.float64(0.5)}
    rec = step_record(FakeSlam(g), _grid(), step=0, time_s=1.23456789, decimals=6,  # type: ignore[arg-type]
                      frontiers=2, best_utility=7.5, truth=truth)
    assert (rec.log_spanning_trees, rec.d_opt) == (0.0, 0.0)       # below two nodes
    assert rec.time_s == 1.234568 and rec.distance_m == 12.345679
    assert (rec.frontiers, rec.best_utility) == (2, 7.5)
    truth["coverage"] = 1.0                                          # the record holds a copy
    assert rec.truth == {"coverage": 0.5} and type(rec.truth["coverage"]) is float
    d = rec.to_dict()
    assert list(d)[-3:] == ["frontiers", "best_utility", "truth"]
