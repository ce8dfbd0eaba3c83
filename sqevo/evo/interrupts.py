"""Ctrl-C and SIGTERM as requests to stop, not as exceptions thrown into the middle of the loop.

A ``KeyboardInterrupt`` can surface at any bytecode: between a container update and the
assignment that publishes it, inside a checkpoint write, inside the C engine's wait. Instead,
while :func:`stop_requests` is active the first SIGINT or SIGTERM only sets an event; the loop
checks it at its safe points (before a dispatch, after an applied job, every
``loop.POLL_S`` seconds while it waits for a job), cancels what is in flight and returns the
state of the last applied job, which the run then saves.

The second signal exits at once. In the command-line job (``hard_exit``) the signals' default
action is restored after the first, so the second kills the process; and since Python runs
signal handlers only between bytecodes of the main thread, which may be inside a long compile,
a watcher thread also reads every signal from a wakeup pipe (:func:`signal.set_wakeup_fd`),
announces the first at once and ends the process on the second, whatever the main thread is
doing. Nothing on disk is torn by this: checkpoints, ``config.yaml``, ``summary.json`` and the
metrics are replaced atomically. Called as a library, Python's own ``KeyboardInterrupt`` is
raised instead (at the next bytecode), so a notebook kernel survives.

Handlers can only be installed from the main thread; elsewhere the context only yields the
event, which the caller may set to stop the run.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
from collections.abc import Iterator
from types import FrameType

__all__ = ["HARD_EXIT_STATUS", "stop_requests"]

log = logging.getLogger(__name__)

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
HARD_EXIT_STATUS = 130  # the status of a process ended by the watcher (128 + SIGINT)


def _announce(signum: int, hard_exit: bool) -> None:
    # the progress bar may own the terminal's current line
    again = "Ctrl-C again quits at once" if hard_exit else "interrupt again to raise at once"
    os.write(
        2,
        (
            f"\n{signal.Signals(signum).name}: stopping after the last finished job and saving a "
            f"checkpoint; {again} (the newest checkpoint stays)\n"
        ).encode(),
    )


class _Watcher:
    """Reads the signals Python's C-level handler writes to the wakeup pipe (this works while
    the main thread is busy in C code): announces and records the first, ends the process on
    the second."""

    def __init__(self, stop: threading.Event, announced: threading.Event):
        self._stop, self._announced = stop, announced
        self._r, self._w = os.pipe()
        os.set_blocking(self._w, False)
        self._previous = signal.set_wakeup_fd(self._w, warn_on_full_buffer=False)
        self._thread = threading.Thread(target=self._watch, name="sqevo-signals", daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        seen = 0
        while True:
            data = os.read(self._r, 64)
            for signum in data:
                if signum == 0:  # close(): the context is over
                    return
                if signum not in _SIGNALS:
                    continue
                seen += 1
                if seen == 1:
                    self._stop.set()
                    if not self._announced.is_set():
                        self._announced.set()
                        _announce(signum, hard_exit=True)
                else:
                    os.write(2, b"\nsecond interrupt: quitting at once\n")
                    os._exit(HARD_EXIT_STATUS)

    def close(self) -> None:
        signal.set_wakeup_fd(self._previous)
        os.write(self._w, b"\0")
        self._thread.join(timeout=5)
        os.close(self._r)
        os.close(self._w)


@contextlib.contextmanager
def stop_requests(
    hard_exit: bool = False, stop: threading.Event | None = None
) -> Iterator[threading.Event]:
    """Yields an event that the first SIGINT or SIGTERM sets.

    Args:
      hard_exit: end the process on the second signal (the command-line job); otherwise the
        second raises KeyboardInterrupt.
      stop: the event to set (a new one when omitted); a caller in another thread may set it
        too, to stop the run.
    """
    stop = threading.Event() if stop is None else stop
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {s: signal.getsignal(s) for s in _SIGNALS}
    announced = threading.Event()

    def second(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    def first(signum: int, frame: FrameType | None) -> None:
        stop.set()
        for s in _SIGNALS:
            signal.signal(s, signal.SIG_DFL if hard_exit else second)
        if not announced.is_set():
            announced.set()
            _announce(signum, hard_exit)

    for s in _SIGNALS:
        signal.signal(s, first)
    watcher = _Watcher(stop, announced) if hard_exit else None
    try:
        yield stop
    finally:
        if watcher is not None:
            watcher.close()
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
