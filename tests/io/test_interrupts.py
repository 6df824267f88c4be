"""A Ctrl-C that lands in a weakref callback is not lost (``redeliver_lost_interrupts``)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

#: a child that raises KeyboardInterrupt inside a weakref callback (where Python cannot raise it)
#: and then waits: it must end by a KeyboardInterrupt all the same
CHILD = textwrap.dedent("""
    import signal, sys, time, weakref
    {handlers}
    {install}

    class Thing:
        pass

    def callback(_ref):
        raise KeyboardInterrupt  # as a SIGINT handler does when the signal lands here

    thing = Thing()
    ref = weakref.ref(thing, callback)
    try:
        del thing
        time.sleep(2.0)
        print("went on")
    except KeyboardInterrupt:
        print("interrupted")
""")


#: Ctrl-C as an interactive interpreter has it (whatever the disposition this test inherited: a
#: shell's background job starts with SIGINT ignored)
CTRL_C = "signal.signal(signal.SIGINT, signal.default_int_handler)"
#: a background job: SIGINT ignored, SIGTERM a KeyboardInterrupt (as ``slamstop``'s CLI has it)
BACKGROUND = ("signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
              "def _terminated(signum, frame):\n    raise KeyboardInterrupt\n"
              "signal.signal(signal.SIGTERM, _terminated)")
FIXED = ("from slamstop.io.atomic import redeliver_lost_interrupts\nredeliver_lost_interrupts()\n"
         "redeliver_lost_interrupts(before=lambda: print('before', flush=True))")  # one hook, two calls


def _child(install: str, handlers: str = CTRL_C) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", CHILD.format(install=install, handlers=handlers)],
                          capture_output=True, text=True, timeout=30)


def test_an_interrupt_lost_in_a_weakref_callback_arrives_after_all() -> None:
    plain = _child("")  # the reference: Python loses it
    assert plain.stdout.strip() == "went on" and "Exception ignored" in plain.stderr
    fixed = _child(FIXED)
    assert fixed.stdout.split() == ["before", "interrupted"], fixed.stderr
    assert "Exception ignored" not in fixed.stderr and "Traceback" not in fixed.stderr


def test_in_a_background_job_the_lost_interrupt_arrives_by_sigterm() -> None:
    """SIGINT ignored (a shell's ``cmd &``), SIGTERM raising: the redelivery uses SIGTERM."""
    fixed = _child(FIXED, handlers=BACKGROUND)
    assert fixed.stdout.split() == ["before", "interrupted"], fixed.stderr


def test_other_unraisable_exceptions_still_reach_the_previous_hook() -> None:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent("""
        import weakref
        from slamstop.io.atomic import redeliver_lost_interrupts
        redeliver_lost_interrupts()
        class Thing:
            pass
        def callback(_ref):
            raise ValueError("boom")
        thing = Thing()
        ref = weakref.ref(thing, callback)
        del thing
    """)], capture_output=True, text=True, timeout=30)
    assert "Exception ignored" in out.stderr and "ValueError: boom" in out.stderr


#: a child that compiles a new numba function with a Ctrl-C arriving in the middle of numba's
#: compiler (``compile_extra``); it says where the KeyboardInterrupt came: inside the compiler,
#: or after it (the function ready), and whether the function works afterwards
JIT_CHILD = textwrap.dedent("""
    import os, signal
    import numba
    from numba.core import compiler
    signal.signal(signal.SIGINT, signal.default_int_handler)
    {install}
    real = compiler.compile_extra
    where = []

    def compile_extra(*args, **kwargs):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(100_000):  # bytecodes, where Python runs the handler
                pass
        except KeyboardInterrupt:
            where.append("inside the compiler")
            raise
        return real(*args, **kwargs)

    compiler.compile_extra = compile_extra

    @numba.njit
    def twice(x):
        return 2 * x

    try:
        twice(21)
        print("no interrupt")
    except KeyboardInterrupt:
        print("interrupted", where[0] if where else "after the compiler")
    compiler.compile_extra = real
    print("then", twice(21))
""")


def _jit_child(install: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", JIT_CHILD.format(install=install)],
                          capture_output=True, text=True, timeout=120)


def test_a_ctrl_c_during_a_numba_compilation_lands_after_it() -> None:
    """``jit_compiles_whole``: the interrupt comes once the function is compiled (so numba's state
    is whole; an interrupt inside it crashed sweep workers later), and the function works."""
    done = _jit_child("from slamstop.io.atomic import jit_compiles_whole\njit_compiles_whole()\njit_compiles_whole()")
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split("\n")[:2] == ["interrupted after the compiler", "then 42"], done.stdout
    # without it, the interrupt lands inside numba's compiler (the test sees the difference)
    plain = _jit_child("")
    assert plain.stdout.startswith("interrupted inside the compiler"), (plain.stdout, plain.stderr[-2000:])


def test_the_cli_and_the_sweep_workers_install_it() -> None:
    """The ``slamstop`` program (``cli.run``, here with ``--help``) and a sweep worker's set-up
    (``_worker_init``) each install the guard in their process."""
    check = "import numba.core.dispatcher as d\nassert getattr(d.Dispatcher.compile, '_slamstop_whole', False)\n"
    cli = ("import sys, slamstop.cli as c\nsys.argv = ['slamstop', '--help']\n"
           "try:\n    c.run()\nexcept SystemExit:\n    pass\n")
    worker = "import os, slamstop.bench.executors as e\ne._worker_init(os.getppid())\n"
    for setup in (cli, worker):
        before = subprocess.run([sys.executable, "-c", "import slamstop.cli\n" + check],
                                capture_output=True, text=True, timeout=60)
        assert before.returncode != 0  # not installed by importing alone: the check can fail
        done = subprocess.run([sys.executable, "-c", setup + check], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr[-2000:]
