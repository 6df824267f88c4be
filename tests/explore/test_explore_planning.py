"""A* and Dijkstra against scipy's Dijkstra on explicitly built graphs; costmap; blocking."""

from __future__ import annotations

import heapq
import itertools
import math

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra as sp_dijkstra

from slamstop.errors import ConfigError
from slamstop.explore import ExploreConfig, MapView, astar, costmap, dijkstra, extract_path, path_blocked


def _graph(cost: np.ndarray) -> csr_matrix:
    """The planner's graph built independently: 8-neighbours, no corner cutting."""
    ny, nx = cost.shape
    rows, cols, vals = [], [], []
    for r in range(ny):
        for c in range(nx):
            if not np.isfinite(cost[r, c]):
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    if dr == dc == 0:
                        continue
                    rr, cc = r + dr, c + dc
                    if not (0 <= rr < ny and 0 <= cc < nx) or not np.isfinite(cost[rr, cc]):
                        continue
                    if dr and dc and not (np.isfinite(cost[r, cc]) and np.isfinite(cost[rr, c])):
                        continue
                    step = math.sqrt(2.0) if dr and dc else 1.0
                    rows.append(r * nx + c)
                    cols.append(rr * nx + cc)
                    vals.append(step * 0.5 * (cost[r, c] + cost[rr, cc]))
    return csr_matrix((vals, (rows, cols)), shape=(ny * nx, ny * nx))


def _random_cost(rng: np.random.Generator, ny: int, nx: int, p_block: float) -> np.ndarray:
    cost = 1.0 + 3.0 * rng.random((ny, nx))
    cost[rng.random((ny, nx)) < p_block] = np.inf
    return cost


