"""The clock the loops and watchdogs read: monotonic seconds, sleeping and waiting on it.

Injected so that tests drive time by hand (tests/_clock.ManualClock) instead of sleeping and
asserting on the wall clock; production code uses MONOTONIC (time.perf_counter).
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    """Monotonic time [s], a sleep on it and a wait on an event bounded by it."""

    def now(self) -> float:
        """Seconds on a monotonic clock (arbitrary origin)."""
        ...

    def sleep(self, seconds: float) -> None:
        """Let `seconds` pass."""
        ...

    def wait(self, event: threading.Event, seconds: float) -> bool:
        """Wait until `event` is set or `seconds` pass; True if it was set."""
        ...


class MonotonicClock:
    """The real clock: time.perf_counter, time.sleep, Event.wait."""

    def now(self) -> float:
        """time.perf_counter() [s]."""
        return time.perf_counter()

    def sleep(self, seconds: float) -> None:
        """time.sleep (clock_nanosleep on Linux)."""
        time.sleep(seconds)

    def wait(self, event: threading.Event, seconds: float) -> bool:
        """event.wait(seconds)."""
        return event.wait(seconds)

    def __repr__(self) -> str:
        return "MonotonicClock()"


MONOTONIC = MonotonicClock()
"""The clock every loop uses unless a test gives another."""
