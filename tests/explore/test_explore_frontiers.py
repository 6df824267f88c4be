"""Frontier detection and clustering on hand-made grids; goal choice; the blacklist."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from slamstop.errors import ConfigError
from slamstop.explore import Blacklist, ExploreConfig, MapView, costmap, dijkstra, find_frontiers, frontier_cells


def _brute_frontier(view: MapView) -> np.ndarray:
    """Free cells with a 4-neighbour that is open unknown: outside the grid, or neither free
    nor occupied and with no occupied cell among its 8 neighbours (not an obstacle surface)."""
    ny, nx = view.shape
    unk = view.unknown

    def open_unknown(r: int, c: int) -> bool:
        if not (0 <= r < ny and 0 <= c < nx):
            return True
        if not unk[r, c]:
            return False
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if 0 <= rr < ny and 0 <= cc < nx and view.occupied[rr, cc]:
                    return False
        return True

    out = np.zeros((ny, nx), dtype=bool)
    for r in range(ny):
        for c in range(nx):
            if view.free[r, c]:
                out[r, c] = any(open_unknown(r + dr, c + dc) for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)))
    return out


ROOMS = [
    "##########",
    "#....#???#",
    "#....#???#",
    "#.........",
    "#....#####",
    "#..?.#....",
    "##########",
]


def test_frontier_cells_match_definition() -> None:
    view = MapView.from_strings(ROOMS)
    got = frontier_cells(view)
    assert np.array_equal(got, _brute_frontier(view))
    # hand count (rows from the top as drawn): the unknown block's left door cell and the row
    # below it, the open end of the corridor, the cells around the '?' hole, the bottom-right
    # room's open end (it touches the grid border)
    drawn = [view.free.shape[0] - 1 - r for r in range(view.shape[0])]
    assert got.sum() == _brute_frontier(view).sum() > 0
    assert got[drawn.index(3), 9]       # corridor end at the grid border
    assert not got[drawn.index(1), 1]   # an interior cell of the left room


@pytest.mark.parametrize("seed", range(4))
def test_frontier_cells_of_random_maps_match_definition(seed: int) -> None:
    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(1, 40)), int(rng.integers(1, 40)))
    u = rng.random(shape)
    free, occ = u < 0.5, u > 0.8
    if seed == 3:
        occ |= rng.random(shape) < 0.1  # cells both free and occupied: not unknown
    view = MapView(free, occ, free | occ, 0.05, (0.0, 0.0))
    got = frontier_cells(view)
    assert got.dtype == bool and got.shape == shape
    assert np.array_equal(got, _brute_frontier(view))


def test_clusters_are_8_connected_components_with_min_size() -> None:
    rows = [
        "????????????",
        "?..........?",
        "?..........?",
        "?....##....?",
        "????????????",
    ]
    view = MapView.from_strings(rows)
    mask = frontier_cells(view)
    from scipy import ndimage

    lab, _n = ndimage.label(mask, structure=np.ones((3, 3)))
    sizes = sorted(np.bincount(lab.ravel())[1:].tolist(), reverse=True)
    fr = find_frontiers(view, min_cells=1)
    assert [f.size for f in fr] == sizes
    assert sum(f.size for f in fr) == mask.sum()
    # a ring of free cells around the box: one cluster
    assert len(fr) == 1
    big = find_frontiers(view, min_cells=mask.sum() + 1)
    assert big == []
    with pytest.raises(ConfigError, match="min_cells"):
        find_frontiers(view, min_cells=0)


def test_two_clusters_and_centroids() -> None:
    rows = [
        "???????#???????",
        "?.....###.....?",
        "?.....###.....?",
        "???????#???????",
    ]
    view = MapView.from_strings(rows, resolution=0.5, origin=(1.0, 2.0))
    fr = find_frontiers(view, min_cells=2)
    assert len(fr) == 2
    from scipy import ndimage

    lab, n = ndimage.label(_brute_frontier(view), structure=np.ones((3, 3)))
    assert n == 2
    want = sorted(tuple(view.center_of(np.argwhere(lab == k)).mean(axis=0)) for k in (1, 2))
    got = sorted(f.centroid for f in fr)
    assert np.allclose(got, want)
    # left region: columns 1..5 -> x from 1 + 1.5 * 0.5 to 1 + 5.5 * 0.5
    assert got[0][0] < 1.0 + 7.0 * 0.5 < got[1][0]


def test_obstacle_surfaces_are_not_frontiers() -> None:
    # the undecided cells '?' between the free row and the wall touch the wall: a surface
    rows = [
        "#########",
        "?????????",
        ".........",
        ".........",
    ]
    view = MapView.from_strings(rows)
    got = frontier_cells(view)
    assert np.array_equal(got, _brute_frontier(view))
    top_free = view.shape[0] - 1 - 2
    assert not got[top_free, 1:-1].any()
    # without the wall the same cells are a frontier
    rows[0] = "?????????"
    assert frontier_cells(MapView.from_strings(rows))[top_free, 1:-1].all()


def test_goals_are_reachable_and_unreachable_clusters_have_none() -> None:
    # 0.1 m cells; left region holds the robot, right region is walled off
    free = np.zeros((30, 60), dtype=bool)
    occ = np.zeros_like(free)
    free[1:29, 1:59] = True
    occ[:, 30] = True
    free[:, 30] = False
    occ[0, :] = occ[-1, :] = True
    free[0, :] = free[-1, :] = False
    occ[:, 0] = True
    free[:, 0] = False
    # unknown strips at both far ends
    free[5:25, 25:29] = False      # unknown pocket in the robot's region
    free[5:25, 55:59] = False      # unknown pocket in the walled-off region
    view = MapView(free, occ, free | occ, 0.1, (0.0, 0.0))
    cfg = ExploreConfig()
    cm = costmap(view, cfg)
    reach, _ = dijkstra(cm.cost, (15, 10))
    fr = find_frontiers(view, min_cells=3, reach_cost=reach, preferred=cm.preferred, search_radius=0.6)
    assert len(fr) >= 2
    with_goal = [f for f in fr if f.goal is not None]
    without = [f for f in fr if f.goal is None]
    assert with_goal and without
    for f in with_goal:
        assert np.isfinite(reach[f.goal]) and cm.preferred[f.goal]
        assert f.goal[1] < 30          # on the robot's side of the wall
        d = np.min(np.hypot(*(view.center_of(f.cells) - np.array(f.goal_xy)).T))
        assert d <= 0.6 + 1e-9
        assert f.goal_cost == reach[f.goal]
    for f in without:
        assert f.cells[:, 1].min() > 30 and np.isinf(f.goal_cost)


def _reference_frontiers(view: MapView, min_cells: int, reach: np.ndarray, preferred: np.ndarray,
                         radius: float) -> list[tuple]:
    """The frontiers by whole-grid operations: ``ndimage.label`` of the frontier mask, one
    distance transform (with indices) of the whole grid for every cluster's zone, and the goal
    rule (nearest to the centroid among the reachable (preferred if any) zone cells, ties: the
    cheaper), sorted largest first, then by first cell."""
    mask = _brute_frontier(view)
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), bool))
    dist, (ir, ic) = ndimage.distance_transform_edt(~mask, return_indices=True)
    zones = np.where(dist * view.resolution <= radius, labels[ir, ic], 0)
    out = []
    for k in range(1, n + 1):
        cells = np.argwhere(labels == k)
        if len(cells) < min_cells:
            continue
        cen = view.center_of(cells).mean(axis=0)
        ok = (zones == k) & np.isfinite(reach)
        if (ok & preferred).any():
            ok &= preferred
        goal, cost = None, np.inf
        if ok.any():
            g = np.argwhere(ok)
            d = np.hypot(*(view.center_of(g) - cen).T)
            best = g[np.lexsort((reach[g[:, 0], g[:, 1]], d))[0]]
            goal, cost = (int(best[0]), int(best[1])), float(reach[tuple(best)])
        out.append((-len(cells), int(cells[0, 0]) * view.shape[1] + int(cells[0, 1]), cells, tuple(cen), goal, cost))
    out.sort(key=lambda t: (t[0], t[1]))
    return out


@pytest.mark.parametrize("seed", range(12))
def test_frontiers_and_goals_equal_a_whole_grid_reference(seed: int) -> None:
    """Random maps with many clusters, small ones (below ``min_cells``) among them: the sparse
    clusters, the zones computed only for the groups of kept clusters, and the goals equal
    the whole-grid reference, ties included."""
    rng = np.random.default_rng(300 + seed)
    ny, nx = int(rng.integers(30, 90)), int(rng.integers(30, 90))
    smooth = ndimage.uniform_filter(rng.random((ny, nx)), size=int(rng.integers(2, 6)))
    free = smooth < np.quantile(smooth, rng.uniform(0.4, 0.8))
    occ = (rng.random((ny, nx)) < 0.04) & ~free
    view = MapView(free, occ, free | occ, 0.05, (0.0, 0.0))
    cfg = ExploreConfig()
    cm = costmap(view, cfg)
    start = tuple(int(v) for v in np.argwhere(np.isfinite(cm.cost))[0]) if np.isfinite(cm.cost).any() else (0, 0)
    reach, _ = dijkstra(cm.cost, start)
    min_cells = int(rng.integers(1, 12))
    radius = float(rng.choice([0.3, 0.6, 1.0]))
    got = find_frontiers(view, min_cells=min_cells, reach_cost=reach, preferred=cm.preferred, search_radius=radius)
    ref = _reference_frontiers(view, min_cells, reach, cm.preferred, radius)
    assert len(got) == len(ref) > 0
    for f, (_, _, cells, cen, goal, cost) in zip(got, ref, strict=True):
        assert np.array_equal(f.cells, cells) and f.centroid == cen and f.goal == goal and f.goal_cost == cost


def test_blacklist() -> None:
    b = Blacklist(0.4)
    assert (1.0, 1.0) not in b and len(b) == 0
    b.add((1.0, 1.0))
    assert (1.0, 1.39) in b
    assert (1.0, 1.41) not in b
    assert (1.3, 1.3) not in b  # 0.424 m away
    assert b.points.shape == (1, 2)
    b.add((3.0, 0.0))
    rng = np.random.default_rng(2)
    q = rng.uniform(0.0, 3.5, (200, 2))
    assert np.array_equal(b.contains_many(q), [tuple(p) in b for p in q])
    assert b.contains_many(np.zeros((0, 2))).shape == (0,)
    b.clear()
    assert not b.contains_many(q).any()
    assert len(b) == 0 and (1.0, 1.0) not in b
    with pytest.raises(ConfigError, match="radius"):
        Blacklist(0.0)


def test_map_strings_errors() -> None:
    with pytest.raises(ConfigError, match="only hold"):
        MapView.from_strings(["..x"])


@pytest.mark.parametrize("seed", range(8))
def test_windows_of_the_layers_equal_the_whole_grid_there(seed: int) -> None:
    """``box``: the costmap, the cells near unknown space and the frontier mask of a window
    equal the whole grid's there, bit for bit (windows at the grid's edges included); the
    costmap is ``inf`` (and not preferred) outside; the frontiers of the whole grid as a box
    are the frontiers."""
    rng = np.random.default_rng(500 + seed)
    ny, nx = int(rng.integers(30, 90)), int(rng.integers(30, 90))
    smooth = ndimage.uniform_filter(rng.random((ny, nx)), size=int(rng.integers(2, 6)))
    free = smooth < np.quantile(smooth, rng.uniform(0.4, 0.8))
    occ = (rng.random((ny, nx)) < 0.04) & ~free
    view = MapView(free, occ, free | occ, 0.05, (1.0, -2.0))
    cfg = ExploreConfig()
    whole = costmap(view, cfg)
    mask = frontier_cells(view)
    for _ in range(6):
        r0, c0 = int(rng.integers(0, ny - 1)), int(rng.integers(0, nx - 1))
        r1, c1 = int(rng.integers(r0 + 1, ny + 1)), int(rng.integers(c0 + 1, nx + 1))
        box = (r0, r1, c0, c1)
        w = (slice(r0, r1), slice(c0, c1))
        cm = costmap(view, cfg, box)
        assert np.array_equal(cm.cost[w], whole.cost[w]) and np.array_equal(cm.preferred[w], whole.preferred[w])
        out = np.ones(view.shape, dtype=bool)
        out[w] = False
        assert np.all(np.isinf(cm.cost[out])) and not cm.preferred[out].any()
        assert np.array_equal(view.near_unknown(0.2, box), view.near_unknown(0.2)[w])
        assert np.array_equal(frontier_cells(view, box), mask[w])
        sub = view.window(box)
        assert sub.shape == (r1 - r0, c1 - c0) and np.allclose(sub.center_of(np.array([[0, 0]])),
                                                               view.center_of(np.array([[r0, c0]])))
    start = tuple(int(v) for v in np.argwhere(np.isfinite(whole.cost))[0]) if np.isfinite(whole.cost).any() else (0, 0)
    reach, _ = dijkstra(whole.cost, start)
    kw = dict(min_cells=3, reach_cost=reach, preferred=whole.preferred, search_radius=0.6)
    a = find_frontiers(view, **kw)
    b = find_frontiers(view, box=(0, ny, 0, nx), **kw)
    assert len(a) == len(b) and all(np.array_equal(f.cells, g.cells) and (f.goal, f.goal_cost, f.centroid)
                                    == (g.goal, g.goal_cost, g.centroid) for f, g in zip(a, b, strict=True))
    with pytest.raises(ConfigError, match="window"):
        view.window((0, 0, 0, nx))


def test_frontiers_of_a_window_are_the_whole_grids_inside_it() -> None:
    """Two rooms far apart with an open side each: the window around one finds its frontier
    with the same cells, goal and cost as the whole grid, and not the other's."""
    free = np.zeros((60, 200), dtype=bool)
    occ = np.zeros_like(free)
    for c0 in (10, 150):
        occ[10:31, c0:c0 + 21] = True
        occ[11:30, c0 + 1:c0 + 20] = False
        free[11:30, c0 + 1:c0 + 20] = True
        occ[15:25, c0 + 20] = False  # the open side: free cells next to unknown
        free[15:25, c0 + 20] = True
    view = MapView(free, occ, free | occ, 0.05, (0.0, 0.0))
    cm = costmap(view, ExploreConfig(robot_radius=0.05, inflation_margin=0.0, safety_margin=0.0))
    reach, _ = dijkstra(cm.cost, (20, 20))
    kw = dict(min_cells=3, reach_cost=reach, preferred=cm.preferred, search_radius=0.3)
    whole = find_frontiers(view, **kw)
    mine = [f for f in whole if f.goal is not None]
    got = find_frontiers(view, box=(0, 60, 0, 80), **kw)
    assert len(whole) == 2 and len(mine) == 1 and len(got) == 1
    assert np.array_equal(got[0].cells, mine[0].cells)
    assert (got[0].goal, got[0].goal_cost, got[0].centroid) == (mine[0].goal, mine[0].goal_cost, mine[0].centroid)
