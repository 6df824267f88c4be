"""The Γ variants against hand-made records with known answers."""

from __future__ import annotations

import pytest

from slamstop.errors import ConfigError
from slamstop.stopping import Gamma, GammaSmooth, GammaSpan, format_criterion, parse_criterion, replay

from _stopping_records import first_stop, record, run_from_changes


def test_gamma_span_time_counts_seconds_not_steps() -> None:
    # steps every 10 s; Γ per step: 5, 1, 1, 1, 1, 1 (ΔU only, ΔA = 0)
    recs = run_from_changes([(5, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0)])
    # the streak starts at record 1 (t = 10 s), before the first step below 2 %;
    # it covers 30 s at record 4 (t = 40 s)
    assert first_stop(GammaSpan(threshold=2, span=30, unit="time"), recs) == 4
    assert first_stop(GammaSpan(threshold=2, span=31, unit="time"), recs) == 5
    assert first_stop(GammaSpan(threshold=2, span=51, unit="time"), recs) is None
    # 2 m per step: 30 m is never covered by five steps (10 m), 6 m is at record 4
    assert first_stop(GammaSpan(threshold=2, span=6, unit="distance"), recs) == 4
    assert first_stop(GammaSpan(threshold=2, span=30, unit="distance"), recs) is None


def test_gamma_span_restarts_on_a_large_step_and_uses_uneven_times() -> None:
    times = [0, 10, 11, 12, 40, 41, 100]
    gammas = [(1, 0), (1, 0), (1, 0), (3, 0), (1, 0), (1, 0)]
    recs = [r.__class__(**{**r.to_dict(), "time_s": float(t)}) for r, t in
            zip(run_from_changes(gammas), times, strict=True)]
    # streak 0->3 covers 12 s (< 20); step 4 (Γ=3) restarts; from t=40: 41-40=1, 100-40=60
    assert first_stop(GammaSpan(threshold=2, span=20), recs) == 6
    assert first_stop(GammaSpan(threshold=2, span=12), recs) == 3
    # three consecutive steps below: the paper's w=3 fires at record 3 already
    assert first_stop(Gamma(threshold=2, window=3), recs) == 3


def test_gamma_smooth_by_hand() -> None:
    # ΔU: 10, 0, 0, 0 ; ΔA: 0, 4, -4, 0  (percent), alpha = 0.5
    recs = run_from_changes([(10, 0), (0, 4), (0, -4), (0, 0)])
    c = GammaSmooth(threshold=2, alpha=0.5, window=1)
    c.reset()
    got = [c.update(r).value for r in recs]
    su = [10.0, 5.0, 2.5, 1.25]
    sa = [0.0, 2.0, 0.5 * (100 * (0.96 - 1)) + 1.0, None]
    sa[3] = 0.5 * sa[2]
    want = [None] + [u + abs(a) for u, a in zip(su, sa, strict=True)]
    assert got[0] is None
    assert got[1:] == pytest.approx(want[1:], rel=1e-12)
    # smoothed Γ: 10, 7, 3.5, 1.875 -> first below 2 at record 4
    assert first_stop(GammaSmooth(threshold=2, alpha=0.5, window=1), recs) == 4


def test_gamma_smooth_with_alpha_one_is_the_paper() -> None:
    changes = [(8, 3), (1, 0.5), (0.5, -0.2), (3, 1), (0.2, 0.1), (0.1, 0.0), (0.3, 0.2), (0, 0)]
    recs = run_from_changes(changes)
    for w in (1, 2, 3):
        assert first_stop(GammaSmooth(threshold=2, alpha=1.0, window=w), recs) == \
            first_stop(Gamma(threshold=2, window=w), recs)


def test_gamma_smooth_one_noisy_step_does_not_reset_it() -> None:
    # Γ below 2 except one spike of 2.5 %: the paper's w=3 starts again after the spike
    recs = run_from_changes([(1, 0), (1, 0), (2.5, 0), (1, 0), (1, 0), (1, 0)])
    assert first_stop(Gamma(threshold=2, window=3), recs) == 6
    # smoothed (alpha 0.5): 1, 1, 1.75, 1.375, ...: all below 2, so three steps at record 3
    assert first_stop(GammaSmooth(threshold=2, alpha=0.5, window=3), recs) == 3


def test_infinite_change_restarts_the_smoothing() -> None:
    recs = [record(0, d_opt=0.0), record(1, d_opt=100.0), record(2, d_opt=101.0), record(3, d_opt=101.5)]
    # ΔU: inf, 1, ~0.5: the smoother starts again at step 2
    assert first_stop(GammaSmooth(threshold=2, alpha=0.5, window=2), recs) == 3


def test_specs_and_errors() -> None:
    assert format_criterion(parse_criterion("gamma_span:span=5,unit=distance")) == \
        "gamma_span:threshold=2,span=5,unit=distance"
    assert parse_criterion("gamma_smooth") == GammaSmooth()
    recs = run_from_changes([(1, 0)] * 8)
    trig = replay(recs, ["gamma_span:span=30", "gamma_smooth:window=3"])
    assert [t.step for t in trig] == [3, 3]
    with pytest.raises(ConfigError, match="gamma_span: parameter span must be > 0"):
        GammaSpan(span=0)
    with pytest.raises(ConfigError, match="unit must be one of time, distance"):
        parse_criterion("gamma_span:unit=steps")
    with pytest.raises(ConfigError, match=r"alpha must be in \(0, 1\]"):
        GammaSmooth(alpha=0)
    with pytest.raises(ConfigError, match="window must be an integer >= 1"):
        GammaSmooth(window=0)