@pytest.mark.parametrize("seed", range(8))
def test_astar_is_optimal_against_scipy_dijkstra(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cost = _random_cost(rng, 12, 15, 0.25)
    if seed % 2:
        cost[np.isfinite(cost)] = 1.0  # uniform costs: many equal-cost paths
    free = np.argwhere(np.isfinite(cost))
    s, t = free[0], free[-1]
    ref = sp_dijkstra(_graph(cost), indices=s[0] * cost.shape[1] + s[1])
    want = ref[t[0] * cost.shape[1] + t[1]]
    path, got = astar(cost, tuple(s), tuple(t))
    if np.isinf(want):
        assert np.isinf(got) and path.shape == (0, 2)
        return
    assert got == pytest.approx(want, rel=1e-12)
    # the path is valid and its cost is what astar says
    assert tuple(path[0]) == tuple(s) and tuple(path[-1]) == tuple(t)
    total = 0.0
    for a, b in itertools.pairwise(path):
        d = b - a
        assert max(abs(d)) == 1 and np.isfinite(cost[tuple(b)])
        if d[0] and d[1]:
            assert np.isfinite(cost[a[0], b[1]]) and np.isfinite(cost[b[0], a[1]])
        total += (math.sqrt(2.0) if d[0] and d[1] else 1.0) * 0.5 * (cost[tuple(a)] + cost[tuple(b)])
    assert total == pytest.approx(got, rel=1e-12)


def test_dijkstra_field_matches_scipy_and_paths_follow_parents() -> None:
    rng = np.random.default_rng(42)
    cost = _random_cost(rng, 10, 11, 0.2)
    free = np.argwhere(np.isfinite(cost))
    s = tuple(free[len(free) // 2])
    g, parent = dijkstra(cost, s)
    ref = sp_dijkstra(_graph(cost), indices=s[0] * cost.shape[1] + s[1]).reshape(cost.shape)
    assert np.allclose(np.where(np.isinf(ref), -1, ref), np.where(np.isinf(g), -1, g), rtol=1e-12)
    for t in free[::7]:
        if np.isfinite(g[tuple(t)]):
            p = extract_path(parent, tuple(t))
            assert tuple(p[0]) == s and tuple(p[-1]) == tuple(t)


def _heapq_search(cost: np.ndarray, start: tuple[int, int],
                  goal: tuple[int, int] | None) -> tuple[np.ndarray, np.ndarray]:
    """The search written in plain Python with :mod:`heapq` on ``(priority, cell)`` tuples: the
    planner's costs, parents and tie-breaking (by cell index), bit for bit."""
    ny, nx = cost.shape
    g = np.full(ny * nx, np.inf)
    parent = np.full(ny * nx, -1, dtype=np.int64)
    closed = np.zeros(ny * nx, dtype=bool)
    s = start[0] * nx + start[1]
    t = -1 if goal is None else goal[0] * nx + goal[1]
    g[s] = 0.0
    heap = [(0.0, s)]
    while heap:
        _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        if u == t:
            break
        ur, uc = divmod(u, nx)
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
            vr, vc = ur + dr, uc + dc
            if not (0 <= vr < ny and 0 <= vc < nx) or closed[vr * nx + vc] or not math.isfinite(cost[vr, vc]):
                continue
            if dr and dc and not (math.isfinite(cost[ur, vc]) and math.isfinite(cost[vr, uc])):
                continue
            v = vr * nx + vc
            ng = g[u] + (math.sqrt(2.0) if dr and dc else 1.0) * 0.5 * (cost[ur, uc] + cost[vr, vc])
            if ng < g[v]:
                g[v], parent[v] = ng, u
                h = 0.0
                if t >= 0:
                    ar, ac = abs(vr - goal[0]), abs(vc - goal[1])  # type: ignore[index]
                    h = (math.sqrt(2.0) - 1.0) * min(ar, ac) + max(ar, ac)
                heapq.heappush(heap, (ng + h, v))
    return g.reshape(cost.shape), parent.reshape(cost.shape)


@pytest.mark.parametrize("seed", range(6))
def test_dijkstra_and_astar_equal_a_heapq_search_bit_for_bit(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    cost = _random_cost(rng, 40, 57, 0.2)
    if seed % 2:
        cost[np.isfinite(cost)] = 1.0  # uniform costs: ties everywhere (decided by the cell index)
    if seed == 4:
        cost = np.where(np.isfinite(cost), np.round(cost), np.inf)  # few distinct costs: equal sums
    free = np.argwhere(np.isfinite(cost))
    s, t = tuple(int(v) for v in free[len(free) // 3]), tuple(int(v) for v in free[-1])
    g, parent = dijkstra(cost, s)
    g_ref, parent_ref = _heapq_search(cost, s, None)
    assert np.array_equal(g, g_ref) and np.array_equal(parent, parent_ref)
    assert np.count_nonzero(np.isfinite(g)) > 1000
    path, total = astar(cost, s, t)
    ga, pa = _heapq_search(cost, s, t)
    if math.isfinite(ga[t]):
        assert total == ga[t] and np.array_equal(path, extract_path(pa, t))
    else:
        assert math.isinf(total) and path.shape == (0, 2)


def _costs_of_kind(rng: np.random.Generator, kind: str, shape: tuple[int, int]) -> np.ndarray:
    if kind == "integers":
        return rng.integers(1, 4, shape).astype(float)
    if kind == "real":
        return 1.0 + 36.0 * rng.random(shape)  # the costmap's range: 1 to 1 + 4 obstacle_cost + unknown_cost
    if kind == "uniform":
        return np.ones(shape)
    values = {"few": [1.0, 1.5, 5.0, 37.0], "below one": [0.1, 0.3, 0.7], "wide ratio": [1e-3, 1.0, 1e2],
              "zero": [0.0, 1.0, 2.0]}[kind]
    out: np.ndarray = rng.choice(values, shape)
    return out


@pytest.mark.parametrize("kind", ["integers", "real", "uniform", "few", "below one", "wide ratio", "zero"])
def test_dijkstra_bucket_queue_equals_the_heap_on_many_small_grids(kind: str) -> None:
    """The bucket queue (every cost range the costmap can give, and costs below 1) and its
    heap fallback (a cost ratio beyond the bucket limit, zero costs) against the heap search,
    bit for bit, ties, starts in a blocked cell and unreachable cells included."""
    rng = np.random.default_rng(abs(hash(kind)) % 2**32)
    for trial in range(60):
        ny, nx = (int(v) for v in rng.integers(1, 18, 2))
        cost = _costs_of_kind(rng, kind, (ny, nx))
        cost[rng.random((ny, nx)) < 0.3 * rng.random()] = np.inf
        s = (int(rng.integers(ny)), int(rng.integers(nx)))
        if trial % 9 == 0:
            cost[s] = np.inf
        g, parent = dijkstra(cost, s)
        g_ref, parent_ref = _heapq_search(cost, s, None)
        assert np.array_equal(g, g_ref) and np.array_equal(parent, parent_ref), (kind, trial)


@pytest.mark.parametrize("kind", ["integers", "real", "uniform", "few", "below one", "wide ratio", "zero"])
def test_bounded_dijkstra_is_the_whole_search_up_to_max_cost(kind: str) -> None:
    """``max_cost``: the whole search's costs and parents, bit for bit, at every cell of cost
    <= max_cost (ties included), ``inf`` and -1 at every other; bounds 0 and beyond the grid."""
    rng = np.random.default_rng(7 + abs(hash(kind)) % 2**32)
    for trial in range(60):
        ny, nx = (int(v) for v in rng.integers(1, 30, 2))
        cost = _costs_of_kind(rng, kind, (ny, nx))
        cost[rng.random((ny, nx)) < 0.3 * rng.random()] = np.inf
        s = (int(rng.integers(ny)), int(rng.integers(nx)))
        g_all, p_all = dijkstra(cost, s)
        finite = g_all[np.isfinite(g_all)]
        bounds = [0.0, float(np.median(finite)), float(finite.max()), 1e9] if finite.size else [0.0, 5.0]
        for m in bounds:
            g, parent = dijkstra(cost, s, max_cost=m)
            inside = g_all <= m
            assert np.array_equal(g[inside], g_all[inside]) and np.array_equal(parent[inside], p_all[inside]), \
                (kind, trial, m)
            assert np.all(np.isinf(g[~inside])) and np.all(parent[~inside] == -1), (kind, trial, m)


def test_bounded_dijkstra_never_reads_beyond_its_window() -> None:
    """A bounded search in a big grid gives the same costs whatever the cells beyond
    ``max_cost / c_min`` (+1) of the start hold: it works on that window only."""
    rng = np.random.default_rng(11)
    a = 1.0 + 3.0 * rng.random((400, 500))
    a[rng.random(a.shape) < 0.2] = np.inf
    s, m = (200, 250), 30.0
    a[s] = 1.0
    b = a.copy()
    far = np.ones(a.shape, dtype=bool)
    far[200 - 31:200 + 32, 250 - 31:250 + 32] = False
    b[far] = 1.0 + 3.0 * rng.random(np.count_nonzero(far))  # everything beyond the window changed
    b[far & (rng.random(a.shape) < 0.5)] = np.inf
    b[0, 0] = 1.0  # (the least cost, as in a: the window's radius is max_cost over it)
    a[0, 0] = 1.0
    ga, pa = dijkstra(a, s, max_cost=m)
    gb, pb = dijkstra(b, s, max_cost=m)
    assert np.array_equal(ga, gb) and np.array_equal(pa, pb)
    g_all, _ = dijkstra(a, s)
    assert np.array_equal(ga[g_all <= m], g_all[g_all <= m]) and np.count_nonzero(np.isfinite(ga)) > 200
    path = extract_path(pa, tuple(int(v) for v in np.argwhere(np.isfinite(ga))[-1]))
    assert tuple(path[0]) == s  # parents are in the whole grid's indices
    with pytest.raises(ConfigError, match="max_cost"):
        dijkstra(a, s, max_cost=-1.0)
    with pytest.raises(ConfigError, match="max_cost"):
        dijkstra(a, s, max_cost=float("nan"))


@pytest.mark.parametrize("seed", range(6))
def test_the_moves_box_holds_every_cell_a_bounded_search_reaches(seed: int) -> None:
    """``moves_box``: the box (grown by one cell) of a brute-force breadth-first flood with the
    searches' moves, depth-limited; every cell of cost <= depth from the start lies in it
    (costs >= 1), so a bounded search on a costmap cut to it gives the same costs."""
    from slamstop.explore.planning import moves_box

    rng = np.random.default_rng(900 + seed)
    cost = _random_cost(rng, 60, 80, 0.3)
    free = np.argwhere(np.isfinite(cost))
    s = tuple(int(v) for v in free[len(free) // 2])
    trav = np.isfinite(cost)
    for depth in (0, 1, 5, 12, 200):
        seen = {s}
        layer = [s]
        for _ in range(depth):
            nxt = []
            for r, c in layer:
                for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
                    v = (r + dr, c + dc)
                    if not (0 <= v[0] < 60 and 0 <= v[1] < 80) or v in seen or not trav[v]:
                        continue
                    if dr and dc and not (trav[r, c + dc] and trav[r + dr, c]):
                        continue
                    seen.add(v)
                    nxt.append(v)
            layer = nxt
        rows, cols = zip(*seen, strict=True)
        want = (max(min(rows) - 1, 0), min(max(rows) + 2, 60), max(min(cols) - 1, 0), min(max(cols) + 2, 80))
        box = moves_box(trav, s, depth)
        assert box == want, (seed, depth)
        g, parent = dijkstra(cost, s, max_cost=float(depth))
        r0, r1, c0, c1 = box
        inside = np.zeros(cost.shape, dtype=bool)
        inside[r0:r1, c0:c1] = True
        assert not np.isfinite(g[~inside]).any()
        cut = np.full(cost.shape, np.inf)
        cut[inside] = cost[inside]
        gc, pc = dijkstra(cut, s, max_cost=float(depth))
        assert np.array_equal(gc, g) and np.array_equal(pc, parent)
    blocked = tuple(int(v) for v in np.argwhere(~trav)[0])
    assert moves_box(trav, blocked, 5) == (max(blocked[0] - 1, 0), min(blocked[0] + 2, 60),
                                           max(blocked[1] - 1, 0), min(blocked[1] + 2, 80))
    with pytest.raises(ConfigError, match="outside"):
        moves_box(trav, (60, 0), 3)


@pytest.mark.parametrize("seed", range(4))
def test_reachable_is_where_dijkstra_is_finite(seed: int) -> None:
    from slamstop.explore.planning import reachable

    rng = np.random.default_rng(200 + seed)
    cost = _random_cost(rng, 50, 61, 0.35)  # dense obstacles: several components, diagonal squeezes
    free = np.argwhere(np.isfinite(cost))
    for s in (tuple(int(v) for v in free[len(free) // 2]), tuple(int(v) for v in free[3])):
        g, _ = dijkstra(cost, s)
        assert np.array_equal(reachable(cost, s), np.isfinite(g))
    blocked = tuple(int(v) for v in np.argwhere(~np.isfinite(cost))[0])
    g, _ = dijkstra(cost, blocked)     # a start of infinite cost: every step from it costs infinity
    assert np.array_equal(reachable(cost, blocked), np.isfinite(g)) and np.count_nonzero(np.isfinite(g)) == 1


def test_uniform_open_grid_costs_are_octile_distances() -> None:
    cost = np.ones((9, 13))
    g, _ = dijkstra(cost, (0, 0))
    r, c = np.mgrid[0:9, 0:13]
    octile = np.maximum(r, c) + (math.sqrt(2.0) - 1.0) * np.minimum(r, c)
    assert np.allclose(g, octile)


def test_unreachable_goal_and_bad_cells() -> None:
    cost = np.ones((5, 5))
    cost[:, 2] = np.inf
    path, c = astar(cost, (0, 0), (4, 4))
    assert np.isinf(c) and len(path) == 0
    path, c = astar(cost, (0, 0), (0, 2))
    assert np.isinf(c) and len(path) == 0
    with pytest.raises(ConfigError, match="outside"):
        astar(cost, (0, 0), (5, 0))
    with pytest.raises(ConfigError, match="outside"):
        dijkstra(cost, (-1, 0))


def test_costmap_lethal_and_unknown_cells() -> None:
    res = 0.05
    free = np.ones((40, 40), dtype=bool)
    occ = np.zeros_like(free)
    occ[20, 20] = True
    free[20, 20] = False
    free[:, :3] = False  # unknown strip
    view = MapView(free, occ, free | occ, res, (0.0, 0.0))
    cfg = ExploreConfig()
    cm = costmap(view, cfg)
    r, c = np.mgrid[0:40, 0:40]
    d = np.hypot(r - 20, c - 20) * res
    lethal = d < cfg.robot_radius + cfg.safety_margin + res / math.sqrt(2.0)
    assert lethal.sum() > (d < cfg.robot_radius + res / math.sqrt(2.0)).sum()
    # a lethal-free cell centre keeps the body safety_margin off the obstacle's square
    sq = np.hypot(np.maximum(np.abs(c - 20) * res - res / 2, 0), np.maximum(np.abs(r - 20) * res - res / 2, 0))
    assert sq[~lethal].min() >= cfg.robot_radius + cfg.safety_margin - 1e-12
    assert np.all(np.isinf(cm.cost[lethal]))
    assert np.all(np.isinf(cm.cost[:, :3]))
    ok = ~lethal & free
    assert np.all(np.isfinite(cm.cost[ok])) and np.all(cm.cost[ok] >= 1.0)
    assert np.array_equal(cm.preferred, ok & (d >= cfg.robot_radius + cfg.inflation_margin))
    # cost falls with the distance to the obstacle along a row
    row = cm.cost[20, 30:39]
    assert np.all(np.diff(row) <= 0)
    # free cells next to unknown space pay the unknown cost
    assert cm.cost[5, 3] > cm.cost[5, 12]


def test_path_blocked_matches_brute_force() -> None:
    rng = np.random.default_rng(3)
    occ = rng.random((30, 30)) < 0.02
    cells = np.column_stack([rng.integers(0, 30, 40), rng.integers(0, 30, 40)])
    occ_rc = np.argwhere(occ)
    for dist in (0.5, 1.0, 2.3, 4.0):
        want = -1
        for k, cell in enumerate(cells):
            if len(occ_rc) and np.any(np.hypot(*(occ_rc - cell).T) < dist):
                want = k
                break
        assert path_blocked(occ, cells, dist) == want
    assert path_blocked(occ, np.zeros((0, 2), dtype=int), 3.0) == -1


def test_smoothed_paths_stay_in_cheap_cells_and_are_not_longer() -> None:
    from slamstop.explore import densify, smooth_path

    rng = np.random.default_rng(7)
    for _ in range(5):
        cost = 1.0 + 0.2 * rng.random((30, 30))
        cost[rng.random((30, 30)) < 0.12] = np.inf
        cost[0, 0] = cost[29, 29] = 1.0
        cells, c = astar(cost, (0, 0), (29, 29))
        if not np.isfinite(c):
            continue
        keep = smooth_path(cells, cost, 1.2)
        assert keep[0] == 0 and keep[-1] == len(cells) - 1 and np.all(np.diff(keep) > 0)
        pts = cells[keep] + 0.5
        # every point of every segment (sampled densely) lies in a traversable cell
        for a, b in itertools.pairwise(pts):
            t = np.linspace(0.0, 1.0, 400)[:, None]
            q = a + t * (b - a)
            assert np.all(np.isfinite(cost[np.floor(q[:, 0]).astype(int), np.floor(q[:, 1]).astype(int)]))
        L = lambda p: float(np.hypot(*np.diff(p, axis=0).T).sum())  # noqa: E731
        assert L(pts) <= L(cells + 0.5) + 1e-9
        d = densify(pts * 0.05, 0.05)
        assert np.all(np.hypot(*np.diff(d, axis=0).T) <= 0.05 + 1e-12)
        assert L(d) == pytest.approx(L(pts * 0.05))


def test_map_view_from_grid_matches_the_grid_probabilities() -> None:
    from slamstop.slam import OccupancyGrid

    g = OccupancyGrid()
    rng = np.random.default_rng(0)
    lo = rng.integers(-10, 10, (120, 90)) * 0.4 + rng.choice([0.0, 0.9], (120, 90))
    lo[rng.random(lo.shape) < 0.3] = 0.0
    g.log_odds = lo.astype(np.float32)
    p = g.probabilities()
    for thr in (None, 0.5):
        v = MapView.from_grid(g, thr)
        assert np.array_equal(v.occupied, p > (g.occupied_thresh if thr is None else thr))
        assert np.array_equal(v.free, g.known & (p < g.free_thresh))
        assert np.array_equal(v.known, g.known)
