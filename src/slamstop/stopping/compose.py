"""Composition of criteria: ``any(...)`` and ``all(...)``.

A composite feeds every record to every child (no short-circuit, so stateful children such as
``gamma`` never miss a step) and combines the children's verdicts *at the same record*:
``any`` holds when at least one child holds now, ``all`` when every child holds now. For
example ``all(gamma,temporal:limit_s=300)`` is "Γ has been low for w steps and at least
300 s have passed".
"""

from __future__ import annotations

from collections.abc import Sequence

from ..errors import ConfigError
from .base import Criterion, ParamValue, Verdict
from .record import StepRecord

__all__ = ["Composite", "AnyOf", "AllOf"]


class Composite:
    """Base of :class:`AnyOf` and :class:`AllOf`: a criterion made of child criteria."""

    name = ""

    def __init__(self, *children: Criterion) -> None:
        if not children:
            raise ConfigError(f"{self.name}(...) needs at least one criterion")
        for child in children:
            if not isinstance(child, Criterion):
                raise ConfigError(f"{self.name}(...): {child!r} is not a criterion")
        self.children: tuple[Criterion, ...] = tuple(children)

    @property
    def params(self) -> dict[str, ParamValue]:
        return {}

    @property
    def requires_truth(self) -> bool:
        return any(child.requires_truth for child in self.children)

    def reset(self) -> None:
        for child in self.children:
            child.reset()

    def _combine(self, flags: Sequence[bool]) -> bool:  # pragma: no cover - abstract
        raise NotImplementedError

    def update(self, record: StepRecord) -> Verdict:
        verdicts = [child.update(record) for child in self.children]
        flags = [v.stop for v in verdicts]
        stop = self._combine(flags)
        held = [f"{c.name}: {v.reason}" for c, v in zip(self.children, verdicts, strict=True) if v.stop]
        reason = (f"{sum(flags)}/{len(flags)} criteria hold"
                  + (" (" + "; ".join(held) + ")" if held else ""))
        return Verdict(stop, float(sum(flags)), reason)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(repr(c) for c in self.children)})"

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self) or not isinstance(other, Composite):
            return NotImplemented
        return self.children == other.children

    def __hash__(self) -> int:
        return hash((type(self), self.children))


class AnyOf(Composite):
    """Holds when at least one child criterion holds at the current record."""

    name = "any"

    def _combine(self, flags: Sequence[bool]) -> bool:
        return any(flags)


class AllOf(Composite):
    """Holds when every child criterion holds at the current record."""

    name = "all"

    def _combine(self, flags: Sequence[bool]) -> bool:
        return all(flags)
