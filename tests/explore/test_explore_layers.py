"""The costmap's incremental layers equal the whole-map distance transforms bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from slamstop.bench.run import run_exploration
from slamstop.errors import ConfigError
from slamstop.explore import ExploreConfig
from slamstop.explore.frontiers import frontier_cells, frontier_clusters, zone_labels
from slamstop.explore.maps import LayerCache, MapView, costmap, dilate8, free_clearance, near_unknown


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit for bit (nan where nan, same bytes)."""
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _view(occ: np.ndarray, free: np.ndarray, origin=(0.0, 0.0), layers=None, res=0.05) -> MapView:
    return MapView(free & ~occ, occ, free | occ, res, origin, layers)


@pytest.mark.parametrize("density", [0.0, 0.02, 0.3, 1.0])
def test_dilate8_is_the_3x3_binary_dilation(density: float) -> None:
    rng = np.random.default_rng(1)
    m = rng.random((37, 53)) < density
    assert np.array_equal(dilate8(m), ndimage.binary_dilation(m, structure=np.ones((3, 3), bool)))


@pytest.mark.parametrize(("res", "radius"), [(0.05, 0.2), (0.05, 0.22), (0.1, 0.35), (1.0, 1.0), (0.05, 0.01)])
def test_near_unknown_equals_the_distance_transform(res: float, radius: float) -> None:
    rng = np.random.default_rng(2)
    for density in (0.0, 0.001, 0.05, 0.5, 0.97, 1.0):
        unk = rng.random((61, 47)) < density
        unk[20:40, 10:30] = True  # a blob with a boundary
        # MapView.unknown_distance: inf without unknown cells
        ref = ndimage.distance_transform_edt(~unk) * res <= radius if unk.any() else np.zeros_like(unk)
        assert np.array_equal(near_unknown(unk, res, radius), ref), (density, res, radius)


def _grow(a: np.ndarray, top: int, bottom: int, left: int, right: int, fill=False) -> np.ndarray:
    return np.pad(a, ((bottom, top), (left, right)), constant_values=fill)


def test_layer_cache_follows_a_changing_growing_grid_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    res = 0.05
    occ = np.zeros((80, 90), bool)
    free = np.zeros((80, 90), bool)
    origin = np.array([0.0, 0.0])
    cache = LayerCache()
    for it in range(60):
        ny, nx = occ.shape
        kind = it % 6
        if kind == 5:  # the grid grows by whole cells on some sides (content kept)
            b, t, lft, r = (int(v) for v in rng.integers(0, 15, 4))
            occ, free = _grow(occ, t, b, lft, r), _grow(free, t, b, lft, r)
            origin = origin - np.array([lft, b]) * res
        else:  # a patch is scanned: free space appears, obstacles appear and disappear
            h, w = int(rng.integers(3, 30)), int(rng.integers(3, 30))
            r0, c0 = int(rng.integers(0, ny - h)), int(rng.integers(0, nx - w))
            patch = rng.random((h, w))
            free[r0:r0 + h, c0:c0 + w] |= patch < 0.7
            occ[r0:r0 + h, c0:c0 + w] = patch > 0.93 if kind != 3 else occ[r0:r0 + h, c0:c0 + w] & (patch > 0.5)
        v = _view(occ.copy(), free.copy(), (float(origin[0]), float(origin[1])), cache)
        ref = _view(occ.copy(), free.copy(), (float(origin[0]), float(origin[1])))
        assert _same(v.free_clearance, free_clearance(ref)), it
        assert np.array_equal(np.isfinite(v.free_clearance), v.free & np.isfinite(ref.clearance))
    assert cache.n_window > 10  # the windows were used, not only whole-map transforms


def test_layer_cache_falls_back_when_the_grid_shrinks_or_has_no_obstacle() -> None:
    cache = LayerCache()
    free = np.ones((30, 40), bool)
    occ = np.zeros((30, 40), bool)
    v = _view(occ, free, layers=cache)
    assert np.all(np.isinf(v.free_clearance[v.free]))  # no obstacle at all: inf, as the EDT view
    occ2 = occ.copy()
    occ2[10, 10] = True
    v2 = _view(occ2, free.copy(), layers=cache)
    assert _same(v2.free_clearance, free_clearance(_view(occ2, free.copy())))
    small = _view(occ2[5:25, 5:35], free[5:25, 5:35], (0.25, 0.25), cache)  # a rebuild shrank the grid
    n = cache.n_full
    assert _same(small.free_clearance, free_clearance(_view(occ2[5:25, 5:35], free[5:25, 5:35], (0.25, 0.25))))
    assert cache.n_full == n + 1


