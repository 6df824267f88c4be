import json
import os
import signal
import stat
import subprocess
import sys
import tempfile

import pytest

from slamstop.errors import SlamstopError
from slamstop.io.atomic import atomic_path, has_steps, mark_run_json, staged_dir, write_text_atomic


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


# ----------------------------------------------------------------------------- staged_dir



def _names(folder):
    return sorted(p.name for p in folder.iterdir())


def test_staged_dir_renames_into_place(tmp_path):
    out = tmp_path / "run"
    with staged_dir(out) as stage:
        assert stage.parent == tmp_path and stage.name.startswith(".run.stage-") and not out.exists()
        (stage / "a.txt").write_text("a")
    assert _names(tmp_path) == ["run"] and (out / "a.txt").read_text() == "a"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~mask  # not mkdtemp's 0700


def test_staged_dir_refuses_non_empty_and_takes_empty(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    with staged_dir(out) as stage:  # an empty folder is taken
        (stage / "new").write_text("x")
    assert _names(out) == ["new"]
    with pytest.raises(SlamstopError, match="exists and is not empty; use --overwrite to replace it"), staged_dir(out):
        raise AssertionError("not reached")
    assert _names(tmp_path) == ["run"] and _names(out) == ["new"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(SlamstopError, match="a file of that name exists"), staged_dir(tmp_path / "file"):
        pass
    with pytest.raises(SlamstopError, match="must not be empty"), staged_dir(""):
        pass


def test_overwrite_replaces_whole(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with staged_dir(out, overwrite=True) as stage:
        (stage / "new.txt").write_text("new")
        assert (out / "old.txt").exists()  # the old run stays until the new one is in place
    assert _names(out) == ["new.txt"] and _names(tmp_path) == ["run"]


def test_failure_without_records_leaves_old_intact(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(RuntimeError), staged_dir(out, overwrite=True, keep_partial=has_steps) as stage:
        (stage / "config.yaml").write_text("x")
        (stage / "steps.jsonl").write_text("")  # no record yet
        raise RuntimeError("boom")
    assert _names(tmp_path) == ["run"] and _names(out) == ["old.txt"]
    with pytest.raises(RuntimeError), staged_dir(tmp_path / "fresh", keep_partial=has_steps):
        raise RuntimeError("boom")
    assert _names(tmp_path) == ["run"]  # absent


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), RuntimeError("boom\nsecond line")])
def test_partial_is_marked_and_replaces(tmp_path, exc):
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(type(exc)), staged_dir(out, overwrite=True, keep_partial=has_steps) as stage:
        (stage / "steps.jsonl").write_text('{"step": 0}\n')
        (stage / "run.json").write_text('{"world": "room"}\n')
        raise exc
    assert _names(tmp_path) == ["run"] and _names(out) == ["run.json", "steps.jsonl"]
    doc = json.loads((out / "run.json").read_text())
    assert doc["world"] == "room" and doc["complete"] is False
    assert doc["reason"] == ("interrupted (KeyboardInterrupt)" if isinstance(exc, KeyboardInterrupt)
                             else "RuntimeError: boom")


def test_mark_run_json(tmp_path):
    mark_run_json(tmp_path, False, "why")
    assert json.loads((tmp_path / "run.json").read_text()) == {"complete": False, "reason": "why"}
    mark_run_json(tmp_path, True)
    assert json.loads((tmp_path / "run.json").read_text()) == {"complete": True}
    (tmp_path / "bench.json").write_text("not json")
    mark_run_json(tmp_path, False, "x", name="bench.json")
    assert json.loads((tmp_path / "bench.json").read_text())["complete"] is False


def test_stale_sibling_of_a_killed_run_is_removed(tmp_path):
    out = tmp_path / "run"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True)
    pid = int(dead.stdout)  # a process that is gone
    stale = tmp_path / f".run.stage-{pid}-abc123"
    stale.mkdir()
    (stale / "steps.jsonl").write_text('{"step": 0')  # what SIGKILL leaves
    alive = tmp_path / f".run.stage-{os.getpid()}-zzz"  # a live run's (here: ours): kept
    alive.mkdir()
    other = tmp_path / f".other.stage-{pid}-abc123"  # another folder's: kept
    other.mkdir()
    with staged_dir(out):
        pass
    assert _names(tmp_path) == sorted([alive.name, other.name, "run"])


def test_out_filled_meanwhile_is_not_replaced(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(SlamstopError, match="was filled while the run went"), staged_dir(out) as stage:
        (stage / "mine").write_text("x")
        out.mkdir()
        (out / "theirs").write_text("y")  # another run got there first
    assert _names(out) == ["theirs"] and _names(stage) == ["mine"]  # neither is lost


def test_stale_temp_files_of_a_killed_sweep_are_removed_on_resume(tmp_path):
    from slamstop.io.atomic import resumable_dir

    out = tmp_path / "bench"
    with resumable_dir(out):
        pass
    with atomic_path(out / "results.csv") as tmp:  # a temporary file is named with its writer's PID
        assert tmp.name.startswith(f".results.csv.{os.getpid()}-") and tmp.name.endswith(".tmp.csv")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True)
    pid = int(dead.stdout)  # a process that is gone
    (out / "figures").mkdir()
    stale = [out / f".results.csv.{pid}-a1b2.tmp.csv", out / "figures" / f".room_seed0_gamma.png.{pid}-x_y.tmp.png"]
    live = out / "figures" / f".room_seed1_gamma.png.{os.getpid()}-zz.tmp.png"  # a live writer's: kept
    unrelated = out / f".notes.{pid}.txt"
    for p in [*stale, live, unrelated]:
        p.write_bytes(b"\x89PNG")
    with resumable_dir(out) as (_, resumed):
        assert resumed
    assert not any(p.exists() for p in stale) and live.exists() and unrelated.exists()


