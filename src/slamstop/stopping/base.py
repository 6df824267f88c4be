"""The criterion protocol, its verdict, and the declared parameters criteria are built from.

Life cycle of a criterion (the shape of evo's metrics): construct it with its parameters, call
:meth:`Criterion.update` once per :class:`~slamstop.stopping.StepRecord` in step order (each
call returns a :class:`Verdict` for the run so far), and :meth:`Criterion.reset` before reusing
it on another run. A verdict says whether the stopping condition *holds at this record*; the
:class:`~slamstop.stopping.Monitor` latches the first record at which it held.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar, Protocol, TypeAlias, runtime_checkable

from ..errors import ConfigError
from .record import StepRecord

__all__ = ["Verdict", "Criterion", "Param", "ParamValue", "BaseCriterion"]

#: The type of a criterion parameter value.
ParamValue: TypeAlias = int | float | str
#: The largest |value| of an integer parameter (int64).
MAX_INT_PARAM = 2**63 - 1


@dataclass(frozen=True)
class Verdict:
    """The answer of a criterion after one record.

    Attributes:
        stop: the stopping condition holds at this record.
        value: the signal the criterion thresholds (Γ_k, time, coverage, ...), or ``None``
            where it is not defined yet (e.g. the first record of a Δ-based criterion).
        reason: one human-readable line explaining the verdict.
    """

    stop: bool
    value: float | None
    reason: str


@runtime_checkable
class Criterion(Protocol):
    """What the monitor, the spec syntax and the explorer need from a stopping criterion."""

    @property
    def name(self) -> str:
        """Registry name, e.g. ``"gamma"``."""
        ...

    @property
    def params(self) -> Mapping[str, ParamValue]:
        """Parameter values by name, in declaration order."""
        ...

    @property
    def requires_truth(self) -> bool:
        """True when the criterion reads ``record.truth`` (usable in simulation only)."""
        ...

    def update(self, record: StepRecord) -> Verdict:
        """Consume the next record of the run and say whether to stop now."""
        ...

    def reset(self) -> None:
        """Forget all records seen (start a new run)."""
        ...


@dataclass(frozen=True)
class Param:
    """A declared criterion parameter: its name, type, default (``None`` = required), doc."""

    name: str
    kind: type
    default: ParamValue | None
    doc: str
    choices: tuple[str, ...] = ()

    def coerce(self, criterion: str, value: object) -> ParamValue:
        """Check and convert a Python value (or the text of a spec) to this parameter's type."""
        where = f"{criterion}: parameter {self.name}"
        if self.kind is str:
            if not isinstance(value, str):
                raise ConfigError(f"{where} must be a string, got {value!r}")
            text = value.strip()
            if self.choices and text not in self.choices:
                raise ConfigError(f"{where} must be one of {', '.join(self.choices)}; got {text!r}")
            return text
        if isinstance(value, bool):
            kind = "an integer" if self.kind is int else "a number"
            raise ConfigError(f"{where} must be {kind}, got {value!r}")
        if self.kind is int:
            if isinstance(value, str):
                text = value.strip()
                if len(text) > 20 and text.lstrip("+-").isdigit():  # beyond int64 (and int()'s 4300 digits)
                    raise ConfigError(f"{where} is beyond the limit |value| <= 2^63 - 1, got {_short(text)}")
                try:
                    integer = int(text)
                except ValueError:
                    raise ConfigError(f"{where} must be an integer, got {_short(value)}") from None
            elif isinstance(value, numbers.Integral):
                integer = int(value)
            else:
                raise ConfigError(f"{where} must be an integer, got {_short(value)}")
            if abs(integer) > MAX_INT_PARAM:
                raise ConfigError(f"{where} is beyond the limit |value| <= 2^63 - 1, got {_short(integer)}")
            return integer
        # float
        if isinstance(value, str):
            try:
                number = float(value.strip())
            except ValueError:
                raise ConfigError(f"{where} must be a number, got {_short(value)}") from None
        elif isinstance(value, numbers.Real):
            try:
                number = float(value)
            except OverflowError:  # an int beyond the float range
                raise ConfigError(f"{where} must be finite, got {_short(value)}") from None
        else:
            raise ConfigError(f"{where} must be a number, got {_short(value)}")
        if not math.isfinite(number):
            raise ConfigError(f"{where} must be finite, got {_short(value)}")
        return number


def _short(value: object, limit: int = 40) -> str:
    """``repr(value)`` cut for an error message."""
    if isinstance(value, int) and value.bit_length() >= 128:
        return f"an integer of {value.bit_length()} bits"
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + f"… ({len(text)} characters)"


class BaseCriterion:
    """Shared plumbing of the built-in criteria: declared parameters and their checks.

    Subclasses set ``name``, ``PARAMS`` (and ``requires_truth`` if they read the truth), call
    :meth:`_init_params` in ``__init__`` and implement ``update`` and ``reset``.
    """

    name: ClassVar[str] = ""
    PARAMS: ClassVar[tuple[Param, ...]] = ()
    requires_truth: ClassVar[bool] = False

    def _init_params(self, **values: object) -> None:
        self._values: dict[str, ParamValue] = {}
        for param in self.PARAMS:
            value = values[param.name]
            if value is None:
                raise ConfigError(f"{self.name}: missing parameter {param.name} ({param.doc})")
            self._values[param.name] = param.coerce(self.name, value)

    @property
    def params(self) -> dict[str, ParamValue]:
        return dict(self._values)

    def _require(self, ok: bool, param: str, rule: str) -> None:
        if not ok:
            value = self._values[param]
            raise ConfigError(f"{self.name}: parameter {param} must be {rule}, got {value!r}")

    def update(self, record: StepRecord) -> Verdict:  # pragma: no cover - abstract
        raise NotImplementedError

    def reset(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self) or not isinstance(other, BaseCriterion):
            return NotImplemented
        return self.params == other.params

    def __hash__(self) -> int:
        return hash((type(self), tuple(self.params.items())))
