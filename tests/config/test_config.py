"""slamstop.config: the RunConfig tree, YAML load/dump, --set overrides, presets, and the
command-line contract (--config reproduces a run bit for bit; errors are one line, exit 2)."""

from __future__ import annotations

import json
import math
import re

import pytest
import yaml

from slamstop.cli import main
from slamstop.config import (
    PRESETS,
    RunConfig,
    apply_overrides,
    dump_config,
    get_preset,
    load_config,
    parse_config,
    resolve_config,
    yaml_load,
)
from slamstop.errors import ConfigError, FormatError


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_dumps_to_a_file_that_loads_back_equal(name, tmp_path) -> None:
    cfg = get_preset(name)
    path = tmp_path / "c.yaml"
    path.write_text(dump_config(cfg))
    assert load_config(path) == cfg
    path.rename(tmp_path / "config.yaml")
    assert load_config(tmp_path) == cfg  # a run folder stands for its config.yaml
    # the dump lists every key of every section
    doc = yaml.safe_load(dump_config(cfg))
    for section in RunConfig.field_names():
        assert list(doc[section]) == list(getattr(cfg, section).to_dict())


def test_dump_has_the_field_comments() -> None:
    text = dump_config()
    assert "  # robot body radius (m)" in text and "\n  robot_radius: 0.2\n" in text
    assert "# minimum response of a sequential match" in text


def test_overrides_apply_in_order_and_are_checked() -> None:
    cfg = apply_overrides(RunConfig(), ["slam.loop_min_score=0.6", "sim.max_time=1e3", "bench.worlds=[room, house]",
                                        "stopping.stop=gamma", "slam.robust_kernel=null", "sim.seed=3", "sim.seed=4"])
    assert cfg.slam.loop_min_score == 0.6 and cfg.sim.max_time == 1000.0 and cfg.bench.worlds == ("room", "house")
    assert cfg.stopping.monitored() == ("gamma",) and cfg.slam.robust_kernel is None and cfg.sim.seed == 4
    assert RunConfig() == RunConfig.from_dict(RunConfig().to_dict())


@pytest.mark.parametrize("override, message", [
    ("slam.loop_min_scor=1", r"unknown key slam.loop_min_scor; did you mean 'loop_min_score'\?"),
    ("slamm.x=1", r"unknown key slamm; did you mean 'slam'\?"),
    ("slam=1", "bad key 'slam': give section.key"),
    ("noequals", "bad --set 'noequals': give KEY=VALUE"),
    ("slam.loop_min_score=1.5", r"slam.loop_min_score must be a number in \[0, 1\], got 1.5"),
    ("slam.robust_kernel=tukey", "slam.robust_kernel must be one of 'cauchy', 'huber', got 'tukey' \\(or null\\)"),
    ("stopping.criteria=[gamma:window=0]", r"stopping.criteria\[0\] is not a valid criterion .*window"),
    ("sim.max_time=.inf", r"sim.max_time must be a number in \(0, 10000000\], got inf"),
    ("explore.robot_radius=0.3", r"explore.robot_radius \(0.3\) must equal sim.robot_radius \(0.2\)"),
    ("bench.worlds=[]", "bench.worlds must list at least one entry"),
    ("sim.world=' '", "sim.world must not be empty"),
])
def test_bad_overrides_name_the_key(override, message) -> None:
    with pytest.raises(ConfigError, match=message):
        apply_overrides(RunConfig(), [override])


def test_yaml_reads_exponent_floats_without_a_dot() -> None:
    assert yaml_load("a: 1e-3\nb: -2E5\nc: 1.5e+2\nd: 12\ne: 1_000\n") == {
        "a": 0.001, "b": -200000.0, "c": 150.0, "d": 12, "e": 1000}
    assert parse_config("slam:\n  loop_max_sigma: 1e-1\n").slam.loop_max_sigma == 0.1


