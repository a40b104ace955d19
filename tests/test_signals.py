"""Ctrl-C and SIGTERM inside a run (jaxvcs.jobs.signals): the exception a signal handler
raises where Python drops it (a ``__del__`` here, a garbage-collector callback in JAX's
case) is raised again by deliver_pending, and a run's loop stops there."""

import os
import signal
import sys

import pytest

from jaxvcs.jobs import signals


class _RaisesInDel:
    """Sends the signal from its ``__del__`` and runs bytecode there, so the handler
    runs inside ``__del__``: Python prints and drops what it raises."""

    def __init__(self, signum):
        self.signum = signum

    def __del__(self):
        os.kill(os.getpid(), self.signum)
        for _ in range(10000):   # the handler runs at one of these bytecodes
            pass


def _lose(signum, monkeypatch):
    """Deliver signum where its exception is dropped; returns the dropped exceptions."""
    dropped = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: dropped.append(u.exc_value))
    _RaisesInDel(signum)   # no reference kept: __del__ runs now
    return dropped


@pytest.fixture
def python_sigint():
    """Python's own Ctrl-C handler for the test (whatever the test runner set), and the
    handlers before the test to compare with after it."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield signal.default_int_handler, signal.getsignal(signal.SIGTERM)
    finally:
        signal.signal(signal.SIGINT, before)


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_dropped_interrupt_is_raised_again(signum, monkeypatch, code, python_sigint):
    with signals.terminate_as_interrupt():
        signals.deliver_pending()   # nothing received: nothing raised
        dropped = _lose(signum, monkeypatch)
        # the handler's exception was dropped, and the block went on
        assert len(dropped) == 1 and isinstance(dropped[0], KeyboardInterrupt)
        with pytest.raises(KeyboardInterrupt) as e:
            signals.deliver_pending()
        assert signals.exit_code(e.value) == code
        assert signals.signal_name(e.value) == signal.Signals(signum).name
    # the block's end forgets it, and gives the handlers back
    signals.deliver_pending()
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == python_sigint


def test_nested_blocks_keep_the_outer_handler_and_note(monkeypatch, python_sigint):
    with signals.terminate_as_interrupt():
        outer = signal.getsignal(signal.SIGINT)
        with signals.terminate_as_interrupt():
            assert signal.getsignal(signal.SIGINT) is outer
            _lose(signal.SIGINT, monkeypatch)
            with pytest.raises(KeyboardInterrupt):
                signals.deliver_pending()
        signals.deliver_pending()   # the inner block's note ended with it
        assert signal.getsignal(signal.SIGINT) is outer


def test_a_callers_own_sigint_handler_is_left_alone():
    seen = []
    previous = signal.signal(signal.SIGINT, lambda s, f: seen.append(s))
    try:
        with signals.terminate_as_interrupt():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10000):
                pass
            signals.deliver_pending()   # the caller's handler took it: nothing noted
        assert seen == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, previous)


def test_the_tuner_stops_at_the_step_where_a_dropped_interrupt_is_noted(monkeypatch):
    """tuning.tuner.tune: a signal dropped during step 2's gradient stops the loop right
    after that step, with the steps before it done (not the 5 asked for)."""
    import numpy as np

    import jaxvcs
    from tuning.params import GainSpace
    from tuning.tuner import TunerSettings, tune

    space = GainSpace.for_controller("legendre")
    z0 = space.encode(jaxvcs.paper_gains())
    target = np.asarray(z0) + 0.3
    calls = []

    def value_and_grad(z, iteration):
        calls.append(iteration)
        if iteration == 1:
            _lose(signal.SIGTERM, monkeypatch)
        d = np.asarray(z) - target
        return float(np.sum(d ** 2)), 2 * d, dict(constraint=1.0, n_failed=0)

    with signals.terminate_as_interrupt():
        with pytest.raises(signals.Terminated):
            tune(value_and_grad, z0, space, TunerSettings(steps=5, patience=0))
    assert calls == [0, 1]
