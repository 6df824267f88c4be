"""Registry and the spec syntax: parse/format round trips and clear errors."""

from __future__ import annotations

import pytest

from slamstop.errors import ConfigError
from slamstop.stopping import (
    COMBINATORS,
    REGISTRY,
    AllOf,
    AnyOf,
    Gamma,
    Temporal,
    build_criterion,
    criterion_names,
    format_criterion,
    parse_criterion,
)

# Non-default values for every parameter of every registered criterion.
SAMPLES: dict[str, dict[str, object]] = {
    "temporal": {"limit_s": 600.0},
    "coverage": {"fraction": 0.9},
    "frontiers": {},
    "entropy": {"threshold": 0.25, "window": 4, "mode": "reduction"},
    "gain": {"threshold": 1.5, "mode": "relative"},
    "gamma": {"threshold": 1.5, "window": 5, "mode": "mean"},
    "dopt": {"target": 3000.0},
    "sigma": {"target_m": 0.05},
    "gamma_span": {"threshold": 1.5, "span": 12.5, "unit": "distance"},
    "gamma_smooth": {"threshold": 2.5, "alpha": 0.25, "window": 3},
}


def test_every_registered_criterion_has_a_sample() -> None:
    assert set(SAMPLES) == set(REGISTRY)
    assert criterion_names() == sorted([*REGISTRY, "any", "all"])
    assert set(COMBINATORS) == {"any", "all"}


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_registry_round_trip(name: str) -> None:
    params = SAMPLES[name]
    c = REGISTRY[name](**params)
    assert c.name == name
    assert dict(c.params) == params
    spec = format_criterion(c)
    back = parse_criterion(spec)
    assert type(back) is REGISTRY[name]
    assert back == c and dict(back.params) == params
    assert format_criterion(back) == spec
    assert build_criterion(name, {k: str(v) for k, v in params.items()}) == c


def test_defaults_are_filled_in_and_written_out() -> None:
    c = parse_criterion("gamma")
    assert c == Gamma(threshold=2.0, window=3, mode="consecutive")
    assert format_criterion(c) == "gamma:threshold=2,window=3,mode=consecutive"
    assert parse_criterion(" gamma : threshold = 2.5 , window = 4 ") == Gamma(2.5, 4)
    assert format_criterion(parse_criterion("temporal:limit_s=1e-3")) == "temporal:limit_s=0.001"


def test_composite_specs() -> None:
    c = parse_criterion("any(gamma:threshold=2,window=3,temporal:limit_s=600)")
    assert isinstance(c, AnyOf)
    assert c.children == (Gamma(2, 3), Temporal(600))
    nested = "all(any(frontiers,coverage:fraction=0.9),sigma:target_m=0.05)"
    n = parse_criterion(nested)
    assert isinstance(n, AllOf) and isinstance(n.children[0], AnyOf)
    assert format_criterion(n) == nested
    assert n.requires_truth and not c.requires_truth
    assert parse_criterion(format_criterion(c)) == c


@pytest.mark.parametrize("spec, message", [
    ("", r"empty criterion spec"),
    ("   ", r"empty criterion spec"),
    ("gama", r"unknown criterion 'gama'; known: all, any, coverage"),
    ("any(gamma,foo:x=1)", r"unknown criterion 'foo'"),
    ("gamma:threshold", r"expected '=', found 'end of text'"),
    ("gamma:threshold=", r"parameter threshold has no value"),
    ("gamma:threshold=1,threshold=2", r"parameter threshold given twice"),
    ("gamma:threshold=2,temporal:limit_s=600", r"unexpected ','; combine criteria with any"),
    ("gamma(temporal:limit_s=1)", r"gamma is not a combinator"),
    ("any", r"any takes criteria in parentheses"),
    ("any()", r"expected a criterion or parameter name"),
    ("any(gamma", r"expected '\)', found 'end of text'"),
    ("any(gamma))", r"unexpected '\)'"),
    ("gamma:window=0", r"bad criterion spec 'gamma:window=0': gamma: parameter window must be an integer >= 1, got 0"),
    ("any(temporal:limit_s=600,gamma:window=0)", r"window must be an integer >= 1"),
    ("gamma:threshold=1=2", r"unexpected '='"),
])
def test_bad_specs(spec: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_criterion(spec)


def test_build_criterion_errors() -> None:
    with pytest.raises(ConfigError, match=r"unknown criterion 'nope'"):
        build_criterion("nope", {})
    with pytest.raises(ConfigError, match=r"temporal: unknown parameter 'limit'; parameters: limit_s"):
        build_criterion("temporal", {"limit": 3})
