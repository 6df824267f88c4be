import json
import math

import pytest

from slamstop import ConfigError, FormatError
from slamstop.bench.sweep import criterion_slug, run_bench, world_label
from slamstop.bench.table import read_csv
from slamstop.config import PAPER_CRITERIA, BenchConfig, RunConfig, dump_config, get_preset, paper_worlds, parse_config
from slamstop.io.steplog import read_steps
from slamstop.stopping import StepRecord, replay

CRITERIA = ("temporal:limit_s=30", "frontiers", "coverage:fraction=0.999", "gamma:threshold=2,window=3")


@pytest.fixture(scope="module")
def small_bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    cfg = RunConfig().with_values({"bench.worlds": ["room"], "bench.seeds": 2, "bench.jobs": 2,
                                   "stopping.criteria": list(CRITERIA), "stopping.stop_when_done": True,
                                   "sim.max_time": 45.0})
    rows = run_bench(cfg, out)
    return out, rows


def test_small_bench_writes_table_csv_and_figures(small_bench):
    out, rows = small_bench
    assert len(rows) == 2 * len(CRITERIA)
    assert read_csv(out / "results.csv")[0].keys() == rows[0].keys()
    table = (out / "table.md").read_text()
    assert table.count("| room |") == len(CRITERIA)
    assert r"\begin{tabular}" in (out / "table.tex").read_text()
    for seed in (0, 1):
        for kind in ("gamma", "triggers", "trajectory"):
            for ext in ("png", "svg"):
                assert (out / "figures" / f"room_seed{seed}_{kind}.{ext}").stat().st_size > 1000
    bench = json.loads((out / "bench.json").read_text())
    assert [r["seed"] for r in bench["runs"]] == [0, 1]


def test_rows_equal_an_independent_replay(small_bench):
    out, rows = small_bench
    for seed in (0, 1):
        records = read_steps(out / "room" / f"seed_{seed}" / "steps.jsonl", StepRecord.from_dict)
        assert records[-1].time_s <= 45.0 + 30.0  # one step may overrun the limit
        for trig in replay(records, list(CRITERIA)):
            row = next(r for r in rows if r["seed"] == seed and r["criterion"] == trig.criterion)
            assert row["fired"] == trig.fired
            if trig.fired:
                assert row["time_s"] == trig.time_s and row["nodes"] == trig.snapshot.nodes
                assert row["coverage_pct"] == pytest.approx(100 * trig.snapshot.truth["coverage"])
            else:
                assert math.isnan(row["time_s"])
        # temporal fires at the first record at or after 30 s, whatever else happens
        first = next(r for r in records if r.time_s >= 30.0)
        row = next(r for r in rows if r["seed"] == seed and r["criterion"] == "temporal:limit_s=30")
        assert row["step"] == first.step


def test_trigger_snapshots_saved(small_bench):
    out, rows = small_bench
    for r in rows:
        png = out / "room" / f"seed_{r['seed']}" / "triggers" / f"{criterion_slug(r['criterion'])}.png"
        assert png.exists() == bool(r["fired"])


def test_bad_bench_configs():
    with pytest.raises(ConfigError, match=r"bench.seeds must be an integer in \[1, 100000\], got 0"):
        BenchConfig(seeds=0)
    with pytest.raises(ConfigError, match=r"bench.first_seed must be an integer >= 0, got -1"):
        BenchConfig(first_seed=-1)
    with pytest.raises(ConfigError, match=r"bench\.worlds must list at least one entry"):
        BenchConfig(worlds=())
    with pytest.raises(ConfigError, match="unknown preset 'nope'"):
        get_preset("nope")
    with pytest.raises(ConfigError, match="window"):
        RunConfig().with_values({"stopping.criteria": ["gamma:window=0"]})
    with pytest.raises(ConfigError, match="at least one criterion"):
        run_bench(RunConfig().with_values({"bench.worlds": ["room"], "bench.seeds": 1}), "/nonexistent/never")
    with pytest.raises((ConfigError, FormatError), match="nowhere"):
        run_bench(RunConfig().with_values({"bench.worlds": ["nowhere.yaml"], "stopping.criteria": ["gamma"]}),
                  "/nonexistent/never")


def test_presets_and_dump(tmp_path):
    paper = get_preset("paper")
    assert paper.stopping.criteria == PAPER_CRITERIA and paper.bench.seeds >= 5 and paper.sim.max_time == 1800.0
    assert paper.stopping.stop_when_done  # the paper's protocol: every criterion checked in the same run
    assert get_preset("paper-all").stopping.criteria == (*PAPER_CRITERIA, "frontiers")
    assert parse_config(dump_config("paper")) == paper
    assert paper_worlds(tmp_path) == ("bookstore", "house")  # no AWS maps there: the look-alike presets
    assert "gamma:threshold=2,window=3" in dump_config("paper")
    assert world_label("/x/aws_bookstore/map.yaml") == "aws_bookstore" and world_label("house") == "house"


def test_a_note_when_the_preset_falls_back_to_the_look_alikes(tmp_path, monkeypatch, capsys):
    import argparse

    import slamstop.config
    from slamstop.cli import _note_look_alikes

    monkeypatch.setattr(slamstop.config, "SHARED_MAPS", tmp_path)      # no AWS maps there
    _note_look_alikes(argparse.Namespace(world=None, config=None))
    err = capsys.readouterr().err
    assert err.startswith(f"note: the AWS maps are not in {tmp_path}: ")
    assert "look-alike worlds bookstore and house" in err
    _note_look_alikes(argparse.Namespace(world=["house"], config=None))   # worlds given: no note
    _note_look_alikes(argparse.Namespace(world=None, config="run.yaml"))  # a config file: its worlds
    for name in ("aws_bookstore", "aws_small_house"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "map.yaml").write_text("image: map.pgm\n")
    _note_look_alikes(argparse.Namespace(world=None, config=None))      # the maps are there
    assert capsys.readouterr().err == ""
