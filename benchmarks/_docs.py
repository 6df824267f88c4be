"""Shared by the benchmark scripts: rewrite one section of docs/benchmarks.md, name the commit."""

from __future__ import annotations

import platform
import re
import subprocess
from pathlib import Path

HEADER = "# Benchmarks\n\nEvery table says the command that made it.\n"


def write_section(path: Path, section: str, body: str) -> None:
    """Replace the ``section`` heading's block in ``path`` (or append it); others stay as they are."""
    text = path.read_text() if path.exists() else HEADER
    block = f"{section}\n\n{body.rstrip()}\n\n"
    pattern = re.compile(rf"^{re.escape(section)}\n.*?(?=^## |\Z)", re.S | re.M)
    text = pattern.sub(lambda _m: block, text) if pattern.search(text) else text.rstrip() + "\n\n" + block
    path.write_text(text.rstrip() + "\n")


def publish(body: str, path: Path | None, section: str) -> None:
    """Print a benchmark's section body and, with ``path``, (re)write it there."""
    print(body)
    if path:
        write_section(path, section, body)


def git_commit() -> str:
    """Short id of the checked-out commit ("unknown" outside git)."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parents[1], check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out or "unknown"


def cpu_name() -> str:
    """The CPU model (for the benchmark tables)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def max_rel_diff(got: list[dict], want: list[dict]) -> float:
    """The largest relative difference of the float fields of two equally long lists of records
    (step records as dicts); infinite when any other field differs."""
    worst = 0.0
    for a, b in zip(got, want, strict=True):
        for k, v in b.items():
            if isinstance(v, float):
                worst = max(worst, abs(a[k] - v) / max(abs(v), 1e-300))
            elif a[k] != v:
                return float("inf")
    return worst
