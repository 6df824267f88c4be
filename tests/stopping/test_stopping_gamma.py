"""The paper's Γ criterion on hand-made runs; every expected step is worked out in comments."""

from __future__ import annotations

import math

import pytest

from slamstop.errors import ConfigError, FormatError
from slamstop.stopping import Gamma, gamma_series, parse_criterion

from _stopping_records import first_stop, record, run_from_changes


def test_gamma_values_are_signed_du_plus_absolute_da() -> None:
    # U: 100 -> 110 -> 99 ; A: 50 -> 55 -> 49.5
    recs = [record(0, d_opt=100.0, known_area_m2=50.0),
            record(1, d_opt=110.0, known_area_m2=55.0),
            record(2, d_opt=99.0, known_area_m2=49.5)]
    c = Gamma()
    v0 = c.update(recs[0])
    assert v0.value is None and not v0.stop
    # step 1: ΔU = +10 %, ΔA = +10 % -> Γ = 20
    assert c.update(recs[1]).value == pytest.approx(20.0)
    # step 2: ΔU = -10 %, ΔA = -10 % -> Γ = -10 + 10 = 0
    assert c.update(recs[2]).value == pytest.approx(0.0, abs=1e-12)
    terms = gamma_series(recs)
    assert [t.step for t in terms] == [1, 2]
    assert terms[1].delta_u == pytest.approx(-10.0)
    assert terms[1].delta_a == pytest.approx(-10.0)


def test_paper_defaults_fire_on_the_record_completing_the_third_low_step() -> None:
    # Γ_k = [50+60, 1+0.5, 0.5+0, 0.2+0.3, 5+5]; below 2 at k = 2, 3, 4 -> fires at step 4
    recs = run_from_changes([(50, 60), (1, 0.5), (0.5, 0), (0.2, 0.3), (5, 5)])
    assert first_stop(Gamma(), recs) == 4
    assert first_stop(Gamma(threshold=2.0, window=2), recs) == 3
    assert first_stop(Gamma(threshold=2.0, window=1), recs) == 2
    assert first_stop(Gamma(threshold=2.0, window=4), recs) is None


def test_verdict_stays_true_while_the_streak_lasts_and_resets_after() -> None:
    # Γ: 10, 1, 1, 1, 1, 10
    recs = run_from_changes([(10, 0), (1, 0), (1, 0), (1, 0), (1, 0), (10, 0)])
    c = Gamma(window=3)
    stops = [c.update(r).stop for r in recs]
    assert stops == [False, False, False, False, True, True, False]


def test_dip_shorter_than_window_does_not_fire() -> None:
    # Γ: 10, 1, 1, 5, 1, 1, 5, 1 -> never three low steps in a row
    recs = run_from_changes([(10, 0), (1, 0), (0, 1), (5, 0), (1, 0), (0.5, 0.5), (0, 5), (1, 0)])
    assert first_stop(Gamma(window=3), recs) is None
    # ... but w = 2 fires at the second low step (step 3)
    assert first_stop(Gamma(window=2), recs) == 3


def test_negative_du_counts_against_and_can_fire() -> None:
    # Γ = ΔU + |ΔA|: (-3, 0.5) -> -2.5; (-1, 2.5) -> 1.5; (-4, -1) -> -3. All < 2.
    # An |ΔU| + |ΔA| implementation would give 3.5, 3.5, 5 and never fire.
    recs = run_from_changes([(20, 20), (-3, 0.5), (-1, 2.5), (-4, -1)])
    assert first_stop(Gamma(), recs) == 4
    c = Gamma()
    values = [c.update(r).value for r in recs]
    assert values[1:] == pytest.approx([40.0, -2.5, 1.5, -3.0])


def test_area_shrinking_after_loop_closure_does_not_fire() -> None:
    # A loop closure: ΔU = +0.5 %, map shrinks ΔA = -5 % -> Γ = 0.5 + 5 = 5.5 >= 2, streak reset.
    # A signed-ΔA implementation would see Γ_3 = -4.5 and fire at step 4.
    recs = run_from_changes([(10, 10), (0.5, 0.5), (0.5, -5), (1, 0), (0.5, 0.5), (0.5, 0.5)])
    # Γ: 20, 1, 5.5, 1, 1, 1 -> low at 4, 5, 6 -> fires at step 6
    assert first_stop(Gamma(), recs) == 6


def test_threshold_is_strict() -> None:
    # U constant, A = 50 + k: ΔA_1 = 100 * 1/50 = 2.0 exactly, so Γ_1 = 2 is not < 2
    recs = [record(0, known_area_m2=50.0)]
    for k in range(1, 6):
        recs.append(record(k, known_area_m2=50.0 + k))  # ΔA = 100/(49+k) %: 2, 1.96, 1.92, ...
    # Γ_1 = 2.0 (not below), Γ_2 = 1.96, Γ_3 = 1.923, Γ_4 = 1.887 -> fires at step 4
    assert first_stop(Gamma(), recs) == 4
    assert recs[1].known_area_m2 == 51.0


