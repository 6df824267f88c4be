"""Shared test fixtures."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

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
