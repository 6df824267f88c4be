"""Atomic file writes and output folders: an output file is either complete or absent.

* :func:`atomic_path` / :func:`write_text_atomic`: write to a temporary file beside the
  target and rename it into place (atomic on POSIX).
* :func:`save_figure`: a matplotlib figure saved atomically in one or more formats.
* :func:`output_dir`: create (or reuse) an output folder, with a one-line
  :class:`~slamstop.errors.SlamstopError` when it cannot be.
* :func:`staged_dir`: a run folder that is whole or absent: written into a hidden sibling and
  renamed into place when complete (docs/reliability.md, "The run-folder contract").
* :func:`resumable_dir`: a sweep folder filled in place, run folder by run folder, and taken
  up again by the next sweep on it (its marker file says whether it is complete).
* :func:`mark_run_json`: set ``"complete"`` (and the reason) in a folder's ``run.json``.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
import shutil
import signal
import stat
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..errors import SlamstopError
from .files import _kind

__all__ = ["redeliver_lost_interrupts", "outside_numba",
           "atomic_path", "write_text_atomic", "save_figure", "output_dir", "staged_dir", "mark_run_json",
           "has_steps", "resumable_dir", "set_aside", "remove_stale_temp_files"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary file name beside ``path``; write to it inside the ``with`` block.

    On success the file is renamed onto ``path`` (atomic on POSIX) with the usual permissions
    (0666 minus the umask); on any error it is removed and ``path`` is left as it was.

    Raises:
        SlamstopError: ``path`` is an existing directory or other non-regular file (a FIFO, a
            device, a socket), or no file can be created beside it
            (a missing or read-only folder, ``/proc``); nothing is written then.
    """
    target = Path(path)
    if target.is_dir():
        raise SlamstopError(f"cannot write {target}: it is a directory")
    try:
        mode = target.stat().st_mode
    except OSError:
        mode = None  # absent (or unreadable: mkstemp below says so)
    if mode is not None and not stat.S_ISREG(mode):  # a FIFO, a device, a socket: never replaced
        raise SlamstopError(f"cannot write {target}: it is {_kind(mode)}, not a regular file")
    name: str | None = None
    try:
        # a Ctrl-C between creating the file and knowing its name would leave it behind
        with _interrupts_deferred():
            try:
                fd, name = tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}-",
                                            suffix=".tmp" + target.suffix, dir=target.parent)
            except OSError as exc:
                raise SlamstopError(f"cannot write {target}: {exc.strerror or exc}") from None
            os.close(fd)
        tmp = Path(name)
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    finally:
        if name is not None and os.path.lexists(name):
            os.unlink(name)


def _in_numba(frame: Any) -> bool:
    """Whether ``frame`` or a frame that called it is numba's or llvmlite's own Python code."""
    while frame is not None:
        name = frame.f_globals.get("__name__") or ""
        if name.partition(".")[0] in ("numba", "llvmlite"):
            return True
        frame = frame.f_back
    return False


def _send_again(signum: int, delay: float = 0.01) -> None:
    """Send ``signum`` to this process again ``delay`` seconds from now (from a helper thread)."""
    timer = threading.Timer(delay, os.kill, (os.getpid(), signum))
    timer.daemon = True
    timer.start()


