"""Variants of the paper's Γ criterion (docs/stopping.md, judged in docs/study.md).

The paper counts its window in steps, and a step is one goal reached: a short hop near the
robot and a long drive across the building both count as one. These variants keep
Γ_k = ΔU_k + |ΔA_k| (the same terms as :class:`~slamstop.stopping.Gamma`) and change how the
evidence is gathered:

* :class:`GammaSpan` (``gamma_span``): Γ_k < Γ_th for every step of the last ``span`` seconds
  (``unit=time``) or metres travelled (``unit=distance``), i.e. the window is measured in
  robot time or travel instead of steps;
* :class:`GammaSmooth` (``gamma_smooth``): exponentially smoothed ΔU and ΔA (weight ``alpha``
  on the newest step), so one noisy step (a loop closure that shrinks the map, a U jump) does
  not reset or complete the streak on its own; fires when the smoothed Γ is below Γ_th for
  ``window`` consecutive steps.

Like every criterion they are pure functions of the records fed since ``reset()``.
"""

from __future__ import annotations

import math

from .base import BaseCriterion, Param, Verdict
from .criteria import _fmt, _gamma_term
from .record import StepRecord

__all__ = ["GammaSpan", "GammaSmooth"]


class GammaSpan(BaseCriterion):
    """Γ_k < Γ_th for every step within the last ``span`` s (or m) of the run.

    The streak starts at the record *before* its first step below the threshold (the step's
    Δ compares the two), and the criterion fires at the first record at which the streak
    covers at least ``span`` of time (``unit=time``, from ``time_s``) or of travel
    (``unit=distance``, from ``distance_m``). A step with Γ_k ≥ Γ_th restarts it.
    """

    name = "gamma_span"
    PARAMS = (
        Param("threshold", float, 2.0, "Γ_th in percent"),
        Param("span", float, 60.0, "window length in s (unit=time) or m (unit=distance), > 0"),
        Param("unit", str, "time", "time or distance", choices=("time", "distance")),
    )

    def __init__(self, threshold: float = 2.0, span: float = 60.0, unit: str = "time") -> None:
        self._init_params(threshold=threshold, span=span, unit=unit)
        self._require(self.span > 0, "span", "> 0")
        self.reset()

    @property
    def threshold(self) -> float:
        return float(self._values["threshold"])

    @property
    def span(self) -> float:
        return float(self._values["span"])

    @property
    def unit(self) -> str:
        return str(self._values["unit"])

    def _at(self, record: StepRecord) -> float:
        return record.time_s if self.unit == "time" else record.distance_m

    def reset(self) -> None:
        self._prev: StepRecord | None = None
        self._start: float | None = None   # time/distance where the current streak began

    def update(self, record: StepRecord) -> Verdict:
        prev, self._prev = self._prev, record
        if prev is None:
            return Verdict(False, None, "first record: no ΔU, ΔA yet")
        g = _gamma_term(prev, record).gamma
        if g >= self.threshold:
            self._start = None
            return Verdict(False, g, f"Γ={_fmt(g)} % >= {_fmt(self.threshold)} %: streak restarts")
        if self._start is None:
            self._start = self._at(prev)
        covered = self._at(record) - self._start
        unit = "s" if self.unit == "time" else "m"
        stop = covered >= self.span
        return Verdict(stop, g, f"Γ={_fmt(g)} % < {_fmt(self.threshold)} % for {_fmt(covered)} {unit} "
                       f"({'>=' if stop else '<'} {_fmt(self.span)} {unit})")


class GammaSmooth(BaseCriterion):
    """Smoothed Γ: S_U,k = α ΔU_k + (1 − α) S_U,k−1 (likewise S_A from ΔA, started at the
    first Δ), Γ̃_k = S_U,k + |S_A,k|; fires when Γ̃_k < Γ_th for ``window`` consecutive steps.

    With ``alpha=1`` it is exactly the paper's Γ with the same window. A step with an infinite
    Δ (U or A was 0 before it) counts as large and restarts the smoothing.
    """

    name = "gamma_smooth"
    PARAMS = (
        Param("threshold", float, 2.0, "Γ_th in percent"),
        Param("alpha", float, 0.5, "weight of the newest step, in (0, 1]"),
        Param("window", int, 2, "consecutive steps with the smoothed Γ below Γ_th (>= 1)"),
    )

    def __init__(self, threshold: float = 2.0, alpha: float = 0.5, window: int = 2) -> None:
        self._init_params(threshold=threshold, alpha=alpha, window=window)
        self._require(0.0 < self.alpha <= 1.0, "alpha", "in (0, 1]")
        self._require(self.window >= 1, "window", "an integer >= 1")
        self.reset()

    @property
    def threshold(self) -> float:
        return float(self._values["threshold"])

    @property
    def alpha(self) -> float:
        return float(self._values["alpha"])

    @property
    def window(self) -> int:
        return int(self._values["window"])

    def reset(self) -> None:
        self._prev: StepRecord | None = None
        self._su: float | None = None
        self._sa: float | None = None
        self._streak = 0

    def update(self, record: StepRecord) -> Verdict:
        prev, self._prev = self._prev, record
        if prev is None:
            return Verdict(False, None, "first record: no ΔU, ΔA yet")
        term = _gamma_term(prev, record)
        if not (math.isfinite(term.delta_u) and math.isfinite(term.delta_a)):
            # a change out of nothing (U or A was 0): "large"; the smoothing restarts after it
            self._su = self._sa = None
            self._streak = 0
            return Verdict(False, term.gamma, f"Γ={_fmt(term.gamma)} %: smoothing restarts")
        a = self.alpha
        if self._su is None or self._sa is None:
            self._su, self._sa = term.delta_u, term.delta_a
        else:
            self._su = a * term.delta_u + (1.0 - a) * self._su
            self._sa = a * term.delta_a + (1.0 - a) * self._sa
        g = self._su + abs(self._sa)
        self._streak = self._streak + 1 if g < self.threshold else 0
        stop = self._streak >= self.window
        return Verdict(stop, g, f"smoothed Γ={_fmt(g)} % {'<' if g < self.threshold else '>='} "
                       f"{_fmt(self.threshold)} %, {self._streak}/{self.window} consecutive step(s) below")
