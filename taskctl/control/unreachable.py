"""UnreachableWatch: when a goal the arm is not meeting counts as out of reach."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

SLOW_S, HORIZON, AFTER, BEFORE = range(4)
"""The entries of UnreachableWatch.state."""


class UnreachableWatch:
    """A goal is unreachable while its distance task predicts more than `horizon` to go.

    The approach speed −d‖η‖/dt = ηᵀJq̇/‖η‖ predicts ‖η‖/speed seconds to go, compared in
    units of the task's time constant 1/gain (a tracked goal predicts 1/gain): a tick is slow
    when ηᵀJq̇·horizon <= gain·‖η‖². Unreachable once `after` seconds of consecutive ticks
    were slow; a converged goal, a hold or a message resets the count (`clear`).

    This is the reference of the fused tick's copy in C (_tick.c `watch_update`), which reads
    and writes `state` as update and clear do: slow_s, horizon, after, and the slow_s before
    the latest update (for `undo`).
    """

    def __init__(self, horizon: float, after: float) -> None:
        self.state: NDArray[np.float64] = np.array([0.0, float(horizon), float(after), 0.0])
        """slow_s, horizon, after, and slow_s before the latest update (SLOW_S...BEFORE)."""

    @property
    def horizon(self) -> float:
        """The predicted time to go beyond which a tick is slow [task time constants]."""
        return float(self.state[HORIZON])

    @property
    def after(self) -> float:
        """Seconds of slow ticks before the goal is unreachable [s]."""
        return float(self.state[AFTER])

    @property
    def slow_s(self) -> float:
        """Seconds of consecutive slow ticks so far."""
        return float(self.state[SLOW_S])

    def update(self, approach: float, square: float, gain: float, step: float) -> bool:
        """One tick of `step` [s], ηᵀJq̇ = approach [m²/s], ‖η‖² = square: now unreachable?"""
        state = self.state
        state[BEFORE] = state[SLOW_S]
        slow = approach * float(state[HORIZON]) <= gain * square
        slow_s = float(state[SLOW_S]) + step if slow else 0.0
        state[SLOW_S] = slow_s
        return slow_s >= float(state[AFTER])

    def clear(self) -> None:
        """The count starts again (a new goal, a converged or held tick)."""
        self.state[BEFORE] = self.state[SLOW_S]
        self.state[SLOW_S] = 0.0

    def undo(self) -> None:
        """Take back the latest `update` or `clear` (or _tick.c's): slow_s as before it."""
        self.state[SLOW_S] = self.state[BEFORE]
