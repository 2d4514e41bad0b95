"""Deferring Ctrl-C (SIGINT) over a block that must not be cut short."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

__all__ = ["deferred_sigint"]


@contextmanager
def deferred_sigint(on_signal=None):
    """Within the block a SIGINT is recorded (and ``on_signal()`` called) instead of handled.

    On leaving, a recorded SIGINT goes to the previous handler; the default one raises
    KeyboardInterrupt, also over an exception leaving the block. Only the main thread runs Python
    signal handlers, so this holds whichever thread the signal arrives in. Elsewhere than in the
    main thread, or when SIGINT is ignored or has a C handler, the block runs unchanged.

    Yields
    ------
    bool
        Whether SIGINT is deferred.
    """
    previous = signal.getsignal(signal.SIGINT)
    if not callable(previous) or threading.current_thread() is not threading.main_thread():
        yield False
        return
    received = []

    def record(signum, frame):
        received.append(frame)
        if on_signal is not None:
            on_signal()

    signal.signal(signal.SIGINT, record)
    try:
        yield True
    finally:
        signal.signal(signal.SIGINT, previous)
        if received:
            previous(signal.SIGINT, received[0])
