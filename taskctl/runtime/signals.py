"""Signals of the daemons: the first SIGINT/SIGTERM asks to stop at a tick boundary."""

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


@contextlib.contextmanager
def capture_signals(stop: threading.Event, name: str = "taskctl") -> Iterator[None]:
    """Set `stop` on the first SIGINT/SIGTERM; a second SIGINT exits at once (status 130)."""
    received: list[int] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        received.append(signum)
        if len(received) > 1 and signum == signal.SIGINT:
            os.write(2, f"{name}: second interrupt, exiting now\n".encode())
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