def test_a_zombie_writes_nothing_so_its_leftovers_are_stale() -> None:
    """A killed sweep's worker is a zombie until init reaps it: its hidden folders are stale."""
    import subprocess
    import time

    from slamstop.io.atomic import _alive

    assert _alive(os.getpid())
    proc = subprocess.Popen(["sleep", "30"])
    try:
        assert _alive(proc.pid)
        proc.kill()
        for _ in range(200):  # a zombie: killed, not yet reaped (no wait() yet)
            with open(f"/proc/{proc.pid}/stat", "rb") as f:
                if f.read().rsplit(b")", 1)[1].split()[0] == b"Z":
                    break
            time.sleep(0.01)
        assert not _alive(proc.pid)
    finally:
        proc.wait()
    assert not _alive(proc.pid)


def test_a_fifo_is_never_replaced_by_an_output(tmp_path):
    fifo = tmp_path / "out.txt"
    os.mkfifo(fifo)
    with pytest.raises(SlamstopError, match=r"cannot write .*out\.txt: it is a FIFO \(named pipe\), not a regular"):
        write_text_atomic(fifo, "x")
    assert fifo.is_fifo() and sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_a_ctrl_c_just_after_the_temporary_file_is_made_leaves_nothing(tmp_path, monkeypatch):
    """The signal arrives as mkstemp returns (before the caller knows the name): the
    KeyboardInterrupt still comes, and neither the target nor a temporary file is left."""
    real = tempfile.mkstemp

    def mkstemp_then_ctrl_c(*args, **kwargs):
        out = real(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)
        return out

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp_then_ctrl_c)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as if interactive: a shell's
    try:  # background job (``make test &``) starts with SIGINT ignored
        with pytest.raises(KeyboardInterrupt):
            write_text_atomic(tmp_path / "config.yaml", "a: 1\n")
    finally:
        signal.signal(signal.SIGINT, previous)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def interactive_sigint_and_a_thread():
    """SIGINT raising KeyboardInterrupt (a shell's background job starts with it ignored), and
    a second thread alive, as in every real run (BLAS threads, a sweep worker's parent watch):
    a signal blocked in the main thread is taken by that thread, and Python still runs the
    handler in the main thread, so blocking it holds nothing back."""
    import threading

    stop = threading.Event()
    thread = threading.Thread(target=stop.wait, daemon=True)
    thread.start()
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        stop.set()
        thread.join()


def test_a_ctrl_c_during_the_overwrite_swap_lands_after_it(tmp_path, monkeypatch, interactive_sigint_and_a_thread):
    """The Ctrl-C arrives just after the old run is moved aside, before the new one is renamed
    onto ``out``: the KeyboardInterrupt comes once the new run is in place (neither is lost)."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    real = os.rename
    calls = []

    def rename_then_ctrl_c(src, dst):
        real(src, dst)
        calls.append(dst)
        if len(calls) == 1 and str(dst).endswith("run") and ".old-" in str(dst):  # the old run moved aside
            os.kill(os.getpid(), signal.SIGINT)
            sum(range(100_000))  # bytecodes, where Python would run the handler

    monkeypatch.setattr(os, "rename", rename_then_ctrl_c)
    with pytest.raises(KeyboardInterrupt), staged_dir(out, overwrite=True) as stage:
        (stage / "new.txt").write_text("new")
    monkeypatch.undo()
    assert len(calls) == 2, calls  # the first (stage onto out) failed on the full folder: not counted
    assert _names(tmp_path) == ["run"] and _names(out) == ["new.txt"]


def test_a_ctrl_c_as_the_stage_is_made_leaves_nothing(tmp_path, monkeypatch, interactive_sigint_and_a_thread):
    """The signal arrives as mkdtemp returns (before staged_dir knows the sibling's name): the
    KeyboardInterrupt still comes, and no hidden sibling is left."""
    real = tempfile.mkdtemp

    def mkdtemp_then_ctrl_c(*args, **kwargs):
        out = real(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)
        sum(range(100_000))
        return out

    monkeypatch.setattr(tempfile, "mkdtemp", mkdtemp_then_ctrl_c)
    with pytest.raises(KeyboardInterrupt), staged_dir(tmp_path / "run") as stage:
        (stage / "x").write_text("x")
    assert list(tmp_path.iterdir()) == []


def test_a_second_ctrl_c_while_a_partial_run_is_placed_lands_after_it(tmp_path, monkeypatch,
                                                                     interactive_sigint_and_a_thread):
    """A Ctrl-C stops the run; a second one arrives while its folder is marked partial: the
    partial folder is still put in place, marked."""
    import slamstop.io.atomic as atomic

    real = atomic.mark_run_json

    def mark_then_ctrl_c(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)
        sum(range(100_000))
        return real(*args, **kwargs)

    monkeypatch.setattr(atomic, "mark_run_json", mark_then_ctrl_c)
    with pytest.raises(KeyboardInterrupt), staged_dir(tmp_path / "run", keep_partial=has_steps) as stage:
        (stage / "steps.jsonl").write_text('{"step": 0}\n')
        raise KeyboardInterrupt
    assert _names(tmp_path) == ["run"] and _names(tmp_path / "run") == ["run.json", "steps.jsonl"]
    assert json.loads((tmp_path / "run" / "run.json").read_text())["complete"] is False
