import os
import stat

import pytest

from slamstop.io.atomic import atomic_path, write_text_atomic


def test_complete_or_absent(tmp_path):
    target = tmp_path / "out.txt"
    write_text_atomic(target, "first\n")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert target.read_text() == "first\n"  # untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]  # no temporary left


def test_normal_permissions(tmp_path):
    target = tmp_path / "f.g2o"
    write_text_atomic(target, "x")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask
