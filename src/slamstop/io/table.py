"""Whitespace-separated numeric text tables (TUM trajectories, relation files, ...)."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from ..errors import FormatError
from .files import open_regular, shorten

__all__ = ["read_numeric_rows", "check_magnitude", "MAX_POSITION_M"]

#: the largest position (m) a TUM trajectory or a relation may hold: UTM-sized coordinates
#: (~10^7 m) pass; beyond, differences of positions lose every digit or overflow
MAX_POSITION_M = 1e9


def read_numeric_rows(path: str | Path, columns: int, layout: str) -> tuple[np.ndarray, np.ndarray]:
    """Rows of exactly ``columns`` finite numbers; ``#`` lines and blank lines are skipped.

    Returns the ``(n, columns)`` array and the ``(n,)`` line numbers (for error messages).
    ``layout`` names the columns in errors, e.g. ``"t x y z qx qy qz qw"``.
    """
    path = Path(path)
    rows: list[list[float]] = []
    lines: list[int] = []
    with io.TextIOWrapper(open_regular(path), encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, start=1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            f = s.split()
            if len(f) != columns:
                raise FormatError(f"expected {columns} numbers ({layout}), got {len(f)} fields", path, lineno)
            try:
                v = [float(x) for x in f]
            except ValueError:
                raise FormatError(f"not a number in {shorten(s, 80)}", path, lineno) from None
            if not all(map(math.isfinite, v)):
                raise FormatError("non-finite value", path, lineno)
            rows.append(v)
            lines.append(lineno)
    return np.array(rows, dtype=float).reshape(-1, columns), np.array(lines, dtype=np.int64)


def check_magnitude(a: np.ndarray, lines: np.ndarray, columns: list[int], names: str, path: str | Path) -> None:
    """Refuse (FormatError with the line) a row whose ``columns`` exceed :data:`MAX_POSITION_M` in magnitude."""
    big = np.any(np.abs(a[:, columns]) > MAX_POSITION_M, axis=1) if len(a) else np.zeros(0, bool)
    if np.any(big):
        k = int(np.argmax(big))
        raise FormatError(f"{names} beyond the limit |v| <= {MAX_POSITION_M:g} m", path, int(lines[k]))
