"""Signals of the daemons: the first SIGINT/SIGTERM asks to stop at a tick boundary.

A second SIGINT exits at once (status 130), but first runs the callbacks registered with
`last_words`: the daemons publish their zero-velocity command there, so a forced exit still
stops the robot.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from types import FrameType

from taskctl.errors import LinkError
from taskctl.exit_codes import EXIT_FORCED, EXIT_OK, EXIT_STARTUP_FAILURE

_LAST_WORDS: list[Callable[[], None]] = []


@contextlib.contextmanager
def last_words(callback: Callable[[], None]) -> Iterator[None]:
    """While inside, a forced exit (second SIGINT) runs `callback` first (e.g. a stop command)."""
    _LAST_WORDS.append(callback)
    try:
        yield
    finally:
        _LAST_WORDS.remove(callback)


def _say_last_words(name: str) -> None:
    """Run every registered callback, newest first; report a failure, never raise."""
    for callback in reversed(list(_LAST_WORDS)):
        try:
            callback()
        except Exception as exc:  # exiting anyway: one line, then the next callback
            os.write(2, f"{name}: error: while stopping: {exc}\n".encode())


@contextlib.contextmanager
def capture_signals(stop: threading.Event, name: str = "taskctl") -> Iterator[None]:
    """Set `stop` on the first SIGINT/SIGTERM; a second SIGINT exits at once (status 130).

    Before that exit the `last_words` callbacks run (a third SIGINT skips them).
    """
    received: list[int] = []
    forcing: list[bool] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        received.append(signum)
        if len(received) > 1 and signum == signal.SIGINT:
            if not forcing:
                forcing.append(True)
                os.write(2, f"{name}: second interrupt, stopping the robot and exiting\n".encode())
                _say_last_words(name)
            os._exit(EXIT_FORCED)
        stop.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def run_with_signals(body: Callable[[threading.Event], int], name: str) -> int:
    """Run `body(stop)` with SIGINT/SIGTERM captured; LinkError → one line, exit 3."""
    stop = threading.Event()
    with capture_signals(stop, name):
        try:
            return body(stop)
        except LinkError as exc:
            if stop.is_set():
                return EXIT_OK
            print(f"{name}: error: {exc}", file=sys.stderr)
            return EXIT_STARTUP_FAILURE
