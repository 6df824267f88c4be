"""Figures of the experiment. Every function draws on a matplotlib ``Axes`` it is given and
returns nothing (the caller owns the figure, its backend and where it is saved).

* :func:`plot_gamma`: ΔD-opt and ΔA per step with the criteria's trigger steps marked (the
  paper's Figure 2).
* :func:`plot_step_series`: any numeric record key (U, known area, truth coverage...) over
  time or steps (the exploration's "U and area over time" figure).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING

from ..errors import ConfigError
from ..stopping import StepRecord, Trigger, gamma_series

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["plot_gamma", "plot_step_series"]

_TRIGGER_COLOURS = ("tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:olive",
                    "tab:cyan", "tab:gray")


def _trigger_steps(triggers: Iterable[Trigger] | Mapping[str, int | None]) -> list[tuple[str, int]]:
    if isinstance(triggers, Mapping):
        items = [(str(label), step) for label, step in triggers.items()]
    else:
        items = [(t.criterion, t.step) for t in triggers]
    return [(label, int(step)) for label, step in items if step is not None]


def plot_gamma(ax: Axes, records: Sequence[StepRecord],
               triggers: Iterable[Trigger] | Mapping[str, int | None] = (), *,
               x: str = "step", threshold: float | None = None, show_gamma: bool = False) -> None:
    """Draw ΔD-opt (blue) and ΔA (red), in percent, for each step after the first.

    Args:
        ax: the axes to draw on.
        records: the run's step records, in order.
        triggers: the criteria that fired (``Monitor.triggers``, never-fired ones are skipped)
            or a mapping label -> step; each is marked by a dashed vertical line and labelled.
        x: ``"step"`` (step number) or ``"time"`` (``time_s``) on the horizontal axis.
        threshold: if given, a dotted horizontal line at Γ_th.
        show_gamma: also draw Γ = ΔD-opt + |ΔA| (grey).
    """
    if x not in ("step", "time"):
        raise ConfigError(f"plot_gamma: x must be 'step' or 'time', got {x!r}")
    terms = gamma_series(records)
    xs = [t.step if x == "step" else t.time_s for t in terms]
    ax.plot(xs, [t.delta_u for t in terms], color="tab:blue", marker=".", label="ΔD-opt (%)")
    ax.plot(xs, [t.delta_a for t in terms], color="tab:red", marker=".", label="ΔA (%)")
    if show_gamma:
        ax.plot(xs, [t.gamma for t in terms], color="0.45", linestyle="--", label="Γ (%)")
    if threshold is not None:
        ax.axhline(threshold, color="0.3", linestyle=":", linewidth=1.0, label=f"Γ_th = {threshold:g} %")
    ax.axhline(0.0, color="black", linewidth=0.6)
    time_of = {r.step: r.time_s for r in records}
    for i, (label, step) in enumerate(_trigger_steps(triggers)):
        if x == "time":
            if step not in time_of:
                raise ConfigError(f"plot_gamma: trigger {label!r} at step {step} is not in the records")
            pos = time_of[step]
        else:
            pos = step
        colour = _TRIGGER_COLOURS[i % len(_TRIGGER_COLOURS)]
        ax.axvline(pos, color=colour, linestyle="--", linewidth=1.2, label=f"{label} (step {step})")
    ax.set_xlabel("active-SLAM step" if x == "step" else "time (s)")
    ax.set_ylabel("variation w.r.t. previous step (%)")
    ax.legend(loc="upper right", fontsize="small")
    ax.grid(True, alpha=0.3)


def plot_step_series(ax: Axes, records: Sequence[StepRecord], key: str, *, x: str = "time",
                     label: str | None = None, colour: str | None = None, scale: float = 1.0) -> None:
    """Draw ``key`` of every record (``truth.<name>`` for a truth metric) times ``scale``.

    Records without the value (``None``) are skipped. ``x`` is ``"time"`` or ``"step"``.
    """
    if x not in ("step", "time"):
        raise ConfigError(f"plot_step_series: x must be 'step' or 'time', got {x!r}")
    xs, ys = [], []
    for r in records:
        if key.startswith("truth."):
            value = None if r.truth is None else r.truth.get(key[6:])
        elif hasattr(r, key):
            value = getattr(r, key)
        else:
            raise ConfigError(f"plot_step_series: records have no key {key!r}")
        if value is None:
            continue
        xs.append(r.time_s if x == "time" else r.step)
        ys.append(float(value) * scale)
    ax.plot(xs, ys, marker=".", color=colour, label=label or key)
    ax.set_xlabel("time (s)" if x == "time" else "active-SLAM step")
    ax.set_ylabel(label or key)
    ax.grid(True, alpha=0.3)
