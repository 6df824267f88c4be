"""MapKeeper: integration of new nodes, rebuild rules of both parameterisations, beam options."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from slamstop.errors import ConfigError, SlamstopError
from slamstop.slam import OccupancyGrid
from slamstop.slam.mapkeeper import MapKeeper


class _Graph:
    def __init__(self) -> None:
        self.poses = np.zeros((0, 3))


class FakeSlam:
    """What MapKeeper reads of a GraphSlam: angles, node scans (``nodes[k].ranges`` / ``.hits``),
    node poses, poses_version."""

    def __init__(self, beams: int = 61) -> None:
        self.angles = np.linspace(-math.pi / 2, math.pi / 2, beams)
        self.node_ranges: list[np.ndarray] = []
        self.node_hits: list[np.ndarray] = []
        self.graph = _Graph()
        self.poses_version = 0

    @property
    def n_nodes(self) -> int:
        return len(self.node_ranges)

    @property
    def nodes(self) -> list[SimpleNamespace]:
        return [SimpleNamespace(ranges=r, hits=h) for r, h in zip(self.node_ranges, self.node_hits, strict=True)]

    def add(self, pose: tuple[float, float, float], ranges: np.ndarray, hits: np.ndarray | None = None) -> None:
        self.node_ranges.append(np.asarray(ranges, dtype=float))
        self.node_hits.append(np.ones(len(ranges), bool) if hits is None else np.asarray(hits, bool))
        self.graph.poses = np.vstack([self.graph.poses, pose])

    def optimise(self, poses: np.ndarray) -> None:
        self.graph.poses = np.array(poses, dtype=float)
        self.poses_version += 1


def _scan(slam: FakeSlam, k: int) -> np.ndarray:
    return 2.0 + 0.3 * np.sin(3.0 * slam.angles + k)


def _fresh(slam: FakeSlam, beam_step: int = 1, no_return: float | None = None) -> OccupancyGrid:
    """An independent rebuild: every node at its current pose, options applied by hand."""
    g = OccupancyGrid(resolution=0.05)
    r = np.array(slam.node_ranges)[:, ::beam_step]
    h = np.array(slam.node_hits)[:, ::beam_step]
    if no_return is not None:
        r = np.where(h, r, np.minimum(r, no_return))
    g.rebuild(slam.graph.poses, r, slam.angles[::beam_step], h)
    return g


def _same(a: OccupancyGrid, b: OccupancyGrid) -> bool:
    return a.log_odds.shape == b.log_odds.shape and np.allclose(a.origin, b.origin) and \
        np.allclose(a.log_odds, b.log_odds, atol=1e-9)


def _three_nodes() -> FakeSlam:
    s = FakeSlam()
    for k in range(3):
        s.add((0.3 * k, 0.0, 0.1 * k), _scan(s, k))
    return s


def test_new_nodes_are_integrated_and_revision_counts_changes() -> None:
    s = FakeSlam()
    keeper = MapKeeper(s, OccupancyGrid(resolution=0.05))
    assert keeper.update().known_area == 0.0 and keeper.revision == 0
    for k in range(3):
        s.add((0.3 * k, 0.0, 0.1 * k), _scan(s, k))
        keeper.update(check=False)
    assert keeper.n_integrated == 3 and keeper.revision == 3 and keeper.n_rebuilds == 0
    one_by_one = OccupancyGrid(resolution=0.05)
    for pose, r in zip(s.graph.poses, s.node_ranges, strict=True):
        one_by_one.integrate(pose, r, s.angles)
    assert _same(keeper.grid, one_by_one)
    np.testing.assert_array_equal(keeper.built, s.graph.poses)
    keeper.update()                      # nothing new, nothing moved: the grid is left alone
    assert keeper.revision == 3
    assert keeper.reach == pytest.approx(max(float(r.max()) for r in s.node_ranges))


@pytest.mark.parametrize("shift_cells, tolerance, rebuilt", [
    (0.9, 1.0, False), (1.1, 1.0, True), (0.4, 0.5, False), (0.6, 0.5, True),
])
def test_translation_beyond_the_tolerance_rebuilds(shift_cells: float, tolerance: float, rebuilt: bool) -> None:
    s = _three_nodes()
    keeper = MapKeeper(s, OccupancyGrid(resolution=0.05), tolerance=tolerance, rotation_arm=5.0, lazy=False)
    keeper.update()
    before = keeper.grid.log_odds.copy()
    P = s.graph.poses.copy()
    P[1, 1] += shift_cells * 0.05
    s.optimise(P)
    keeper.update()
    assert keeper.n_rebuilds == int(rebuilt)
    if rebuilt:
        assert _same(keeper.grid, _fresh(s))
        np.testing.assert_array_equal(keeper.built, P)
    else:
        np.testing.assert_array_equal(keeper.grid.log_odds, before)


def test_rotation_counts_by_its_arm() -> None:
    # a rotation moves the arm's end by arm * dθ: 4.5 cm and 5.5 cm at 5 m, 1.1 cm at 1 m (cell: 5 cm)
    for dth, arm, rebuilt in ((0.009, 5.0, False), (0.011, 5.0, True), (0.011, 1.0, False)):
        s = _three_nodes()
        keeper = MapKeeper(s, OccupancyGrid(resolution=0.05), tolerance=1.0, rotation_arm=arm, lazy=False)
        keeper.update()
        P = s.graph.poses.copy()
        P[2, 2] += dth
        s.optimise(P)
        keeper.update()
        assert keeper.n_rebuilds == int(rebuilt), (dth, arm)


def test_rotation_arm_defaults_to_the_longest_beam_integrated() -> None:
    s = _three_nodes()
    keeper = MapKeeper(s, OccupancyGrid(resolution=0.05), tolerance=0.5)
    keeper.update()
    reach = max(float(r.max()) for r in s.node_ranges)
    assert keeper.reach == pytest.approx(reach)
    for dth, rebuilt in ((0.9 * 0.025 / reach, False), (1.1 * 0.025 / reach, True)):
        s2 = _three_nodes()
        k2 = MapKeeper(s2, OccupancyGrid(resolution=0.05), tolerance=0.5)
        k2.update()
        P = s2.graph.poses.copy()
        P[0, 2] += dth
        s2.optimise(P)
        k2.update()
        assert k2.n_rebuilds == int(rebuilt)


def test_lazy_keeper_checks_only_after_the_poses_changed() -> None:
    s = _three_nodes()
    lazy = MapKeeper(s, OccupancyGrid(resolution=0.05), lazy=True)
    eager = MapKeeper(s, OccupancyGrid(resolution=0.05), lazy=False)
    lazy.update()
    eager.update()
    s.graph.poses[1, 0] += 0.2           # moved without a new poses_version
    lazy.update()
    eager.update()
    assert lazy.n_rebuilds == 0 and eager.n_rebuilds == 1
    s.poses_version += 1
    lazy.update()
    assert lazy.n_rebuilds == 1 and _same(lazy.grid, eager.grid)
    # check=False only integrates, however far nodes moved; force always rebuilds
    s.graph.poses[0, 0] += 0.5
    s.poses_version += 1
    eager.update(check=False)
    assert eager.n_rebuilds == 1
    eager.update(check=False, force=True)
    assert eager.n_rebuilds == 2 and _same(eager.grid, _fresh(s))


def test_beam_step_and_no_return_range() -> None:
    s = FakeSlam()
    for k in range(2):
        r = _scan(s, k)
        h = np.ones(len(r), bool)
        r[20:30], h[20:30] = 9.0, False  # no returns
        s.add((0.3 * k, 0.0, 0.0), r, h)
    every3 = MapKeeper(s, OccupancyGrid(resolution=0.05), beam_step=3)
    every3.update()
    assert _same(every3.grid, _fresh(s, beam_step=3))
    short = MapKeeper(s, OccupancyGrid(resolution=0.05), no_return_range=2.5)
    short.update()
    assert _same(short.grid, _fresh(s, no_return=2.5))
    assert short.reach == pytest.approx(max(2.5, max(float(r[h].max()) for r, h in zip(
        s.node_ranges, s.node_hits, strict=True))))
    whole = MapKeeper(s, OccupancyGrid(resolution=0.05))
    whole.update()
    assert whole.grid.known_area > short.grid.known_area
    assert _same(whole.grid, _fresh(s)) and not _same(whole.grid, short.grid)


@pytest.mark.parametrize("kwargs, match", [
    ({"beam_step": 0}, "beam_step"), ({"beam_step": True}, "beam_step"), ({"tolerance": 0.0}, "tolerance"),
    ({"no_return_range": 0.0}, "no_return_range"), ({"rotation_arm": -1.0}, "rotation_arm"),
])
def test_bad_options(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        MapKeeper(FakeSlam(), OccupancyGrid(resolution=0.05), **kwargs)  # type: ignore[arg-type]


# --- partial redraws ---------------------------------------------------------------------------
def _rebuilt_in_frame(keeper: MapKeeper) -> np.ndarray:
    """An independent reference: every node drawn at its drawn pose (``keeper.built``), in node
    order, into an empty grid with the keeper's frame (origin and shape)."""
    s, g = keeper.slam, keeper.grid
    ref = OccupancyGrid(resolution=g.resolution, summed=g.summed)
    ref.origin = g.origin.copy()
    ref.log_odds = np.zeros_like(g.log_odds)
    ref.sums = np.zeros_like(g.sums)
    r = np.array(s.node_ranges)[:, :: keeper.beam_step]
    h = np.array(s.node_hits)[:, :: keeper.beam_step]
    ref.integrate_many(keeper.built, r, keeper.angles, h)
    assert ref.log_odds.shape == g.log_odds.shape  # the reference did not grow
    return ref.log_odds


