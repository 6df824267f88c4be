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
