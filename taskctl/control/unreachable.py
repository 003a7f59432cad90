"""UnreachableWatch: when a goal the arm is not meeting counts as out of reach."""

from __future__ import annotations


class UnreachableWatch:
    """A goal is unreachable while its distance task predicts more than `horizon` to go.

    The approach speed −d‖η‖/dt = ηᵀJq̇/‖η‖ predicts ‖η‖/speed seconds to go, compared in
    units of the task's time constant 1/gain (a tracked goal predicts 1/gain): a tick is slow
    when ηᵀJq̇·horizon <= gain·‖η‖². Unreachable once `after` seconds of consecutive ticks
    were slow; a converged goal, a hold or a message resets the count (`clear`).
    """

    def __init__(self, horizon: float, after: float) -> None:
        self.horizon = float(horizon)
        """The predicted time to go beyond which a tick is slow [task time constants]."""
        self.after = float(after)
        """Seconds of slow ticks before the goal is unreachable [s]."""
        self.slow_s = 0.0
        """Seconds of consecutive slow ticks so far."""

    def update(self, approach: float, square: float, gain: float, step: float) -> bool:
        """One tick of `step` [s], ηᵀJq̇ = approach [m²/s], ‖η‖² = square: now unreachable?"""
        slow = approach * self.horizon <= gain * square
        self.slow_s = self.slow_s + step if slow else 0.0
        return self.slow_s >= self.after

    def clear(self) -> None:
        """The count starts again (a new goal, a converged or held tick)."""
        self.slow_s = 0.0
