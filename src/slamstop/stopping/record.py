"""The step record: what an active-SLAM step (or a `slamstop slam` checkpoint) reports.

A :class:`StepRecord` is plain data. Its JSON form is one object per line of ``steps.jsonl``
with exactly the keys of :data:`REQUIRED_KEYS` plus, optionally, those of
:data:`OPTIONAL_KEYS`. Records written by ``slamstop slam`` have no ``frontiers`` /
``best_utility``; only simulated runs carry ``truth``.

The dataclass is the one declaration of the schema: the key lists, which keys are integers
and which are numbers, the checks of :meth:`StepRecord.__post_init__`, the reader
(:meth:`StepRecord.from_dict`) and the writer (:meth:`StepRecord.to_dict`) are all derived
from its fields (a field without a default is required, one with a default is optional).

Parsing lives here (:meth:`StepRecord.from_dict`), not in :mod:`slamstop.io.steplog`: the io
module reads and writes JSON Lines of plain dicts and never imports :mod:`slamstop.stopping`;
callers join the two with ``read_steps(path, StepRecord.from_dict)``, or, to check the order of
the records too, ``read_steps(path, OrderedRecords())``.

Values: ``time_s`` and ``distance_m`` are finite and >= 0, integers lie in [0, 2^63 - 1]; along
a run ``step`` increases strictly and ``time_s`` never decreases (:class:`OrderedRecords`, and
the :class:`~slamstop.stopping.Monitor`). Other numbers may be NaN or infinite here (a reader
accepts them); the criteria that use them refuse them.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..errors import FormatError

__all__ = ["StepRecord", "OrderedRecords", "REQUIRED_KEYS", "OPTIONAL_KEYS", "MAX_INT"]

#: The largest integer a record holds (int64, what numpy and the JSON writers of other tools keep).
MAX_INT = 2**63 - 1
#: Number keys that must be finite and >= 0.
_NON_NEGATIVE_KEYS = ("time_s", "distance_m")

def _type_name(value: object) -> str:
    return "null" if value is None else type(value).__name__


def _as_int(key: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise FormatError(f"key {key!r} must be an integer, got {_type_name(value)} {value!r}")
    number = int(value)
    if number < 0:
        raise FormatError(f"key {key!r} must be >= 0, got {number}")
    if number > MAX_INT:
        raise FormatError(f"key {key!r} is beyond the limit 2^63 - 1 (an integer of {len(str(number))} digits)")
    return number


def _as_float(key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise FormatError(f"key {key!r} must be a number, got {_type_name(value)} {value!r}")
    return float(value)


def _plain(value: Any) -> Any:
    """numpy scalars (and other numbers) as Python int/float so the truth is JSON data."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    return value


