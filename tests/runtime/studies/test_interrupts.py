"""Signals held to a study's safe point: acted on there, at once when repeated, restored."""

from __future__ import annotations

import os
import signal

import pytest

from maryland.runtime.studies.interrupts import DeferredSignals


def _send(signum: int) -> None:
    """``signum`` to this process: Linux delivers it before kill returns, and Python runs
    the handler at the next bytecode, in this call's caller."""
    os.kill(os.getpid(), signum)


def test_a_signal_waits_for_the_checkpoint_and_raises_there():
    before = signal.getsignal(signal.SIGINT)
    reached = []
    with pytest.raises(KeyboardInterrupt), DeferredSignals() as signals:
        _send(signal.SIGINT)
        reached.append("after the signal")  # not interrupted: held
        signals.checkpoint()
        reached.append("after the checkpoint")
    assert reached == ["after the signal"]
    assert signal.getsignal(signal.SIGINT) is before


def test_a_second_signal_is_acted_on_at_once():
    reached = []
    with pytest.raises(KeyboardInterrupt), DeferredSignals():
        _send(signal.SIGINT)
        reached.append("held")
        _send(signal.SIGINT)
        reached.append("not reached")
    assert reached == ["held"]


def test_a_second_signal_of_another_kind_is_acted_on_as_itself():
    """Ctrl-C held, then SIGTERM: the SIGTERM's handler runs, at once."""

    class TerminatedError(Exception):
        pass

    def terminate(signum, frame):
        raise TerminatedError

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        with pytest.raises(TerminatedError), DeferredSignals():
            _send(signal.SIGINT)
            _send(signal.SIGTERM)
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_sigterm_reaches_the_handler_installed_before():
    class StopError(Exception):
        pass

    def stop(signum, frame):
        raise StopError(signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        with pytest.raises(StopError), DeferredSignals() as signals:
            _send(signal.SIGTERM)
            signals.checkpoint()
        assert signal.getsignal(signal.SIGTERM) is stop
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_a_signal_during_the_last_group_is_acted_on_at_the_end():
    with pytest.raises(KeyboardInterrupt), DeferredSignals():
        _send(signal.SIGINT)


def test_an_ignored_signal_stays_ignored():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with DeferredSignals() as signals:
            _send(signal.SIGINT)
            signals.checkpoint()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
