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
            signal.raise_signal(signal.SIGINT)
    assert guard.while_stopping == 3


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
