"""The error contract over the CLI (issue 14): every bad input is one line on stderr, exit 2,
naming the file (and line), no traceback, nothing written. One row per case of the issue's list,
grouped by reader and by command; each row builds its input in tmp_path."""

from __future__ import annotations

import json
import os
import re
import signal
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from slamstop.cli import main

from _records import RECORD  # tests/ is on sys.path (rootdir conftest)


def _flaser(x: float | str, t: float, r: str = "1.0") -> str:
    return f"FLASER 180 {' '.join([r] * 180)} {x} 0 0 {x} 0 0 {t} host {t}\n"


def _g2o_k4(info: Callable[[int, int], str]) -> str:
    """Four vertices and all six edges; ``info(i, j)`` gives the diagonal of edge i-j."""
    text = "".join(f"VERTEX_SE2 {i} {i} {i % 2} 0\n" for i in range(4))
    for i in range(4):
        for j in range(i + 1, 4):
            v = info(i, j)
            text += f"EDGE_SE2 {i} {j} 1 0 0 {v} 0 0 {v} 0 {v}\n"
    return text


def _steps(*records: dict[str, object]) -> str:
    return "".join(json.dumps({**RECORD, **r}) + "\n" for r in records)


def _map(tmp: Path, pgm: bytes, yaml_text: str = "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n") -> str:
    (tmp / "m.pgm").write_bytes(pgm)
    (tmp / "m.yaml").write_text(yaml_text)
    return str(tmp / "m.yaml")


def _write(tmp: Path, name: str, text: str) -> str:
    (tmp / name).write_text(text)
    return str(tmp / name)


def _bytes(tmp: Path, name: str, data: bytes) -> str:
    (tmp / name).write_bytes(data)
    return str(tmp / name)


def _fifo(tmp: Path, name: str) -> str:
    os.mkfifo(tmp / name)
    return str(tmp / name)


def _map_with_fifo_image(tmp: Path) -> str:
    _fifo(tmp, "m.pgm")
    return _write(tmp, "m.yaml", "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")


def _dir(tmp: Path, name: str) -> str:
    (tmp / name).mkdir()
    return str(tmp / name)


OUT = "{out}"  # replaced by tmp/out: a folder or a file that must not appear
OK_PGM = b"P5\n10 10\n255\n" + bytes([254] * 100)