def outside_numba(handler: Callable[[int, Any], Any]) -> Callable[[int, Any], Any]:
    """``handler`` (one that raises, e.g. ``signal.default_int_handler``), made to raise only
    outside numba's Python code: a signal that arrives while numba's or llvmlite's code is on
    the stack is sent again 10 ms later, until it lands elsewhere.

    numba runs Python code of its own in places where an exception cannot be raised cleanly:
    while it compiles a function or loads it from its cache (a KeyboardInterrupt there leaves its
    LLVM state half built, and a later call crashes the process: a segmentation fault in
    ``codegen.set_env``, or ``AttributeError: 'ValueRef' object has no attribute
    '_as_parameter_'``), and on every return of an array from compiled code, whose boxing calls
    ``numba.core.serialize._numba_unpickle`` and then ignores its error (``SystemError:
    CPUDispatcher(...) returned a result with an exception set``). Neither is the
    KeyboardInterrupt that marks a run partial: the run's hidden sibling may stay, or the run
    ends with a traceback. Found by killing runs and sweeps (``tests/cli/test_cli_sweep_kill.py``,
    ``tests/cli/test_cli_run_folders.py``: a few in a thousand signals, in a process's first
    seconds). The commands' handlers (:func:`slamstop.cli.run`) and the sweep workers' are
    wrapped so."""
    if getattr(handler, "_slamstop_outside_numba", False):
        return handler

    @functools.wraps(handler)
    def guarded(signum: int, frame: Any) -> Any:
        if _in_numba(frame):
            _send_again(signum)
            return None
        return handler(signum, frame)

    guarded._slamstop_outside_numba = True  # type: ignore[attr-defined]
    return guarded


@contextmanager
def _interrupts_deferred() -> Iterator[None]:
    """A SIGINT or SIGTERM that arrives inside is held back and raised again when the block
    ends, to the handler there was before (Python runs signal handlers in the main thread
    only, so elsewhere this does nothing; blocking the signal instead would not do: a signal
    sent to the process is taken by any thread that does not block it, e.g. a BLAS thread's)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []

    def hold(signum: int, frame: Any) -> None:
        held.append(signum)

    old = {sig: signal.signal(sig, hold) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        for signum in dict.fromkeys(held):
            signal.raise_signal(signum)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write a UTF-8 text file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def save_figure(fig: Any, path: str | os.PathLike[str], *, formats: Sequence[str] | None = None,
                dpi: int = 110, tight: bool = True) -> list[Path]:
    """Save a matplotlib ``Figure`` atomically; returns the files written.

    Without ``formats`` the file is ``path`` in the format its suffix names; with
    ``formats`` (e.g. ``("png", "svg")``) one file per format, ``path`` with that suffix.
    """
    base = Path(path)
    targets = [base] if formats is None else [base.with_suffix(f".{ext}") for ext in formats]
    for target in targets:
        fmt = target.suffix.lstrip(".").lower() or "png"
        with atomic_path(target) as tmp:
            fig.savefig(tmp, dpi=dpi, format=fmt, bbox_inches="tight" if tight else None)
    return targets


def preload_plotting() -> None:
    """Import what the figures need; commands call it before they stage a run folder.

    matplotlib's compiled modules are pybind11 extensions. A Ctrl-C or SIGTERM that lands while
    one initialises comes out as ``ImportError: initialization failed`` (a traceback), not as
    the KeyboardInterrupt that marks the run partial. Imported before the run, such a signal
    stops the command before anything is written."""
    import matplotlib.figure  # noqa: F401
    from matplotlib.backends import backend_agg  # noqa: F401  (what Figure.savefig draws with)


def output_dir(path: str | os.PathLike[str]) -> Path:
    """Create the output folder ``path`` (and its parents) if needed and return it.

    Raises:
        SlamstopError: ``path`` is empty, is an existing file, or cannot be created.
    """
    if not os.fspath(path):
        raise SlamstopError("the output folder must not be empty (give --out DIR)")
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise SlamstopError(f"cannot create output folder {out}: a file of that name exists") from None
    except OSError as exc:
        raise SlamstopError(f"cannot create output folder {out}: {exc.strerror or exc}") from None
    return out


# --------------------------------------------------------------------------- run folders

#: the hidden siblings of ``OUT``: ``.OUT.stage-PID-XXXX`` (a run being written) and
#: ``.OUT.old-PID-XXXX`` (the previous ``OUT`` during ``--overwrite``'s swap)
_SIBLING = re.compile(r"\.(?P<name>.+)\.(?:stage|old)-(?P<pid>[0-9]+)-[A-Za-z0-9_]+$")


def _alive(pid: int) -> bool:
    """Whether process ``pid`` may still write: it exists and is not a zombie (a killed
    sweep's worker is one until init reaps it, and a zombie writes nothing)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: a process of someone else's
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            state = f.read().rsplit(b")", 1)[1].split()[0]  # the field after "(command)"
    except FileNotFoundError:  # it ended just now (or no /proc: then kill(pid, 0) decides)
        return not os.path.isdir("/proc/self")
    except (OSError, IndexError):
        return True
    return state not in (b"Z", b"X")


def _remove_stale_siblings(out: Path) -> None:
    """Remove the hidden siblings of ``out`` left by a killed run (its process is gone)."""
    try:
        entries = list(out.parent.iterdir())
    except OSError:
        return
    for entry in entries:
        m = _SIBLING.match(entry.name)
        if m and m["name"] == out.name and not _alive(int(m["pid"])) and entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)


