"""House rule: no numba kernel of slamstop has a default argument.

numba's dispatcher finds the compiled version of a call in C only when every argument is
given; a call that leaves one to its default goes through the dispatcher's Python fallback
(type inference of every argument, ~0.5 ms for the scan matcher's branch and bound, against
microseconds), on every call. The scan matcher lost a tenth of its time that way.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import types

import numba as nb
import numpy as np
from numba.core.registry import CPUDispatcher

import slamstop


def _kernels_with_defaults(modules: list[types.ModuleType]) -> list[str]:
    """``module.function(args)`` of every numba-compiled function defined in ``modules`` that
    has parameters with defaults."""
    out = []
    for mod in modules:
        for name, obj in vars(mod).items():
            if not isinstance(obj, CPUDispatcher) or obj.py_func.__module__ != mod.__name__:
                continue
            params = inspect.signature(obj.py_func).parameters.values()
            with_default = [p.name for p in params if p.default is not inspect.Parameter.empty]
            if with_default:
                out.append(f"{mod.__name__}.{name}({', '.join(with_default)})")
    return out


def _slamstop_modules() -> list[types.ModuleType]:
    names = [m.name for m in pkgutil.walk_packages(slamstop.__path__, "slamstop.")
             if not m.name.endswith("__main__")]
    return [importlib.import_module(n) for n in names]


def test_no_numba_kernel_has_a_default_argument() -> None:
    modules = _slamstop_modules()
    assert any(m.__name__ == "slamstop.slam.scanmatch" for m in modules)
    assert _kernels_with_defaults(modules) == []


def test_the_check_finds_a_kernel_with_a_default() -> None:
    mod = types.ModuleType("made_up")

    def kernel(a: np.ndarray, k: int = 3) -> float:
        return float(a[0]) + k

    def plain(a: np.ndarray, k: int = 3) -> float:  # (not compiled: not the rule's business)
        return float(a[0]) + k

    kernel.__module__ = plain.__module__ = "made_up"
    mod.kernel = nb.njit(kernel)
    mod.plain = plain
    assert _kernels_with_defaults([mod]) == ["made_up.kernel(k)"]