# id -> (argv builder, regex the one line must match (after "slamstop CMD: error: "))
CASES: dict[str, tuple[Callable[[Path], list[str]], str]] = {
    # g2o / TORO (io/posegraph.py, graph/sparse.py)
    "g2o id 2^63": (
        lambda t: ["dopt", _write(t, "a.g2o", "VERTEX_SE2 9223372036854775808 0 0 0\n")],
        r"a\.g2o:1: id 9223372036854775808 is beyond the id limit \|id\| <= 2\^63 - 1",
    ),
    "g2o edge to 2^64": (
        lambda t: ["dopt", _write(t, "a.g2o", "EDGE_SE2 0 18446744073709551616 1 0 0 1 0 0 1 0 1\n")],
        r"a\.g2o:1: id 18446744073709551616 is beyond the id limit",
    ),
    "g2o 4301-digit id": (
        lambda t: ["dopt", _write(t, "a.g2o", f"VERTEX_SE2 {'9' * 4301} 0 0 0\n")],
        r"a\.g2o:1: id '9{30,}'… \(4301 characters\) is beyond the id limit",
    ),
    "g2o information 1e300 beside 1": (
        lambda t: ["dopt", _write(t, "a.g2o", _g2o_k4(lambda i, j: "1e300" if (i, j) == (1, 2) else "1"))],
        r"a\.g2o: matrix is numerically singular: its diagonal spans .* too many orders of magnitude",
    ),
    "g2o information 1e300 --exact": (
        lambda t: ["dopt", "--exact", _write(t, "a.g2o", _g2o_k4(lambda i, j: "1e300" if (i, j) == (1, 2) else "1"))],
        r"a\.g2o: matrix is numerically singular",
    ),
    "g2o FIFO": (lambda t: ["dopt", _fifo(t, "a.g2o")], r"a\.g2o: is a FIFO \(named pipe\), not a regular file"),
    "g2o device": (lambda t: ["dopt", "/dev/zero"], r"/dev/zero: is a character device, not a regular file"),
    "g2o directory": (lambda t: ["dopt", str(t)], r": is a directory, not a regular file"),
    "g2o not UTF-8": (
        lambda t: ["dopt", _bytes(t, "b.g2o", b"VERTEX_SE2 0 0 0 0\n\xff\n")],
        r"b\.g2o:2: not UTF-8 text",
    ),
    # CARMEN (io/carmen.py)
    "carmen odometry 1e9": (
        lambda t: [
            "slam",
            _write(t, "a.clf", "".join(_flaser(1e9 if k == 5 else 0.1 * k, 0.1 * k) for k in range(20))),
            "--out",
            OUT,
        ],
        r"a\.clf:6: FLASER laser pose 1e\+09 0 0: beyond the limit \|x\|, \|y\|, \|theta\| <= 1e\+06",
    ),
    "carmen odometry 1e308": (
        lambda t: [
            "slam",
            _write(t, "a.clf", "".join(_flaser("1e308" if k == 3 else 0.1 * k, k) for k in range(20))),
            "--out",
            OUT,
        ],
        r"a\.clf:4: FLASER laser pose 1e\+308 0 0: beyond the limit",
    ),
    "carmen ODOM 1e9": (
        lambda t: [
            "slam",
            _write(t, "a.clf", "ODOM 1e9 0 0 0 0 0 0.5 host 0.5\n" + "".join(_flaser(0.1 * k, k) for k in range(5))),
            "--out",
            OUT,
        ],
        r"a\.clf:1: ODOM pose 1e\+09 0 0: beyond the limit",
    ),
    "carmen timestamp 1e300": (
        lambda t: ["slam", _write(t, "a.clf", _flaser(0, 1e300)), "--out", OUT],
        r"a\.clf:1: FLASER timestamp 1e\+300: beyond the limit \|t\| <= 1e\+11 s",
    ),
    "carmen time back 4.4 s": (
        lambda t: [
            "slam",
            _write(t, "a.clf", "".join(_flaser(0.3 * k, 0.1 if k == 10 else 0.5 * k) for k in range(40))),
            "--out",
            OUT,
        ],
        r"a\.clf:11: FLASER timestamp 0\.100000 goes back 4\.400 s \(line 10 has 4\.500000; "
        r"at most 1 s of clock jitter is accepted\): the log is out of order",
    ),
    "carmen all ranges 0": (
        lambda t: ["slam", _write(t, "a.clf", "".join(_flaser(0.1 * k, k, "0.0") for k in range(5))), "--out", OUT],
        r"a\.clf: every reading of the 5 FLASER scans is 0: nothing to map",
    ),
    "carmen FIFO": (lambda t: ["slam", _fifo(t, "a.clf"), "--out", OUT], r"a\.clf: is a FIFO"),
    "carmen directory": (lambda t: ["slam", str(t), "--out", OUT], r": is a directory, not a regular file"),
    "bag FIFO": (lambda t: ["slam", _fifo(t, "a.mcap"), "--out", OUT], r"a\.mcap: is a FIFO"),
    # steps.jsonl (io/steplog.py, stopping/record.py)
    "steps 4301-digit integer": (
        lambda t: ["replay", _write(t, "s.jsonl", _steps({}).replace('"nodes": 1', '"nodes": ' + "9" * 4301))],
        r"s\.jsonl:1: invalid JSON: Exceeds the limit \(4300 digits\)",
    ),
    "steps integer 2^63": (
        lambda t: ["replay", _write(t, "s.jsonl", _steps({"nodes": 2**63}))],
        r"s\.jsonl:1: key 'nodes' is beyond the limit 2\^63 - 1",
    ),
    "steps nested 1000": (
        lambda t: ["replay", _write(t, "s.jsonl", "[" * 1000 + "]" * 1000 + "\n")],
        r"s\.jsonl:1: JSON nested deeper than the limit of 64 levels",
    ),
    "steps object nested 1000": (
        lambda t: ["replay", _write(t, "s.jsonl", '{"a": ' + "[" * 1000 + "]" * 1000 + "}\n")],
        r"s\.jsonl:1: JSON nested deeper than the limit",
    ),
    "steps NaN time": (
        lambda t: [
            "replay",
            _write(t, "s.jsonl", _steps({}) + _steps({"step": 1}).replace('"time_s": 0.0', '"time_s": NaN')),
        ],
        r"s\.jsonl:2: key 'time_s' must be finite and >= 0, got nan",
    ),
    "steps NaN then back": (
        lambda t: [
            "replay",
            _write(
                t,
                "s.jsonl",
                _steps({})
                + _steps({"step": 1}).replace('"time_s": 0.0', '"time_s": NaN')
                + _steps({"step": 2, "time_s": -1.0}),
            ),
        ],
        r"s\.jsonl:2: key 'time_s' must be finite",
    ),
    "steps time back": (
        lambda t: ["replay", _write(t, "s.jsonl", _steps({}, {"step": 1, "time_s": 5.0}, {"step": 2, "time_s": 2.0}))],
        r"s\.jsonl:3: step 2: time_s 2\.0 goes back \(previous step 1 at 5\.0\)",
    ),
    "steps step repeats": (
        lambda t: ["replay", _write(t, "s.jsonl", _steps({}, {"step": 0, "time_s": 1.0}))],
        r"s\.jsonl:2: step records out of order: step 0 after step 0",
    ),
    "steps infinite distance": (
        lambda t: ["replay", _write(t, "s.jsonl", _steps({}).replace('"distance_m": 0.0', '"distance_m": Infinity'))],
        r"s\.jsonl:1: key 'distance_m' must be finite and >= 0, got inf",
    ),
    "steps FIFO": (lambda t: ["replay", _fifo(t, "s.jsonl")], r"s\.jsonl: cannot read step log: is a FIFO"),
    "steps device": (lambda t: ["replay", "/dev/zero"], r"/dev/zero: cannot read step log: is a character device"),
    # criterion specs (stopping/spec.py, stopping/base.py)
    "spec window 2^63": (
        lambda t: ["replay", _write(t, "s.jsonl", _steps({})), "-c", "gamma:window=9223372036854775808"],
        r"gamma: parameter window is beyond the limit \|value\| <= 2\^63 - 1",
    ),
    "spec window 5000 digits": (
        lambda t: ["replay", _write(t, "s.jsonl", _steps({})), "-c", "gamma:window=" + "9" * 5000],
        r"parameter window is beyond the limit .*\(500\d characters\)",
    ),
    "spec any( 331 deep": (
        lambda t: ["replay", _write(t, "s.jsonl", _steps({})), "-c", "any(" * 331 + "gamma" + ")" * 331],
        r"nested deeper than the limit of 32 levels",
    ),
    "spec threshold 1e999": (
        lambda t: ["replay", _write(t, "s.jsonl", _steps({})), "-c", "gamma:threshold=1e999"],
        r"gamma: parameter threshold must be finite",
    ),
    # map_server YAML + PGM (io/mapserver.py), world show (cli.py, sim/world.py)
    "pgm P2 header on binary": (
        lambda t: ["world", "show", _map(t, b"P2\n4 4\n255\n" + bytes(range(16))), "--out", OUT + ".png"],
        r"m\.yaml:1: field 'image': cannot read image .*m\.pgm",
    ),
    "pgm missing maxval": (
        lambda t: ["world", "show", _map(t, b"P5\n4 4\n" + bytes(16)), "--out", OUT + ".png"],
        r"m\.yaml:1: field 'image': cannot read image .*Token too long",
    ),
    "pgm maxval 0": (
        lambda t: ["world", "show", _map(t, b"P5\n4 4\n0\n" + bytes(16)), "--out", OUT + ".png"],
        r"m\.yaml:1: field 'image': cannot read image .*maxval must be greater than 0",
    ),
    "pgm 20000x20000 header": (
        lambda t: ["world", "show", _map(t, b"P5\n20000 20000\n255\n" + bytes(100)), "--out", OUT + ".png"],
        r"m\.yaml:1: field 'image': .*m\.pgm is beyond the limit of 67108864 pixels",
    ),
    "pgm 9000x9000 header": (
        lambda t: ["world", "show", _map(t, b"P5\n9000 9000\n255\n" + bytes(100)), "--out", OUT + ".png"],
        r"m\.yaml:1: field 'image': .*m\.pgm is 9000 x 9000 pixels, beyond the limit of 67108864",
    ),
    "pgm truncated": (
        lambda t: ["world", "show", _map(t, b"P5\n100 100\n255\n" + bytes(10)), "--out", OUT + ".png"],
        r"m\.yaml:1: field 'image': cannot read image",
    ),
    "pgm FIFO": (
        lambda t: ["world", "show", _map_with_fifo_image(t), "--out", OUT + ".png"],
        r"m\.yaml:1: field 'image': image file is a FIFO",
    ),
    "map resolution 1e-300": (
        lambda t: [
            "world",
            "show",
            _map(t, OK_PGM, "image: m.pgm\nresolution: 1e-300\norigin: [0, 0, 0]\n"),
            "--out",
            OUT + ".png",
        ],
        r"m\.yaml:2: field 'resolution' 1e-300 m is beyond the limits \[1e-06, 1000\] m per pixel",
    ),
    "map origin 1e300": (
        lambda t: [
            "world",
            "show",
            _map(t, OK_PGM, "image: m.pgm\nresolution: 0.05\norigin: [1e300, 0, 0]\n"),
            "--out",
            OUT + ".png",
        ],
        r"m\.yaml:3: field 'origin' .* is beyond the limit",
    ),
    "map YAML nested 2000": (
        lambda t: [
            "world",
            "show",
            _write(t, "m.yaml", "image: " + "[" * 2000 + "]" * 2000 + "\n"),
            "--out",
            OUT + ".png",
        ],
        r"m\.yaml: invalid YAML: nested too deeply",
    ),
    "map YAML FIFO": (lambda t: ["world", "show", _fifo(t, "m.yaml"), "--out", OUT + ".png"], r"m\.yaml: is a FIFO"),
    "world show --close-gaps 1e9": (
        lambda t: ["world", "show", _map(t, OK_PGM), "--close-gaps", "1e9", "--out", OUT + ".png"],
        r"close_gaps \(1e\+09 m\) is beyond the limit of twice the size of the map",
    ),
    "world show --out /proc": (
        lambda t: ["world", "show", "room", "--out", "/proc/slamstop-test.png"],
        r"cannot write /proc/slamstop-test\.png: ",
    ),
    "world show --close-gaps nan (preset)": (
        lambda t: ["world", "show", "room", "--close-gaps", "nan", "--out", OUT + ".png"],
        r"close_gaps must be a distance >= 0 in metres, got nan",
    ),
    "world show --out FIFO": (
        lambda t: ["world", "show", "room", "--out", _fifo(t, "w.png")],
        r"cannot write .*w\.png: it is a FIFO \(named pipe\), not a regular file",
    ),
    "explore --bag FIFO": (
        lambda t: ["explore", "--world", "room", "--max-time", "2", "--out", OUT, "--bag", _fifo(t, "b.mcap")],
        r"cannot write .*b\.mcap: it is a FIFO \(named pipe\), not a regular file",
    ),
    "config dump --preset ''": (lambda t: ["config", "dump", "--preset", ""], r"unknown preset ''"),
    "slam --fov 0": (
        lambda t: ["slam", _write(t, "a.clf", _flaser(0, 0)), "--fov", "0", "--out", OUT],
        r"--fov must be in \(0, 360\] degrees, got 0",
    ),
    "slam --fov nan": (
        lambda t: ["slam", _write(t, "a.clf", _flaser(0, 0)), "--fov", "nan", "--out", OUT],
        r"--fov must be in \(0, 360\] degrees, got nan",
    ),
    "slam --fov on a bag": (
        lambda t: ["slam", _write(t, "a.mcap", "x"), "--fov", "270", "--out", OUT],
        r"--fov: for CARMEN FLASER logs only \(.*a\.mcap is read as a bag",
    ),
    "slam --fov on ROBOTLASER1": (
        lambda t: ["slam", _write(t, "a.clf", "".join(
            f"ROBOTLASER1 0 -1.570796 3.141593 0.785398 81.9 0.01 0 5 1 1 1 1 1 0 {0.1 * k} 0 0 {0.1 * k} 0 0 "
            f"0 0 0.5 0.5 0 {k:.3f} host {k:.3f}\n" for k in range(3))), "--fov", "270", "--out", OUT],
        r"--fov: for FLASER lines only; .*a\.clf's ROBOTLASER1 lines state their own geometry",
    ),
    "slam --preset unknown": (
        lambda t: ["slam", _write(t, "a.clf", _flaser(0, 0)), "--preset", "log", "--out", OUT],
        r"unknown preset 'log' \(have: default, paper, paper-all, smoke, study, logs\)",
    ),
    "slam --preset and --config": (
        lambda t: ["slam", _write(t, "a.clf", _flaser(0, 0)), "--preset", "logs",
                   "--config", _write(t, "c.yaml", "slam:\n  loop_search: fixed\n"), "--out", OUT],
        r"give --config FILE or --preset NAME, not both",
    ),
    "world show --out DIR": (
        lambda t: ["world", "show", "room", "--out", _dir(t, "out.png")],
        r"cannot write .*out\.png: it is a directory",
    ),
    # TUM, relations (io/table.py), config YAML (config.py)
    "tum FIFO": (
        lambda t: ["evaluate", "relations", _fifo(t, "a.tum"), _write(t, "r.txt", "0 1 0 0 0 0 0 0\n")],
        r"a\.tum: is a FIFO",
    ),
    "relations device": (
        lambda t: ["evaluate", "relations", _write(t, "a.tum", "0 0 0 0 0 0 0 1\n"), "/dev/zero"],
        r"/dev/zero: is a character device",
    ),
    "config FIFO": (lambda t: ["config", "dump", "--config", _fifo(t, "c.yaml")], r"c\.yaml: is a FIFO"),
    "config nested 2000": (
        lambda t: ["config", "dump", "--config", _write(t, "c.yaml", "sim: " + "[" * 2000 + "]" * 2000)],
        r"c\.yaml: invalid YAML: nested too deeply",
    ),
    "config not UTF-8": (
        lambda t: ["config", "dump", "--config", _bytes(t, "c.yaml", b"sim:\n  seed: \xff\n")],
        r"c\.yaml:2: not UTF-8 text",
    ),
    # explore options (cli.py, config.py)
    "explore --max-time inf": (
        lambda t: ["explore", "--max-time", "inf", "--out", OUT],
        r"--max-time must be a positive number of seconds, got inf",
    ),
    "explore --out ''": (lambda t: ["explore", "--max-time", "1", "--out", ""], r"the output folder must not be empty"),
    # found by the second probe (docs/reliability.md): each a traceback, a hang or a run that never ends
    "explore --max-time 1e20": (
        lambda t: ["explore", "--max-time", "1e20", "--out", OUT],
        r"sim\.max_time must be a number in \(0, 10000000\], got 1e\+20",
    ),
    "bench --jobs 10^30": (
        lambda t: ["bench", "--preset", "smoke", "--jobs", "9" * 30, "--out", OUT],
        r"bench\.jobs must be an integer in \[1, 1024\], got 9{30}",
    ),
    "bench --seeds 10^30": (
        lambda t: ["bench", "--preset", "smoke", "--seeds", "9" * 30, "--out", OUT],
        r"bench\.seeds must be an integer in \[1, 100000\], got 9{30}",
    ),
    "explore --set sim.dt=1e-300": (
        lambda t: ["explore", "--max-time", "1", "--set", "sim.dt=1e-300", "--out", OUT],
        r"sim\.dt must be a finite number >= 0\.0001, got 1e-300",
    ),
    "explore --set sim.laser_beams=10^8": (
        lambda t: ["explore", "--max-time", "1", "--set", "sim.laser_beams=100000000", "--out", OUT],
        r"sim\.laser_beams must be an integer in \[2, 100000\], got 100000000",
    ),
    "explore --set sim.laser_max_range=1e300": (
        lambda t: ["explore", "--max-time", "1", "--set", "sim.laser_max_range=1e300", "--out", OUT],
        r"sim\.laser_max_range must be a number in \(0, 1000\], got 1e\+300",
    ),
    "explore --set explore.map_redraw=tiles": (
        lambda t: ["explore", "--max-time", "1", "--set", "explore.map_redraw=tiles", "--out", OUT],
        r"explore\.map_redraw must be one of 'rebuild', 'partial', 'move', got 'tiles'",
    ),
    "explore --set slam.loop_prior_gate=yes": (
        lambda t: ["explore", "--max-time", "1", "--set", "slam.loop_prior_gate=maybe", "--out", OUT],
        r"slam\.loop_prior_gate must be true or false, got 'maybe'",
    ),
    "tum position 1e308": (
        lambda t: ["evaluate", "relations", _write(t, "a.tum", "0 0 0 0 0 0 0 1\n1 -1e308 0 0 0 0 0 1\n"),
                   _write(t, "r.txt", "0 1 1 0 0 0 0 0\n")],
        r"a\.tum:2: x y z beyond the limit \|v\| <= 1e\+09 m",
    ),
    "relations position 1e308": (
        lambda t: ["evaluate", "relations", _write(t, "a.tum", "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n"),
                   _write(t, "r.txt", "# t1 t2 x y z roll pitch yaw\n0 1 1e308 0 0 0 0 0\n")],
        r"r\.txt:2: x y z beyond the limit",
    ),
    "study --seeds 10^6": (
        lambda t: ["study", "--preset", "smoke", "--seeds", "1000000", "--out", OUT],
        r"bench\.seeds must be an integer in \[1, 100000\], got 1000000",
    ),
}


