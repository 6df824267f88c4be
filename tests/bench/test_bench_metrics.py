"""Ground-truth metrics: coverage, ATE and map error against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamstop.bench.metrics import ate_rmse, coverage, map_error, to_start_frame
from slamstop.errors import ConfigError
from slamstop.sim import World
from slamstop.slam import OccupancyGrid


def _box_world(start=(1.0, 1.0, 0.0)) -> World:
    occ = np.zeros((40, 60), dtype=bool)  # 3 x 2 m at 0.05 m
    occ[0, :] = occ[-1, :] = True
    occ[:, 0] = occ[:, -1] = True
    return World(occ, 0.05, (0.0, 0.0), start)


def _grid(known_fn, size: float = 8.0) -> OccupancyGrid:
    g = OccupancyGrid(resolution=0.05)
    n = int(size / 0.05)
    g.origin = np.array([-size / 2, -size / 2])
    r, c = np.mgrid[0:n, 0:n]
    x = g.origin[0] + (c + 0.5) * 0.05
    y = g.origin[1] + (r + 0.5) * 0.05
    g.log_odds = np.where(known_fn(x, y), -2.0, 0.0).astype(np.float32)
    return g


@pytest.mark.parametrize("theta", [0.0, math.pi / 2, 0.7])
def test_coverage_against_explicit_rotation(theta: float) -> None:
    w = _box_world((1.0, 0.8, theta))
    obs = w.observable_mask(5.0, 0.2)
    grid = _grid(lambda x, y: x > 0.3)  # known where the map-frame x > 0.3
    got = coverage(w, grid, np.array(w.start), max_range=5.0, robot_radius=0.2)
    rows, cols = np.nonzero(obs)
    hit = 0
    c, s = math.cos(theta), math.sin(theta)
    for r_, c_ in zip(rows, cols, strict=True):
        x = (c_ + 0.5) * 0.05 - 1.0
        y = (r_ + 0.5) * 0.05 - 0.8
        lx, ly = c * x + s * y, -s * x + c * y     # world -> start frame
        col = math.floor((lx + 4.0) / 0.05)
        row = math.floor((ly + 4.0) / 0.05)
        hit += bool(grid.known[row, col])
    assert got == pytest.approx(hit / len(rows), abs=1e-12)
    assert 0.0 < got < 1.0
    assert coverage(w, _grid(lambda x, y: x > -100), w.start, max_range=5.0, robot_radius=0.2) == 1.0


def test_coverage_of_an_empty_grid_and_no_observable_cells() -> None:
    w = _box_world()
    assert coverage(w, OccupancyGrid(), w.start, max_range=5.0, robot_radius=0.2) == 0.0
    with pytest.raises(ConfigError, match="no observable"):
        coverage(w, _grid(lambda x, y: x > 0), w.start, max_range=5.0, robot_radius=0.2,
                 observable=np.zeros(w.shape, dtype=bool))


def test_ate() -> None:
    est = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    tru = est + np.array([[0.0, 0.0, 0.0], [0.3, 0.4, 0.1], [0.0, -1.0, 0.0]])
    rmse, mx = ate_rmse(est, tru)
    assert rmse == pytest.approx(math.sqrt((0.25 + 1.0) / 3))
    assert mx == pytest.approx(1.0)
    with pytest.raises(ConfigError, match="poses"):
        ate_rmse(est, tru[:2])
    start = np.array([1.0, 2.0, math.pi / 2])
    local = to_start_frame(start, np.array([[1.0, 3.0, math.pi / 2], [0.0, 2.0, 0.0]]))
    assert local == pytest.approx(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -math.pi / 2]]))


def test_map_error() -> None:
    w = _box_world((1.0, 1.0, 0.0))
    g = OccupancyGrid(resolution=0.05)
    g.origin = np.array([-1.0, -1.0])     # map frame = world shifted by the start (1, 1)
    g.log_odds = np.zeros((40, 60), dtype=np.float32)
    g.log_odds[0, 10] = 3.0               # on the bottom wall: error 0
    g.log_odds[3, 30] = 3.0               # 3 cells above the bottom wall: 0.15 m
    rmse, mx, n = map_error(w, g, np.array(w.start))
    assert n == 2
    assert mx == pytest.approx(0.15)
    assert rmse == pytest.approx(math.sqrt(0.15**2 / 2))
    assert map_error(w, OccupancyGrid(), w.start) == (0.0, 0.0, 0)


def _relative(a, b) -> np.ndarray:
    """b seen from a, by explicit rotation matrices (independent of slamstop.graph.se2)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    R = np.array([[c, -s], [s, c]])
    d = R.T @ (np.asarray(b[:2], float) - np.asarray(a[:2], float))
    th = (b[2] - a[2] + math.pi) % (2 * math.pi) - math.pi
    return np.array([d[0], d[1], th])


