"""benchmarks/bench_graph.py: the revisit tables' reading of the 400x target, quiet or shared host."""

from __future__ import annotations

from _scripts import load


def test_the_reading_judges_the_target_side_by_side_on_a_quiet_host_only() -> None:
    bg = load("bench_graph")
    last = {"n": 10_000, "qdldl": 0.040, "default": 0.020, "dense_wall": 11.0}   # 550x here, 2x QDLDL
    prof = {"numeric": 0.009, "amd": 0.006}
    quiet = bg.revisit_reading(last, prof, load=0.5)
    assert "550x dense measured side by side here: above the 400x target" in quiet
    carried = bg._quiet(2.0)
    assert f"~{carried:.0f}x on that host, short of the target there" in quiet
    shared = bg.revisit_reading(last, prof, load=30.0)
    assert "side by side here" not in shared
    assert f"~{carried:.0f}x dense on the issue's quiet host: short of the 400x target" in shared
    slow = bg.revisit_reading(dict(last, dense_wall=6.0), prof, load=0.5)   # 300x
    assert "300x dense measured side by side here: short of the 400x target" in slow
