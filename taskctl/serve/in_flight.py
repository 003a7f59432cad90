"""The commands in flight: sent by the controller, not yet reflected in the robot's state.

Every joint state of `taskctl robot` carries `command_seq`, the seq of the controller's latest
command the robot had taken when it measured q (docs/protocol.md, state). At the tick that will
send seq s, a state echoing c is (s − c) ticks old in the loop (one tick when the robot answers
each command before the next tick), and the commands c+1 … s−1 are in flight: sent, but not in
q. The controller plans from q plus their motion, q + dt·Σ q̇ (`predict`, a Smith predictor of
the robot's kinematic model), instead of from the late q.

Why: a loop that acts on a state d ticks old is stable only for per-tick gains below
2 sin(π/(4d+2)) (0.15 for d = 10), and near the workspace boundary the controller's gains
approach 1 (taskctl/control/solvers/assemble.py, "the loop's delay"): serve with its state 10
or more ticks late (a loaded host, a slow bridge, a network hop) alternated at the velocity
limit on a pose goal at the boundary. Damping by the measured delay instead moved the arm's
rest point with every change of the delay (the damped optimum depends on λ), so a jittering
delay kept the arm wandering; the prediction removes the delay of what was sent and leaves the
damping alone.

Bounds: the prediction spans at most `max_age_s` of commands (an echo older than that predicts
nothing: the robot is not taking the commands, and serve's state timeout holds soon after),
and stays inside the joint limits. A robot that takes a command but does not move by it (held
by its guard, clamped, a servo lagging) is off the prediction by at most that window's motion,
which its next state corrects. A state without the echo (a bridge that does not send it) is
planned from as measured.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class InFlight:
    """The last commands sent (seq, q̇), and q predicted over those a state does not reflect.

    nq joints; dt: the controller's period [s]; lower, upper: the joint limits [rad or m];
    max_age_s: the longest span of commands predicted over [s].
    """

    def __init__(self, lower: FloatArray, upper: FloatArray, dt: float, max_age_s: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt}")
        self.dt = dt
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.capacity = max(1, math.ceil(max_age_s / dt))
        self._seqs = np.full(self.capacity, -1, dtype=np.int64)
        self._qdots = np.zeros((self.capacity, self.lower.size))
        self._next = 0
        self.delay_s: float | None = None
        """The latest state's loop delay (seq − command_seq)·dt [s]; None: no echo."""
        self.predicted = 0
        """Commands the latest prediction added to the measured q."""

    def sent(self, seq: int, qdot: FloatArray) -> None:
        """Remember a command put on the wire (seq strictly increasing, q̇ [rad/s or m/s])."""
        i = self._next % self.capacity
        self._seqs[i] = seq
        self._qdots[i] = qdot
        self._next += 1

    def predict(self, q: FloatArray, command_seq: int | None, seq: int) -> FloatArray:
        """The measured q [rad or m] after command `command_seq`, moved by the commands since.

        seq: that of the command this tick will send. No echo, an echo from the future
        (another controller's seq), or one older than the window: q as measured.
        """
        self.predicted = 0
        if command_seq is None or command_seq >= seq:
            self.delay_s = None
            return q
        self.delay_s = (seq - command_seq) * self.dt
        if seq - 1 - command_seq > self.capacity:
            return q
        newer = self._seqs > command_seq
        self.predicted = int(np.count_nonzero(newer))
        if not self.predicted:
            return q
        moved = self.dt * self._qdots[newer].sum(axis=0)
        predicted: FloatArray = np.clip(q + moved, self.lower, self.upper)
        return predicted
