"""slamstop.settings: declared field constraints, conversions, plain-data round trips."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Annotated, ClassVar, Literal

import pytest

from slamstop.errors import ConfigError
from slamstop.settings import Check, NonNegativeInt, Positive, Range, Section, field_docs


def _even(v: int) -> str | None:
    return None if v % 2 == 0 else "must be even"


@dataclass(frozen=True)
class Inner(Section):
    _section: ClassVar[str] = "inner"

    #: a speed (m/s)
    speed: Positive = 1.0
    count: Annotated[int, Range(ge=2, le=10), Check(_even)] = 4


@dataclass(frozen=True)
class Outer(Section):
    _section: ClassVar[str] = "outer"

    #: the mode,
    #: over two lines
    mode: Literal["a", "b"] = "a"
    pair: tuple[Positive, NonNegativeInt] = (1.0, 0)
    names: tuple[str, ...] = ()
    limit: Positive | None = None
    flag: bool = False
    inner: Inner = field(default_factory=Inner)


@pytest.mark.parametrize("kwargs, message", [
    ({"speed": 0}, "inner.speed must be a finite number > 0, got 0"),
    ({"speed": math.inf}, "inner.speed must be a finite number > 0, got inf"),
    ({"speed": math.nan}, "inner.speed must be a finite number > 0, got nan"),
    ({"speed": True}, "inner.speed must be a number, got True"),
    ({"speed": "1.0"}, "inner.speed must be a number, got '1.0'"),
    ({"count": 11}, r"inner.count must be an integer in \[2, 10\], got 11"),
    ({"count": 3}, "inner.count must be even"),
    ({"count": 4.0}, "inner.count must be an integer, got 4.0"),
])
def test_inner_errors_name_the_key_and_the_allowed_values(kwargs, message) -> None:
    with pytest.raises(ConfigError, match=f"^{message}$"):
        Inner(**kwargs)


@pytest.mark.parametrize("data, message", [
    ({"mode": "c"}, "outer.mode must be one of 'a', 'b', got 'c'"),
    ({"pair": [1.0]}, "outer.pair must be a list of 2 values, got 1"),
    ({"pair": [1.0, -1]}, r"outer.pair\[1\] must be an integer >= 0, got -1"),
    ({"pair": "ab"}, "outer.pair must be a list, got 'ab'"),
    ({"names": ["x", 3]}, r"outer.names\[1\] must be a string, got 3"),
    ({"limit": -2}, r"outer.limit must be a finite number > 0, got -2 \(or null\)"),
    ({"flag": "yes"}, "outer.flag must be true or false, got 'yes'"),
    ({"inner": {"sped": 2}}, "unknown key inner.sped; did you mean 'speed'?"),
    ({"inner": 3}, "inner must be a mapping of keys to values, got 3"),
    ({"modes": "a"}, "unknown key outer.modes; did you mean 'mode'?"),
])
def test_from_dict_errors(data, message) -> None:
    with pytest.raises(ConfigError, match=f"^{message}"):
        Outer.from_dict(data)


def test_conversions_and_round_trip() -> None:
    o = Outer.from_dict({"pair": [2, 3], "names": ["x"], "limit": 5, "inner": {"speed": 2}})
    assert o.pair == (2.0, 3) and isinstance(o.pair[0], float) and isinstance(o.limit, float)
    assert o.names == ("x",) and o.inner == Inner(speed=2.0)
    d = o.to_dict()
    assert d == {"mode": "a", "pair": [2.0, 3], "names": ["x"], "limit": 5.0, "flag": False,
                 "inner": {"speed": 2.0, "count": 4}}
    assert Outer.from_dict(d) == o and hash(Outer.from_dict(d)) == hash(o)
    assert Outer.from_dict(None) == Outer()
    # replace() checks like any construction; dataclasses.replace does too
    assert o.replace(mode="b").mode == "b"
    with pytest.raises(ConfigError, match=r"outer\.mode"):
        dataclasses.replace(o, mode="z")


def test_field_docs_come_from_the_comments() -> None:
    assert field_docs(Outer) == {"mode": "the mode, over two lines"}
    assert field_docs(Inner) == {"speed": "a speed (m/s)"}


def test_describe_of_ranges() -> None:
    assert Range(gt=0).describe() == "a finite number > 0"
    assert Range(ge=0, le=1).describe() == "a number in [0, 1]"
    assert Range(gt=0, lt=1).describe() == "a number in (0, 1)"
    assert Range(le=5, finite=False).describe() == "a number <= 5"
    assert Range(ge=1).describe(integer=True) == "an integer >= 1"
    assert Range(ge=0.5).accepts(0.5) and not Range(gt=0.5).accepts(0.5)
    assert not Range(le=5, finite=False).accepts(math.nan) and Range(le=5, finite=False).accepts(-math.inf)
