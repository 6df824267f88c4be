"""Interrupts that land where Python or numba cannot raise them: a weakref callback
(``redeliver_lost_interrupts``), numba's own code (``outside_numba``)."""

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


#: the Ctrl-C handler of the children below: the interpreter's, or wrapped by ``outside_numba``
PLAIN = "signal.signal(signal.SIGINT, signal.default_int_handler)"
GUARDED = ("from slamstop.io.atomic import outside_numba\n"
           "signal.signal(signal.SIGINT, outside_numba(outside_numba(signal.default_int_handler)))")

#: a child whose Ctrl-C arrives inside numba's own Python code: in its compiler
#: (``compile_extra``) or in the boxing of a returned array (``serialize._numba_unpickle``,
#: which every call returning an array runs); it says where the KeyboardInterrupt came (inside,
#: or after the call), or what came instead, and whether the function works afterwards
JIT_CHILD = textwrap.dedent("""
    import os, signal, time
    import numpy as np
    import numba
    from numba.core import compiler, serialize
    {install}
    where = []

    armed = []

    def interrupt_if_armed():
        if armed:
            try:
                os.kill(os.getpid(), signal.SIGINT)
                for _ in range(100_000):  # bytecodes, where Python runs the handler
                    pass
            except KeyboardInterrupt:
                where.append("inside")
                raise

    def compile_extra(*args, real=compiler.compile_extra, **kwargs):
        interrupt_if_armed()
        return real(*args, **kwargs)

    class Memo(dict):  # looked up by _numba_unpickle on each call
        def __getitem__(self, key):
            interrupt_if_armed()
            return dict.__getitem__(self, key)

    {target}

    @numba.njit
    def twice(x):
        return 2 * x, x  # a tuple: numba boxes its items without looking at their errors

    {first}  # compiled (the boxing case), or not yet (the compiler case)
    armed.append(True)
    try:
        out = twice({arg})
        time.sleep(0.5)  # where an interrupt sent again lands
        print("no interrupt")
    except KeyboardInterrupt:
        print("interrupted", where[0] if where else "after")
    except SystemError as exc:
        while exc.__cause__ is not None:
            exc = exc.__cause__
        print("SystemError from", type(exc).__name__)
    armed.clear()
    print("then", int(np.sum(twice({arg})[0])))
""")


#: where the children's Ctrl-C comes: numba's compiler, or its unpickling of a boxed array's type
IN_COMPILER = "compiler.compile_extra = compile_extra"
IN_BOXING = "serialize._unpickled_memo = Memo(serialize._unpickled_memo)"


def _jit_child(target: str, install: str) -> subprocess.CompletedProcess[str]:
    # the compiler case needs a function not compiled yet: a new argument type, the same code
    arg, first = ("np.arange(3)", "twice(np.arange(3))") if "serialize" in target else ("21", "pass")
    code = JIT_CHILD.format(install=install, arg=arg, target=target, first=first)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


def test_a_ctrl_c_during_a_numba_compilation_lands_after_it() -> None:
    """``outside_numba``: the interrupt comes once the function is compiled (so numba's state is
    whole; an interrupt inside it crashed sweep workers later), and the function works."""
    done = _jit_child(IN_COMPILER, GUARDED)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split("\n")[:2] == ["interrupted after", "then 42"], done.stdout
    # without it, the interrupt lands inside numba's compiler (the test sees the difference)
    plain = _jit_child(IN_COMPILER, PLAIN)
    assert plain.stdout.startswith("interrupted inside"), (plain.stdout, plain.stderr[-2000:])


def test_a_ctrl_c_while_numba_boxes_a_returned_array_lands_after_it() -> None:
    """Every call of a compiled function that returns an array runs numba's Python code
    (``_numba_unpickle``) while it boxes the result; numba boxes a tuple's items without
    looking at their errors, so a KeyboardInterrupt raised there came out as ``SystemError:
    CPUDispatcher(...) returned a result with an exception set`` (seen in a killed run's
    traceback: the planner's ``_buckets`` returns two arrays). With the guard it is the
    KeyboardInterrupt, after the call."""
    done = _jit_child(IN_BOXING, GUARDED)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split("\n")[:2] == ["interrupted after", "then 6"], done.stdout
    plain = _jit_child(IN_BOXING, PLAIN)
    assert plain.stdout.startswith("SystemError from KeyboardInterrupt"), (plain.stdout, plain.stderr[-2000:])


def test_the_cli_and_the_sweep_workers_install_it() -> None:
    """The ``slamstop`` program (``cli.run``) wraps its SIGINT and SIGTERM handlers while the
    command goes, and a sweep worker's run (``_run_in_worker``) its own; a ``slamstop`` started
    with SIGINT ignored (a shell's ``cmd &``) keeps it ignored."""
    check = ("import signal\nfor s in (signal.SIGINT, signal.SIGTERM):\n"
             "    assert getattr(signal.getsignal(s), '_slamstop_outside_numba', False), s\n")
    ignored = "import signal\nassert signal.getsignal(signal.SIGINT) is signal.SIG_IGN\n"

    def cli(sigint: str, inside: str) -> str:  # the command's body replaced by the check
        return (f"import signal, slamstop.cli as c\nsignal.signal(signal.SIGINT, {sigint})\n"
                f"c.main = lambda: exec({inside!r}) or 0\nc.run()\n")

    worker = ("import slamstop.bench.executors as e\n"
              f"e.run_one = lambda spec, folder: exec({check!r})\ne._run_in_worker(None, None)\n")
    assert subprocess.run([sys.executable, "-c", "import slamstop.cli\n" + check],
                          capture_output=True, text=True, timeout=60).returncode != 0  # the check can fail
    sigterm_only = check.replace("(signal.SIGINT, signal.SIGTERM)", "(signal.SIGTERM,)")
    for setup in (cli("signal.default_int_handler", check), worker, cli("signal.SIG_IGN", ignored + sigterm_only)):
        done = subprocess.run([sys.executable, "-c", setup], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr[-2000:]


def test_the_guard_sees_numba_frames_anywhere_on_the_stack() -> None:
    """``_in_numba``: a frame of numba's or llvmlite's modules, or one they called; not a module
    whose name only begins so (``numbat``)."""
    from slamstop.io.atomic import _in_numba

    def frame_in(module: str, inner: str = "__main__") -> bool:
        called = {"__name__": inner, "_in_numba": _in_numba}
        exec("import sys\ndef here():\n    return _in_numba(sys._getframe())", called)
        caller = {"__name__": module, "here": called["here"]}
        exec("def outer():\n    return here()", caller)
        return bool(caller["outer"]())

    assert frame_in("numba.core.serialize") and frame_in("llvmlite.binding") and frame_in("numba")
    assert frame_in("x", inner="numba.core.dispatcher")
    assert not frame_in("numbat") and not frame_in("slamstop.explore.planning")
