"""The benchmark scripts of ``benchmarks/`` as modules and paths, for the tests of their
option handling and table code."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from types import ModuleType

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


def script(name: str) -> Path:
    """The path of ``benchmarks/NAME.py``."""
    return BENCHMARKS / f"{name}.py"


def load(name: str) -> ModuleType:
    """``benchmarks/NAME.py`` imported as a module (``benchmarks/`` on the path while it loads,
    for its ``_docs`` helper)."""
    sys.path.insert(0, str(BENCHMARKS))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(BENCHMARKS))