def test_costmap_frontiers_of_an_exploration_equal_the_whole_map_reference() -> None:
    """Along a real run, the costmap of every step's view (layers derived step to step) equals
    the costmap of the same layers without the cache, bit for bit."""
    cfg = ExploreConfig()
    checked = []

    def on_step(res, rec) -> None:
        view = res.agent.view
        whole = MapView.from_grid(res.agent.grid, occupied_above=cfg.occupied_above)
        for layer in ("free", "occupied", "known"):  # the view updated node by node = the whole grid's
            assert np.array_equal(getattr(view, layer), getattr(whole, layer)), layer
        assert view.origin == whole.origin
        plain = MapView(view.free, view.occupied, view.known, view.resolution, view.origin)
        a, b = costmap(view, cfg), costmap(plain, cfg)
        assert _same(a.cost, b.cost) and _same(a.clearance, b.clearance) and _same(a.preferred, b.preferred)
        unk = ndimage.distance_transform_edt(~plain.unknown) * plain.resolution <= cfg.robot_radius
        assert np.array_equal(plain.near_unknown(cfg.robot_radius), unk)
        surface = plain.unknown & ndimage.binary_dilation(plain.occupied, structure=np.ones((3, 3), bool))
        pad = np.pad(plain.unknown & ~surface, 1, constant_values=True)
        near = pad[:-2, 1:-1] | pad[2:, 1:-1] | pad[1:-1, :-2] | pad[1:-1, 2:]
        assert np.array_equal(frontier_cells(plain), plain.free & near)
        checked.append(view.shape)

    res = run_exploration("bookstore", seed=1, max_time=240, truth_every_step=False, on_step=on_step)
    assert len(checked) >= 5 and res.agent.mapper.layers.n_window > 0 and res.agent.mapper.view_updates > 100


@pytest.mark.parametrize("seed", range(6))
def test_zone_labels_on_the_masks_box_equal_the_whole_grids(seed: int) -> None:
    """Ties included: clusters on a lattice make many cells equidistant from two clusters."""
    rng = np.random.default_rng(seed)
    mask = np.zeros((90, 120), bool)
    r0, c0 = int(rng.integers(10, 40)), int(rng.integers(10, 50))
    mask[r0:r0 + 40:6, c0:c0 + 60:5] = True  # isolated cells at even spacings: ties everywhere
    mask[rng.integers(r0, r0 + 40, 30), rng.integers(c0, c0 + 60, 30)] = True
    labels, _ = ndimage.label(mask, structure=np.ones((3, 3), bool))
    for radius in (0.3, 0.6, 2.0):
        dist, (ir, ic) = ndimage.distance_transform_edt(~mask, return_indices=True)
        ref = np.where(dist * 0.05 <= radius, labels[ir, ic], 0)
        assert np.array_equal(zone_labels(mask, labels, 0.05, radius), ref)
    assert not zone_labels(np.zeros((5, 5), bool), np.zeros((5, 5), np.int32), 0.05, 0.6).any()


@pytest.mark.parametrize("seed", range(40))
def test_zone_labels_by_groups_equal_the_whole_grids_with_far_apart_tie_lattices(seed: int) -> None:
    """Several lattices of isolated cells (ties everywhere), some far apart (separate groups,
    each transformed on its own box), some near each other (one group), and scattered cells."""
    rng = np.random.default_rng(1000 + seed)
    ny, nx = int(rng.integers(60, 220)), int(rng.integers(60, 220))
    mask = np.zeros((ny, nx), bool)
    for _ in range(int(rng.integers(2, 7))):
        r0, c0 = int(rng.integers(0, ny)), int(rng.integers(0, nx))
        sr, sc = int(rng.integers(2, 30)), int(rng.integers(2, 30))
        mask[r0:r0 + 40:sr, c0:c0 + 60:sc] = True
    mask[rng.integers(0, ny, 20), rng.integers(0, nx, 20)] = True
    labels, _ = ndimage.label(mask, structure=np.ones((3, 3), bool))
    dist, (ir, ic) = ndimage.distance_transform_edt(~mask, return_indices=True)
    for radius in (0.3, 0.6, float(rng.uniform(0.1, 2.0))):
        ref = np.where(dist * 0.05 <= radius, labels[ir, ic], 0)
        assert np.array_equal(zone_labels(mask, labels, 0.05, radius), ref)


