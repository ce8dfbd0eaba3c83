"""Ctrl-C and SIGTERM as requests to stop, not as exceptions thrown into the middle of the loop.

A ``KeyboardInterrupt`` can surface at any bytecode: between a container update and the
assignment that publishes it, inside a checkpoint write, inside the C engine's wait. Instead,
while :func:`stop_requests` is active the first SIGINT or SIGTERM only sets an event; the loop
checks it at its safe points (before a dispatch, after an applied job, every
``loop.POLL_S`` seconds while it waits for a job), cancels what is in flight and returns the
state of the last applied job, which the run then saves.

The second signal exits at once: in the command-line job the signal's default action is
restored, so the process dies even inside a long compile or a device wait (every file the run
writes is replaced atomically, so nothing on disk is torn); called as a library, Python's own
``KeyboardInterrupt`` is raised instead, so a notebook kernel survives.

Handlers can only be installed from the main thread; elsewhere the context does nothing and
the run stops only through exceptions.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import sys
import threading
from collections.abc import Iterator

__all__ = ["stop_requests"]

log = logging.getLogger(__name__)

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def stop_requests(hard_exit: bool = False) -> Iterator[threading.Event]:
    """Yields an event that the first SIGINT or SIGTERM sets.

    Args:
      hard_exit: after the first signal, restore the signals' default action (the process is
        killed by the second); otherwise the second raises KeyboardInterrupt.
    """
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {s: signal.getsignal(s) for s in _SIGNALS}

    def second(signum, frame):
        raise KeyboardInterrupt

    def first(signum, frame):
        stop.set()
        for s in _SIGNALS:
            signal.signal(s, signal.SIG_DFL if hard_exit else second)
        name = signal.Signals(signum).name
        # the progress bar may own the terminal's current line
        sys.stderr.write(
            f"\n{name}: stopping after the last finished job and saving a checkpoint; "
            f"{'Ctrl-C again quits at once' if hard_exit else 'interrupt again to raise at once'}"
            " (the newest checkpoint stays)\n"
        )
        sys.stderr.flush()

    for s in _SIGNALS:
        signal.signal(s, first)
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
