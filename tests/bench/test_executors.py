"""Sweeps: the local and the Ray executor give the same files; a sweep resumes where it stopped.

The sweep is 4 tiny runs: the ``room`` preset and a map-file world (``hall/map.yaml``, written
here), seeds 0 and 1, 10 simulated seconds each. The Ray tests start one local Ray (2 CPUs,
127.0.0.1, no dashboard) for the module; they skip when Ray is not installed, unless
``SLAMSTOP_REQUIRE_RAY=1`` (CI), which makes that a failure.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from slamstop import ConfigError, SlamstopError
from slamstop.bench.executors import LocalExecutor, RayExecutor, make_executor, run_packed, unpack_run
from slamstop.bench.sweep import bench_runs, run_bench, run_state
from slamstop.cli import main
from slamstop.config import RunConfig, dump_config
from slamstop.sim import load_world, make_world

CRITERIA = ["temporal:limit_s=5", "frontiers", "gamma:threshold=2,window=3"]
#: keys whose values are wall-clock times or name the output folder (they differ between any two sweeps)
CLOCK = {"wall_time_s", "real_time_factor", "out_dir"}


def _config(map_yaml: Path, **values: object) -> RunConfig:
    return RunConfig().with_values({"bench.worlds": ["room", str(map_yaml)], "bench.seeds": 2, "bench.jobs": 2,
                                    "stopping.criteria": CRITERIA, "sim.max_time": 10.0, **values})


def _strip(doc: object) -> object:
    """A JSON document without its wall-clock keys and the sweep's executor settings."""
    if isinstance(doc, dict):
        return {k: _strip(v) for k, v in doc.items() if k not in CLOCK and k not in ("executor", "address")}
    if isinstance(doc, list):
        return [_strip(v) for v in doc]
    return doc


def _tree(out: Path) -> dict[str, object]:
    """Every file of a bench folder: bytes, JSON without wall-clock keys; SVGs only by name
    (matplotlib writes the date and random ids into them, in any two runs)."""
    files: dict[str, object] = {}
    for p in sorted(out.rglob("*")):
        if not p.is_file():
            continue
        rel = p.relative_to(out).as_posix()
        if p.suffix == ".json":
            files[rel] = _strip(json.loads(p.read_text()))
        elif p.suffix == ".svg":
            files[rel] = "svg"
        else:
            files[rel] = p.read_bytes()
    return files


class SpyExecutor:
    """The local executor (one process), recording which runs it was given."""

    def __init__(self) -> None:
        self.given: list[str] = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass

    def run(self, tasks):
        self.given += [f"{s.label}/{s.config.sim.seed}" for s, _ in tasks]
        yield from LocalExecutor(1).run(tasks)


@pytest.fixture(scope="module")
def map_yaml(tmp_path_factory) -> Path:
    return make_world("room", 1).to_map_yaml(tmp_path_factory.mktemp("maps") / "hall" / "map.yaml")


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory, map_yaml) -> Path:
    out = tmp_path_factory.mktemp("local") / "sweep"
    run_bench(_config(map_yaml), out)
    return out


# --------------------------------------------------------------------------- local, resume


def test_the_sweep_has_four_complete_runs(local_sweep, map_yaml):
    bench = json.loads((local_sweep / "bench.json").read_text())
    assert bench["complete"] is True
    assert [(r["world"], r["seed"]) for r in bench["runs"]] == [("hall", 0), ("hall", 1), ("room", 0), ("room", 1)]
    specs = bench_runs(_config(map_yaml), local_sweep)
    assert [run_state(s, Path(s.out_dir)) for s in specs] == ["complete"] * 4
    assert (local_sweep / "room" / "seed_0" / "config.yaml").read_text() == dump_config(specs[0].config)
    # how the runs are executed is not part of a run's configuration
    other = bench_runs(_config(map_yaml, **{"bench.jobs": 1, "bench.executor": "ray"}), local_sweep)
    assert [s.config for s in other] == [s.config for s in specs]
    assert (specs[0].config.bench.jobs, specs[0].config.bench.executor) == (2, "local")