#: an :func:`atomic_path` temporary file: ``.NAME.PID-XXXX.tmp.EXT``
_TEMP_FILE = re.compile(r"\.(?P<name>.+)\.(?P<pid>[0-9]+)-[A-Za-z0-9_]+\.tmp(?:\.[^.]*)?$")


def remove_stale_temp_files(folder: Path) -> None:
    """Remove the :func:`atomic_path` temporary files under ``folder`` whose process is gone
    (a SIGKILL while the file was written; the file it was for is absent or an older one)."""
    for root, _dirs, files in os.walk(folder):
        for name in files:
            m = _TEMP_FILE.match(name)
            if m and not _alive(int(m["pid"])):
                with contextlib.suppress(OSError):
                    os.unlink(os.path.join(root, name))


def has_steps(folder: Path) -> bool:
    """Whether ``folder/steps.jsonl`` holds at least one record (a run worth keeping as partial)."""
    try:
        return (folder / "steps.jsonl").stat().st_size > 0
    except OSError:
        return False


def mark_run_json(folder: str | os.PathLike[str], complete: bool, reason: str | None = None,
                  name: str = "run.json") -> Path:
    """Set ``"complete"`` (and ``"reason"`` when given) in ``folder/name``, atomically.

    The keys are added to the file's JSON object (created when the file is absent or is not
    one: a partial run may not have reached it)."""
    path = Path(folder) / name
    doc: dict[str, Any] = {}
    try:
        loaded = json.loads(path.read_text(encoding="utf-8"))
        if isinstance(loaded, dict):
            doc = loaded
    except (OSError, ValueError):
        pass
    doc["complete"] = complete
    if reason is not None:
        doc["reason"] = reason
    elif complete:
        doc.pop("reason", None)
    write_text_atomic(path, json.dumps(doc, indent=2, default=float) + "\n")
    return path


#: called (in the helper thread) just before a lost interrupt is sent again
_BEFORE_REDELIVERY: list[Callable[[], None]] = []


def _redelivery_signal() -> int:
    """SIGINT, or SIGTERM when only SIGTERM has a Python handler (one that can raise)."""
    if not callable(signal.getsignal(signal.SIGINT)) and callable(signal.getsignal(signal.SIGTERM)):
        return signal.SIGTERM
    return signal.SIGINT