def _offset(z, dx: float, dy: float, dth: float) -> np.ndarray:
    """z followed by a small motion (dx, dy, dth) in z's own frame."""
    c, s = math.cos(z[2]), math.sin(z[2])
    return np.array([z[0] + c * dx - s * dy, z[1] + s * dx + c * dy, z[2] + dth])


def _loop_graph(closures):
    """A square path of truth poses (world frame, not the start frame), exact odometry and the
    given loop-closure edges ``(i, j, measurement)``."""
    from slamstop.graph import PoseGraph

    truth = np.array([[2.0, -1.0, 0.3], [3.0, -0.5, 1.2], [2.6, 0.7, 2.5], [1.4, 0.4, -2.9],
                      [1.5, -0.8, -1.1], [2.1, -1.05, 0.35]])
    g = PoseGraph()
    info = np.eye(3) * 100.0
    for p in truth:
        g.add_node(p)
    for k in range(len(truth) - 1):
        g.add_edge(k, k + 1, _relative(truth[k], truth[k + 1]), info)
    for i, j, z in closures:
        g.add_edge(i, j, z, info)
    return g, truth


def test_false_closures_a_right_and_wrong_edges() -> None:
    from slamstop.bench.metrics import closure_errors, false_closures

    base = _loop_graph([])[1]
    right = _offset(_relative(base[0], base[5]), 0.05, -0.03, math.radians(1.0))   # within 0.2 m / 3 deg
    shifted = _offset(_relative(base[0], base[4]), 0.15, 0.15, 0.0)                # 0.212 m: false
    turned = _offset(_relative(base[1], base[5]), 0.0, 0.0, math.radians(-3.5))    # 3.5 deg: false
    g, truth = _loop_graph([(0, 5, right), (0, 4, shifted), (1, 5, turned)])
    idx, e_xy, e_th = closure_errors(g, truth)
    assert list(idx) == [5, 6, 7]  # the odometry edges (|i - j| = 1) are not closures
    np.testing.assert_allclose(e_xy, [math.hypot(0.05, 0.03), math.hypot(0.15, 0.15), 0.0], atol=1e-12)
    np.testing.assert_allclose(e_th, np.radians([1.0, 0.0, 3.5]), atol=1e-12)
    assert false_closures(g, truth) == 2
    assert false_closures(g, truth, max_xy=0.25, max_theta=math.radians(4.0)) == 0
    # the truth in another frame gives the same answer: only relative poses count
    moved = np.array([_offset(np.array([5.0, 3.0, 2.0]), *p) for p in truth])
    assert false_closures(g, moved) == 2
    # a graph without closures has none
    g0, truth0 = _loop_graph([])
    assert false_closures(g0, truth0) == 0


def test_false_closures_needs_a_truth_pose_per_node() -> None:
    from slamstop.bench.metrics import false_closures

    g, truth = _loop_graph([])
    with pytest.raises(ConfigError, match="the graph has 6 nodes, the truth 5 poses"):
        false_closures(g, truth[:5])
