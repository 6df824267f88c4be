"""plot_gamma draws ΔD-opt and ΔA per step and marks the trigger steps (paper, Figure 2)."""

from __future__ import annotations

from pathlib import Path

import pytest
from matplotlib.figure import Figure

from slamstop.bench.figures import plot_gamma
from slamstop.errors import ConfigError
from slamstop.stopping import replay

from _stopping_records import run_from_changes


def test_plot_gamma_lines_and_triggers(tmp_path: Path) -> None:
    changes = [(50.0, 60.0), (1.0, 0.5), (0.5, -2.0), (0.2, 0.3), (5.0, 5.0)]
    recs = run_from_changes(changes)
    triggers = replay(recs, ["gamma:window=2", "temporal:limit_s=20", "dopt:target=1e9"])
    fig = Figure()
    ax = fig.add_subplot()
    assert plot_gamma(ax, recs, triggers, threshold=2.0, show_gamma=True) is None
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    du = lines["ΔD-opt (%)"]
    assert list(du.get_xdata()) == [1, 2, 3, 4, 5]
    assert list(du.get_ydata()) == pytest.approx([c[0] for c in changes])
    assert list(lines["ΔA (%)"].get_ydata()) == pytest.approx([c[1] for c in changes])
    assert list(lines["Γ (%)"].get_ydata()) == pytest.approx([u + abs(a) for u, a in changes])
    # Γ: 110, 1.5, 2.5, 0.5, 10 -> window 2 never; temporal 20 s at step 2; dopt never
    marks = [lbl for lbl in lines if "(step" in lbl]
    assert marks == ["temporal:limit_s=20 (step 2)"]
    assert list(lines[marks[0]].get_xdata()) == [2, 2]
    fig.savefig(tmp_path / "gamma.png")
    assert (tmp_path / "gamma.png").stat().st_size > 0


def test_plot_gamma_on_time_axis_with_mapping() -> None:
    recs = run_from_changes([(5.0, 5.0), (1.0, 0.0), (0.5, 0.0)])
    ax = Figure().add_subplot()
    plot_gamma(ax, recs, {"mine": 2, "never": None}, x="time")
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert list(lines["ΔA (%)"].get_xdata()) == [10.0, 20.0, 30.0]
    assert list(lines["mine (step 2)"].get_xdata()) == [20.0, 20.0]
    assert not any("never" in lbl for lbl in lines)
    with pytest.raises(ConfigError, match=r"x must be 'step' or 'time'"):
        plot_gamma(ax, recs, x="distance")
    with pytest.raises(ConfigError, match=r"trigger 'late' at step 9 is not in the records"):
        plot_gamma(ax, recs, {"late": 9}, x="time")