def redeliver_lost_interrupts(before: Callable[[], None] | None = None) -> None:
    """Make a Ctrl-C that Python would lose arrive after all.

    A signal handler's KeyboardInterrupt (Ctrl-C; SIGTERM in the CLI) that fires while Python
    runs a callback it cannot raise from (a weakref callback, ``__del__``, a GC finaliser) is
    lost: Python prints "Exception ignored in ... KeyboardInterrupt" with a traceback and the
    program goes on, so a run meant to stop keeps going. The ``sys.unraisablehook`` installed
    here swallows such an interrupt and sends SIGINT to this process again 10 ms later (from a
    helper thread), where its handler can raise; SIGTERM instead when SIGINT has no Python
    handler and SIGTERM has (a process started in the background by a shell ignores SIGINT, and
    is stopped by ``kill``). ``before`` (e.g. re-arming a one-shot handler) is called in that
    thread just before. Other unraisable exceptions go to the hook that was
    there before. The hook is installed once; each call adds its ``before``."""
    if before is not None:
        _BEFORE_REDELIVERY.append(before)
    previous = sys.unraisablehook
    if getattr(previous, "_slamstop_redeliver", False):
        return

    def again() -> None:
        for f in _BEFORE_REDELIVERY:
            f()
        os.kill(os.getpid(), _redelivery_signal())

    def hook(unraisable: Any) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            timer = threading.Timer(0.01, again)
            timer.daemon = True
            timer.start()
            return
        previous(unraisable)

    hook._slamstop_redeliver = True  # type: ignore[attr-defined]
    sys.unraisablehook = hook


def _reason(exc: BaseException) -> str:
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted (KeyboardInterrupt)"
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class _Appeared(SlamstopError):
    """``out`` was filled by someone else while the run went (the run stays in its sibling)."""


def _place(stage: Path, out: Path, overwrite: bool) -> None:
    """Rename ``stage`` onto ``out``: ``out`` is absent, an empty folder, or (``--overwrite``)
    an older run, which is moved aside first and removed once the new folder is in place."""
    try:
        os.rename(stage, out)  # absent, or an empty folder: one atomic rename
        return
    except OSError:
        if not out.is_dir() or out.is_symlink():
            raise
    if not overwrite:
        raise _Appeared(f"{out} was filled while the run went (another run?); this run is left in {stage}")
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-{os.getpid()}-", dir=out.parent))
    os.rename(out, old / "run")
    os.rename(stage, out)
    shutil.rmtree(old, ignore_errors=True)


