"""Configuration sections: frozen dataclasses whose fields declare their own constraints.

Every section of :class:`slamstop.config.RunConfig` (``sim``, ``slam``, ``explore``,
``stopping``, ``bench``) is a frozen dataclass deriving from :class:`Section`. A field's
type says what it holds and an ``Annotated`` marker says what values it may take::

    @dataclass(frozen=True)
    class ExampleConfig(Section):
        _section: ClassVar[str] = "example"
        #: speed limit (m/s)
        max_v: Positive = 0.2
        #: a fraction
        share: Annotated[float, Range(ge=0, le=1)] = 0.5
        mode: Literal["a", "b"] = "a"

Construction checks every field (whoever builds the section: the core, a test, a YAML file)
and raises :class:`~slamstop.errors.ConfigError` naming the key path and the allowed values,
e.g. ``explore.max_v must be > 0, got -1``. Integers given for float fields become floats,
lists given for tuple fields become tuples; nothing else is converted (no strings as numbers,
no booleans as numbers). :meth:`Section.from_dict` builds a section from plain data and
refuses unknown keys; :meth:`Section.to_dict` gives plain data back (YAML/JSON-able), and
``from_dict(to_dict())`` is the identity.

This module knows nothing of the project's algorithms: it imports only :mod:`slamstop.errors`.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import numbers
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal, TypeVar, Union

from .errors import ConfigError

__all__ = [
    "Range", "Check", "Section", "Positive", "NonNegative", "Fraction", "OpenFraction", "PositiveInt",
    "NonNegativeInt", "Seconds", "describe_value", "field_docs", "unknown_key_message",
]

S = TypeVar("S", bound="Section")


@dataclass(frozen=True)
class Range:
    """Bounds of a number: ``gt``/``ge`` below, ``lt``/``le`` above; ``finite`` (default) also
    refuses inf and NaN."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    finite: bool = True

    def accepts(self, value: float) -> bool:
        if math.isnan(value):
            return False
        if self.finite and not math.isfinite(value):
            return False
        return not ((self.gt is not None and not value > self.gt) or (self.ge is not None and not value >= self.ge)
                    or (self.lt is not None and not value < self.lt) or (self.le is not None and not value <= self.le))

    def describe(self, integer: bool = False) -> str:
        """``"a finite number > 0"``, ``"an integer >= 1"``, ``"a number in [0, 1]"``..."""
        lo = (f"({_num(self.gt)}" if self.gt is not None else f"[{_num(self.ge)}" if self.ge is not None else None)
        hi = (f"{_num(self.lt)})" if self.lt is not None else f"{_num(self.le)}]" if self.le is not None else None)
        if lo is not None and hi is not None:
            bound = f" in {lo}, {hi}"
        elif lo is not None:
            bound = (" > " if lo[0] == "(" else " >= ") + lo[1:]
        elif hi is not None:
            bound = (" < " if hi[-1] == ")" else " <= ") + hi[:-1]
        else:
            bound = ""
        if integer:
            return "an integer" + bound
        one_sided = lo is None or hi is None
        return ("a finite number" if self.finite and one_sided else "a number") + bound


@dataclass(frozen=True)
class Check:
    """A custom check of a field's (already typed) value: ``func(value)`` returns an error
    message (without the key path) or ``None``."""

    func: Callable[[Any], str | None]


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(float(x))


#: common constrained types
Positive = Annotated[float, Range(gt=0)]
NonNegative = Annotated[float, Range(ge=0)]
Fraction = Annotated[float, Range(ge=0, le=1)]
OpenFraction = Annotated[float, Range(gt=0, lt=1)]
PositiveInt = Annotated[int, Range(ge=1)]
NonNegativeInt = Annotated[int, Range(ge=0)]
Seconds = Annotated[float, Range(gt=0)]


def describe_value(value: object) -> str:
    """A short form of ``value`` for messages (type name for containers)."""
    if value is None:
        return "null"
    if isinstance(value, (bool, numbers.Number, str)):
        text = repr(value)
        return text if len(text) <= 60 else text[:57] + "..."
    return f"a {type(value).__name__}"


class Section:
    """Base of the configuration sections (frozen dataclasses; see the module docstring).

    Subclasses set ``_section`` (their key in :class:`slamstop.config.RunConfig`, used as the
    prefix of error messages).
    """

    _section: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for f, hint in _hints(type(self)).items():
            value = _check(getattr(self, f), hint, f"{self._prefix()}{f}")
            object.__setattr__(self, f, value)
        self.validate()

    def validate(self) -> None:
        """Cross-field checks of a section (override; raise :class:`ConfigError`)."""

    @classmethod
    def _prefix(cls) -> str:
        return f"{cls._section}." if cls._section else ""

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(_hints(cls))

    @classmethod
    def from_dict(cls: type[S], data: Mapping[str, Any] | None) -> S:
        """Build the section from plain data; missing keys take their defaults.

        Raises:
            ConfigError: not a mapping, an unknown key (with the nearest known one), or a
                bad value (key path and allowed values).
        """
        name = cls._section or cls.__name__
        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            raise ConfigError(f"{name} must be a mapping of keys to values, got {describe_value(data)}")
        known = cls.field_names()
        for key in data:
            if not isinstance(key, str) or key not in known:
                raise ConfigError(unknown_key_message(f"{cls._prefix()}{key}", str(key), known))
        hints = _hints(cls)
        values: dict[str, Any] = {}
        for key, value in data.items():
            sub = _section_type(hints[key])
            values[key] = sub.from_dict(value) if sub is not None and not isinstance(value, sub) else value
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (tuples as lists, nested sections as dicts), in field order."""
        return {f: _plain(getattr(self, f)) for f in _hints(type(self))}

    def replace(self: S, **changes: Any) -> S:
        """A copy with some fields changed (checked like any construction)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]  # subclasses are dataclasses


