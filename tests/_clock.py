"""ManualClock: time that moves only when the code under test sleeps or a test advances it."""

from __future__ import annotations

import threading


class ManualClock:
    """A runtime.clock.Clock driven by hand: sleep() and an unset wait() advance `t` exactly.

    oversleep_s is added to every sleep and unset wait, to play a late wake-up.
    """

    def __init__(self, start: float = 100.0, oversleep_s: float = 0.0) -> None:
        self.t = start
        self.oversleep_s = oversleep_s
        self.sleeps: list[float] = []

    def now(self) -> float:
        """The current manual time [s]."""
        return self.t

    def advance(self, seconds: float) -> None:
        """Let `seconds` pass (work done between ticks)."""
        self.t += seconds

    def sleep(self, seconds: float) -> None:
        """Record the request and move time by it (plus oversleep_s)."""
        self.sleeps.append(seconds)
        self.t += seconds + self.oversleep_s

    def wait(self, event: threading.Event, seconds: float) -> bool:
        """A set event ends the wait at once; otherwise the whole timeout passes."""
        if event.is_set():
            return True
        self.sleep(seconds)
        return False
