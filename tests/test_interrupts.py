"""A run's signals: held back inside a deferred section, only counted once the run is stopping."""

from __future__ import annotations

import signal

import pytest

from tralign.evaluation.interrupts import Interrupts, Terminated, guarded


def test_a_signal_inside_a_deferred_section_is_raised_at_its_end():
    reached = []
    with guarded() as guard, pytest.raises(KeyboardInterrupt):
        with guard.deferred():
            signal.raise_signal(signal.SIGINT)
            reached.append("after the signal")  # the section ran to its end
    assert reached == ["after the signal"]
    with guarded() as guard, pytest.raises(Terminated):
        with guard.deferred(), guard.deferred():  # nested: raised once the outer one ends
            signal.raise_signal(signal.SIGTERM)


def test_outside_a_section_a_signal_interrupts_at_once_and_once_stopping_it_is_counted():
    with guarded() as guard:
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
        guard.stop()
        signal.raise_signal(signal.SIGINT)
        signal.raise_signal(signal.SIGTERM)
        with guard.deferred():
            signal.raise_signal(signal.SIGTERM)  # a third SIGINT would end the process (see below)
    assert guard.while_stopping == 3 and guard.ctrl_c == 2


def test_the_handlers_are_put_back_and_a_nested_guard_is_the_outer_one():
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with guarded() as outer:
        assert outer.active
        with guarded() as inner:
            assert inner is outer
        outer.stop()
        with guarded() as again:  # a run inside the CLI's guard after a stop: still only counted
            signal.raise_signal(signal.SIGINT)
        assert again.while_stopping == 1
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


def test_a_signal_the_caller_ignores_stays_ignored():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with guarded():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            signal.raise_signal(signal.SIGINT)  # nothing happens
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)


def test_off_the_main_thread_the_guard_is_inactive():
    import threading

    seen: list[Interrupts] = []

    def run() -> None:
        with guarded() as guard, guard.deferred():
            seen.append(guard)

    thread = threading.Thread(target=run)
    thread.start()
    thread.join(10)
    assert len(seen) == 1 and not seen[0].active


_STOP_THAT_HANGS = """
import signal, sys, time
from tralign.evaluation.interrupts import guarded
with guarded() as guard:
    try:
        signal.raise_signal(signal.SIGINT)
    except KeyboardInterrupt:
        guard.stop()  # the run stops, and its stop hangs:
    print("stopping", flush=True)
    for _ in range(60):
        time.sleep(1)
print("the stop ended", flush=True)
"""


def test_the_third_ctrl_c_while_a_run_stops_exits_at_once_with_status_130():
    """A stop that hung ignored every further Ctrl-C: only kill -9 ended it. The second is still only
    counted; the third ends the process at once, with one line that says what is kept."""
    import subprocess
    import sys
    import time

    from tralign.evaluation.interrupts import FORCED_EXIT_MESSAGE

    proc = subprocess.Popen([sys.executable, "-c", _STOP_THAT_HANGS], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline() == "stopping\n"
        proc.send_signal(signal.SIGINT)  # the second: counted, the stop goes on
        time.sleep(0.5)
        assert proc.poll() is None
        started = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 130 and time.monotonic() - started < 10
    assert err.strip() == FORCED_EXIT_MESSAGE and "the stop ended" not in out
    assert "results already written are kept" in err and "resumes" in err
