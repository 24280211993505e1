"""Catchable signals raise into the normal cleanup, so that a stopped run closes ``results.h5``.

Inside :func:`signals_raise` (the CLI wraps every verb in it) SIGINT, SIGTERM, SIGHUP and
SIGQUIT raise :class:`Terminated`, a ``KeyboardInterrupt``: ``with`` blocks and ``finally``
clauses run, the results file is flushed and closed, and plain ``h5py.File(path, "r")`` opens
it afterwards.

Python runs a signal handler between two bytecodes of the main thread, and an exception
raised while that thread is inside a weakref callback or a ``__del__`` is printed and dropped
(h5py releases objects through such callbacks after every frame). The handler therefore also
records the signal, and :func:`raise_pending`, which every output point calls
(``ResultsWriter.write_frame``/``write_fluid``, :func:`coupler.checks.check_finite`), raises it
again: a run stops at its next frame at the latest.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator

__all__ = ["Terminated", "CAUGHT_SIGNALS", "signals_raise", "raise_pending", "pending_signal", "clear_pending"]

#: Signals turned into :class:`Terminated`.
CAUGHT_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)

_pending: int | None = None


class Terminated(KeyboardInterrupt):
    """A catchable signal raised into the normal cleanup; the exit status is 128 + ``signum``."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _handler(signum: int, frame: object) -> None:
    global _pending
    _pending = signum
    raise Terminated(signum)


def raise_pending() -> None:
    """Raise :class:`Terminated` if a signal arrived whose exception was dropped (see the module notes)."""
    if _pending is not None:
        raise Terminated(_pending)


def pending_signal() -> int | None:
    """The signal that arrived since :func:`signals_raise` began, if any.

    An exception raised from the handler while a compiled (numba) function calls back into
    Python surfaces as a ``SystemError``; the CLI reports such a failure as the signal.
    """
    return _pending


def clear_pending() -> None:
    """Forget a signal once it has been handled (the CLI reported it)."""
    global _pending
    _pending = None


@contextlib.contextmanager
def signals_raise() -> Iterator[None]:
    """Install the raising handlers for the duration (main thread only; restored afterwards)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.getsignal(sig) for sig in CAUGHT_SIGNALS}
    previous_hook = sys.unraisablehook

    def quiet_hook(unraisable: sys.UnraisableHookArgs) -> None:
        # A dropped Terminated is raised again by raise_pending: no "Exception ignored" traceback.
        if unraisable.exc_type is None or not issubclass(unraisable.exc_type, Terminated):
            previous_hook(unraisable)

    clear_pending()
    sys.unraisablehook = quiet_hook
    for sig in CAUGHT_SIGNALS:
        signal.signal(sig, _handler)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        sys.unraisablehook = previous_hook
        clear_pending()
