"""SIGTERM handled like Ctrl-C: a long run stops cleanly, says what it kept, and exits
with the shell's code for the signal (130 for SIGINT, 143 for SIGTERM).

Inside :func:`terminate_as_interrupt` a SIGTERM raises :class:`Terminated`, a
``KeyboardInterrupt``, in the main thread, so every ``except KeyboardInterrupt`` that
keeps finished work (and every ``finally`` that removes a temp file) runs for it too.

A signal's exception can be lost: Python runs a handler at the next bytecode of the main
thread, and where that bytecode belongs to a garbage-collector callback (JAX registers
one) or a ``__del__``, the exception is printed as "Exception ignored in ..." and
dropped, and the run goes on as if the key had not been pressed (seen in
tests/test_long_jobs.py: Ctrl-C during a compile, and the run finished with exit 0). So
the block's handlers also note the signal, and long jobs call :func:`deliver_pending` at
their safe points (after the first chunk's compile, after each chunk is saved, after
each tuning step), which raises it again if it was lost.
"""

from __future__ import annotations

import contextlib
import signal
import threading


class Terminated(KeyboardInterrupt):
    """The process got SIGTERM (or another terminating signal)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def signal_name(exc: BaseException) -> str:
    return signal.Signals(exc.signum).name if isinstance(exc, Terminated) else "SIGINT"


def exit_code(exc: BaseException) -> int:
    """128 + the signal number: 143 for SIGTERM, 130 for Ctrl-C."""
    return 128 + (exc.signum if isinstance(exc, Terminated) else signal.SIGINT)


# the signal number a handler of terminate_as_interrupt raised for, until the block ends
# (its exception may have been dropped: deliver_pending raises it again)
_pending: int | None = None


def _interrupt(signum: int) -> KeyboardInterrupt:
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)


def deliver_pending() -> None:
    """Raise the interrupt of a signal received inside :func:`terminate_as_interrupt`
    whose exception was dropped on the way (see the module's docstring); nothing if
    none was received. Call it where stopping is safe: no half-written state."""
    if _pending is not None:
        raise _interrupt(_pending)


@contextlib.contextmanager
def terminate_as_interrupt(signums=(signal.SIGTERM,)):
    """Within the block, the signals raise :class:`Terminated`, and Ctrl-C (SIGINT, where
    its handler is Python's own) raises ``KeyboardInterrupt`` as before; both are noted
    for :func:`deliver_pending` (main thread only)."""
    global _pending
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def raise_interrupt(signum, frame):
        global _pending
        _pending = signum
        raise _interrupt(signum)

    ours = list(signums)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler \
            and signal.SIGINT not in ours:
        ours.append(signal.SIGINT)   # a caller's own SIGINT handler is left alone
    previous = {s: signal.signal(s, raise_interrupt) for s in ours}
    outer = _pending
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _pending = outer


__all__ = ["Terminated", "deliver_pending", "exit_code", "signal_name",
           "terminate_as_interrupt"]
