"""The monitor: many criteria evaluated on one run, each latched at the first record it fired.

This is the paper's protocol ("different criteria are evaluated during the same exploration
run ... if any of them is met, results for that criterion are extracted. Then, the
exploration is resumed"): the run goes on until :attr:`Monitor.done` (all fired) or a hard
time limit the caller enforces.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError, FormatError
from .base import Criterion, Verdict
from .record import StepRecord
from .spec import format_criterion, parse_criterion

__all__ = ["Trigger", "Monitor", "replay"]


@dataclass(frozen=True)
class Trigger:
    """When one criterion first fired in a run (``step`` is ``None`` while it has not).

    Attributes:
        criterion: the spec the criterion was given by (its key in the monitor).
        step, time_s: step and time of the record at which it first fired.
        value, reason: the criterion's verdict at that record.
        snapshot: that record itself (all metrics at the trigger, truth included).
    """

    criterion: str
    step: int | None = None
    time_s: float | None = None
    value: float | None = None
    reason: str = ""
    snapshot: StepRecord | None = None

    @property
    def fired(self) -> bool:
        return self.step is not None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON data: criterion, step, time_s, value, reason and the snapshot's dict."""
        return {
            "criterion": self.criterion, "step": self.step, "time_s": self.time_s,
            "value": self.value, "reason": self.reason,
            "snapshot": None if self.snapshot is None else self.snapshot.to_dict(),
        }


class Monitor:
    """Evaluate several criteria on one run of records.

    Args:
        criteria: specs (``"gamma:threshold=2"``), criterion objects, or a mapping from a
            label to a criterion. Specs are kept as given as the labels; objects are labelled
            with their canonical spec. Labels must be unique.

    Each :meth:`update` feeds the record to every criterion that has not fired yet and returns
    the triggers that fired at this record. Records must come in strictly increasing step order.
    """

    def __init__(self, criteria: Sequence[str | Criterion] | Mapping[str, Criterion]) -> None:
        items: list[tuple[str, Criterion]] = []
        if isinstance(criteria, Mapping):
            items = [(str(k), v) for k, v in criteria.items()]
        else:
            if isinstance(criteria, str):
                criteria = [criteria]
            for c in criteria:
                if isinstance(c, str):
                    items.append((c.strip(), parse_criterion(c)))
                else:
                    items.append((format_criterion(c), c))
        if not items:
            raise ConfigError("a monitor needs at least one criterion")
        labels = [label for label, _ in items]
        dupes = sorted({label for label in labels if labels.count(label) > 1})
        if dupes:
            raise ConfigError(f"criterion given twice: {', '.join(dupes)}")
        self._criteria: dict[str, Criterion] = dict(items)
        self.reset()

    def reset(self) -> None:
        """Start a new run: reset every criterion and forget the triggers."""
        for criterion in self._criteria.values():
            criterion.reset()
        self._triggers: dict[str, Trigger] = {label: Trigger(label) for label in self._criteria}
        self._last: dict[str, Verdict] = {}
        self._last_record: StepRecord | None = None
        self.records_seen = 0

    @property
    def criteria(self) -> dict[str, Criterion]:
        """The criteria by label."""
        return dict(self._criteria)

    @property
    def requires_truth(self) -> bool:
        """True when some criterion needs ``record.truth``."""
        return any(c.requires_truth for c in self._criteria.values())

    def update(self, record: StepRecord) -> list[Trigger]:
        """Feed one record; return the triggers that fired at it (possibly none)."""
        last = self._last_record
        if last is not None and record.step <= last.step:
            raise FormatError(f"step records out of order: step {record.step} after step {last.step}")
        if last is not None and record.time_s < last.time_s:
            raise FormatError(f"step {record.step}: time_s {record.time_s} goes back "
                              f"(previous step {last.step} at {last.time_s})")
        self._last_record = record
        self.records_seen += 1
        fired: list[Trigger] = []
        for label, criterion in self._criteria.items():
            if self._triggers[label].fired:
                continue
            verdict = criterion.update(record)
            self._last[label] = verdict
            if verdict.stop:
                trigger = Trigger(label, record.step, record.time_s, verdict.value,
                                  verdict.reason, record)
                self._triggers[label] = trigger
                fired.append(trigger)
        return fired

    @property
    def done(self) -> bool:
        """True when every criterion has fired."""
        return all(t.fired for t in self._triggers.values())

    @property
    def triggers(self) -> list[Trigger]:
        """One trigger per criterion, in the order the criteria were given."""
        return list(self._triggers.values())

    def trigger(self, label: str) -> Trigger:
        """The trigger of one criterion, by label."""
        try:
            return self._triggers[label]
        except KeyError:
            raise ConfigError(f"no criterion {label!r} in this monitor") from None

    def last_verdicts(self) -> dict[str, Verdict]:
        """The latest verdict of each criterion that has seen a record."""
        return dict(self._last)


def replay(records: Iterable[StepRecord],
           criteria: Sequence[str | Criterion] | Mapping[str, Criterion]) -> list[Trigger]:
    """Run a :class:`Monitor` over a recorded run; one trigger per criterion, in order.

    Stops reading records once every criterion has fired.
    """
    monitor = Monitor(criteria)
    for record in records:
        monitor.update(record)
        if monitor.done:
            break
    return monitor.triggers
