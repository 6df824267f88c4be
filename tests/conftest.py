"""Shared test fixtures."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

try:  # the Hypothesis budget (tests/io/test_fuzz.py): small in `make test`, large in `make fuzz`
    import os

    from hypothesis import HealthCheck, settings

    settings.register_profile("test", max_examples=60, deadline=None, print_blob=True,
                              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    settings.register_profile("fuzz", max_examples=int(os.environ.get("SLAMSTOP_FUZZ_EXAMPLES", "100000")),
                              deadline=None, print_blob=True,
                              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                                     HealthCheck.data_too_large])
    settings.load_profile(os.environ.get("SLAMSTOP_HYPOTHESIS", "test"))
except ImportError:  # pragma: no cover - hypothesis is in the test extra
    pass

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture
def data_file() -> Callable[..., Path]:
    """``data_file("posegraphs", "intel.g2o")``: a file of ../shared/data, or skip with the reason."""

    def get(*parts: str) -> Path:
        p = DATA.joinpath(*parts)
        if not p.exists():
            pytest.skip(f"real data not available: {p} (../shared/data is beside the checkout)")
        return p

    return get
