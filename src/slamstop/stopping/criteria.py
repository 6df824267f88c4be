"""The built-in stopping criteria (see docs/stopping.md for the full description).

Every criterion is a pure function of the sequence of records it has been fed since the last
``reset()``: no clocks, no randomness, no I/O. Parameter names are those of the spec syntax
(``gamma:threshold=2,window=3``).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

from ..errors import ConfigError, FormatError
from .base import BaseCriterion, Param, Verdict
from .record import StepRecord

__all__ = [
    "Temporal", "Coverage", "Frontiers", "Entropy", "Gain", "Gamma", "DOpt", "Sigma",
    "percent_change", "GammaTerm", "gamma_series", "sigma_bound",
]


def percent_change(previous: float, current: float, what: str = "value",
                   step: int | None = None) -> float:
    """The percentage change ``100 (current - previous) / previous``.

    Conventions where the quotient is undefined: 0 when both values are 0, ``+inf`` when only
    the previous one is 0 (a change out of nothing is "large"). A negative or non-finite
    previous/current value is a malformed record: :class:`FormatError` naming key and step.
    """
    at = "" if step is None else f"step {step}: "
    for v in (previous, current):
        if not math.isfinite(v) or v < 0:
            raise FormatError(f"{at}{what} must be finite and >= 0 to take percent changes, got {v}")
    if previous == 0.0:
        return 0.0 if current == 0.0 else math.inf
    return 100.0 * (current - previous) / previous


@dataclass(frozen=True)
class GammaTerm:
    """The terms of the paper's criterion at one step k >= 1 (all in percent)."""

    step: int
    time_s: float
    delta_u: float
    delta_a: float

    @property
    def gamma(self) -> float:
        """Γ_k = ΔU_k + |ΔA_k|."""
        return self.delta_u + abs(self.delta_a)


def _gamma_term(prev: StepRecord, cur: StepRecord) -> GammaTerm:
    return GammaTerm(
        step=cur.step, time_s=cur.time_s,
        delta_u=percent_change(prev.d_opt, cur.d_opt, "d_opt", cur.step),
        delta_a=percent_change(prev.known_area_m2, cur.known_area_m2, "known_area_m2", cur.step),
    )


def gamma_series(records: Iterable[StepRecord]) -> list[GammaTerm]:
    """ΔU_k, ΔA_k (and Γ_k) for every record after the first, in order."""
    out: list[GammaTerm] = []
    prev: StepRecord | None = None
    for rec in records:
        if prev is not None:
            out.append(_gamma_term(prev, rec))
        prev = rec
    return out


def sigma_bound(d_opt: float) -> float:
    """σ_D = U^(-1/2), the equal-volume pose standard deviation implied by U (see :class:`Sigma`)."""
    if not math.isfinite(d_opt) or d_opt <= 0.0:
        return math.inf
    return 1.0 / math.sqrt(d_opt)


def _fmt(x: float) -> str:
    return f"{x:.4g}"


class Temporal(BaseCriterion):
    """Stop at the first record with ``time_s >= limit_s`` (the paper's 10 min budget)."""

    name = "temporal"
    PARAMS = (Param("limit_s", float, None, "time budget in seconds (> 0)"),)

    def __init__(self, limit_s: float) -> None:
        self._init_params(limit_s=limit_s)
        self._require(self.limit_s > 0, "limit_s", "> 0")

    @property
    def limit_s(self) -> float:
        return float(self._values["limit_s"])

    def reset(self) -> None:
        pass

    def update(self, record: StepRecord) -> Verdict:
        stop = record.time_s >= self.limit_s
        rel = ">=" if stop else "<"
        return Verdict(stop, record.time_s, f"time {_fmt(record.time_s)} s {rel} {_fmt(self.limit_s)} s")


