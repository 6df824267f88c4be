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