def test_the_grid_reports_the_box_of_the_cells_it_wrote() -> None:
    from slamstop.slam import OccupancyGrid

    g = OccupancyGrid(resolution=0.1)
    angles = np.linspace(-1.0, 1.0, 9)
    g.integrate(np.array([0.0, 0.0, 0.0]), np.full(9, 1.5), angles)
    assert g.take_touched() is not None and g.take_touched() is None
    before = g.log_odds.copy()
    arr = g.log_odds
    g.integrate(np.array([0.2, 0.1, 0.3]), np.full(9, 0.8), angles)
    assert g.log_odds is arr  # no growth: the same array, written in the box only
    r0, r1, c0, c1 = g.take_touched()
    outside = np.ones(arr.shape, bool)
    outside[r0:r1, c0:c1] = False
    assert np.array_equal(arr[outside], before[outside]) and not np.array_equal(arr, before)
    g.integrate(np.array([0.0, 0.0, 0.0]), np.full(9, 9.0), angles)  # beyond the margin: the grid grows
    assert g.log_odds is not arr


def _frontier_reference(view: MapView) -> np.ndarray:
    """The frontier cells by whole-array operations (a 3x3 dilation and padded shifts)."""
    surface = view.unknown & ndimage.binary_dilation(view.occupied, structure=np.ones((3, 3), bool))
    pad = np.pad(view.unknown & ~surface, 1, constant_values=True)
    near = pad[:-2, 1:-1] | pad[2:, 1:-1] | pad[1:-1, :-2] | pad[1:-1, 2:]
    out: np.ndarray = view.free & near
    return out


@pytest.mark.parametrize("seed", range(30))
def test_frontier_cells_and_clusters_equal_the_whole_array_references(seed: int) -> None:
    """Random maps (blobs of free, occupied and unknown cells, shapes down to one row or
    column): the one-pass frontier mask against the whole-array expression, and the sparse
    clusters against ``ndimage.label`` (the same labels, sizes and boxes)."""
    rng = np.random.default_rng(seed)
    ny, nx = int(rng.integers(1, 70)), int(rng.integers(1, 70))
    smooth = ndimage.uniform_filter(rng.random((ny, nx)), size=int(rng.integers(1, 6)))
    a, b = np.quantile(smooth, [rng.uniform(0.1, 0.6), rng.uniform(0.6, 0.95)])
    free, occ = smooth < a, smooth > b
    occ |= rng.random((ny, nx)) < 0.03
    view = _view(occ, free & ~occ)
    mask = frontier_cells(view)
    assert np.array_equal(mask, _frontier_reference(view))
    for m in (mask, rng.random((ny, nx)) < rng.uniform(0.05, 0.7)):
        labels, n = ndimage.label(m, structure=np.ones((3, 3), bool))
        cl = frontier_clusters(m)
        assert cl.n == n
        got = np.zeros((ny, nx), np.int32)
        got[cl.rows, cl.cols] = cl.labels
        assert np.array_equal(got, labels)
        assert np.array_equal(cl.sizes, np.bincount(labels.ravel(), minlength=n + 1) * (np.arange(n + 1) > 0))
        for k, sl in enumerate(ndimage.find_objects(labels), start=1):
            assert tuple(cl.boxes[k - 1]) == (sl[0].start, sl[0].stop - 1, sl[1].start, sl[1].stop - 1)
            assert np.array_equal(cl.cells(k), np.argwhere(labels == k))
    assert frontier_clusters(np.zeros((4, 4), bool)).n == 0
    with pytest.raises(ConfigError, match="2-D mask"):
        frontier_clusters(np.zeros(5, bool))
