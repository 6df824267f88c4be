"""Property-based tests of every reader and parser (issue 14, docs/reliability.md).

For each: arbitrary bytes, and structured mutations of a valid input (byte flips, line deletions
and duplications, token swaps, extreme tokens), either parse or raise a ``SlamstopError``
subclass: never another exception, never a hang. Writers round-trip: write, read back, same data.

The budget comes from the Hypothesis profile (tests/conftest.py): a few seconds per reader in
``make test``; ``make fuzz`` runs the long campaign (``SLAMSTOP_HYPOTHESIS=fuzz``).
"""

from __future__ import annotations

import contextlib
import json
import math
import tempfile
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, example, given
from hypothesis import strategies as st

from slamstop.config import RunConfig, dump_config, parse_config
from slamstop.errors import SlamstopError
from slamstop.io.carmen import read_carmen
from slamstop.io.mapserver import read_map_yaml, write_map_yaml
from slamstop.io.posegraph import format_posegraph, parse_posegraph
from slamstop.io.relations import read_relations
from slamstop.io.steplog import read_steps, write_steps
from slamstop.io.tum import read_tum, write_tum
from slamstop.stopping import OrderedRecords, StepRecord, format_criterion, parse_criterion

from _records import RECORD  # tests/ is on sys.path (rootdir conftest)

# ----------------------------------------------------------------------------- inputs

EXTREME = [
    "0",
    "-0",
    "1",
    "-1",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "NaN",
    "9" * 25,
    "9223372036854775808",
    "-9223372036854775809",
    "18446744073709551616",
    "1e9",
    "0x10",
    "1_0",
    "",
    "\x00",
    "\xff",
    "é",
    "[",
    "{",
    "#",
]


@st.composite
def mutated(draw: st.DrawFn, seed: bytes) -> bytes:
    """``seed`` after a few random edits: byte flips, line deletions/duplications, token swaps,
    extreme tokens put in place of a token."""
    lines = seed.split(b"\n")
    for _ in range(draw(st.integers(0, 6))):
        op = draw(st.sampled_from(["flip", "delete", "duplicate", "swap", "extreme", "truncate"]))
        k = draw(st.integers(0, max(0, len(lines) - 1)))
        if op == "flip" and lines[k]:
            line = bytearray(lines[k])
            i = draw(st.integers(0, len(line) - 1))
            line[i] = draw(st.integers(0, 255))
            lines[k] = bytes(line)
        elif op == "delete" and len(lines) > 1:
            del lines[k]
        elif op == "duplicate":
            lines.insert(k, lines[k])
        elif op in ("swap", "extreme"):
            tok = lines[k].split(b" ")
            i = draw(st.integers(0, len(tok) - 1))
            if op == "swap":
                j = draw(st.integers(0, len(tok) - 1))
                tok[i], tok[j] = tok[j], tok[i]
            else:
                tok[i] = draw(st.sampled_from(EXTREME)).encode("utf-8")
            lines[k] = b" ".join(tok)
        elif op == "truncate" and lines[k]:
            lines[k] = lines[k][: draw(st.integers(0, len(lines[k]) - 1))]
    return b"\n".join(lines)


def inputs(seed: bytes) -> st.SearchStrategy[bytes]:
    """Arbitrary bytes, or a mutation of ``seed``."""
    return st.one_of(st.binary(max_size=2000), mutated(seed))


@pytest.fixture(scope="module")
def scratch() -> Iterator[Path]:
    """One folder for the whole module (Hypothesis reuses it across examples)."""
    with tempfile.TemporaryDirectory(prefix="slamstop-fuzz-") as tmp:
        yield Path(tmp)


