"""The simple criteria (temporal, coverage, frontiers, entropy, gain, dopt, sigma)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamstop.errors import ConfigError, FormatError
from slamstop.stopping import (
    Coverage,
    DOpt,
    Entropy,
    Frontiers,
    Gain,
    Sigma,
    Temporal,
    parse_criterion,
    sigma_bound,
)

from _stopping_records import first_stop, record


def test_temporal_fires_at_first_time_reaching_the_limit() -> None:
    times = [0.0, 100.0, 599.9, 600.0, 700.0]
    recs = [record(k, time_s=t) for k, t in enumerate(times)]
    assert first_stop(Temporal(limit_s=600), recs) == 3
    assert first_stop(Temporal(limit_s=650), recs) == 4
    assert first_stop(Temporal(limit_s=701), recs) is None
    v = Temporal(limit_s=600).update(recs[3])
    assert v.stop and v.value == 600.0 and "600" in v.reason


def test_coverage_needs_truth_and_fires_at_fraction() -> None:
    cov = [0.5, 0.89, 0.9, 0.95]
    recs = [record(k, truth={"coverage": c, "ate_rmse_m": 0.1}) for k, c in enumerate(cov)]
    assert first_stop(Coverage(fraction=0.9), recs) == 2
    assert first_stop(Coverage(fraction=0.99), recs) is None
    assert Coverage(fraction=0.9).requires_truth
    assert not Temporal(limit_s=1).requires_truth


def test_coverage_without_truth_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match=r"coverage criterion needs ground truth, but step 3 has no 'truth'"):
        Coverage(fraction=0.9).update(record(3))
    with pytest.raises(ConfigError, match=r"no numeric truth\['coverage'\]"):
        Coverage(fraction=0.9).update(record(0, truth={"ate_rmse_m": 0.1}))
    with pytest.raises(ConfigError, match=r"truth\['coverage'\] = 87.0 is not a fraction in \[0, 1\]"):
        Coverage(fraction=0.9).update(record(0, truth={"coverage": 87.0}))
    with pytest.raises(ConfigError, match=r"fraction must be in \(0, 1\]"):
        parse_criterion("coverage:fraction=90")


def test_frontiers_fires_when_none_left() -> None:
    recs = [record(k, frontiers=f) for k, f in enumerate([5, 3, 0, 2, 0])]
    assert first_stop(Frontiers(), recs) == 2
    c = Frontiers()
    assert [c.update(r).stop for r in recs] == [False, False, True, False, True]


def test_frontiers_without_counts_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match=r"frontiers criterion needs a 'frontiers' count, but step 0 has none"):
        Frontiers().update(record(0))
    with pytest.raises(ConfigError, match=r"frontiers: unknown parameter 'n'; parameters: none"):
        parse_criterion("frontiers:n=1")


def test_entropy_change_below_threshold_over_window() -> None:
    h = [1000.0, 900.0, 850.0, 845.0, 843.0, 842.0, 800.0]
    # changes: 100, 50, 5, 2, 1, 42 -> below 10 at steps 3, 4, 5
    recs = [record(k, entropy=e) for k, e in enumerate(h)]
    assert first_stop(Entropy(threshold=10, window=3), recs) == 5
    assert first_stop(Entropy(threshold=10, window=1), recs) == 3
    assert first_stop(Entropy(threshold=10, window=4), recs) is None
    assert first_stop(Entropy(threshold=10, window=3, mode="reduction"), recs) == 5


def test_entropy_growth_is_activity_in_change_mode_only() -> None:
    # a growing grid: H 100 -> 150 -> 160 -> 161 -> 161.5 ; changes +50, +10, +1, +0.5
    recs = [record(k, entropy=e) for k, e in enumerate([100.0, 150.0, 160.0, 161.0, 161.5])]
    # change: |ΔH| = 50, 10, 1, 0.5 -> below 2 at steps 3, 4 -> window 2 fires at step 4
    assert first_stop(Entropy(threshold=2, window=2), recs) == 4
    # reduction: -50, -10, -1, -0.5 are all below 2 -> window 2 fires at step 2
    assert first_stop(Entropy(threshold=2, window=2, mode="reduction"), recs) == 2
    v = Entropy(threshold=2, mode="reduction")
    assert [v.update(r).value for r in recs] == [None, -50.0, -10.0, -1.0, -0.5]


def test_entropy_needs_a_threshold() -> None:
    with pytest.raises(ConfigError, match=r"entropy: missing parameter threshold"):
        parse_criterion("entropy")
    with pytest.raises(ConfigError, match=r"window must be an integer >= 1, got 0"):
        parse_criterion("entropy:threshold=1,window=0")
    with pytest.raises(FormatError, match=r"step 0: entropy must be finite"):
        Entropy(threshold=1).update(record(0, entropy=math.nan))


def test_gain_raw_and_relative() -> None:
    recs = [record(k, best_utility=b) for k, b in enumerate([5.0, 3.0, 0.5, 0.2])]
    assert first_stop(Gain(threshold=1.0), recs) == 2
    # relative: 100 (best - U) / U with U = 100: 10 %, 3 %, 1.5 % -> below 2 % at step 2
    rel = [record(k, d_opt=100.0, best_utility=b) for k, b in enumerate([110.0, 103.0, 101.5])]
    assert first_stop(Gain(threshold=2.0, mode="relative"), rel) == 2
    assert Gain(threshold=2.0, mode="relative").update(rel[1]).value == pytest.approx(3.0)
    with pytest.raises(ConfigError, match=r"gain criterion needs 'best_utility', but step 0 has none"):
        Gain(threshold=1).update(record(0))


def test_dopt_target() -> None:
    recs = [record(k, d_opt=u) for k, u in enumerate([1.0, 5.0, 10.0, 9.0])]
    assert first_stop(DOpt(target=10), recs) == 2
    assert first_stop(DOpt(target=10.5), recs) is None
    with pytest.raises(ConfigError, match=r"dopt: parameter target must be > 0, got -1.0"):
        parse_criterion("dopt:target=-1")


def test_sigma_is_u_to_the_minus_half() -> None:
    # target 0.1 m <=> U >= 1 / 0.1**2 = 100
    recs = [record(k, d_opt=u) for k, u in enumerate([50.0, 99.0, 100.5, 400.0])]
    assert first_stop(Sigma(target_m=0.1), recs) == 2
    assert Sigma(target_m=0.1).update(recs[3]).value == pytest.approx(0.05)
    # equivalent to dopt:target=1/target_m**2 on a sweep of values
    us = np.geomspace(1.0, 1e6, 200)
    recs = [record(k, d_opt=float(u)) for k, u in enumerate(us)]
    for target in (0.5, 0.02, 0.0033):
        assert first_stop(Sigma(target_m=target), recs) == first_stop(DOpt(target=1 / target**2), recs)
    assert sigma_bound(0.0) == math.inf


def test_sigma_derivation_bounds_on_dense_covariances() -> None:
    """σ_D² = D(Σ) = 1/D(Y); and λ_min(Σ) <= σ_D² <= tr(Σ)/d <= λ_max(Σ) (AM-GM)."""
    rng = np.random.default_rng(7)
    for d in (3, 9, 30):
        a = rng.normal(size=(d, d))
        cov = a @ a.T + 0.05 * np.eye(d)
        info = np.linalg.inv(cov)
        u = math.exp(np.linalg.slogdet(info)[1] / d)  # D(Y) = det(Y)^(1/d)
        s2 = sigma_bound(u) ** 2
        eig = np.linalg.eigvalsh(cov)
        assert s2 == pytest.approx(math.exp(np.mean(np.log(eig))), rel=1e-9)
        assert eig.min() <= s2 <= np.trace(cov) / d <= eig.max()


@pytest.mark.parametrize("spec, message", [
    ("temporal", r"temporal: missing parameter limit_s"),
    ("temporal:limit_s=0", r"limit_s must be > 0"),
    ("temporal:limit_s=ten", r"limit_s must be a number, got 'ten'"),
    ("sigma:target_m=0", r"target_m must be > 0"),
    ("gain:threshold=1,mode=abs", r"mode must be one of raw, relative"),
])
def test_bad_simple_specs(spec: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_criterion(spec)
