"""MapKeeper: integration of new nodes, rebuild rules of both parameterisations, beam options."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from slamstop.errors import ConfigError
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
