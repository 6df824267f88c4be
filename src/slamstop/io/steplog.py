"""JSON Lines step logs (``steps.jsonl``): one JSON object per line, one line per step.

This module knows JSON Lines, not step records: it reads and writes plain dicts and never
imports :mod:`slamstop.stopping` (which in turn never imports io). Typed records come from
passing a converter, which is called on every object and whose errors are reported with the
file and line::

    from slamstop.io.steplog import read_steps
    from slamstop.stopping import StepRecord
    records = read_steps("run/steps.jsonl", StepRecord.from_dict)

Format rules: UTF-8; blank lines are skipped; every other line must be one JSON object.
The reader accepts the non-standard ``NaN``/``Infinity`` tokens some writers produce; the
writer produces strict JSON and refuses non-finite numbers. :class:`StepLogWriter` flushes
after every record, so an interrupted run keeps all the steps it finished.

Limits (a FormatError with the line): the file must be a regular file; a line longer than
:data:`MAX_LINE_BYTES`, JSON nested deeper than :data:`MAX_DEPTH` or an integer of more than
4300 digits (Python's own limit) is refused.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Protocol, TypeVar, overload

from ..errors import FormatError, SlamstopError
from .atomic import write_text_atomic
from .files import open_regular

__all__ = ["read_steps", "iter_steps", "write_steps", "StepLogWriter", "SupportsToDict", "MAX_LINE_BYTES",
           "MAX_DEPTH"]

#: Longest line read (bytes): a step record is a few hundred bytes.
MAX_LINE_BYTES = 1 << 20
#: Deepest nesting of JSON arrays and objects read in a line (a record nests 2 deep).
MAX_DEPTH = 64

T = TypeVar("T")
PathLike = str | os.PathLike[str]


class SupportsToDict(Protocol):
    """Anything with a ``to_dict()`` returning a JSON-able mapping (e.g. a StepRecord)."""

    def to_dict(self) -> Mapping[str, Any]: ...


def _convert_error(exc: SlamstopError) -> str:
    return exc.detail if isinstance(exc, FormatError) else str(exc)


def _depth(line: str) -> int:
    """The deepest nesting of brackets outside strings (checked before json.loads recurses)."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in line:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


@overload
def iter_steps(path: PathLike) -> Iterator[dict[str, Any]]: ...
@overload
def iter_steps(path: PathLike, convert: Callable[[dict[str, Any]], T]) -> Iterator[T]: ...
@overload
def iter_steps(path: PathLike, convert: Callable[[dict[str, Any]], Any] | None = None) -> Iterator[Any]: ...


def iter_steps(path: PathLike, convert: Callable[[dict[str, Any]], Any] | None = None) -> Iterator[Any]:
    """Yield the objects of a step log one by one (converted if ``convert`` is given).

    Raises :class:`FormatError` ``path:line: ...`` on an unreadable file, a line that is not a
    JSON object, or an error the converter raises (any :class:`SlamstopError`).
    """
    try:
        handle = open_regular(path)
    except FormatError as exc:
        detail = "No such file or directory" if exc.detail == "no such file" else exc.detail
        raise FormatError(f"cannot read step log: {detail}", path) from None
    with handle:
        lineno = 0
        while True:
            try:
                raw = handle.readline(MAX_LINE_BYTES + 1)
            except OSError as exc:
                raise FormatError(f"cannot read step log: {exc.strerror or exc}", path) from None
            if not raw:
                return
            lineno += 1
            if len(raw) > MAX_LINE_BYTES:
                raise FormatError(f"line longer than the limit of {MAX_LINE_BYTES} bytes", path, lineno)
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise FormatError("not UTF-8 text", path, lineno) from None
            if not line.strip():
                continue
            if line.count("[") + line.count("{") > MAX_DEPTH and _depth(line) > MAX_DEPTH:
                raise FormatError(f"JSON nested deeper than the limit of {MAX_DEPTH} levels", path, lineno)
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as exc:
                raise FormatError(f"invalid JSON: {exc.msg} (column {exc.colno})", path, lineno) from None
            except ValueError as exc:  # an integer beyond Python's 4300-digit conversion limit
                raise FormatError(f"invalid JSON: {str(exc).split(';')[0]}", path, lineno) from None
            except RecursionError:
                raise FormatError("JSON nested too deeply", path, lineno) from None
            if not isinstance(obj, dict):
                raise FormatError(f"expected a JSON object, got {type(obj).__name__}", path, lineno)
            if convert is None:
                yield obj
                continue
            try:
                item = convert(obj)
            except SlamstopError as exc:
                raise FormatError(_convert_error(exc), path, lineno) from None
            yield item


