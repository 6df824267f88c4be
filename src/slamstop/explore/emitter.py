"""The explorer's step records (:class:`Emitter`).

At the end of every step the emitter brings the map up to date, counts the frontier clusters
left (8-connected frontier cells, at least ``min_frontier_cells`` of them), asks for the truth
(simulation only) and builds the :class:`~slamstop.stopping.StepRecord` with
:func:`slamstop.slam.records.step_record` (the one builder the log pipeline uses too), keeps it
and feeds it to the stopping monitor.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ..slam.records import step_record
from ..stopping import Monitor, StepRecord
from .frontiers import frontier_cells, frontier_clusters
from .mapper import Mapper
from .maps import MapView

__all__ = ["Emitter", "count_frontiers"]



def count_frontiers(view: MapView, min_cells: int) -> int:
    """Number of 8-connected clusters of frontier cells with at least ``min_cells`` cells."""
    return int(np.count_nonzero(frontier_clusters(frontier_cells(view)).sizes[1:] >= min_cells))


class Emitter:
    """Builds, keeps and reports the record of every step.

    Args:
        mapper: the belief the records describe.
        min_frontier_cells: smaller frontier clusters are not counted.
        monitor: optional stopping monitor, updated with every record.
        truth: optional ``f() -> mapping`` of ground-truth metrics (or ``None``), called after
            the map is brought up to date; stored in the record's ``truth``.

    Attributes:
        records: every record so far (``records[k].step == k``).
    """

    def __init__(self, mapper: Mapper, *, min_frontier_cells: int, monitor: Monitor | None = None,
                 truth: Callable[[], Mapping[str, Any] | None] | None = None) -> None:
        self.mapper = mapper
        self.min_frontier_cells = int(min_frontier_cells)
        self.monitor = monitor
        self.truth = truth
        self.records: list[StepRecord] = []

    def emit(self, best_utility: float | None) -> StepRecord:
        """The record of the step that just ended (``best_utility``: the chosen candidate's)."""
        mapper = self.mapper
        view = mapper.refresh()
        frontiers = count_frontiers(view, self.min_frontier_cells)
        truth = self.truth() if self.truth is not None else None
        rec = step_record(mapper.slam, mapper.grid, step=len(self.records), time_s=mapper.time,
                          frontiers=frontiers, best_utility=best_utility, truth=truth)
        self.records.append(rec)
        if self.monitor is not None:
            self.monitor.update(rec)
        return rec