class Coverage(BaseCriterion):
    """Stop at the first record whose true coverage ``truth['coverage'] >= fraction``.

    Needs ground truth (``requires_truth``): usable in simulation only. A record without
    ``truth`` or without a numeric ``truth['coverage']`` in [0, 1] raises :class:`ConfigError`.
    """

    name = "coverage"
    PARAMS = (Param("fraction", float, None, "covered fraction of the true free area, in (0, 1]"),)
    requires_truth = True

    def __init__(self, fraction: float) -> None:
        self._init_params(fraction=fraction)
        self._require(0.0 < self.fraction <= 1.0, "fraction", "in (0, 1] (0.9 means 90 %)")

    @property
    def fraction(self) -> float:
        return float(self._values["fraction"])

    def reset(self) -> None:
        pass

    def update(self, record: StepRecord) -> Verdict:
        if record.truth is None:
            raise ConfigError(
                f"coverage criterion needs ground truth, but step {record.step} has no 'truth' "
                "(only simulated runs have it; use it with `slamstop explore`, not on real logs)")
        value = record.truth.get("coverage")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"coverage criterion: step {record.step} has no numeric "
                              f"truth['coverage'] (got {value!r})")
        if not 0.0 <= value <= 1.0:
            raise ConfigError(f"coverage criterion: step {record.step}: truth['coverage'] = {value} "
                              "is not a fraction in [0, 1]")
        stop = value >= self.fraction
        rel = ">=" if stop else "<"
        return Verdict(stop, float(value), f"coverage {_fmt(100 * value)} % {rel} {_fmt(100 * self.fraction)} %")


class Frontiers(BaseCriterion):
    """Stop at the first record with no frontier left (``frontiers == 0``).

    Needs explorer records: a record without a ``frontiers`` count (e.g. from `slamstop slam`)
    raises :class:`ConfigError`.
    """

    name = "frontiers"

    def __init__(self) -> None:
        self._init_params()

    def reset(self) -> None:
        pass

    def update(self, record: StepRecord) -> Verdict:
        if record.frontiers is None:
            raise ConfigError(f"frontiers criterion needs a 'frontiers' count, but step {record.step} "
                              "has none (`slamstop slam` logs have no frontiers)")
        stop = record.frontiers == 0
        return Verdict(stop, float(record.frontiers), f"{record.frontiers} frontier(s) left")


class _StreakBelow(BaseCriterion):
    """Helper: count consecutive steps whose per-step signal is below a threshold."""

    def _init_streak(self) -> None:
        self._streak = 0

    def _advance(self, signal: float, threshold: float, window: int) -> bool:
        self._streak = self._streak + 1 if signal < threshold else 0
        return self._streak >= window


class Entropy(_StreakBelow):
    """Information-theoretic: stop when the map entropy has changed by less than ``threshold``
    per step for ``window`` consecutive steps.

    ``mode=change`` (default) thresholds ``|H_{k-1} - H_k|``; ``mode=reduction`` thresholds the
    signed reduction ``H_{k-1} - H_k``, for which entropy growth counts as below threshold.
    Use ``reduction`` only for maps of fixed extent: slamstop.slam's grid grows as scans
    arrive, and each new unknown cell adds one bit, so its entropy rises while the robot
    discovers new space (and moves either way when the map is rebuilt after an optimisation);
    ``change`` treats both as activity, as Γ treats |ΔA|. The threshold is in the unit of the
    records' ``entropy`` (bits for slamstop.slam); the first record has no change.
    """

    name = "entropy"
    PARAMS = (
        Param("threshold", float, None, "minimum entropy change per step (record's unit)"),
        Param("window", int, 3, "number of consecutive steps (>= 1)"),
        Param("mode", str, "change", "change: |H_{k-1} - H_k|; reduction: H_{k-1} - H_k",
              choices=("change", "reduction")),
    )

    def __init__(self, threshold: float, window: int = 3, mode: str = "change") -> None:
        self._init_params(threshold=threshold, window=window, mode=mode)
        self._require(self.window >= 1, "window", "an integer >= 1")
        self.reset()

    @property
    def threshold(self) -> float:
        return float(self._values["threshold"])

    @property
    def window(self) -> int:
        return int(self._values["window"])

    @property
    def mode(self) -> str:
        return str(self._values["mode"])

    def reset(self) -> None:
        self._prev: float | None = None
        self._init_streak()

    def update(self, record: StepRecord) -> Verdict:
        if not math.isfinite(record.entropy):
            raise FormatError(f"step {record.step}: entropy must be finite, got {record.entropy}")
        prev, self._prev = self._prev, record.entropy
        if prev is None:
            return Verdict(False, None, "first record: no entropy change yet")
        signal = prev - record.entropy
        what = "entropy reduction"
        if self.mode == "change":
            signal, what = abs(signal), "entropy change"
        stop = self._advance(signal, self.threshold, self.window)
        return Verdict(stop, signal, f"{what} {_fmt(signal)} "
                       f"{'<' if signal < self.threshold else '>='} {_fmt(self.threshold)}, "
                       f"{self._streak}/{self.window} consecutive step(s) below")