@overload
def read_steps(path: PathLike) -> list[dict[str, Any]]: ...
@overload
def read_steps(path: PathLike, convert: Callable[[dict[str, Any]], T]) -> list[T]: ...
@overload
def read_steps(path: PathLike, convert: Callable[[dict[str, Any]], Any] | None = None) -> list[Any]: ...


def read_steps(path: PathLike, convert: Callable[[dict[str, Any]], Any] | None = None) -> list[Any]:
    """All objects of a step log, as dicts or converted (``read_steps(p, StepRecord.from_dict)``)."""
    return list(iter_steps(path, convert))


def _to_line(record: Mapping[str, Any] | SupportsToDict) -> str:
    if isinstance(record, Mapping):
        data: Any = dict(record)
    elif callable(getattr(record, "to_dict", None)):
        data = record.to_dict()
    else:
        raise FormatError(f"cannot write {type(record).__name__} to a step log: "
                          "need a mapping or an object with to_dict()")
    try:
        return json.dumps(data, allow_nan=False, ensure_ascii=False, separators=(", ", ": ")) + "\n"
    except ValueError:
        step = data.get("step") if isinstance(data, Mapping) else None
        raise FormatError(f"step record {step!r} has a NaN or infinite value; "
                          "step logs are strict JSON") from None
    except TypeError as exc:
        raise FormatError(f"step record is not JSON data: {exc}") from None


class StepLogWriter:
    """Write a step log record by record, flushing after each one.

    Use as a context manager. ``append=True`` continues an existing log. A record that cannot
    be serialised raises :class:`FormatError` before anything of it is written.
    """

    def __init__(self, path: PathLike, *, append: bool = False) -> None:
        self.path = Path(path)
        try:
            self._handle: IO[str] | None = open(  # noqa: SIM115 (the writer owns it; close() / __exit__)
                self.path, "a" if append else "w", encoding="utf-8")
        except OSError as exc:
            raise FormatError(f"cannot write step log: {exc.strerror or exc}", self.path) from None
        self.count = 0

    def write(self, record: Mapping[str, Any] | SupportsToDict) -> None:
        """Append one record (a mapping or an object with ``to_dict()``) and flush."""
        if self._handle is None:
            raise FormatError("step log is closed", self.path)
        try:
            line = _to_line(record)
        except FormatError as exc:
            raise FormatError(exc.detail, self.path) from None
        self._handle.write(line)
        self._handle.flush()
        self.count += 1

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def __enter__(self) -> StepLogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def write_steps(path: PathLike, records: Iterable[Mapping[str, Any] | SupportsToDict]) -> None:
    """Write a whole step log at once, atomically: on any error no file is left behind."""
    path = Path(path)
    lines: list[str] = []
    for record in records:
        try:
            lines.append(_to_line(record))
        except FormatError as exc:
            raise FormatError(exc.detail, path) from None
    try:
        write_text_atomic(path, "".join(lines))
    except OSError as exc:
        raise FormatError(f"cannot write step log: {exc.strerror or exc}", path) from None
    except SlamstopError as exc:  # no temporary file beside it (atomic_path says why, after the path)
        raise FormatError(f"cannot write step log: {str(exc).rsplit(': ', 1)[-1]}", path) from None