def parses_or_refuses(read: Callable[[], object]) -> None:
    """The property: the reader returns, or raises a SlamstopError (anything else fails)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with contextlib.suppress(SlamstopError):
            read()


# ----------------------------------------------------------------------------- seeds

G2O = (
    b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0.1\nVERTEX_SE2 2 1 1 1.5\n"
    b"EDGE_SE2 0 1 1 0 0.1 100 0 0 100 0 1000\nEDGE_SE2 1 2 0 1 1.4 100 0 0 100 0 1000\n"
    b"EDGE_SE2 2 0 -1 0 -1.5 50 1 0 50 0 500\nFIX 0\n# comment\n"
)
TORO = b"VERTEX2 0 0 0 0\nVERTEX2 1 1 0 0\nEDGE2 0 1 1 0 0 100 0 100 1000 0 0\n"


def _flaser(k: int) -> bytes:
    return (
        f"FLASER 8 {' '.join(['1.5'] * 7)} 81.9 {0.1 * k} 0 0 {0.1 * k} 0 0 {k * 0.2:.3f} host {k * 0.2:.3f}\n".encode()
    )


def _robotlaser(k: int) -> bytes:
    return (
        f"ROBOTLASER1 0 -1.570796 3.141593 0.785398 81.9 0.01 0 5 1 1 1 1 1 0 {0.1 * k} 0 0 {0.1 * k} 0 0 "
        f"0 0 0.5 0.5 0 {k * 0.2:.3f} host {k * 0.2:.3f}\n"
    ).encode()


CARMEN = (
    b"# CARMEN log\nPARAM robot_width 0.5\n"
    + b"".join(_flaser(k) for k in range(6))
    + b"ODOM 0 0 0 0 0 0 0.1 host 0.1\nODOM 0.5 0 0 0 0 0 0.9 host 0.9\n"
)
ROBOTLASER = b"".join(_robotlaser(k) for k in range(6))
RAWLASER = (
    b"PARAM robot_frontlaser_offset 0.1 host 0\n"
    + b"".join(f"ODOM {0.1 * k} 0 {0.5 * k} 0 0 0 {k * 0.2:.3f} host {k * 0.2:.3f}\n".encode() for k in range(7))
    + b"".join(f"RAWLASER1 0 -1.570796 3.141593 0.785398 81.9 0.01 0 5 1 1 1 1 1 0 {k * 0.2 + 0.1:.3f} host "
               f"{k * 0.2 + 0.1:.3f}\n".encode() for k in range(6))
)
MAP_YAML = (
    b"image: m.pgm\nresolution: 0.05\norigin: [-1.0, -1.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
)
PGM = b"P5\n4 3\n255\n" + bytes([0, 254, 205, 254] * 3)
STEPS = "".join(
    json.dumps({**RECORD, "step": k, "time_s": 2.0 * k, "truth": {"coverage": 0.1 * k}}) + "\n" for k in range(4)
).encode()
TUM = b"# timestamp x y z qx qy qz qw\n0.0 0 0 0 0 0 0 1\n0.5 1 0 0 0 0 0.2 0.98\n"
RELATIONS = b"0.0 0.5 1 0 0 0 0 0.1\n0.5 1.0 0 1 0 0 0 -0.2\n"


# ----------------------------------------------------------------------------- readers


@given(data=inputs(G2O) | mutated(TORO))
def test_posegraph_parses_or_refuses(scratch: Path, data: bytes) -> None:
    p = scratch / "g.g2o"
    p.write_bytes(data)
    parses_or_refuses(lambda: parse_posegraph(p))


@given(data=inputs(G2O))
def test_dopt_of_a_parsed_graph_or_refuses(scratch: Path, data: bytes) -> None:
    """Past the parser: the optimality report of whatever parses (graph/sparse.py errors)."""
    from slamstop.graph.report import optimality_report

    p = scratch / "r.g2o"
    p.write_bytes(data)
    parses_or_refuses(lambda: optimality_report(str(p), exact=True))


@given(data=inputs(CARMEN) | mutated(ROBOTLASER) | mutated(RAWLASER), compressed=st.sampled_from(["", ".gz", ".bz2"]))
def test_carmen_parses_or_refuses(scratch: Path, data: bytes, compressed: str) -> None:
    p = scratch / f"log.clf{compressed}"
    if compressed == ".gz":
        import gzip

        payload = gzip.compress(data) if data[:1] != b"\x00" else data  # a raw (not gzip) file too
    elif compressed == ".bz2":
        import bz2

        payload = bz2.compress(data) if data[:1] != b"\x00" else data
    else:
        payload = data
    p.write_bytes(payload)
    parses_or_refuses(lambda: read_carmen(p))


@given(yaml_text=inputs(MAP_YAML), pgm=inputs(PGM))
def test_map_yaml_and_pgm_parse_or_refuse(scratch: Path, yaml_text: bytes, pgm: bytes) -> None:
    (scratch / "m.pgm").write_bytes(pgm)
    (scratch / "m.yaml").write_bytes(yaml_text)
    parses_or_refuses(lambda: read_map_yaml(scratch / "m.yaml"))


@st.composite
def pgm_headers(draw: st.DrawFn) -> bytes:
    """PNM files with random magic, sizes (up to 10^6) and maxval, and random data."""
    magic = draw(st.sampled_from([b"P1", b"P2", b"P3", b"P4", b"P5", b"P6", b"P7", b"P9"]))
    w, h = draw(st.integers(-2, 10**6)), draw(st.integers(-2, 10**6))
    maxval = draw(st.sampled_from([b"", b"0", b"1", b"255", b"256", b"65535", b"65536", b"-1"]))
    return magic + b"\n" + f"{w} {h}".encode() + b"\n" + maxval + b"\n" + draw(st.binary(max_size=200))


@given(pgm=pgm_headers())
def test_pgm_headers_parse_or_refuse(scratch: Path, pgm: bytes) -> None:
    (scratch / "h.pgm").write_bytes(pgm)
    (scratch / "h.yaml").write_bytes(MAP_YAML.replace(b"m.pgm", b"h.pgm"))
    parses_or_refuses(lambda: read_map_yaml(scratch / "h.yaml"))


@given(data=inputs(STEPS))
def test_steps_jsonl_parses_or_refuses(scratch: Path, data: bytes) -> None:
    p = scratch / "steps.jsonl"
    p.write_bytes(data)
    parses_or_refuses(lambda: read_steps(p))
    parses_or_refuses(lambda: read_steps(p, OrderedRecords()))


@given(data=inputs(TUM))
def test_tum_parses_or_refuses(scratch: Path, data: bytes) -> None:
    p = scratch / "t.tum"
    p.write_bytes(data)
    parses_or_refuses(lambda: read_tum(p))


@given(data=inputs(RELATIONS))
def test_relations_parse_or_refuse(scratch: Path, data: bytes) -> None:
    p = scratch / "relations.txt"
    p.write_bytes(data)
    parses_or_refuses(lambda: read_relations(p))


SPEC_ALPHABET = st.sampled_from(
    [*"anylgmtpors_:=,()0123456789.-e ", "any(", "all(", "gamma", "temporal", "window=", "threshold=", "limit_s="]
)


@given(text=st.text(max_size=200) | st.lists(SPEC_ALPHABET, max_size=60).map("".join))
def test_criterion_specs_parse_or_refuse(text: str) -> None:
    parses_or_refuses(lambda: parse_criterion(text))


CONFIG_YAML = dump_config().encode()


@given(data=inputs(CONFIG_YAML))
def test_config_yaml_parses_or_refuses(data: bytes) -> None:
    text = data.decode("utf-8", errors="replace")
    parses_or_refuses(lambda: parse_config(text, "fuzz.yaml"))


# found by the campaign (docs/reliability.md): a record length of 2^63 (OverflowError), of 2^56 (MemoryError)
@example(data=b"\x01\x00\x00\x00\x00\x00\x00\x00\x80", kind=".mcap")
@example(data=b"\x01\x00\x00\x00\x00\x00\x00\x00\x01", kind=".mcap")
@given(data=st.binary(max_size=3000), kind=st.sampled_from([".mcap", ".bag", ".db3"]))
def test_bags_parse_or_refuse(scratch: Path, data: bytes, kind: str) -> None:
    pytest.importorskip("rosbags", reason="the 'bags' extra is not installed")
    from slamstop.io.bags import read_bag

    p = scratch / f"b{kind}"
    prefix = {".mcap": b"\x89MCAP0\r\n", ".bag": b"#ROSBAG V2.0\n", ".db3": b"SQLite format 3\x00"}[kind]
    p.write_bytes(prefix + data if data[:1] != b"\x00" else data)
    parses_or_refuses(lambda: read_bag(p))


# ----------------------------------------------------------------------------- round trips

finite = st.floats(-1e6, 1e6, allow_nan=False, width=64)


@given(n=st.integers(2, 8), fmt=st.sampled_from(["g2o", "toro"]), data=st.data())
def test_posegraph_round_trip(scratch: Path, n: int, fmt: str, data: st.DataObject) -> None:
    poses = np.array(data.draw(st.lists(st.tuples(finite, finite, st.floats(-3.14, 3.14)), min_size=n, max_size=n)))
    m = data.draw(st.integers(1, 10))
    pairs = data.draw(
        st.lists(
            st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)).filter(lambda e: e[0] != e[1]),
            min_size=m,
            max_size=m,
        )
    )
    ei, ej = np.array([a for a, _ in pairs]), np.array([b for _, b in pairs])
    meas = np.array(data.draw(st.lists(st.tuples(finite, finite, finite), min_size=m, max_size=m)))
    root = np.array(data.draw(st.lists(st.lists(st.floats(-10, 10), min_size=3, max_size=3), min_size=3, max_size=3)))
    info = np.stack([root @ root.T + (k + 1) * np.eye(3) for k in range(m)])
    p = scratch / f"rt.{fmt}"
    p.write_text(format_posegraph(poses, ei, ej, meas, info, fmt=fmt))
    back = parse_posegraph(p)
    assert back.format == fmt and np.array_equal(back.ids, np.arange(n))
    assert back.poses is not None and np.array_equal(back.poses, poses)
    assert np.array_equal(back.edge_i, ei) and np.array_equal(back.edge_j, ej)
    assert np.array_equal(back.measurements, meas) and np.array_equal(back.information, info)


record_values = st.fixed_dictionaries(
    {
        "time_s": st.floats(0, 1e9),
        "distance_m": st.floats(0, 1e9),
        "nodes": st.integers(0, 2**63 - 1),
        "edges": st.integers(0, 10**6),
        "loop_closures": st.integers(0, 10**6),
        "optimizations": st.integers(0, 10**6),
        "log_spanning_trees": st.floats(-1e300, 1e300),
        "d_opt": st.floats(0, 1e300),
        "known_area_m2": st.floats(0, 1e12),
        "entropy": st.floats(0, 1e12),
        "frontiers": st.none() | st.integers(0, 1000),
        "best_utility": st.none() | st.floats(-1e300, 1e300),
        "truth": st.none()
        | st.dictionaries(st.text(max_size=8), st.floats(-1e6, 1e6) | st.integers(-5, 5), max_size=3),
    }
)


@given(rows=st.lists(record_values, max_size=6))
def test_steps_round_trip(scratch: Path, rows: list[dict[str, Any]]) -> None:
    times = sorted(r["time_s"] for r in rows)
    records = [StepRecord(step=k, **{**r, "time_s": t}) for k, (r, t) in enumerate(zip(rows, times, strict=True))]
    p = scratch / "rt.jsonl"
    write_steps(p, records)
    assert read_steps(p, OrderedRecords()) == records


@given(
    rows=st.lists(st.tuples(st.floats(0, 1e6), finite, finite, st.floats(-3.14159, 3.14159)), min_size=1, max_size=8)
)
def test_tum_round_trip(scratch: Path, rows: list[tuple[float, float, float, float]]) -> None:
    a = np.array(rows)
    p = scratch / "rt.tum"
    write_tum(p, a[:, 0], a[:, 1:])
    t, poses = read_tum(p)
    assert np.allclose(t, a[:, 0], atol=1e-6) and np.allclose(poses[:, :2], a[:, 1:3], atol=1e-6)
    assert np.allclose(np.angle(np.exp(1j * (poses[:, 2] - a[:, 3]))), 0, atol=1e-6)


cells = st.sampled_from([-1, 0, 100])
rectangular = st.integers(1, 6).flatmap(
    lambda w: st.lists(st.lists(cells, min_size=w, max_size=w), min_size=1, max_size=6)
)


@given(grid=rectangular, resolution=st.floats(1e-3, 10), ox=finite, oy=finite)
def test_map_round_trip(scratch: Path, grid: list[list[int]], resolution: float, ox: float, oy: float) -> None:
    g = np.array(grid)
    assert g.ndim == 2
    write_map_yaml(scratch / "rt.yaml", g, resolution, (ox, oy))
    back = read_map_yaml(scratch / "rt.yaml")
    assert np.array_equal(back.grid, g) and back.resolution == resolution and back.origin == (ox, oy, 0.0)


@given(
    spec=st.sampled_from(
        [
            "gamma",
            "temporal:limit_s=600",
            "coverage:threshold=0.9",
            "frontiers",
            "gamma_span:window_s=30",
            "gamma_smooth",
        ]
    ),
    threshold=st.floats(0.01, 100),
    window=st.integers(1, 2**63 - 1),
    nest=st.sampled_from(["{}", "any({},temporal:limit_s=5)", "all(any({}))"]),
)
def test_criterion_spec_round_trip(spec: str, threshold: float, window: int, nest: str) -> None:
    text = nest.format(f"gamma:threshold={threshold!r},window={window}" if spec == "gamma" else spec)
    try:
        criterion = parse_criterion(text)
    except SlamstopError:
        assume(False)
    assert parse_criterion(format_criterion(criterion)) == criterion


# ~35 ms an example, nearly all of it PyYAML (pure Python) writing and reading the whole file
@given(seed=st.integers(0, 2**31), max_time=st.floats(1, 1e6), threshold=st.floats(0.01, 1.0))
def test_config_round_trip(seed: int, max_time: float, threshold: float) -> None:
    cfg = RunConfig().with_values({"sim.seed": seed, "sim.max_time": max_time, "slam.loop_min_score": threshold})
    back = parse_config(dump_config(cfg))  # one dump and one load of the whole file
    assert back == cfg and math.isfinite(back.sim.max_time)