def test_first_record_never_fires_even_with_window_one() -> None:
    recs = run_from_changes([(0, 0)])
    c = Gamma(threshold=1000.0, window=1)
    assert not c.update(recs[0]).stop
    assert c.update(recs[1]).stop


def test_mean_mode_fires_when_the_window_mean_is_below() -> None:
    # Γ: 10, 3, 1, 1, 1.5
    recs = run_from_changes([(10, 0), (3, 0), (1, 0), (0.5, 0.5), (1.5, 0)])
    # consecutive: low at 3, 4, 5 -> step 5
    assert first_stop(Gamma(mode="consecutive"), recs) == 5
    # mean: k=3 (10+3+1)/3 = 4.67; k=4 (3+1+1)/3 = 1.67 < 2 -> step 4
    assert first_stop(Gamma(mode="mean"), recs) == 4
    c = Gamma(mode="mean")
    values = [c.update(r).value for r in recs]
    assert values[:3] == [None, None, None]
    assert values[3] == pytest.approx(14.0 / 3.0)
    assert values[4] == pytest.approx(5.0 / 3.0)


def test_mean_mode_tolerates_one_high_step_consecutive_does_not() -> None:
    # Γ: 10, 0.5, 4, 0.5 -> mean over (0.5, 4, 0.5) = 1.67 at step 4; never 3 in a row
    recs = run_from_changes([(10, 0), (0.5, 0), (4, 0), (0.5, 0)])
    assert first_stop(Gamma(mode="mean"), recs) == 4
    assert first_stop(Gamma(mode="consecutive"), recs) is None


def test_reset_forgets_the_run() -> None:
    recs = run_from_changes([(50, 60), (1, 0.5), (0.5, 0), (0.2, 0.3)])
    c = Gamma()
    first = [c.update(r) for r in recs]
    c.reset()
    again = [c.update(r) for r in recs]
    assert first == again
    assert first[-1].stop


def test_zero_area_conventions() -> None:
    # A: 0 -> 0 is no change (Γ = ΔU = 0); 0 -> 5 is an infinite change (resets the streak)
    recs = [record(0, known_area_m2=0.0), record(1, known_area_m2=0.0),
            record(2, known_area_m2=5.0), record(3, known_area_m2=5.0)]
    c = Gamma(window=1)
    vals = [c.update(r) for r in recs]
    assert vals[1].value == 0.0 and vals[1].stop
    assert vals[2].value == math.inf and not vals[2].stop
    assert vals[3].stop


def test_negative_or_nan_metrics_are_format_errors() -> None:
    c = Gamma()
    c.update(record(0))
    with pytest.raises(FormatError, match=r"step 1: d_opt must be finite and >= 0"):
        c.update(record(1, d_opt=float("nan")))
    c.reset()
    c.update(record(0))
    with pytest.raises(FormatError, match=r"step 1: known_area_m2 must be finite"):
        c.update(record(1, known_area_m2=-1.0))


@pytest.mark.parametrize("spec, message", [
    ("gamma:window=0", r"window must be an integer >= 1, got 0"),
    ("gamma:window=-2", r"window must be an integer >= 1, got -2"),
    ("gamma:window=2.5", r"window must be an integer, got '2.5'"),
    ("gamma:threshold=two", r"threshold must be a number, got 'two'"),
    ("gamma:threshold=inf", r"threshold must be finite"),
    ("gamma:mode=median", r"mode must be one of consecutive, mean; got 'median'"),
    ("gamma:treshold=2", r"gamma: unknown parameter 'treshold'; parameters: threshold, window, mode"),
])
def test_bad_gamma_specs(spec: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_criterion(spec)


def test_gamma_constructor_checks_like_the_spec() -> None:
    with pytest.raises(ConfigError, match=r"window must be an integer >= 1"):
        Gamma(window=0)
    with pytest.raises(ConfigError, match=r"window must be an integer, got True"):
        Gamma(window=True)


def test_slam_log_start_with_zero_d_opt() -> None:
    # `slamstop slam` writes d_opt = 0 while the graph has < 2 nodes: 0 -> 2500 is an
    # infinite ΔU (not below), then Γ: 1 + 0.5, 0.5 + 0.5, 0.2 + 0 -> fires at step 4
    recs = [record(0, d_opt=0.0), record(1, d_opt=2500.0, known_area_m2=50.0),
            record(2, d_opt=2525.0, known_area_m2=50.25), record(3, d_opt=2537.625, known_area_m2=50.50125),
            record(4, d_opt=2542.700250, known_area_m2=50.50125)]
    c = Gamma()
    verdicts = [c.update(r) for r in recs]
    assert verdicts[1].value == math.inf
    assert [v.value for v in verdicts[2:]] == pytest.approx([1.5, 1.0, 0.2])
    assert [v.stop for v in verdicts] == [False, False, False, False, True]
