"""Who runs the explorations of a sweep: this machine's processes, or a Ray cluster.

An executor takes the runs still to do (each a :class:`~slamstop.bench.sweep.RunSpec` and
the folder it goes to) and yields each run's :class:`~slamstop.bench.run.RunSummary` as it
finishes, once its folder is in place (whole: :func:`~slamstop.io.atomic.staged_dir`).

* :class:`LocalExecutor` (``bench.executor: local``, the default): :func:`run_one` in this
  process (``bench.jobs: 1``) or in a pool of ``bench.jobs`` processes; each run writes its
  folder itself.
* :class:`RayExecutor` (``bench.executor: ray``): each run is one Ray task, on the cluster at
  ``bench.address`` or on a local Ray started with ``bench.jobs`` CPUs. A task runs in a
  temporary folder of the node it lands on and returns the run's files; the driver (this
  process) writes them, so the outputs land on the driver's disk and the nodes need no
  shared file system. A world given as a map file is loaded on the driver and sent to the
  tasks as data (the map need not exist on the nodes). The nodes must run the same versions
  of slamstop and its numerical dependencies as the driver (checked by each task), so that a
  run gives the same files wherever it runs (docs/cluster.md).

Ray is imported only inside :class:`RayExecutor` (``pip install 'slamstop[ray]'``).
"""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from importlib import metadata
from itertools import islice
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any, Protocol

from ..config import BenchConfig
from ..errors import ConfigError, SlamstopError
from ..io.atomic import outside_numba, redeliver_lost_interrupts
from .run import RunSummary
from .sweep import RunSpec, run_one

if TYPE_CHECKING:
    from ..sim import World

__all__ = ["Executor", "LocalExecutor", "RayExecutor", "make_executor", "run_packed", "unpack_run",
           "is_map_file", "VERSIONED_PACKAGES"]

#: packages whose versions a Ray node must share with the driver (the numbers of a run depend on them)
VERSIONED_PACKAGES = ("slamstop", "numpy", "scipy", "gtsam", "numba", "qdldl", "matplotlib")

Task = tuple[RunSpec, Path]


class Executor(Protocol):
    """Runs sweep runs; yields each summary as its run folder is in place. Used as a context
    manager: entering it connects to what runs the tasks (so a bad cluster address fails
    before the sweep folder is touched), leaving it lets go of what entering started."""

    def __enter__(self) -> Executor: ...

    def __exit__(self, *exc: object) -> None: ...

    def run(self, tasks: Sequence[Task]) -> Iterator[RunSummary]: ...


def make_executor(bench: BenchConfig) -> Executor:
    """The executor ``bench.executor`` names, set up from ``bench.jobs`` and ``bench.address``."""
    if bench.executor == "ray":
        return RayExecutor(bench.address, bench.jobs)
    return LocalExecutor(bench.jobs)


class LocalExecutor:
    """:func:`run_one` in this process (``jobs == 1``) or in a pool of ``jobs`` processes.

    On Ctrl-C or SIGTERM (the CLI turns it into a KeyboardInterrupt), the runs not yet started
    are dropped and the running ones are interrupted (each marks its run folder partial, or
    leaves none before its first step record), whether the signal reached the whole process
    group (a terminal's Ctrl-C) or this process only (``kill -INT``); on a failed run, the
    runs not started are dropped and the running ones finish. A
    worker process ends with the process that started it, even one killed with SIGKILL
    (:func:`_worker_init`): what it was writing stays in a hidden sibling, removed by the
    next run on that folder."""

    def __init__(self, jobs: int = 1) -> None:
        self.jobs = jobs

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def run(self, tasks: Sequence[Task]) -> Iterator[RunSummary]:
        if self.jobs == 1:
            for spec, folder in tasks:
                yield run_one(spec, folder)
            return
        # at most ``jobs`` runs handed to the pool at a time (a pool queues more than it runs, and
        # what it has queued it runs even after a Ctrl-C)
        queue = iter(tasks)
        pool = ProcessPoolExecutor(max_workers=max(1, min(self.jobs, len(tasks))),  # no idle ones
                                   initializer=_worker_init, initargs=(os.getpid(),))

        def submit(n: int) -> set[Future[RunSummary]]:
            with _signals_held():  # a worker forked now starts with SIGINT and SIGTERM held back
                return {pool.submit(_run_in_worker, spec, folder) for spec, folder in islice(queue, n)}

        running: set[Future[RunSummary]] = set()
        try:
            running = submit(self.jobs)
            while running:
                done, running = wait(running, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
                    running |= submit(1)
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM, perhaps to this process only: interrupt the runs
            for pid in list(getattr(pool, "_processes", None) or {}):  # {pid: process} of the pool
                with contextlib.suppress(OSError):
                    os.kill(pid, signal.SIGINT)  # a run in progress marks its folder partial
            raise
        finally:  # Ctrl-C or a failed run: the runs not started are dropped, the running ones end
            pool.shutdown(wait=True, cancel_futures=True)


_RUN_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back in this thread (delivered when the block ends)."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, set(_RUN_SIGNALS))
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _worker_init(parent: int) -> None:
    """Set up a pool process: SIGINT and SIGTERM are ignored between runs (a second Ctrl-C
    must not kill it while it reports an interrupted run, nor print a traceback), and the
    process ends (SIGKILL, as its parent did) as soon as its parent is gone: a worker never
    outlives the sweep."""
    for sig in _RUN_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    redeliver_lost_interrupts(before=_rearm)  # a SIGINT lost in a weakref callback still interrupts the run
    signal.pthread_sigmask(signal.SIG_UNBLOCK, set(_RUN_SIGNALS))

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.1)
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=watch, name="slamstop-parent-watch", daemon=True).start()
    if os.getppid() != parent:  # the parent died before the watch began
        os.kill(os.getpid(), signal.SIGKILL)


