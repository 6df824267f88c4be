"""Grid path planning: A* to one goal and Dijkstra to every cell, on a costmap.

The graph: 8-connected cells; moving from cell u to a neighbour v costs
``step · (cost[u] + cost[v]) / 2`` with step 1 (edge neighbours) or √2 (diagonal, allowed only
when both cells it cuts past are traversable); ``inf`` cells are not traversable. Path costs
are in cells (times the resolution: metres weighted by the costmap). A*'s heuristic is the
octile distance, admissible and consistent because every finite cost is >= 1, so A* returns
an optimal path.

:func:`dijkstra` runs a bucket queue (Dial's algorithm: every move costs at least the cheapest
cell, so the buckets' cells are final in turn) when the costs' range allows it, else the heap
of A*; both give the same costs and parents, bit for bit, ties included (tested). The bucket
queue is 2-3x faster per cell on the explorer's costmaps (docs/benchmarks.md, "Big worlds").

:func:`smooth_path` shortcuts a grid path greedily through cells no more expensive than a
bound (the explorer uses the cost at the inflation margin's edge), and :func:`densify`
resamples the result for the follower.
"""

from __future__ import annotations

import heapq
import itertools
import math

import numba as nb
import numpy as np

from ..errors import ConfigError
from .maps import grown

__all__ = ["astar", "dijkstra", "reachable", "moves_box", "extract_path", "path_length", "path_blocked",
           "smooth_path", "densify", "SQRT2"]

SQRT2 = math.sqrt(2.0)
_DR = np.array([1, -1, 0, 0, 1, 1, -1, -1], dtype=np.int64)
_DC = np.array([0, 0, 1, -1, 1, -1, 1, -1], dtype=np.int64)
#: :func:`dijkstra` uses the bucket queue when the dearest cell costs less than this many times
#: the cheapest (else as many buckets as that ratio, mostly empty, would be swept): the heap
_MAX_BUCKETS = 1e4


