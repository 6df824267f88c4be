"""Emitter: frontier count against a flood fill, records of the mapper's state, monitor, truth."""

from __future__ import annotations

from collections import deque

import numpy as np
from _fakes import ScriptedRobot

from slamstop.explore.emitter import Emitter, count_frontiers
from slamstop.explore.frontiers import frontier_cells
from slamstop.explore.mapper import Mapper
from slamstop.explore.maps import MapView
from slamstop.slam.records import step_record
from slamstop.stopping import Monitor


def _flood_sizes(mask: np.ndarray) -> list[int]:
    """Sizes of the 8-connected components of ``mask`` (breadth-first search)."""
    seen = np.zeros_like(mask)
    sizes = []
    ny, nx = mask.shape
    for r0, c0 in np.argwhere(mask):
        if seen[r0, c0]:
            continue
        seen[r0, c0] = True
        q, n = deque([(r0, c0)]), 0
        while q:
            r, c = q.popleft()
            n += 1
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < ny and 0 <= cc < nx and mask[rr, cc] and not seen[rr, cc]:
                        seen[rr, cc] = True
                        q.append((rr, cc))
        sizes.append(n)
    return sizes


def test_count_frontiers_against_a_flood_fill() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        chars = rng.choice(np.array([".", "?", "#"]), size=(25, 30), p=[0.6, 0.3, 0.1])
        view = MapView.from_strings(["".join(r) for r in chars])
        sizes = _flood_sizes(frontier_cells(view))
        for min_cells in (1, 3, 6):
            assert count_frontiers(view, min_cells) == sum(s >= min_cells for s in sizes)
    empty = MapView.from_strings(["...", "..."])
    assert count_frontiers(empty, 1) == 1 and count_frontiers(empty, 7) == 0  # outside counts as unknown
    closed = MapView.from_strings(["#####", "#...#", "#####"])
    assert count_frontiers(closed, 1) == 0


def test_emit_records_the_mapper_state_and_feeds_the_monitor() -> None:
    robot = ScriptedRobot(odometry=(0.05, 0.0, 0.0))
    mapper = Mapper(robot, beam_step=1)
    monitor = Monitor(["temporal:limit_s=0.5"])
    seen: list[int] = []

    def truth() -> dict[str, float]:
        seen.append(mapper.keeper.n_integrated)         # called with the map up to date
        return {"coverage": 0.25}

    em = Emitter(mapper, min_frontier_cells=3, monitor=monitor, truth=truth)
    r0 = em.emit(None)
    for _ in range(12):
        mapper.advance(robot.step(0.2, 0.0)[0])
    r1 = em.emit(2.5)
    assert [r.step for r in em.records] == [0, 1] and em.records == [r0, r1]
    assert monitor.records_seen == 2
    assert seen == [1, mapper.slam.n_nodes] and mapper.slam.n_nodes > 1
    want = step_record(mapper.slam, mapper.grid, step=1, time_s=robot.time,
                       frontiers=count_frontiers(mapper.view, 3), best_utility=2.5, truth={"coverage": 0.25})
    assert r1 == want and r1.truth == {"coverage": 0.25}
    assert r0.best_utility is None and r1.time_s == robot.time > r0.time_s == 0.0
    quiet = Emitter(mapper, min_frontier_cells=3)
    assert quiet.emit(None).truth is None