#: whether this worker's run has been interrupted (a run is interrupted once: a Ctrl-C at a
#: terminal reaches the worker twice, from the process group and forwarded by the sweep, and
#: a second KeyboardInterrupt would land in the first one's clean-up)
_interrupted = False


def _interrupt(signum: int, frame: object) -> None:
    global _interrupted
    if _interrupted:
        return
    _interrupted = True
    raise KeyboardInterrupt


#: the handler installed while a run goes: never raising inside numba's code (sent again after)
_GUARDED_INTERRUPT = outside_numba(_interrupt)


def _rearm() -> None:
    """The interrupt was lost (raised where Python cannot raise): the next SIGINT counts."""
    global _interrupted
    _interrupted = False


def _run_in_worker(spec: RunSpec, folder: Path) -> RunSummary:
    """:func:`run_one` in a pool process: SIGINT and SIGTERM interrupt the run (its folder is
    marked partial) only while it goes, once."""
    _rearm()
    for sig in _RUN_SIGNALS:
        signal.signal(sig, _GUARDED_INTERRUPT)
    try:
        return run_one(spec, folder)
    finally:
        for sig in _RUN_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)


# --------------------------------------------------------------------------- Ray


def _source_digest() -> str:
    """The first 12 hex digits of a SHA-256 over slamstop's own source files (two checkouts of
    one version number at different commits differ here)."""
    import hashlib

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def _versions() -> dict[str, str]:
    """The versions a Ray node must share with the driver: :data:`VERSIONED_PACKAGES` and
    slamstop's source (``slamstop-source``)."""
    out = {}
    for name in VERSIONED_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    out["slamstop-source"] = _source_digest()
    return out


def is_map_file(world: str) -> bool:
    """Whether a world spec names a map file (not a procedural preset)."""
    from ..sim import PRESETS

    return world not in PRESETS and Path(world).suffix.lower() in (".yaml", ".yml")


