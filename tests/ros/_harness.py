"""Process helpers for the ROS node tests (ROS 2 and ROS 1): a private network namespace per
test, processes started in it with their own environment and log files, and killed (only
those, by their process group) when the test ends.

    with Netns(tmp_path) as ns:
        node = ns.spawn([python, "-m", "slamstop.cli", ...], env, "node")
        player = ns.spawn([python, PLAYER, ...], env, "player")
        player.wait(timeout=60)
    # ns.log("node") is the node's stdout + stderr

The namespace (``unshare -n``, loopback up) has no route out, so DDS discovery or a roscore
never reaches another test or the machine's network; processes join it with ``nsenter``.
Needs root (CI and the development machines run as root); :func:`netns_problem` says why not.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
REQUIRE = os.environ.get("SLAMSTOP_REQUIRE_ROS") == "1"


def skip_or_fail(reason: str) -> None:
    """Skip with ``reason``; fail instead when ``SLAMSTOP_REQUIRE_ROS=1`` (CI)."""
    if REQUIRE:
        pytest.fail(f"{reason} (SLAMSTOP_REQUIRE_ROS=1)")
    pytest.skip(reason)


def netns_problem() -> str | None:
    """Why a private network namespace cannot be made here (``None``: it can)."""
    for tool in ("unshare", "nsenter", "ip"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed"
    if os.geteuid() != 0:
        return "private network namespaces need root"
    r = subprocess.run(["unshare", "-n", "true"], capture_output=True, text=True, timeout=10)
    if r.returncode != 0:
        return f"unshare -n fails: {r.stderr.strip()}"
    return None


def ros_env(tmp_path: Path, **extra: str) -> dict[str, str]:
    """The environment of a test's ROS processes: this checkout's sources first, logs and ROS
    home in ``tmp_path``, unbuffered output, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("ROS_", "AMENT_", "RMW_"))}
    (tmp_path / "ros_home" / "log").mkdir(parents=True, exist_ok=True)
    env.update(PYTHONPATH=str(ROOT / "src"), PYTHONUNBUFFERED="1", ROS_HOME=str(tmp_path / "ros_home"),
               ROS_LOG_DIR=str(tmp_path / "ros_home" / "log"), **extra)
    return env


class Netns:
    """A private network namespace (loopback up) and the processes a test starts in it."""

    def __init__(self, tmp_path: Path) -> None:
        self.dir = tmp_path
        self.procs: list[subprocess.Popen[bytes]] = []
        self.holder: subprocess.Popen[str] | None = None

    def __enter__(self) -> Netns:
        problem = netns_problem()
        if problem is not None:
            skip_or_fail(f"no private network namespace: {problem}")
        self.holder = subprocess.Popen(
            ["unshare", "-n", "sh", "-c", "ip link set lo up && echo up && exec sleep 600"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        assert self.holder.stdout is not None
        line = self.holder.stdout.readline().strip()
        if line != "up":
            self.close()
            pytest.fail(f"the network namespace did not come up: {line!r}")
        return self

    def spawn(self, argv: list[str], env: dict[str, str], name: str) -> subprocess.Popen[bytes]:
        """Start ``argv`` in the namespace (its own process group); output to ``name``'s log."""
        assert self.holder is not None
        log = open(self.dir / f"{name}.log", "wb")  # noqa: SIM115 - closed with the process
        with log:
            proc = subprocess.Popen(["nsenter", f"--net=/proc/{self.holder.pid}/ns/net", "--", *argv], env=env,
                                    stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                    start_new_session=True)
        self.procs.append(proc)
        return proc

    def log(self, name: str) -> str:
        path = self.dir / f"{name}.log"
        return path.read_text(encoding="utf-8", errors="replace") if path.exists() else ""

    @staticmethod
    def stop(proc: subprocess.Popen[bytes] | subprocess.Popen[str], grace_s: float = 5.0) -> int | None:
        """SIGINT to the process group of ``proc`` (one of ours), SIGKILL after ``grace_s``."""
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGINT)
            deadline = time.monotonic() + grace_s
            while proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
        return proc.returncode

    def close(self) -> None:
        for proc in reversed(self.procs):
            self.stop(proc)
        if self.holder is not None:
            self.stop(self.holder, grace_s=1.0)
            if self.holder.stdout is not None:
                self.holder.stdout.close()

    def __exit__(self, *exc: object) -> None:
        self.close()
