"""Generated worlds through the CLI: `world show`, a short `explore`, and the run folder
recording the spec so the run repeats with --config."""

from __future__ import annotations

import json

import numpy as np
import pytest

from slamstop.bench.sweep import bench_runs, world_label
from slamstop.cli import main
from slamstop.config import RunConfig, load_config
from slamstop.sim import generate_world, load_world


def test_world_show_draws_a_generated_office(tmp_path, capsys):
    out = tmp_path / "office.png"
    assert main(["world", "show", "office:size=40x30,seed=5", "--out", str(out), "--noiseless"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "office:size=40x30,seed=5" in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir()] == ["office.png"]


def test_bench_folders_are_named_by_the_canonical_spec(tmp_path):
    cfg = RunConfig().with_values({"bench.worlds": ["office:seed=1,size=20x15", "room"], "bench.seeds": 2})
    folders = [s.out_dir for s in bench_runs(cfg, tmp_path)]
    assert folders[:2] == [str(tmp_path / "office_size=20x15_seed=1" / f"seed_{k}") for k in (0, 1)]
    assert world_label("office:size=20x15,seed=1") == "office_size=20x15_seed=1"
    later = bench_runs(cfg.with_values({"bench.first_seed": 20}), tmp_path)
    assert [s.config.sim.seed for s in later] == [20, 21, 20, 21]
    assert later[1].out_dir == str(tmp_path / "office_size=20x15_seed=1" / "seed_21")


@pytest.mark.slow
def test_explore_a_generated_office_and_repeat_its_world_from_the_config(tmp_path, capsys):
    spec = "office:size=20x15,seed=1"
    out = tmp_path / "run"
    assert main(["explore", "--world", spec, "--seed", "2", "--max-time", "120", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["summary"]
    assert summary["world"] == spec and summary["seed"] == 2 and summary["collisions"] == 0
    assert summary["steps"] >= 3
    run = json.loads((out / "run.json").read_text())
    cfg = load_config(out / "config.yaml")
    assert cfg.sim.world == spec and cfg.sim.seed == 2
    # the config rebuilds the same world, start pose included
    again = load_world(cfg.sim.world, cfg.sim.seed, close_gaps=cfg.sim.close_gaps)
    np.testing.assert_array_equal(again.occupied, generate_world(spec).occupied)
    assert again.start.tolist() == pytest.approx(run["start_pose_world"])
    assert again.start.tolist() != generate_world(spec, 0).start.tolist()  # the run seed moved it