@pytest.fixture
def deadline() -> Iterator[None]:
    """Fail (instead of hanging) when a case blocks, e.g. on a FIFO."""

    def expire(signum: int, frame: object) -> None:
        raise TimeoutError("the command blocked for 20 s")

    old = signal.signal(signal.SIGALRM, expire)
    signal.alarm(20)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_is_one_line_exit_2_nothing_written(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], deadline: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    build, pattern = CASES[case]
    work = tmp_path / "in"
    work.mkdir()
    monkeypatch.chdir(tmp_path)  # a run written "into the current folder" would show up here
    out = tmp_path / "out"
    argv = [a.replace(OUT, str(out)) for a in build(work)]
    before = sorted(p.name for p in tmp_path.iterdir())
    rc = main(argv)
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert rc == 2, captured.err
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert lines[0].startswith(f"slamstop {argv[0]}: error: ")
    assert re.search(pattern, lines[0]), lines[0]
    assert captured.out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no output folder or picture


def test_a_warning_is_one_line_too(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A library warning (a CARMEN line skipped) is one line, ``slamstop CMD: warning: ...``,
    not Python's two (file:line: Category: text, then the source line)."""
    log = _write(tmp_path, "a.clf", "FLASER \xff\n" + "".join(_flaser(0.1 * k, 0.1 * k) for k in range(5)))
    main(["slam", log, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.splitlines()
    warnings = [line for line in err if "warning" in line.lower()]
    assert warnings and all(line.startswith("slamstop slam: warning: ") for line in warnings), err
    assert re.search(r"a\.clf: skipped 1 malformed line\(s\); first at line 1", warnings[0]), warnings
    assert not any("RuntimeWarning" in line or "read_carmen(" in line for line in err), err
