"""The registry of criteria and the spec syntax ``name:param=value,...``.

Grammar (whitespace around tokens is ignored)::

    spec   := leaf | combo
    leaf   := NAME [":" param ("," param)*]
    param  := NAME "=" VALUE                 VALUE: any text without , ( ) =
    combo  := ("any" | "all") "(" spec ("," spec)* ")"

Inside ``any(...)`` a comma followed by ``NAME=`` continues the parameters of the current leaf,
any other comma starts the next criterion: ``any(gamma:threshold=2,window=3,temporal:limit_s=600)``.
Parameters left out take their defaults; :func:`format_criterion` writes every parameter, so
``parse_criterion(format_criterion(c)) == c``. Limits: ``any``/``all`` nest at most
:data:`MAX_NESTING` levels deep, a spec is at most :data:`MAX_SPEC_LENGTH` characters, integer
parameters lie within 2^63 - 1.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

from ..errors import ConfigError
from .base import BaseCriterion, Criterion, ParamValue
from .compose import AllOf, AnyOf, Composite
from .criteria import Coverage, DOpt, Entropy, Frontiers, Gain, Gamma, Sigma, Temporal
from .variants import GammaSmooth, GammaSpan

__all__ = ["REGISTRY", "COMBINATORS", "parse_criterion", "format_criterion", "criterion_names"]

#: Name -> class of every leaf criterion (explicit: no module scanning).
REGISTRY: dict[str, type[BaseCriterion]] = {
    "temporal": Temporal,
    "coverage": Coverage,
    "frontiers": Frontiers,
    "entropy": Entropy,
    "gain": Gain,
    "gamma": Gamma,
    "gamma_span": GammaSpan,
    "gamma_smooth": GammaSmooth,
    "dopt": DOpt,
    "sigma": Sigma,
}

#: Name -> class of the composition operators.
COMBINATORS: dict[str, type[Composite]] = {"any": AnyOf, "all": AllOf}

_NAME = re.compile(r"\s*([A-Za-z_][A-Za-z0-9_]*)\s*")
_PARAM_AHEAD = re.compile(r"\s*[A-Za-z_][A-Za-z0-9_]*\s*=")
_VALUE = re.compile(r"[^,()=]*")
#: Deepest nesting of any(...) / all(...) accepted.
MAX_NESTING = 32
#: Longest spec accepted (characters).
MAX_SPEC_LENGTH = 10_000


def criterion_names() -> list[str]:
    """All names the spec syntax knows, sorted."""
    return sorted([*REGISTRY, *COMBINATORS])


class _Parser:
    def __init__(self, text: str) -> None:
        self.text = text
        self.pos = 0
        self.depth = 0

    def error(self, what: str) -> ConfigError:
        return ConfigError(f"bad criterion spec {_shown(self.text)}: {what} (at character {self.pos + 1})")

    def peek(self) -> str:
        while self.pos < len(self.text) and self.text[self.pos].isspace():
            self.pos += 1
        return self.text[self.pos] if self.pos < len(self.text) else ""

    def expect(self, char: str) -> None:
        if self.peek() != char:
            found = self.peek() or "end of text"
            raise self.error(f"expected {char!r}, found {found!r}")
        self.pos += 1

    def name(self) -> str:
        m = _NAME.match(self.text, self.pos)
        if not m:
            raise self.error("expected a criterion or parameter name")
        self.pos = m.end()
        return m.group(1)

    def spec(self) -> Criterion:
        start = self.pos
        name = self.name()
        if name in COMBINATORS:
            if self.peek() != "(":
                raise self.error(f"{name} takes criteria in parentheses, e.g. {name}(gamma,temporal:limit_s=600)")
            self.pos += 1
            self.depth += 1
            if self.depth > MAX_NESTING:
                raise self.error(f"any(...) / all(...) nested deeper than the limit of {MAX_NESTING} levels")
            children = [self.spec()]
            while self.peek() == ",":
                self.pos += 1
                children.append(self.spec())
            self.expect(")")
            self.depth -= 1
            return COMBINATORS[name](*children)
        cls = REGISTRY.get(name)
        if cls is None:
            self.pos = start
            raise self.error(f"unknown criterion {_shown(name)}; known: {', '.join(criterion_names())}")
        raw: dict[str, str] = {}
        if self.peek() == ":":
            self.pos += 1
            while True:
                key = self.name()
                self.expect("=")
                m = _VALUE.match(self.text, self.pos)
                value = m.group(0).strip() if m else ""
                self.pos = m.end() if m else self.pos
                if not value:
                    raise self.error(f"{name}: parameter {key} has no value")
                if key in raw:
                    raise self.error(f"{name}: parameter {key} given twice")
                raw[key] = value
                if self.peek() == "," and _PARAM_AHEAD.match(self.text, self.pos + 1):
                    self.pos += 1
                    continue
                break
        elif self.peek() == "(":
            raise self.error(f"{name} is not a combinator (only {', '.join(COMBINATORS)} take parentheses)")
        try:
            return build_criterion(name, raw)
        except ConfigError as exc:
            raise ConfigError(f"bad criterion spec {_shown(self.text)}: {exc}") from None


def _shown(text: str, limit: int = 80) -> str:
    """``repr(text)`` cut for an error message."""
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f"… ({len(text)} characters)"


def build_criterion(name: str, params: Mapping[str, ParamValue]) -> BaseCriterion:
    """Instantiate leaf criterion ``name`` from parameter values (text or Python values)."""
    cls = REGISTRY.get(name)
    if cls is None:
        raise ConfigError(f"unknown criterion {name!r}; known: {', '.join(criterion_names())}")
    declared = {p.name: p for p in cls.PARAMS}
    unknown = [k for k in params if k not in declared]
    if unknown:
        allowed = ", ".join(declared) if declared else "none"
        raise ConfigError(f"{name}: unknown parameter {unknown[0]!r}; parameters: {allowed}")
    values = {k: p.coerce(name, params[k]) if k in params else p.default for k, p in declared.items()}
    return cls(**values)


def parse_criterion(text: str) -> Criterion:
    """Build a criterion from its spec, e.g. ``"gamma:threshold=2,window=3"``.

    Raises :class:`ConfigError` naming the problem: unknown criterion or parameter, a value of
    the wrong type, a value out of range (``gamma:window=0``), bad syntax.
    """
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(f"empty criterion spec {text!r}")
    if len(text) > MAX_SPEC_LENGTH:
        raise ConfigError(f"criterion spec of {len(text)} characters: beyond the limit of {MAX_SPEC_LENGTH}")
    parser = _Parser(text)
    criterion = parser.spec()
    if parser.peek() == ",":
        raise parser.error("unexpected ','; combine criteria with any(...) or all(...)")
    if parser.peek():
        raise parser.error(f"unexpected {parser.peek()!r}")
    return criterion


def _format_value(value: ParamValue) -> str:
    if isinstance(value, float):
        text = repr(value)
        return text[:-2] if text.endswith(".0") else text
    return str(value)


def format_criterion(criterion: Criterion) -> str:
    """The canonical spec of a criterion (every parameter written out)."""
    if isinstance(criterion, Composite):
        return f"{criterion.name}(" + ",".join(format_criterion(c) for c in criterion.children) + ")"
    params = criterion.params
    if not params:
        return criterion.name
    return criterion.name + ":" + ",".join(f"{k}={_format_value(v)}" for k, v in params.items())
