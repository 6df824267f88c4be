"""House rule: stopping/ imports only stopping/, slamstop.errors, the stdlib and numpy;
io.steplog never imports stopping."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import slamstop

SRC = Path(slamstop.__file__).resolve().parent


def _imports(path: Path) -> list[tuple[int, str]]:
    """(relative level, module) of every import in a file."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(0, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((node.level, node.module or ""))
    return out


def test_stopping_imports_only_plain_data() -> None:
    files = sorted((SRC / "stopping").rglob("*.py"))
    assert len(files) >= 6
    for f in files:
        for level, mod in _imports(f):
            if level == 1:
                continue  # a sibling in stopping/
            if level == 2:
                assert mod == "errors", f"{f.name} imports slamstop.{mod}"
                continue
            top = mod.split(".")[0]
            assert level == 0 and (top in sys.stdlib_module_names or top in ("numpy", "__future__")
                                   or mod == "slamstop.errors"), f"{f.name} imports {mod}"


def test_steplog_does_not_import_stopping() -> None:
    for level, mod in _imports(SRC / "io" / "steplog.py"):
        assert "stopping" not in mod
        assert level == 0 or mod == "errors" or (level == 1 and mod in ("atomic", "files"))  # io siblings
    for sibling in ("atomic.py", "files.py"):  # ... that do not import stopping either
        assert not [m for _, m in _imports(SRC / "io" / sibling) if "stopping" in m]
