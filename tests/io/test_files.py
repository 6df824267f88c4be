"""io/files.py: regular files only, refused at once (no hang on a FIFO)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from slamstop.errors import FormatError, GraphError, SlamstopError
from slamstop.graph.sparse import Cholesky
from slamstop.io.files import check_regular, clip, open_regular, read_text_regular, shorten
from slamstop.slam.grid import OccupancyGrid
from slamstop.stopping import OrderedRecords


def test_regular_file_reads(tmp_path: Path) -> None:
    p = tmp_path / "a.txt"
    p.write_text("é\n")
    assert read_text_regular(p) == "é\n" and check_regular(p) == p
    with open_regular(p) as fh:
        assert fh.read() == "é\n".encode()


@pytest.mark.parametrize(("make", "match"), [
    (lambda p: os.mkfifo(p), r"a: is a FIFO \(named pipe\), not a regular file"),
    (lambda p: p.mkdir(), r"a: is a directory, not a regular file"),
    (lambda p: None, r"a: no such file"),
])
def test_non_regular_refused_at_once(tmp_path: Path, make, match: str) -> None:
    p = tmp_path / "a"
    make(p)
    for check in (open_regular, check_regular, read_text_regular):
        with pytest.raises(FormatError, match=match):
            check(p)


def test_device_refused() -> None:
    with pytest.raises(FormatError, match=r"/dev/zero: is a character device"):
        read_text_regular("/dev/zero")


def test_not_utf8_names_the_line(tmp_path: Path) -> None:
    p = tmp_path / "a"
    p.write_bytes(b"ok\nok\n\xff\n")
    with pytest.raises(FormatError, match=r"a:3: not UTF-8 text \(byte 7\)"):
        read_text_regular(p)


def test_messages_are_cut() -> None:
    assert shorten("9" * 4301) == repr("9" * 40) + "… (4301 characters)"
    assert clip("x" * 200 + "\nmore", 10) == "x" * 10 + "…"


def test_grid_beyond_2_gib_is_refused() -> None:
    grid = OccupancyGrid(resolution=0.05)
    angles = np.linspace(-1.5, 1.5, 5)
    grid.integrate(np.array([0.0, 0.0, 0.0]), np.ones(5), angles)
    with pytest.raises(SlamstopError, match=r"would cover .* GiB\), beyond the limit of 2 GiB"):
        grid.integrate(np.array([1e5, 1e5, 0.0]), np.ones(5), angles)


def test_cholesky_says_why_it_failed() -> None:
    import scipy.sparse as sp

    with pytest.raises(GraphError, match=r"infinite or NaN entries: the information .* overflows"):
        Cholesky(sp.csc_matrix(np.diag([1.0, np.inf])))
    bad = sp.csc_matrix(np.array([[1e300, -1e300, 0.0], [-1e300, 1e300 + 1.0, -1.0], [0.0, -1.0, 2.0]]))
    for backend in ("qdldl", "splu"):
        with pytest.raises(GraphError, match=r"numerically singular: its diagonal spans 2 to 1e\+300"):
            Cholesky(sp.triu(bad).tocsc(), backend=backend)
    singular = sp.csc_matrix(np.array([[1.0, -1.0], [-1.0, 1.0]]))
    with pytest.raises(GraphError, match=r"not positive definite \(is the graph connected\?"):
        Cholesky(sp.triu(singular).tocsc())


def test_ordered_records_check_step_and_time() -> None:
    base = {"step": 0, "time_s": 1.0, "distance_m": 0.0, "nodes": 1, "edges": 0, "loop_closures": 0,
            "optimizations": 0, "log_spanning_trees": 0.0, "d_opt": 1.0, "known_area_m2": 1.0, "entropy": 1.0}
    conv = OrderedRecords()
    conv(base)
    conv({**base, "step": 1, "time_s": 1.0})  # equal time is fine
    with pytest.raises(FormatError, match=r"step 2: time_s 0.5 goes back \(previous step 1 at 1.0\)"):
        conv({**base, "step": 2, "time_s": 0.5})
    with pytest.raises(FormatError, match=r"out of order: step 1 after step 1"):
        conv({**base, "step": 1, "time_s": 2.0})
    with pytest.raises(FormatError, match=r"key 'time_s' must be finite and >= 0, got nan"):
        OrderedRecords()({**base, "time_s": float("nan")})