@contextmanager
def staged_dir(path: str | os.PathLike[str], *, overwrite: bool = False,
               keep_partial: Callable[[Path], bool] | None = None, marker: str = "run.json") -> Iterator[Path]:
    """A run folder that is whole or absent: yields a new hidden sibling of ``path`` to write into.

    * On entry: ``path`` must not be empty nor a file; an existing ``path`` that is not an
      empty folder is refused (``... exists and is not empty; use --overwrite to replace it``)
      unless ``overwrite``. Hidden siblings left by a killed run (``.NAME.stage-PID-*`` of a
      process that is gone) are removed.
    * On success the sibling is renamed onto ``path``; an older ``path`` (``overwrite``) is
      moved aside just before and removed just after (SIGINT is held back meanwhile).
    * On an error or Ctrl-C: when ``keep_partial(stage)`` is true (e.g. :func:`has_steps`: the
      run has complete step records), ``marker`` (``run.json``) gets ``"complete": false`` and
      the reason and the folder is renamed onto ``path`` as above; otherwise the sibling is
      removed and ``path`` is left as it was. The exception propagates either way.
    * SIGKILL runs no code: the sibling stays, hidden (``path`` is never mixed); the next
      ``staged_dir`` on the same ``path`` removes it.

    Raises:
        SlamstopError: a bad ``path`` (above), or the sibling cannot be created.
    """
    if not os.fspath(path):
        raise SlamstopError("the output folder must not be empty (give --out DIR)")
    out = Path(os.path.abspath(path))
    shown = os.fspath(path)
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise SlamstopError(f"cannot create output folder {shown}: a file of that name exists")
        if not overwrite and any(out.iterdir()):
            raise SlamstopError(f"{shown} exists and is not empty; use --overwrite to replace it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise SlamstopError(f"cannot create output folder {shown}: a file of that name exists") from None
    except OSError as exc:
        raise SlamstopError(f"cannot create output folder {shown}: {exc.strerror or exc}") from None
    _remove_stale_siblings(out)
    stage: Path | None = None
    kept = False
    try:
        # a Ctrl-C between creating the sibling and knowing its name would leave it behind
        with _interrupts_deferred():
            try:
                stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.stage-{os.getpid()}-", dir=out.parent))
                os.chmod(stage, 0o777 & ~_umask())  # mkdtemp's 0700 would become the run folder's
            except OSError as exc:
                raise SlamstopError(f"cannot create output folder {shown}: {exc.strerror or exc}") from None
        try:
            yield stage
        except BaseException as exc:
            with _interrupts_deferred():
                if keep_partial is not None and keep_partial(stage):
                    mark_run_json(stage, False, _reason(exc), name=marker)
                    _place(stage, out, overwrite)
            raise
        with _interrupts_deferred():
            _place(stage, out, overwrite)
    except _Appeared:
        kept = True  # another run filled ``out`` meanwhile: neither is lost (the message says where)
        raise
    finally:
        if not kept and stage is not None and stage.exists():
            with _interrupts_deferred():  # a second Ctrl-C must not leave it half removed
                shutil.rmtree(stage, ignore_errors=True)


def set_aside(folder: Path) -> None:
    """Remove ``folder``: renamed first to a hidden sibling (``.NAME.old-PID-resume``), so a
    kill while it is being removed leaves no half-removed folder under its name (the
    sibling is removed by the next :func:`staged_dir` on ``folder``)."""
    aside = folder.parent / f".{folder.name}.old-{os.getpid()}-resume"
    if aside.exists():
        shutil.rmtree(aside)
    os.rename(folder, aside)
    shutil.rmtree(aside, ignore_errors=True)


@contextmanager
def resumable_dir(path: str | os.PathLike[str], *, marker: str = "bench.json") -> Iterator[tuple[Path, bool]]:
    """A folder filled in place and taken up again by the next run on it (a sweep:
    docs/reliability.md); yields ``(folder, resumed)``.

    * On entry: ``path`` absent or an empty folder: created (``resumed`` false); a folder
      holding ``marker``: taken up (``resumed`` true). Either way ``marker`` is set to
      ``"complete": false`` first (reason ``"running"``): the body writes it complete at its
      end. Any other non-empty folder is refused (``... is not a sweep folder (no
      bench.json); use --overwrite to replace it``).
    * The body fills the folder itself, each part whole (e.g. run folders by
      :func:`staged_dir`).
    * On an error or Ctrl-C, ``marker`` gets ``"complete": false`` and the reason (SIGINT
      held back meanwhile); the exception propagates. SIGKILL leaves ``marker`` at
      ``"running"`` (and perhaps an :func:`atomic_path` temporary file, which the next run
      on ``path`` removes when its process is gone); either way the next run on ``path``
      takes the folder up.

    Raises:
        SlamstopError: a bad ``path`` (as :func:`staged_dir`), or a non-empty folder without
            ``marker``.
    """
    if not os.fspath(path):
        raise SlamstopError("the output folder must not be empty (give --out DIR)")
    out = Path(path)
    shown = os.fspath(path)
    if (out.exists() or out.is_symlink()) and not out.is_dir():
        raise SlamstopError(f"cannot create output folder {shown}: a file of that name exists")
    resumed = out.is_dir() and (out / marker).is_file()
    if out.is_dir() and not resumed and any(out.iterdir()):
        raise SlamstopError(f"{shown} exists, is not empty and is not a sweep folder (no {marker}); "
                            "use --overwrite to replace it")
    output_dir(out)
    if resumed:
        remove_stale_temp_files(out)  # what a killed sweep was writing (results.csv, figures...)
    mark_run_json(out, False, "running", name=marker)
    try:
        yield out, resumed
    except BaseException as exc:
        with _interrupts_deferred():
            mark_run_json(out, False, _reason(exc), name=marker)
        raise