def run_packed(spec: RunSpec, world: World | None, driver_versions: Mapping[str, str]
               ) -> tuple[RunSummary, dict[str, bytes]]:
    """One run in a temporary folder of this machine; returns its summary and its files
    (``<world>/seed_<k>/...`` and ``figures/...``, as paths relative to the bench folder).

    ``world``: the world already loaded (a map file read on the driver), else it is loaded here
    from ``spec`` (a preset). Raises :class:`ConfigError` when this machine's versions of
    :data:`VERSIONED_PACKAGES` are not the driver's."""
    import socket

    mine = _versions()
    differ = [f"{k} {mine.get(k)} (driver: {v})" for k, v in driver_versions.items() if mine.get(k) != v]
    if differ:
        raise ConfigError(f"Ray node {socket.gethostname()} has {', '.join(differ)}: install the driver's "
                          "versions on every node (docs/cluster.md)")
    rel = Path(spec.label) / f"seed_{spec.config.sim.seed}"
    with tempfile.TemporaryDirectory(prefix="slamstop-ray-") as tmp:
        root = Path(tmp)
        summary = run_one(spec, root / rel, world=world)
        files = {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
    return summary, files


def _probe(address: str | None, where: str) -> None:
    """For a ``HOST:PORT`` address: a TCP connection to it (5 s), else a one-line error."""
    import socket

    if address is None or "://" in address or address == "auto":
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise ConfigError(f"bench.address must be HOST:PORT, auto or ray://HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=5.0).close()
    except OSError as exc:
        raise SlamstopError(f"cannot {where}: {exc.strerror or exc}") from None


def _safe_rel(rel: str) -> PurePosixPath:
    p = PurePosixPath(rel)
    if p.is_absolute() or ".." in p.parts or not p.parts:
        raise SlamstopError(f"a Ray task returned a bad file name {rel!r}")
    return p


def unpack_run(files: Mapping[str, bytes], folder: Path) -> None:
    """Write a run's files (:func:`run_packed`) for the run folder ``folder`` (absent or empty)
    of the bench folder ``folder.parent.parent``: the figures beside it first (each atomic),
    then the run folder whole (:func:`~slamstop.io.atomic.staged_dir`), as :func:`run_one`
    orders them locally."""
    from ..io.atomic import atomic_path, staged_dir

    bench = folder.parent.parent
    run_rel = PurePosixPath(folder.relative_to(bench).as_posix())
    inside: dict[PurePosixPath, bytes] = {}
    for rel, data in sorted(files.items()):
        p = _safe_rel(rel)
        if p.parts[: len(run_rel.parts)] == run_rel.parts:
            inside[PurePosixPath(*p.parts[len(run_rel.parts):])] = data
            continue
        target = bench / p
        target.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(target) as tmp:
            tmp.write_bytes(data)
    with staged_dir(folder) as stage:
        for p, data in inside.items():
            target = stage / p
            target.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(target) as tmp:
                tmp.write_bytes(data)


class RayExecutor:
    """Each run one Ray task (1 CPU) on the cluster at ``address`` (``HOST:PORT``, ``auto``,
    ``ray://HOST:PORT``), or on a local Ray with ``jobs`` CPUs when ``address`` is None.

    Entering connects: a Ray already initialised in this process (``ray.init`` by the caller)
    is used as it is and left running; one started (or connected to) here is shut down on
    leaving. A ``HOST:PORT`` address is tried first (a TCP connection, 5 s), so a wrong one
    fails at once rather than after Ray's long retries. Ctrl-C (or a failed run) cancels the
    tasks not yet returned: their runs leave no folder (the next sweep does them).
    """

    def __init__(self, address: str | None = None, jobs: int = 1) -> None:
        self.address = address
        self.jobs = jobs
        self._ray: Any = None
        self._started = False

    def __enter__(self) -> RayExecutor:
        import logging

        try:
            import ray
        except ImportError:
            raise ConfigError("bench.executor=ray needs Ray: pip install 'slamstop[ray]'") from None
        self._ray = ray
        if ray.is_initialized():
            return self
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                  "logging_level": logging.WARNING, "configure_logging": True}
        if self.address is None:
            kwargs["num_cpus"] = self.jobs
        where = "start a local Ray" if self.address is None else f"connect to the Ray cluster at {self.address}"
        _probe(self.address, where)
        try:
            ray.init(address=self.address, **kwargs)
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise SlamstopError(f"cannot {where}: {text}") from None
        self._started = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._started:
            self._ray.shutdown()
            self._started = False

    def run(self, tasks: Sequence[Task]) -> Iterator[RunSummary]:
        from ..sim import load_world

        if not tasks:
            return
        ray = self._ray
        if ray is None:
            raise SlamstopError("RayExecutor.run outside its with block")
        remote = ray.remote(num_cpus=1)(run_packed)
        versions = _versions()
        worlds: dict[tuple[str, float], Any] = {}
        pending: dict[Any, Task] = {}
        for spec, folder in tasks:
            sim = spec.config.sim
            world_ref = None
            if is_map_file(sim.world):
                key = (sim.world, sim.close_gaps)
                if key not in worlds:
                    worlds[key] = ray.put(load_world(sim.world, close_gaps=sim.close_gaps))
                world_ref = worlds[key]
            pending[remote.remote(spec, world_ref, versions)] = (spec, folder)
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                spec, folder = pending.pop(ready[0])
                summary, files = self._get(ray, ready[0], spec)
                unpack_run(files, folder)
                yield summary
        finally:
            for ref in pending:
                ray.cancel(ref)  # a KeyboardInterrupt in the task: its temporary folder is removed
            if pending:
                ray.wait(list(pending), num_returns=len(pending), timeout=10.0)

    @staticmethod
    def _get(ray: Any, ref: Any, spec: RunSpec) -> tuple[RunSummary, dict[str, bytes]]:
        from ray.exceptions import RayError, RayTaskError

        where = f"{spec.label} seed {spec.config.sim.seed}"
        try:
            summary, files = ray.get(ref)
        except RayTaskError as exc:
            cause = exc.cause if isinstance(getattr(exc, "cause", None), BaseException) else exc
            if isinstance(cause, KeyboardInterrupt):
                raise KeyboardInterrupt from None
            text = str(cause).strip().splitlines()[0] if str(cause).strip() else ""
            if isinstance(cause, SlamstopError):
                raise SlamstopError(f"{where}: {text}") from None
            raise SlamstopError(f"{where} failed on Ray: {type(cause).__name__}: {text}") from None
        except RayError as exc:  # a node or worker died (after Ray's retries)
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise SlamstopError(f"{where} failed on Ray: {text}") from None
        return summary, files