def test_resume_redoes_exactly_the_deleted_and_the_truncated_run(local_sweep, map_yaml, tmp_path):
    out = tmp_path / "sweep"
    shutil.copytree(local_sweep, out)
    before = _tree(out)
    shutil.rmtree(out / "room" / "seed_1")
    steps = out / "hall" / "seed_0" / "steps.jsonl"
    steps.write_bytes(steps.read_bytes()[: steps.stat().st_size // 2])  # cut inside a record
    (out / "results.csv").unlink()
    kept = {p: p.stat().st_mtime_ns for p in (out / "hall" / "seed_1").rglob("*")}
    spy, skipped = SpyExecutor(), []
    run_bench(_config(map_yaml), out, executor=spy, skipped=skipped.extend)
    assert sorted(spy.given) == ["hall/0", "room/1"]
    assert sorted((s.world, s.seed) for s in skipped) == [("hall", 1), ("room", 0)]
    assert {p: p.stat().st_mtime_ns for p in (out / "hall" / "seed_1").rglob("*")} == kept
    assert _tree(out) == before
    assert not [p.name for p in out.rglob(".*")]  # no hidden stage or set-aside folder left


def test_resume_of_a_complete_sweep_runs_nothing_and_rebuilds_the_tables(local_sweep, map_yaml, tmp_path):
    out = tmp_path / "sweep"
    shutil.copytree(local_sweep, out)
    (out / "table.md").write_text("stale")
    spy = SpyExecutor()
    # another executor and --jobs do not change what a run is: the runs are kept
    run_bench(_config(map_yaml, **{"bench.jobs": 1}), out, executor=spy)
    assert spy.given == []
    assert (out / "table.md").read_bytes() == (local_sweep / "table.md").read_bytes()


def test_a_sweep_extended_by_a_seed_runs_only_the_new_run(local_sweep, map_yaml, tmp_path):
    out = tmp_path / "sweep"
    shutil.copytree(local_sweep, out)
    spy = SpyExecutor()
    rows = run_bench(_config(map_yaml, **{"bench.worlds": ["room"], "bench.seeds": 3}), out, executor=spy)
    assert spy.given == ["room/2"]
    assert sorted({(r["world"], r["seed"]) for r in rows}) == [("room", 0), ("room", 1), ("room", 2)]
    assert (out / "hall" / "seed_0" / "run.json").is_file()  # runs outside the command are left alone


def test_partial_run_folder_is_done_again(local_sweep, map_yaml, tmp_path):
    out = tmp_path / "sweep"
    shutil.copytree(local_sweep, out)
    run_json = out / "room" / "seed_0" / "run.json"
    run_json.write_text(json.dumps({**json.loads(run_json.read_text()), "complete": False}))
    spy = SpyExecutor()
    run_bench(_config(map_yaml), out, executor=spy)
    assert spy.given == ["room/0"]
    assert json.loads(run_json.read_text())["complete"] is True


def test_a_run_folder_of_another_configuration_is_refused(local_sweep, map_yaml, tmp_path):
    out = tmp_path / "sweep"
    shutil.copytree(local_sweep, out)
    before = _tree(out)
    with pytest.raises(ConfigError, match=r"room/seed_0 holds a run of a different configuration "
                                          r"\(sim.max_time: 10.0 there, 12.0 now\); use --overwrite"):
        run_bench(_config(map_yaml, **{"sim.max_time": 12.0}), out, executor=SpyExecutor())
    assert _tree(out) == before  # nothing changed, bench.json still complete
    assert main(["bench", "--world", "room", "--seeds", "1", "--max-time", "12", "--criteria", *CRITERIA,
                 "--out", str(out), "--preset", "default"]) == 2


def test_interrupted_sweep_keeps_the_finished_runs_and_resumes(map_yaml, tmp_path):
    out = tmp_path / "sweep"
    cfg = _config(map_yaml, **{"bench.worlds": ["room"]})

    def stop(summary):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_bench(cfg, out, executor=LocalExecutor(1), progress=stop)
    bench = json.loads((out / "bench.json").read_text())
    assert (bench["complete"], bench["reason"]) == (False, "interrupted (KeyboardInterrupt)")
    assert sorted(p.name for p in (out / "room").iterdir()) == ["seed_0"]  # seed 1 never started
    spy = SpyExecutor()
    run_bench(cfg, out, executor=spy)
    assert spy.given == ["room/1"]
    assert json.loads((out / "bench.json").read_text())["complete"] is True


def test_a_folder_that_is_not_a_sweep_is_refused(map_yaml, tmp_path):
    out = tmp_path / "other"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(SlamstopError, match=r"other exists, is not empty and is not a sweep folder "
                                            r"\(no bench.json\); use --overwrite"):
        run_bench(_config(map_yaml), out, executor=SpyExecutor())
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_map_world_reaches_a_run_as_data_not_as_a_path(map_yaml, tmp_path):
    """What a Ray node gets: the world loaded on the driver; its map file need not exist there."""
    spec = bench_runs(_config(map_yaml), tmp_path / "driver" / "sweep")[2]
    world = load_world(str(map_yaml))
    moved = tmp_path / "gone"
    shutil.move(map_yaml.parent, moved)
    try:
        with pytest.raises(ConfigError, match="map YAML file not found"):
            load_world(str(map_yaml))
        from slamstop.bench.executors import _versions

        summary, files = run_packed(spec, world, _versions())
    finally:
        shutil.move(moved, map_yaml.parent)
    assert (summary.world, summary.seed, summary.out_dir) == ("hall", 0, spec.out_dir)
    assert {"hall/seed_0/run.json", "hall/seed_0/steps.jsonl", "figures/hall_seed0_gamma.png"} <= set(files)
    folder = tmp_path / "driver" / "sweep" / "hall" / "seed_0"
    unpack_run(files, folder)
    assert run_state(spec, folder) == "complete"
    with pytest.raises(SlamstopError, match=r"bad file name '\.\./x'"):
        unpack_run({"../x": b""}, tmp_path / "driver" / "sweep" / "hall" / "seed_1")


def test_a_node_with_other_versions_refuses_to_run(map_yaml, tmp_path):
    spec = bench_runs(_config(map_yaml), tmp_path)[0]
    with pytest.raises(ConfigError, match=r"has numpy \S+ \(driver: 0.0\): install the driver's versions"):
        run_packed(spec, None, {"numpy": "0.0"})


def test_executor_config_keys(map_yaml):
    cfg = RunConfig().with_values({"bench.executor": "ray", "bench.address": "10.0.0.5:6379"})
    ex = make_executor(cfg.bench)
    assert isinstance(ex, RayExecutor) and (ex.address, ex.jobs) == ("10.0.0.5:6379", 2)
    assert isinstance(make_executor(RunConfig().bench), LocalExecutor)
    with pytest.raises(ConfigError, match=r"bench.executor must be one of"):
        RunConfig().with_values({"bench.executor": "dask"})
    with pytest.raises(ConfigError, match=r"bench.address \('h:1'\) is for bench.executor=ray"):
        RunConfig().with_values({"bench.address": "h:1"})


def test_cli_executor_flags_errors(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["bench", "--world", "room", "--address", "h:1", "--out", str(out)]) == 2
    assert "is for bench.executor=ray (give --executor ray)" in capsys.readouterr().err
    assert not out.exists()


def test_an_unreachable_cluster_fails_at_once_and_leaves_no_folder(tmp_path, capsys):
    _require_ray()
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "b"
    assert main(["bench", "--world", "room", "--seeds", "1", "--executor", "ray", "--address", f"127.0.0.1:{port}",
                 "--out", str(out), "--preset", "smoke"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"slamstop bench: error: cannot connect to the Ray cluster at 127.0.0.1:{port}: ")
    assert len(err.splitlines()) == 1 and not out.exists()
    with pytest.raises(ConfigError, match=r"bench.address must be HOST:PORT, auto or ray://HOST:PORT, got 'nowhere'"):
        run_bench(RunConfig().with_values({"bench.executor": "ray", "bench.address": "nowhere",
                                           "bench.worlds": ["room"], "stopping.criteria": ["frontiers"]}), out)


# --------------------------------------------------------------------------- Ray


def _require_ray():
    """``ray``, or skip with the reason (a failure with ``SLAMSTOP_REQUIRE_RAY=1``, as in CI)."""
    try:
        import ray
    except ImportError:
        if os.environ.get("SLAMSTOP_REQUIRE_RAY") == "1":
            pytest.fail("SLAMSTOP_REQUIRE_RAY=1 but Ray is not installed (pip install 'slamstop[ray]')")
        pytest.skip("Ray is not installed (pip install 'slamstop[ray]'; SLAMSTOP_REQUIRE_RAY=1 fails instead)")
    return ray


@pytest.fixture(scope="module")
def ray_cluster():
    ray = _require_ray()
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False,
             object_store_memory=100 * 1024**2)
    yield ray
    ray.shutdown()


def test_ray_sweep_equals_the_local_sweep(ray_cluster, local_sweep, map_yaml, tmp_path):
    out = tmp_path / "sweep"
    rows = run_bench(_config(map_yaml, **{"bench.executor": "ray"}), out)
    assert len(rows) == 4 * len(CRITERIA)
    for name in ("results.csv", "table.md", "table.tex"):
        assert (out / name).read_bytes() == (local_sweep / name).read_bytes(), name
    assert _tree(out) == _tree(local_sweep)  # run folders and PNG figures byte for byte
    assert ray_cluster.is_initialized()  # a Ray initialised by the caller is left running


def test_ray_resume_and_a_failing_task(ray_cluster, local_sweep, map_yaml, tmp_path, monkeypatch):
    out = tmp_path / "sweep"
    shutil.copytree(local_sweep, out)
    shutil.rmtree(out / "hall" / "seed_1")
    cfg = _config(map_yaml, **{"bench.executor": "ray"})
    # the driver claims other versions: the task refuses, the error names the run, no folder is left
    import slamstop.bench.executors as ex

    monkeypatch.setattr(ex, "_versions", lambda: {"slamstop": "0.0.0"})
    with pytest.raises(SlamstopError, match=r"^hall seed 1: Ray node \S+ has slamstop \S+ \(driver: 0.0.0\)"):
        run_bench(cfg, out)
    assert not (out / "hall" / "seed_1").exists()
    assert json.loads((out / "bench.json").read_text())["complete"] is False
    monkeypatch.undo()
    run_bench(cfg, out)
    assert _tree(out) == _tree(local_sweep)


def test_a_pool_never_has_more_processes_than_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """``--jobs 100000`` for one run once forked 100 000 interpreters (a fork-start pool starts
    all its workers at once): the pool is sized to the runs, and bench.jobs is capped."""
    import slamstop.bench.executors as ex

    sizes: list[int] = []

    class Spy:
        def __init__(self, max_workers: int, **_: object) -> None:
            sizes.append(max_workers)
            raise RuntimeError("spy: no pool needed")

    monkeypatch.setattr(ex, "ProcessPoolExecutor", Spy)
    with pytest.raises(RuntimeError, match="spy"):
        list(LocalExecutor(jobs=500).run([("spec-a", "a"), ("spec-b", "b")]))  # type: ignore[list-item]
    assert sizes == [2]
    with pytest.raises(ConfigError, match=r"bench.jobs must be an integer in \[1, 1024\], got 1025"):
        RunConfig().with_values({"bench.jobs": 1025})
    assert main(["bench", "--preset", "smoke", "--jobs", "100000", "--seeds", "1", "--out", "unused"]) == 2
