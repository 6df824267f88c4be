"""slamstop.stopping: when to stop (see DESIGN.md and docs/stopping.md).

Plain data in, verdicts out: this package imports only itself, the standard library and
:mod:`slamstop.errors`, so the same criteria run online, on a replayed ``steps.jsonl`` and
inside a ROS node.
"""

from .base import BaseCriterion, Criterion, Param, ParamValue, Verdict
from .compose import AllOf, AnyOf, Composite
from .criteria import (
    Coverage,
    DOpt,
    Entropy,
    Frontiers,
    Gain,
    Gamma,
    GammaTerm,
    Sigma,
    Temporal,
    gamma_series,
    percent_change,
    sigma_bound,
)
from .monitor import Monitor, Trigger, replay
from .record import OPTIONAL_KEYS, REQUIRED_KEYS, OrderedRecords, StepRecord
from .spec import COMBINATORS, REGISTRY, build_criterion, criterion_names, format_criterion, parse_criterion
from .variants import GammaSmooth, GammaSpan

__all__ = [
    "StepRecord", "OrderedRecords", "REQUIRED_KEYS", "OPTIONAL_KEYS",
    "Verdict", "Criterion", "Param", "ParamValue", "BaseCriterion",
    "Temporal", "Coverage", "Frontiers", "Entropy", "Gain", "Gamma", "DOpt", "Sigma",
    "GammaSpan", "GammaSmooth",
    "AnyOf", "AllOf", "Composite",
    "GammaTerm", "gamma_series", "percent_change", "sigma_bound",
    "REGISTRY", "COMBINATORS", "parse_criterion", "format_criterion", "build_criterion",
    "criterion_names",
    "Monitor", "Trigger", "replay",
]
