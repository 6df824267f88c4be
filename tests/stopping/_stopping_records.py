"""Hand-made step-record sequences for the stopping tests.

``run_from_changes`` builds a run whose percent changes of D-opt and area are the given
numbers, so a test can state Γ_k = ΔU_k + |ΔA_k| by hand from the same literals.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from slamstop.stopping import StepRecord


def record(step: int, **over: Any) -> StepRecord:
    """A valid record at ``step`` (time 10 s per step), fields overridden by keyword."""
    values: dict[str, Any] = dict(
        step=step, time_s=10.0 * step, distance_m=2.0 * step, nodes=step + 1, edges=step,
        loop_closures=0, optimizations=0, log_spanning_trees=float(step), d_opt=100.0,
        known_area_m2=50.0, entropy=1000.0,
    )
    values.update(over)
    return StepRecord(**values)


def run_from_changes(changes: Sequence[tuple[float, float]], u0: float = 100.0,
                     a0: float = 50.0, **over: Any) -> list[StepRecord]:
    """Records 0..len(changes): record k >= 1 changes U by changes[k-1][0] % and A by [1] %."""
    u, a = u0, a0
    out = [record(0, d_opt=u, known_area_m2=a, **over)]
    for k, (du, da) in enumerate(changes, start=1):
        u *= 1.0 + du / 100.0
        a *= 1.0 + da / 100.0
        out.append(record(k, d_opt=u, known_area_m2=a, **over))
    return out


def first_stop(criterion: Any, records: Sequence[StepRecord]) -> int | None:
    """Step of the first record whose verdict says stop (criterion reset first)."""
    criterion.reset()
    for rec in records:
        if criterion.update(rec).stop:
            return rec.step
    return None
