"""The bag reader streams: its memory grows with the scans it returns, by about the size of the
returned arrays (the rows are written into preallocated arrays as they are decoded), not by a
multiple of it.

Measured with tracemalloc as the growth of the peak from a 500-scan to a 3000-scan MCAP over the
growth of the returned arrays: 2.7 when the rows were kept as per-scan arrays in lists, stacked,
then reordered; 1.8 now, of which about 0.8 is rosbags' own reading (iterating the messages
and dropping them peaks 1.3 kB higher per scan, 180 beams, with its Odometry).
"""

from __future__ import annotations

import os
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

try:
    import rosbags  # noqa: F401
except ImportError:  # the `bags` extra is absent: CI (CI=true) installs it, so there this fails
    if os.environ.get("CI"):
        raise
    pytest.skip("the 'bags' extra (rosbags) is not installed: pip install -e '.[bags]'", allow_module_level=True)

from slamstop.io import read_bag
from slamstop.io.bags import _Rows
from slamstop.io.mcap_writer import McapBagWriter

BEAMS = 180


def write_bag(path: Path, n: int) -> Path:
    rng = np.random.default_rng(n)
    with McapBagWriter(path) as w:
        w.transforms("/tf_static", 0, [("base_link", "laser", (0.0, 0.0, 0.0))])
        for k in range(n):
            t = k * 100_000_000
            w.odometry("/odom", t, "odom", "base_link", (0.01 * k, 0.0, 0.0))
            w.laser_scan("/scan", t, "laser", rng.uniform(0.5, 4.0, BEAMS), angle_min=-1.5,
                         angle_increment=3.0 / (BEAMS - 1), range_min=0.0, range_max=5.0)
    return path


def traced_peak(path: Path) -> tuple[int, int]:
    """(peak traced bytes of one read_bag, bytes of the arrays it returned)."""
    read_bag(path)  # warm-up: imports and caches
    tracemalloc.start()
    try:
        log = read_bag(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak, sum(v.nbytes for v in vars(log).values() if isinstance(v, np.ndarray))


def test_memory_grows_by_the_output_not_a_multiple(tmp_path: Path) -> None:
    small, out_small = traced_peak(write_bag(tmp_path / "small.mcap", 500))
    large, out_large = traced_peak(write_bag(tmp_path / "large.mcap", 3000))
    slope = (large - small) / (out_large - out_small)
    assert slope < 2.2, slope  # per-scan arrays in a list, stacked, then reordered: 2.7


def test_rows_grow_past_a_wrong_count_and_reorder() -> None:
    rng = np.random.default_rng(0)
    r = rng.uniform(0, 5, (37, 4))
    h = r > 2.5
    rows = _Rows(expected=5)  # the bag said 5: the buffer doubles
    for a, b in zip(r, h, strict=True):
        rows.append(a, b)
    order = np.arange(37)
    got_r, got_h = rows.arrays(order)
    np.testing.assert_array_equal(got_r, r)
    np.testing.assert_array_equal(got_h, h)
    assert got_r.shape == (37, 4) and not np.shares_memory(got_r, rows.ranges[37:])
    perm = rng.permutation(37)
    got_r, got_h = rows.arrays(perm)
    np.testing.assert_array_equal(got_r, r[perm])
    np.testing.assert_array_equal(got_h, h[perm])
    exact = _Rows(expected=3)
    for a, b in zip(r[:3], h[:3], strict=True):
        exact.append(a, b)
    got_r, _ = exact.arrays(np.arange(3))
    assert np.shares_memory(got_r, exact.ranges)  # the count was right: no copy