def unknown_key_message(path: str, key: str, known: tuple[str, ...]) -> str:
    near = difflib.get_close_matches(key, known, n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return f"unknown key {path}{hint} (`slamstop config dump` lists every key)"


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    """Field name -> resolved type hint (with ``Annotated`` extras), cached per class."""
    if cls not in _HINTS:
        all_hints = typing.get_type_hints(cls, include_extras=True)
        _HINTS[cls] = {f.name: all_hints[f.name] for f in dataclasses.fields(cls)}
    return _HINTS[cls]


def _section_type(hint: Any) -> type[Section] | None:
    base, _ = _unwrap(hint)
    return base if isinstance(base, type) and issubclass(base, Section) else None


def _unwrap(hint: Any) -> tuple[Any, list[Any]]:
    """``Annotated[T, m1, m2]`` -> ``(T, [m1, m2])``."""
    if typing.get_origin(hint) is Annotated:
        args = typing.get_args(hint)
        return args[0], list(args[1:])
    return hint, []


def _plain(value: Any) -> Any:
    if isinstance(value, Section):
        return value.to_dict()
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def _check(value: Any, hint: Any, path: str) -> Any:
    """``value`` checked against ``hint`` (converted where allowed); raises ConfigError."""
    base, marks = _unwrap(hint)
    origin = typing.get_origin(base)
    if origin in (Union, types.UnionType):
        options = typing.get_args(base)
        if value is None and type(None) in options:
            return None
        rest = [o for o in options if o is not type(None)]
        if len(rest) != 1:
            raise TypeError(f"{path}: only X | None unions are supported")
        try:
            out = _check(value, rest[0], path)
        except ConfigError as exc:
            if type(None) not in options:
                raise
            raise ConfigError(f"{exc} (or null)") from None
    elif origin is Literal:
        allowed = typing.get_args(base)
        if value not in allowed or isinstance(value, bool) != any(isinstance(a, bool) for a in allowed):
            raise ConfigError(f"{path} must be one of {', '.join(repr(a) for a in allowed)}, "
                              f"got {describe_value(value)}")
        out = value
    elif origin is tuple:
        out = _check_tuple(value, typing.get_args(base), path)
    elif base is float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ConfigError(f"{path} must be a number, got {describe_value(value)}")
        out = float(value)
    elif base is int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ConfigError(f"{path} must be an integer, got {describe_value(value)}")
        out = int(value)
    elif base is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path} must be true or false, got {describe_value(value)}")
        out = value
    elif base is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path} must be a string, got {describe_value(value)}")
        out = value
    elif isinstance(base, type) and issubclass(base, Section):
        if isinstance(value, Mapping):
            return base.from_dict(value)
        if not isinstance(value, base):
            raise ConfigError(f"{path} must be a mapping ({base.__name__}), got {describe_value(value)}")
        return value
    else:
        raise TypeError(f"{path}: unsupported field type {base!r}")
    for mark in marks:
        if isinstance(mark, Range) and not mark.accepts(out):
            raise ConfigError(f"{path} must be {mark.describe(integer=base is int)}, got {describe_value(value)}")
        if isinstance(mark, Check):
            problem = mark.func(out)
            if problem is not None:
                raise ConfigError(f"{path} {problem}")
    return out


def _check_tuple(value: Any, args: tuple[Any, ...], path: str) -> tuple[Any, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
        raise ConfigError(f"{path} must be a list, got {describe_value(value)}")
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(_check(v, args[0], f"{path}[{k}]") for k, v in enumerate(value))
    if len(value) != len(args):
        raise ConfigError(f"{path} must be a list of {len(args)} values, got {len(value)}")
    return tuple(_check(v, a, f"{path}[{k}]") for k, (v, a) in enumerate(zip(value, args, strict=True)))


def field_docs(cls: type) -> dict[str, str]:
    """The ``#:`` comment block written above each field in the class's source (a field that
    shares the block of the one before it gets none). Empty if the source is unavailable."""
    return dict(_field_docs(cls))  # a copy: the cached one is shared


@functools.cache
def _field_docs(cls: type) -> dict[str, str]:
    # cached per class: reading and parsing the source was most of `dump_config`'s time
    import inspect

    try:
        lines = inspect.getsource(cls).splitlines()
    except (OSError, TypeError):
        return {}
    names = {f.name for f in dataclasses.fields(cls)}
    docs: dict[str, str] = {}
    block: list[str] = []
    for line in lines:
        text = line.strip()
        if text.startswith("#:"):
            block.append(text[2:].strip())
            continue
        name = text.split(":", 1)[0].strip() if ":" in text else ""
        if name in names and block:
            docs[name] = " ".join(block)
        block = []
    return docs
