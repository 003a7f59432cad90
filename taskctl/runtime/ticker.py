"""Tick scheduling at a fixed rate (absolute deadlines on a monotonic clock) and its lateness."""

from __future__ import annotations

import math
import threading

import numpy as np

from taskctl.runtime.clock import MONOTONIC, Clock


class TickLateness:
    """How late ticks start: wake-up time minus deadline, in a histogram of 5 µs bins.

    `add` costs one array increment (cheap enough for every tick at 1 kHz); percentiles are
    read from the histogram (to within a bin, the upper edge), the maximum exactly.
    """

    BIN_S = 5e-6
    BINS = 4000
    """Bins cover 0 to 20 ms; anything later counts in the last bin."""

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS, dtype=np.int64)
        self.n = 0
        self.max_s = 0.0

    def add(self, late_s: float) -> None:
        """Count one tick that started `late_s` seconds after its deadline (clamped at 0)."""
        late_s = max(late_s, 0.0)
        self.counts[min(int(late_s / self.BIN_S), self.BINS - 1)] += 1
        self.n += 1
        self.max_s = max(self.max_s, late_s)

    def percentile_us(self, p: float) -> float | None:
        """The p-th percentile [µs]: its bin's upper edge, at most the maximum; None if empty."""
        if self.n == 0:
            return None
        rank = math.ceil(p / 100.0 * self.n)
        index = int(np.searchsorted(np.cumsum(self.counts), max(rank, 1)))
        return min((index + 1) * self.BIN_S, self.max_s) * 1e6


WAKE_HOLDOFF_PERIODS = 10
"""After a tick started early by a wake, wakes wait this many periods: a stream of goals is
handled at the regular rate (at most one early tick per WAKE_HOLDOFF_PERIODS), a goal after a
quiet spell at once. Without it, a flood of valid goals from several sources (each accepted
one sets the wake) would tick the loop at the goal worker's rate, twice its own or more."""


class Ticker:
    """Absolute-deadline scheduling: tick k is due at start + k·period (on `clock`).

    When a tick overruns by more than a whole period, the schedule restarts from now rather
    than bursting to catch up. `lateness` records how late each tick starts (wake-up time
    minus deadline; 0 after a restart). With a wake event (taskctl serve's default), a new
    goal starts a tick at once and the schedule from it, at most once per
    WAKE_HOLDOFF_PERIODS periods (see `wait`). `clock` defaults to
    time.perf_counter and time.sleep (runtime.clock.MONOTONIC); tests pass a manual one.
    """

    def __init__(self, rate_hz: float, clock: Clock = MONOTONIC) -> None:
        self.period = 1.0 / rate_hz
        self.clock = clock
        self.next = clock.now()
        self.overruns = 0
        self.early = 0
        self.lateness = TickLateness()
        self._holdoff_until = -math.inf

    def wait(self, wake: threading.Event | None = None) -> float:
        """Sleep until the next deadline or until `wake` is set; return the time then.

        A set `wake` (a goal was accepted) ends the sleep at once: that tick runs early, is
        counted in `early`, and the next deadline is one period after it. Within
        WAKE_HOLDOFF_PERIODS periods of an early tick the wake is not waited on (it stays set
        for later; the tick at the deadline reads the newest goal anyway). Times are the
        clock's seconds.
        """
        clock = self.clock
        self.next += self.period
        now = clock.now()
        delay = self.next - now
        if delay > 0.0:
            if wake is None or now < self._holdoff_until:
                clock.sleep(delay)
            elif clock.wait(wake, delay):  # a new goal: tick now, the schedule restarts here
                wake.clear()
                now = clock.now()
                self.next = now
                self.early += 1
                self._holdoff_until = now + WAKE_HOLDOFF_PERIODS * self.period
                return now
            now = clock.now()
        elif delay < -self.period:
            self.overruns += 1
            self.next = now
        self.lateness.add(now - self.next)
        return now