@nb.njit(cache=True)
def _search(cost: np.ndarray, start: int, goal: int, dr: np.ndarray,
            dc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ny, nx = cost.shape
    n = ny * nx
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    g[start] = 0.0
    heap = [(0.0, start)]
    gr = goal // nx
    gc = goal % nx
    sq2 = math.sqrt(2.0)
    while len(heap) > 0:
        item = heapq.heappop(heap)
        u = item[1]
        if closed[u]:
            continue
        closed[u] = True
        if u == goal:
            break
        ur = u // nx
        uc = u % nx
        cu = cost[ur, uc]
        for k in range(8):
            vr = ur + dr[k]
            vc = uc + dc[k]
            if vr < 0 or vr >= ny or vc < 0 or vc >= nx:
                continue
            v = vr * nx + vc
            if closed[v]:
                continue
            cv = cost[vr, vc]
            if not math.isfinite(cv):
                continue
            if k >= 4:
                if not (math.isfinite(cost[ur, vc]) and math.isfinite(cost[vr, uc])):
                    continue
                step = sq2
            else:
                step = 1.0
            ng = g[u] + step * 0.5 * (cu + cv)
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                h = 0.0
                if goal >= 0:
                    ar = abs(vr - gr)
                    ac = abs(vc - gc)
                    h = (sq2 - 1.0) * min(ar, ac) + max(ar, ac)
                heapq.heappush(heap, (ng + h, v))
    return g, parent


@nb.njit(cache=True)
def _padded(cost: np.ndarray) -> np.ndarray:
    """``cost`` flattened with a border of ``inf`` around it (row length ``nx + 2``): the
    searches below move by flat offsets without bounds tests (row-major order is kept)."""
    ny, nx = cost.shape
    W = nx + 2
    cp = np.full((ny + 2) * W, np.inf)
    for r in range(ny):
        for c in range(nx):
            cp[(r + 1) * W + c + 1] = cost[r, c]
    return cp


@nb.njit(cache=True)
def _offsets(W: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The moves of ``_DR``/``_DC`` as flat offsets in a padded grid of row length ``W``, and
    for a diagonal move the offsets of the two cells it passes (column first, then row)."""
    off = np.array([W, -W, 1, -1, W + 1, W - 1, -W + 1, -W - 1])
    side_c = np.array([0, 0, 0, 0, 1, -1, 1, -1])
    side_r = np.array([0, 0, 0, 0, W, W, -W, -W])
    return off, side_c, side_r


@nb.njit(cache=True)
def _flood(cost: np.ndarray, start: int) -> np.ndarray:
    """The cells :func:`_search` reaches from ``start`` (the same moves: 8-connected, no diagonal
    past a non-traversable cell; nothing beyond a start of infinite cost, whose every step costs
    infinity), by a depth-first flood instead of a priority queue."""
    ny, nx = cost.shape
    out = np.zeros(ny * nx, dtype=np.bool_)
    out[start] = True
    if not math.isfinite(cost[start // nx, start % nx]):
        return out
    W = nx + 2
    cp = _padded(cost)
    off, side_c, side_r = _offsets(W)
    seen = np.zeros(cp.size, dtype=np.bool_)
    s = (start // nx + 1) * W + start % nx + 1
    seen[s] = True
    stack = np.empty(ny * nx, dtype=np.int64)  # (a cell is pushed once: when first seen)
    stack[0] = s
    top = 1
    while top > 0:
        top -= 1
        u = stack[top]
        for k in range(8):
            v = u + off[k]
            if seen[v] or not math.isfinite(cp[v]):
                continue
            if k >= 4 and not (math.isfinite(cp[u + side_c[k]]) and math.isfinite(cp[u + side_r[k]])):
                continue
            seen[v] = True
            stack[top] = v
            top += 1
    for r in range(ny):
        for c in range(nx):
            out[r * nx + c] = seen[(r + 1) * W + c + 1]
    return out


@nb.njit(cache=True)
def _moves_box(trav: np.ndarray, sr: int, sc: int, depth: int) -> tuple[int, int, int, int]:
    """The inclusive box ``(r0, r1, c0, c1)`` of the cells of ``trav`` (traversable) that are at
    most ``depth`` of the searches' moves from ``(sr, sc)`` (8-connected, no diagonal past a
    non-traversable cell), by a breadth-first flood; only the start if it is not traversable."""
    ny, nx = trav.shape
    r0, r1, c0, c1 = sr, sr, sc, sc
    if not trav[sr, sc]:
        return r0, r1, c0, c1
    seen = np.zeros((ny, nx), dtype=np.bool_)
    seen[sr, sc] = True
    cur = np.empty(ny * nx, dtype=np.int64)
    nxt = np.empty(ny * nx, dtype=np.int64)
    cur[0] = sr * nx + sc
    n_cur = 1
    for _ in range(depth):
        n_nxt = 0
        for i in range(n_cur):
            ur, uc = cur[i] // nx, cur[i] % nx
            for k in range(8):
                vr, vc = ur + _DR[k], uc + _DC[k]
                if vr < 0 or vr >= ny or vc < 0 or vc >= nx or seen[vr, vc] or not trav[vr, vc]:
                    continue
                if k >= 4 and not (trav[ur, vc] and trav[vr, uc]):
                    continue
                seen[vr, vc] = True
                nxt[n_nxt] = vr * nx + vc
                n_nxt += 1
                r0, r1, c0, c1 = min(r0, vr), max(r1, vr), min(c0, vc), max(c1, vc)
        if n_nxt == 0:
            break
        cur, nxt, n_cur = nxt, cur, n_nxt
    return r0, r1, c0, c1


def moves_box(traversable: np.ndarray, start: tuple[int, int], depth: int) -> tuple[int, int, int, int]:
    """``(r0, r1, c0, c1)`` (half-open) of the cells at most ``depth`` moves from ``start``
    through ``traversable`` cells, grown by one cell and clipped to the grid. Every move of the
    searches costs at least the cheapest cell, so with costs >= 1 every cell of cost <= ``depth``
    from ``start`` lies in it (what a bounded :func:`dijkstra` reaches)."""
    trav = np.ascontiguousarray(traversable, dtype=bool)
    ny, nx = trav.shape
    r, c = (int(v) for v in start)
    if not (0 <= r < ny and 0 <= c < nx):
        raise ConfigError(f"start {start} is outside the {ny} x {nx} grid")
    r0, r1, c0, c1 = _moves_box(trav, r, c, max(int(depth), 0))
    return grown((r0, r1 + 1, c0, c1 + 1), 1, trav.shape)


@nb.njit(cache=True)
def _buckets(cost: np.ndarray, start: int, width: float, nb_: int,
             limit: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_search` without a goal, by a bucket queue (Dial's algorithm), bit for bit.

    Bucket ``b`` holds the cells reached with ``floor(g / width) = b``; ``width`` is at most the
    cheapest move, so a move from a cell of bucket ``b`` lands in a later bucket, and a bucket's
    cells are final when it is reached, in whatever order they are taken (a cell improved again
    is pushed again; the copy taken after it is closed is skipped). ``nb_`` buckets (more than
    the dearest move spans) are reused cyclically. Every cost is the least ``g[u] + step`` over
    the final costs of its neighbours, the same floating-point sums as the heap's; of the moves
    that give it, the parent is the one the heap takes first, the least ``(g[u], u)``. The
    search runs on a copy of ``cost`` with a border of ``inf`` (no bounds tests; row-major
    order is kept, so the comparison of ``u`` is the same). 2-3x faster than the heap (tested
    equal, ties included). With a finite ``limit`` the search ends after the bucket that holds
    ``limit``: every cell of cost <= ``limit`` is final by then."""
    ny, nx = cost.shape
    W = nx + 2
    cp = _padded(cost)
    n = cp.size
    g = np.full(n, np.inf)
    move = np.full(n, -1, dtype=np.int8)  # the move (index into off) that reached each cell
    closed = np.zeros(n, dtype=np.bool_)
    bufs = np.empty((nb_, 256), dtype=np.int32)
    size = np.zeros(nb_, dtype=np.int64)
    off, side_c, side_r = _offsets(W)
    inv = 1.0 / width
    sq2 = math.sqrt(2.0)
    s = (start // nx + 1) * W + start % nx + 1
    g[s] = 0.0
    bufs[0, 0] = s
    size[0] = 1
    pending = 1
    cur = 0
    while pending > 0 and cur * width <= limit:
        slot = cur % nb_
        while size[slot] > 0:
            size[slot] -= 1
            pending -= 1
            u = bufs[slot, size[slot]]
            if closed[u]:
                continue
            closed[u] = True
            cu = cp[u]
            gu = g[u]
            for k in range(8):
                v = u + off[k]
                if closed[v]:
                    continue
                cv = cp[v]
                if not math.isfinite(cv):
                    continue
                if k >= 4:
                    if not (math.isfinite(cp[u + side_c[k]]) and math.isfinite(cp[u + side_r[k]])):
                        continue
                    ng = gu + sq2 * 0.5 * (cu + cv)
                else:
                    ng = gu + 1.0 * 0.5 * (cu + cv)
                gv = g[v]
                if ng < gv:
                    g[v] = ng
                    move[v] = k
                    b = int(ng * inv) % nb_
                    m = size[b]
                    if m == bufs.shape[1]:
                        grown = np.empty((nb_, 2 * m), dtype=np.int32)
                        grown[:, :m] = bufs
                        bufs = grown
                    bufs[b, m] = v
                    size[b] = m + 1
                    pending += 1
                elif ng == gv and move[v] >= 0:  # (not an unreached cell: inf == inf)
                    p = v - off[move[v]]
                    if gu < g[p] or (gu == g[p] and u < p):
                        move[v] = k
        cur += 1
    g_out = np.empty(ny * nx)
    p_out = np.full(ny * nx, -1, dtype=np.int64)
    flat = np.array([nx, -nx, 1, -1, nx + 1, nx - 1, -nx + 1, -nx - 1])  # off in the unpadded grid
    for r in range(ny):
        for c in range(nx):
            i = (r + 1) * W + c + 1
            g_out[r * nx + c] = g[i]
            if move[i] >= 0:
                p_out[r * nx + c] = r * nx + c - flat[move[i]]
    return g_out, p_out


def _check(cost: np.ndarray, cell: tuple[int, int], what: str) -> int:
    ny, nx = cost.shape
    r, c = int(cell[0]), int(cell[1])
    if not (0 <= r < ny and 0 <= c < nx):
        raise ConfigError(f"{what} cell {cell} is outside the {ny}x{nx} costmap")
    return int(r * nx + c)


@nb.njit(cache=True)
def _finite_range(cost: np.ndarray) -> tuple[float, float]:
    """The least and the greatest finite value of ``cost`` (0, 0 if none), in one pass."""
    lo, hi = np.inf, -np.inf
    ny, nx = cost.shape
    for r in range(ny):
        for c in range(nx):
            v = cost[r, c]
            if v < np.inf:  # (false for inf and nan)
                if v < lo:
                    lo = v
                if v > hi:
                    hi = v
    return (lo, hi) if hi >= lo else (0.0, 0.0)


def _window(shape: tuple[int, int], s: int, radius: float) -> tuple[int, int, int, int]:
    """``[r0, r1, c0, c1]``: the cells within Chebyshev distance ``radius`` (+1) of flat cell
    ``s``, clipped to ``shape`` (the whole grid for an infinite radius)."""
    ny, nx = shape
    if not math.isfinite(radius) or radius >= max(ny, nx):
        return 0, ny, 0, nx
    r, c = s // nx, s % nx
    return grown((r, r + 1, c, c + 1), int(radius) + 1, shape)


def dijkstra(cost: np.ndarray, start: tuple[int, int],
             max_cost: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """Costs from ``start`` to every cell (``inf``: unreachable) and the parent of each cell
    (flat index, -1 for the start and unreachable cells), both of the costmap's shape.

    The start cell itself may be non-traversable (the robot may stand in a lethal cell after a
    map update): it is left through its traversable neighbours.

    With a finite ``max_cost`` the search is bounded: the costs and parents of the cells of cost
    <= ``max_cost`` are those of the whole search, bit for bit, and every other cell is ``inf``
    (parent -1). Its work is that of the cells within ``max_cost / c_min`` cells of the start
    (every move costs at least the cheapest cell ``c_min``), whatever the grid's size.
    """
    cost = np.ascontiguousarray(cost, dtype=float)
    s = _check(cost, start, "start")
    if not (isinstance(max_cost, (int, float)) and max_cost >= 0):  # (nan fails too)
        raise ConfigError(f"max_cost must be a number >= 0, got {max_cost!r}")
    lo, hi = _finite_range(cost)
    bounded = math.isfinite(max_cost) and lo > 0
    # a path of cost <= max_cost stays within max_cost / lo cells of the start: search a copy
    # of that window (and one cell more, a margin for rounding), in the same row-major order
    r0, r1, c0, c1 = _window(cost.shape, s, max_cost / lo) if bounded else (0, cost.shape[0], 0, cost.shape[1])
    sub = np.ascontiguousarray(cost[r0:r1, c0:c1])
    ws = (s // cost.shape[1] - r0) * (c1 - c0) + s % cost.shape[1] - c0
    limit = float(max_cost) if bounded else math.inf
    if lo > 0 and hi / lo < _MAX_BUCKETS:
        # every move costs at least lo (a diagonal's step √2 > 1) and at most √2 hi; the width
        # is a hair under lo so that rounding cannot put a move's end in its start's bucket
        width = lo * (1.0 - 1e-9)
        g, parent = _buckets(sub, ws, width, int(SQRT2 * hi / width) + 2, limit)
    else:
        g, parent = _search(sub, ws, -1, _DR, _DC)
    if (r0, r1, c0, c1) == (0, cost.shape[0], 0, cost.shape[1]) and not math.isfinite(max_cost):
        return g.reshape(cost.shape), parent.reshape(cost.shape)
    g_out = np.full(cost.shape, np.inf)
    p_out = np.full(cost.shape, -1, dtype=np.int64)
    _embed(g, parent, g_out, p_out, r0, c0, c1 - c0, float(max_cost))
    return g_out, p_out


@nb.njit(cache=True)
def _embed(g: np.ndarray, parent: np.ndarray, g_out: np.ndarray, p_out: np.ndarray, r0: int, c0: int, w: int,
           limit: float) -> None:
    """A window's costs and parents (flat, row length ``w``, corner ``(r0, c0)``) into the
    whole grid's ``g_out`` / ``p_out`` (flat indices of the whole grid), where the cost is at
    most ``limit`` (the other cells keep ``g_out``'s ``inf`` and ``p_out``'s -1)."""
    nx = g_out.shape[1]
    for i in range(g.size):
        if g[i] <= limit:
            r, c = i // w + r0, i % w + c0
            g_out[r, c] = g[i]
            p = parent[i]
            if p >= 0:
                p_out[r, c] = (p // w + r0) * nx + p % w + c0


def reachable(cost: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Boolean mask of the cells reachable from ``start``: where :func:`dijkstra`'s costs are
    finite, found without computing them (a flood, several times cheaper per cell)."""
    cost = np.ascontiguousarray(cost, dtype=float)
    s = _check(cost, start, "start")
    out: np.ndarray = _flood(cost, s).reshape(cost.shape)
    return out


def astar(cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> tuple[np.ndarray, float]:
    """Optimal path ``(k, 2)`` of (row, col) cells from ``start`` to ``goal`` and its cost.

    Returns an empty ``(0, 2)`` array and ``inf`` when the goal cannot be reached.
    """
    cost = np.ascontiguousarray(cost, dtype=float)
    s = _check(cost, start, "start")
    t = _check(cost, goal, "goal")
    if not math.isfinite(cost.flat[t]):
        return np.zeros((0, 2), dtype=np.int64), math.inf
    g, parent = _search(cost, s, t, _DR, _DC)
    if not math.isfinite(g[t]):
        return np.zeros((0, 2), dtype=np.int64), math.inf
    return extract_path(parent.reshape(cost.shape), goal), float(g[t])


def extract_path(parent: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """Cells from the search's start to ``goal`` by following ``parent`` (``(k, 2)`` rows, cols)."""
    nx = parent.shape[1]
    flat = parent.reshape(-1)
    u = int(goal[0]) * nx + int(goal[1])
    out = [u]
    while flat[u] >= 0:
        u = int(flat[u])
        out.append(u)
        if len(out) > flat.size:
            raise ConfigError("parent array has a cycle")
    idx = np.array(out[::-1], dtype=np.int64)
    return np.column_stack([idx // nx, idx % nx])


def path_length(xy: np.ndarray) -> float:
    """Length (m) of a polyline ``(k, 2)``."""
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return 0.0
    return float(np.hypot(*np.diff(p, axis=0).T).sum())


@nb.njit(cache=True)
def _blocked(occ: np.ndarray, rows: np.ndarray, cols: np.ndarray, reach: int, d2: float) -> int:
    ny, nx = occ.shape
    for k in range(rows.shape[0]):
        r0 = rows[k]
        c0 = cols[k]
        for dr in range(-reach, reach + 1):
            for dc in range(-reach, reach + 1):
                if dr * dr + dc * dc >= d2:
                    continue
                r = r0 + dr
                c = c0 + dc
                if 0 <= r < ny and 0 <= c < nx and occ[r, c]:
                    return k
    return -1


def path_blocked(occupied: np.ndarray, cells: np.ndarray, distance_cells: float) -> int:
    """Index of the first path cell with an occupied cell centre closer than ``distance_cells``
    (in cells), or -1 if the path is clear."""
    c = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    if len(c) == 0:
        return -1
    reach = int(math.ceil(distance_cells))
    return int(_blocked(np.ascontiguousarray(occupied), np.ascontiguousarray(c[:, 0]),
                        np.ascontiguousarray(c[:, 1]), reach, float(distance_cells) ** 2))


@nb.njit(cache=True)
def _segment_ok(cost: np.ndarray, r0: int, c0: int, r1: int, c1: int, max_cost: float) -> bool:
    """Every cell of the supercover of the segment between two cell centres has a cost of at
    most ``max_cost`` (so the straight line never crosses a worse or blocked cell)."""
    dr = r1 - r0
    dc = c1 - c0
    n = max(abs(dr), abs(dc)) * 4 + 1
    for k in range(n + 1):
        t = k / n
        r = r0 + 0.5 + t * dr
        c = c0 + 0.5 + t * dc
        # the cells this sample point and its +-1/4-cell neighbourhood touch
        for er in (-0.25, 0.25):
            for ec in (-0.25, 0.25):
                rr = int(math.floor(r + er))
                cc = int(math.floor(c + ec))
                if rr < 0 or rr >= cost.shape[0] or cc < 0 or cc >= cost.shape[1]:
                    return False
                v = cost[rr, cc]
                if not (v <= max_cost):
                    return False
    return True


@nb.njit(cache=True)
def _shortcut(cost: np.ndarray, rows: np.ndarray, cols: np.ndarray, max_cost: float) -> np.ndarray:
    n = rows.shape[0]
    keep = [0]
    i = 0
    while i < n - 1:
        j = n - 1
        while j > i + 1 and not _segment_ok(cost, rows[i], cols[i], rows[j], cols[j], max_cost):
            j -= 1
        keep.append(j)
        i = j
    return np.array(keep, dtype=np.int64)


def smooth_path(cells: np.ndarray, cost: np.ndarray, max_cost: float) -> np.ndarray:
    """Indices of the cells kept by greedy shortcutting: from each kept cell, jump to the
    farthest later cell whose straight segment only crosses cells of cost <= ``max_cost``
    (the path's own cost may exceed it: those stretches are kept cell by cell). The first and
    last cells are always kept."""
    c = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    if len(c) <= 2:
        return np.arange(len(c), dtype=np.int64)
    keep: np.ndarray = _shortcut(np.ascontiguousarray(cost, dtype=float), np.ascontiguousarray(c[:, 0]),
                                 np.ascontiguousarray(c[:, 1]), float(max_cost))
    return keep


def densify(xy: np.ndarray, step: float) -> np.ndarray:
    """A polyline resampled so that consecutive points are at most ``step`` apart (the
    original vertices are kept)."""
    p: np.ndarray = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        same: np.ndarray = p.copy()
        return same
    out = [p[:1]]
    for a, b in itertools.pairwise(p):
        n = max(1, int(math.ceil(float(np.hypot(*(b - a))) / step)))
        t = (np.arange(1, n + 1) / n)[:, None]
        out.append(a + t * (b - a))
    dense: np.ndarray = np.vstack(out)
    return dense
