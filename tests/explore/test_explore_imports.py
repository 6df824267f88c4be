"""House rule: slamstop.explore never imports slamstop.sim (truth reaches metrics via bench/)."""

from __future__ import annotations

import ast
from pathlib import Path

import slamstop.explore

ROOT = Path(slamstop.explore.__file__).parent


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            out.append("." * node.level + mod)
        elif isinstance(node, ast.Import):
            out.extend(a.name for a in node.names)
    return out


def test_explore_does_not_import_sim_or_bench() -> None:
    files = sorted(ROOT.glob("*.py"))
    assert len(files) >= 6
    for f in files:
        for mod in _imports(f):
            parts = mod.lstrip(".").split(".")
            assert "sim" not in parts and "bench" not in parts, f"{f.name} imports {mod}"
            assert not mod.startswith("slamstop.sim"), f"{f.name} imports {mod}"
