"""Ctrl-C and SIGTERM: the first asks for the stop; during it, more are acknowledged and
change nothing; three SIGINTs within 2 s skip only the wait for the final posture."""

from __future__ import annotations

import io
import os
import signal
import time

from nao_lab.trial.stop_signals import StopSignals


def _deliver(number: int) -> None:
    os.kill(os.getpid(), number)
    time.sleep(0.01)  # the handler runs at the next bytecode


def test_the_first_signal_asks_for_the_stop_and_raises_nothing():
    said = io.StringIO()
    before = signal.getsignal(signal.SIGINT)  # a job started in the background ignores SIGINT
    with StopSignals(said) as signals:
        _deliver(signal.SIGTERM)
        assert signals.requested.is_set() and not signals.skip_wait.is_set()
    assert "SIGTERM: stopping the trial safely" in said.getvalue()
    assert signal.getsignal(signal.SIGINT) is before  # restored


def test_during_the_stop_more_signals_are_acknowledged_and_three_sigints_skip_the_wait():
    said = io.StringIO()
    with StopSignals(said) as signals:
        _deliver(signal.SIGINT)
        signals.stopping()
        _deliver(signal.SIGTERM)
        _deliver(signal.SIGINT)
        assert not signals.skip_wait.is_set()
        assert said.getvalue().count("will not be interrupted") == 2
        _deliver(signal.SIGINT)
        assert signals.skip_wait.is_set()
    assert "skipping the wait for the final posture" in said.getvalue()


def test_sigints_spread_over_more_than_two_seconds_do_not_skip():
    with StopSignals(io.StringIO()) as signals:
        _deliver(signal.SIGINT)
        signals.stopping()
        time.sleep(1.1)
        _deliver(signal.SIGINT)
        time.sleep(1.1)
        _deliver(signal.SIGINT)
        assert not signals.skip_wait.is_set()


def test_guards_nest_and_the_outermost_restores_the_handlers():
    outer = StopSignals(io.StringIO())
    before = signal.getsignal(signal.SIGINT)
    with outer:
        with outer:
            pass
        assert signal.getsignal(signal.SIGINT) == outer._handle
    assert signal.getsignal(signal.SIGINT) is before