def _corridor_walk(n: int, rng: np.random.Generator) -> FakeSlam:
    """A robot driving 0.25 m per node along a 30 m corridor and back, scans of 2-4 m."""
    s = FakeSlam(beams=91)
    for k in range(n):
        x = 0.25 * (k % 120) if (k // 120) % 2 == 0 else 30.0 - 0.25 * (k % 120)
        s.add((x, 0.5 * math.sin(0.1 * k), 0.05 * k), 2.0 + 2.0 * rng.random(91))
    return s


@pytest.mark.parametrize("summed", [False, True], ids=["partial redraws", "moves"])
@pytest.mark.parametrize("seed", range(4))
def test_partial_redraw_equals_a_rebuild_at_the_drawn_poses(seed: int, summed: bool) -> None:
    rng = np.random.default_rng(seed)
    s = _corridor_walk(240, rng)
    keeper = MapKeeper(s, OccupancyGrid(resolution=0.05, tight_growth=True, summed=summed), tolerance=1.0,
                       rotation_arm=5.0, lazy=False, partial=True, beam_step=2)
    full = MapKeeper(s, OccupancyGrid(resolution=0.05), tolerance=1.0, rotation_arm=5.0, lazy=False,
                     beam_step=2)
    keeper.update()
    full.update()
    tol = 1.0 * 0.05
    moved = 0
    for _ in range(6):
        P = s.graph.poses.copy()
        # a "loop closure": one stretch of nodes moves (some far, some below the tolerance), the rest
        # jitters a little
        a = int(rng.integers(0, len(P) - 40))
        b = a + int(rng.integers(5, 40))
        P[a:b, :2] += rng.normal(0.0, 0.08, (b - a, 2))
        P[a:b, 2] += rng.normal(0.0, 0.01, b - a)
        P[:, :2] += rng.normal(0.0, 0.004, (len(P), 2))
        s.optimise(P)
        d = P - keeper.built
        moved += int(np.count_nonzero(np.hypot(d[:, 0], d[:, 1]) + 5.0 * np.abs(d[:, 2]) > tol))
        keeper.update()
        full.update()
        np.testing.assert_array_equal(keeper.grid.log_odds, _rebuilt_in_frame(keeper))
        d = P - keeper.built
        assert np.all(np.hypot(d[:, 0], d[:, 1]) + 5.0 * np.abs(d[:, 2]) <= tol + 1e-12)
    assert keeper.n_rebuilds == full.n_rebuilds == 6
    # the partial redraws drew fewer scans than the rebuilds' 6 x 240; the moves, the moved ones only
    assert full.n_redrawn == 6 * 240 and keeper.n_redrawn < 0.8 * full.n_redrawn
    assert moved > 0 and (keeper.n_redrawn == moved) == summed


def test_partial_redraw_grows_the_grid_and_force_rebuilds() -> None:
    s = _three_nodes()
    keeper = MapKeeper(s, OccupancyGrid(resolution=0.05), tolerance=1.0, rotation_arm=5.0, lazy=False,
                       partial=True)
    keeper.update()
    shape = keeper.grid.shape
    P = s.graph.poses.copy()
    P[2, :2] += (6.0, 1.0)                 # beyond the grid's 2 m margin
    s.optimise(P)
    keeper.update()
    assert keeper.grid.shape != shape and keeper.n_rebuilds == 1
    assert keeper.n_redrawn == 3           # node 2's old tiles are the others' too
    np.testing.assert_array_equal(keeper.built, P)
    np.testing.assert_array_equal(keeper.grid.log_odds, _rebuilt_in_frame(keeper))  # the cells it left: cleared
    P[0, 0] += 0.01                        # within the tolerance: nothing happens
    s.optimise(P)
    keeper.update()
    assert keeper.n_rebuilds == 1
    keeper.update(force=True)              # a forced update is a whole rebuild at the current poses
    assert keeper.n_rebuilds == 2 and keeper.n_redrawn == 6 and _same(keeper.grid, _fresh(s))


def test_tile_masks_and_box_tests_against_brute_force() -> None:
    rng = np.random.default_rng(3)
    g = OccupancyGrid(resolution=0.05)
    g.cover(np.array([[-3.0, -2.0, 9.0, 4.0]]))
    boxes = np.column_stack([rng.uniform(-4, 9, 30), rng.uniform(-3, 4, 30), np.zeros(30), np.zeros(30)])
    boxes[:, 2:] = boxes[:, :2] + rng.uniform(0, 3, (30, 2))
    boxes[0] = (np.inf, np.inf, -np.inf, -np.inf)          # empty
    boxes[1] = (20.0, 20.0, 21.0, 21.0)                    # outside the grid
    tiles = g.tiles_of(boxes[:10])
    ny, nx = g.shape
    cell = np.zeros((ny, nx), bool)                        # brute force: the cells of each box
    for b in boxes[:10]:
        c0, r0 = np.floor((b[:2] - g.origin) / g.resolution)
        c1, r1 = np.floor((b[2:] - g.origin) / g.resolution)
        if np.isfinite(c0) and c0 <= c1:
            cell[max(int(r0), 0):max(int(r1) + 1, 0), max(int(c0), 0):max(int(c1) + 1, 0)] = True
    t = 32
    want = np.array([[cell[i * t:(i + 1) * t, j * t:(j + 1) * t].any() for j in range(tiles.shape[1])]
                     for i in range(tiles.shape[0])])
    np.testing.assert_array_equal(tiles, want)
    cells_of_tiles = np.repeat(np.repeat(tiles, t, 0), t, 1)[:ny, :nx]
    for b, meet in zip(boxes, g.boxes_meet(tiles, boxes), strict=True):
        c0, r0 = np.floor((b[:2] - g.origin) / g.resolution)
        c1, r1 = np.floor((b[2:] - g.origin) / g.resolution)
        if not (np.isfinite(c0) and c0 <= c1):
            assert not meet
            continue
        sub = cells_of_tiles[max(int(r0), 0):max(int(r1) + 1, 0), max(int(c0), 0):max(int(c1) + 1, 0)]
        assert meet == bool(sub.any())
    with pytest.raises(SlamstopError, match="tile mask"):
        g.redraw(tiles[:-1], np.zeros((1, 3)), np.ones((1, 3)), np.zeros(3))