class Gain(BaseCriterion):
    """Stop when the best candidate's expected gain is below ``threshold``.

    ``mode=raw`` (default) thresholds the explorer's ``best_utility`` as it is;
    ``mode=relative`` thresholds the expected percent gain of U,
    ``100 (best_utility - d_opt) / d_opt``, which is meaningful when ``best_utility`` is the
    D-optimality of the best candidate's hypothetical graph. Needs explorer records: a record
    without ``best_utility`` raises :class:`ConfigError`.
    """

    name = "gain"
    PARAMS = (
        Param("threshold", float, None, "minimum expected gain"),
        Param("mode", str, "raw", "raw: best_utility; relative: percent gain over d_opt",
              choices=("raw", "relative")),
    )

    def __init__(self, threshold: float, mode: str = "raw") -> None:
        self._init_params(threshold=threshold, mode=mode)

    @property
    def threshold(self) -> float:
        return float(self._values["threshold"])

    @property
    def mode(self) -> str:
        return str(self._values["mode"])

    def reset(self) -> None:
        pass

    def update(self, record: StepRecord) -> Verdict:
        if record.best_utility is None:
            raise ConfigError(f"gain criterion needs 'best_utility', but step {record.step} has none "
                              "(`slamstop slam` logs have no candidates)")
        if self.mode == "raw":
            gain = record.best_utility
        else:
            if not math.isfinite(record.d_opt) or record.d_opt <= 0:
                raise FormatError(f"step {record.step}: d_opt must be > 0 for a relative gain, "
                                  f"got {record.d_opt}")
            gain = 100.0 * (record.best_utility - record.d_opt) / record.d_opt
        stop = gain < self.threshold
        return Verdict(stop, gain, f"expected gain {_fmt(gain)} {'<' if stop else '>='} "
                       f"{_fmt(self.threshold)}")


class Gamma(BaseCriterion):
    """The paper's criterion: Γ_k = ΔU_k + |ΔA_k| < Γ_th over a window of w steps.

    ΔU_k = 100 (U_k - U_{k-1}) / U_{k-1} from ``d_opt`` (signed: information loss counts
    against) and ΔA_k = 100 (A_k - A_{k-1}) / A_{k-1} from ``known_area_m2`` (absolute value:
    a map shrinking after a loop closure is a change, not a reason to stop). The first record
    has no Δ. ``mode=consecutive`` (the paper) fires at the record that completes the w-th
    consecutive step with Γ_k < Γ_th; ``mode=mean`` fires at the first record where the mean
    of the last w values of Γ is below Γ_th. See :func:`percent_change` for zero values.
    """

    name = "gamma"
    PARAMS = (
        Param("threshold", float, 2.0, "Γ_th in percent"),
        Param("window", int, 3, "w, number of steps (>= 1)"),
        Param("mode", str, "consecutive", "consecutive (the paper) or mean over the window",
              choices=("consecutive", "mean")),
    )

    def __init__(self, threshold: float = 2.0, window: int = 3, mode: str = "consecutive") -> None:
        self._init_params(threshold=threshold, window=window, mode=mode)
        self._require(self.window >= 1, "window", "an integer >= 1")
        self.reset()

    @property
    def threshold(self) -> float:
        return float(self._values["threshold"])

    @property
    def window(self) -> int:
        return int(self._values["window"])

    @property
    def mode(self) -> str:
        return str(self._values["mode"])

    def reset(self) -> None:
        self._prev: StepRecord | None = None
        self._streak = 0
        self._recent: deque[float] = deque(maxlen=self.window)

    def update(self, record: StepRecord) -> Verdict:
        prev, self._prev = self._prev, record
        if prev is None:
            return Verdict(False, None, "first record: no ΔU, ΔA yet")
        term = _gamma_term(prev, record)
        g = term.gamma
        terms = f"ΔU={_fmt(term.delta_u)} %, ΔA={_fmt(term.delta_a)} %"
        if self.mode == "consecutive":
            self._streak = self._streak + 1 if g < self.threshold else 0
            stop = self._streak >= self.window
            return Verdict(stop, g, f"Γ={_fmt(g)} % ({terms}) "
                           f"{'<' if g < self.threshold else '>='} {_fmt(self.threshold)} %, "
                           f"{self._streak}/{self.window} consecutive step(s) below")
        self._recent.append(g)
        if len(self._recent) < self.window:
            return Verdict(False, None, f"Γ={_fmt(g)} % ({terms}), "
                           f"{len(self._recent)}/{self.window} step(s) for the mean")
        mean = math.fsum(self._recent) / self.window
        stop = mean < self.threshold
        return Verdict(stop, mean, f"mean Γ over {self.window} step(s) = {_fmt(mean)} % "
                       f"{'<' if stop else '>='} {_fmt(self.threshold)} % (last {terms})")