def test_config_file_errors(tmp_path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("slam:\n  node_distance: [\n")
    with pytest.raises(FormatError, match=r"bad.yaml:\d+: invalid YAML"):
        load_config(bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(FormatError, match="a config file must be a YAML mapping of sections"):
        load_config(bad)
    bad.write_text("explore:\n  max_v: -1\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: explore.max_v must be a finite number > 0, got -1"):
        load_config(bad)
    with pytest.raises(FormatError, match="no such config file"):
        load_config(tmp_path / "none.yaml")
    with pytest.raises(ConfigError, match="not both"):
        resolve_config(config_file=str(bad), preset="paper")
    assert parse_config("") == RunConfig()


def test_explore_config_file_reproduces_the_run_bit_for_bit(tmp_path, capsys) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["explore", "--world", "room", "--seed", "3", "--max-time", "30", "--criteria", "gamma",
                 "--criteria", "temporal:limit_s=10", "frontiers", "--set", "slam.loop_min_score=0.5",
                 "--set", "explore.max_candidates=6", "sim.laser_noise_std=0.02", "--out", str(a)]) == 0
    cfg = load_config(a / "config.yaml")
    assert cfg.stopping.criteria == ("gamma", "temporal:limit_s=10", "frontiers")  # repeated flags add up
    assert cfg.slam.loop_min_score == 0.5 and cfg.explore.max_candidates == 6 and cfg.sim.laser_noise_std == 0.02
    assert main(["explore", "--config", str(a / "config.yaml"), "--out", str(b)]) == 0
    for name in ("steps.jsonl", "trajectory.tum", "truth.tum", "graph.g2o", "config.yaml"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    # a changed setting changes the run (so the comparison above can fail)
    c = tmp_path / "c"
    assert main(["explore", "--config", str(a), "--set", "sim.laser_noise_std=0.01", "--out", str(c)]) == 0
    assert (a / "steps.jsonl").read_bytes() != (c / "steps.jsonl").read_bytes()
    capsys.readouterr()


def test_explore_json_is_one_object_on_stdout(tmp_path, capsys) -> None:
    assert main(["explore", "--world", "room", "--max-time", "8", "--criteria", "temporal:limit_s=4",
                 "--json", "--out", str(tmp_path / "r")]) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert doc["summary"]["world"] == "room" and doc["triggers"][0]["criterion"] == "temporal:limit_s=4"
    assert "room seed 0" in cap.err


@pytest.mark.parametrize("argv, message", [
    (["explore", "--world", "room", "--set", "slam.nope=1"], "unknown key slam.nope"),
    (["explore", "--world", "room", "--set", "explore.max_v=fast"], "explore.max_v must be a number, got 'fast'"),
    (["explore", "--config", "/nonexistent/c.yaml"], "no such config file"),
    (["bench", "--config", "/nonexistent/c.yaml", "--preset", "paper"], "not both"),
    (["replay", "x.jsonl", "--set", "stopping.criteria=[nope]"], r"stopping.criteria\[0\] is not a valid criterion"),
    (["config", "dump", "--set", "sim.seed=-1"], "sim.seed must be an integer >= 0, got -1"),
])
def test_cli_config_errors_are_one_line_exit_2(tmp_path, capsys, argv, message) -> None:
    if argv[0] in ("explore", "bench"):
        argv = [*argv, "--out", str(tmp_path / "out")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(message, err), err
    assert not (tmp_path / "out" / "steps.jsonl").exists()


def test_config_dump_cli_and_version(capsys) -> None:
    assert main(["config", "dump", "--preset", "smoke", "--set", "sim.seed=7"]) == 0
    cfg = parse_config(capsys.readouterr().out)
    assert cfg.sim.seed == 7 and cfg.bench.worlds == ("room",)
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.startswith("slamstop ")


def test_replay_takes_the_criteria_of_a_config(tmp_path, capsys) -> None:
    run = tmp_path / "r"
    assert main(["explore", "--world", "room", "--max-time", "12", "--out", str(run)]) == 0
    capsys.readouterr()
    assert main(["replay", str(run / "steps.jsonl"), "--config", str(run / "config.yaml"),
                 "--set", "stopping.criteria=[temporal:limit_s=5, frontiers]", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert [t["criterion"] for t in got] == ["temporal:limit_s=5", "frontiers"]
    assert got[0]["time_s"] is not None and got[0]["time_s"] >= 5 and not math.isnan(got[0]["time_s"])