@dataclass(frozen=True)
class StepRecord:
    """The metrics of one active-SLAM step, as the stopping criteria see them.

    Attributes:
        step: step index (0-based, strictly increasing along a run).
        time_s: time since the start of the run (simulated or log time), seconds.
        distance_m: distance travelled since the start, metres.
        nodes: number of pose-graph nodes n.
        edges: number of pose-graph edges.
        loop_closures: number of loop-closure edges so far.
        optimizations: number of back-end optimisations so far.
        log_spanning_trees: log t(G), the log weighted number of spanning trees.
        d_opt: graph D-optimality U = (n t(G))^(1/n) (see DESIGN.md).
        known_area_m2: known (free + occupied) map area A, square metres.
        entropy: map entropy (in the unit of the map code; bits for slamstop.slam).
        frontiers: number of frontier clusters left (explorer logs only, else ``None``).
        best_utility: utility of the chosen candidate (explorer logs only, else ``None``).
        truth: ground-truth metrics (``coverage`` as a fraction in [0, 1], ``ate_rmse_m``,
            ...), only in simulation, else ``None``. Treat it as read-only.
    """

    step: int
    time_s: float
    distance_m: float
    nodes: int
    edges: int
    loop_closures: int
    optimizations: int
    log_spanning_trees: float
    d_opt: float
    known_area_m2: float
    entropy: float
    frontiers: int | None = None
    best_utility: float | None = None
    truth: dict[str, Any] | None = field(default=None, hash=False)

    def __post_init__(self) -> None:
        # Normalise and check every field, whoever built the record (numpy scalars become
        # Python numbers, so the record is always JSON data).
        for key in _INT_KEYS:
            value = getattr(self, key)
            if value is not None or key in REQUIRED_KEYS:
                object.__setattr__(self, key, _as_int(key, value))
        for key in _FLOAT_KEYS:
            value = getattr(self, key)
            if value is not None or key in REQUIRED_KEYS:
                object.__setattr__(self, key, _as_float(key, value))
        for key in _NON_NEGATIVE_KEYS:
            number = getattr(self, key)
            if not (math.isfinite(number) and number >= 0):
                raise FormatError(f"key {key!r} must be finite and >= 0, got {number!r}")
        truth = self.truth
        if truth is not None:
            if not isinstance(truth, Mapping):
                raise FormatError(f"key 'truth' must be an object, got {_type_name(truth)}")
            bad = [k for k in truth if not isinstance(k, str)]
            if bad:
                raise FormatError(f"key 'truth' has non-string keys {bad!r}")
            object.__setattr__(self, "truth", {k: _plain(v) for k, v in truth.items()})

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> StepRecord:
        """Build a record from its JSON object; extra keys are ignored.

        Optional keys may be absent or ``null``. Raises :class:`FormatError` naming the key
        that is missing or has the wrong type (the step-log reader adds file and line).
        """
        if not isinstance(data, Mapping):
            raise FormatError(f"a step record must be a JSON object, got {_type_name(data)}")
        missing = [k for k in REQUIRED_KEYS if k not in data]
        if missing:
            raise FormatError("step record lacks key(s) " + ", ".join(repr(k) for k in missing))
        values = {k: data[k] for k in REQUIRED_KEYS}
        for key in OPTIONAL_KEYS:
            values[key] = data.get(key)
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of this record; optional keys that are ``None`` are left out."""
        out: dict[str, Any] = {key: getattr(self, key) for key in REQUIRED_KEYS}
        for key in OPTIONAL_KEYS:
            value = getattr(self, key)
            if value is not None:
                out[key] = dict(value) if isinstance(value, Mapping) else value
        return out


class OrderedRecords:
    """A converter for :func:`slamstop.io.steplog.read_steps` that checks the run's order.

    ``read_steps(path, OrderedRecords())`` builds each record with :meth:`StepRecord.from_dict`
    and raises :class:`FormatError` (with the file and line, added by the reader) when a
    record's ``step`` does not increase or its ``time_s`` goes back.
    """

    def __init__(self) -> None:
        self.last: StepRecord | None = None

    def __call__(self, data: Mapping[str, Any]) -> StepRecord:
        record = StepRecord.from_dict(data)
        last = self.last
        if last is not None and record.step <= last.step:
            raise FormatError(f"step records out of order: step {record.step} after step {last.step}")
        if last is not None and record.time_s < last.time_s:
            raise FormatError(f"step {record.step}: time_s {record.time_s} goes back "
                              f"(previous step {last.step} at {last.time_s})")
        self.last = record
        return record


def _schema() -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """Required keys, optional keys, integer keys and number keys, from StepRecord's fields."""
    hints = typing.get_type_hints(StepRecord)
    fields = dataclasses.fields(StepRecord)
    required = tuple(f.name for f in fields if f.default is dataclasses.MISSING
                     and f.default_factory is dataclasses.MISSING)
    optional = tuple(f.name for f in fields if f.name not in required)

    def base(hint: Any) -> Any:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return args[0] if typing.get_origin(hint) in (typing.Union, types.UnionType) and len(args) == 1 else hint

    ints = tuple(f.name for f in fields if base(hints[f.name]) is int)
    floats = tuple(f.name for f in fields if base(hints[f.name]) is float)
    return required, optional, ints, floats


#: Keys every record has, in their canonical order; keys only some records have (explorer
#: logs; simulation); the integer and the number keys. All derived from StepRecord's fields.
REQUIRED_KEYS, OPTIONAL_KEYS, _INT_KEYS, _FLOAT_KEYS = _schema()