class DOpt(BaseCriterion):
    """Raw optimality: stop at the first record with graph D-optimality ``d_opt >= target``."""

    name = "dopt"
    PARAMS = (Param("target", float, None, "D-optimality U to reach (> 0)"),)

    def __init__(self, target: float) -> None:
        self._init_params(target=target)
        self._require(self.target > 0, "target", "> 0")

    @property
    def target(self) -> float:
        return float(self._values["target"])

    def reset(self) -> None:
        pass

    def update(self, record: StepRecord) -> Verdict:
        stop = record.d_opt >= self.target
        return Verdict(stop, record.d_opt, f"D-opt {_fmt(record.d_opt)} "
                       f"{'>=' if stop else '<'} {_fmt(self.target)}")


class Sigma(BaseCriterion):
    """Stop when the pose standard deviation implied by U, σ_D = U^(-1/2), is <= ``target_m``.

    Derivation. Let Y be the anchored Fisher information of the trajectory (d = 3(n-1)
    coordinates) and Σ = Y^-1 the covariance of the estimate (Cramér-Rao / Laplace). The
    modern D-optimality is the geometric mean of the eigenvalues, D(Y) = det(Y)^(1/d), and
    since eig(Σ) = 1 / eig(Y), D(Σ) = 1 / D(Y). D(Σ) is the variance σ_D² of the isotropic
    Gaussian whose uncertainty ellipsoid has the same volume as Σ's (volume ∝ sqrt(det Σ) =
    σ_D^d). With the graph approximation U ≈ D(Y) (paper, eq. dopt_graph):

        σ_D = U^(-1/2).

    What it bounds: λ_min(Σ) <= σ_D² <= λ_max(Σ), and by the AM-GM inequality
    σ_D² = (Π λ_i)^(1/d) <= (Σ λ_i)/d = tr(Σ)/d. Hence the RMS standard deviation over all
    pose coordinates, sqrt(tr(Σ)/d), and the largest one, sqrt(λ_max(Σ)), are both *at
    least* U^(-1/2). So σ_D <= target_m is a necessary (not sufficient) condition for an RMS
    pose standard deviation <= target_m: while it fails, the poses are certainly not that
    accurate. x and y are in metres and θ in radians, so σ_D is in metres only when a radian
    of heading error is weighed like a metre; the bound inherits the accuracy of U ≈ D(Y).
    Equivalent to ``dopt:target=1/target_m**2``.
    """

    name = "sigma"
    PARAMS = (Param("target_m", float, None, "pose standard deviation to reach, metres (> 0)"),)

    def __init__(self, target_m: float) -> None:
        self._init_params(target_m=target_m)
        self._require(self.target_m > 0, "target_m", "> 0")

    @property
    def target_m(self) -> float:
        return float(self._values["target_m"])

    def reset(self) -> None:
        pass

    def update(self, record: StepRecord) -> Verdict:
        sigma = sigma_bound(record.d_opt)
        stop = sigma <= self.target_m
        return Verdict(stop, sigma, f"σ_D = U^-1/2 = {_fmt(sigma)} m "
                       f"{'<=' if stop else '>'} {_fmt(self.target_m)} m")
