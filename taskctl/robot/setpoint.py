"""The position set point of a position-interface driver: the guarded q̇, integrated.

A position-controlled arm (ros2_control's forward_position_controller, a servo's set point,
the MuJoCo position servo) is sent where the plan says the arm should be, not where it was
last measured plus one tick of motion. The latter, `q_measured + q̇·dt`, only asks for
q̇·dt beyond a measurement that lags the arm (a /joint_states at 100 Hz against a 500 Hz loop
repeats the same q for 5 ticks; a PD servo needs an error of q̇·kd/kp to move at q̇), so the
arm moves at a fraction of q̇: 1/5 on a 100 Hz ROS 2 arm, 1/20 on the MuJoCo servo.

So the target integrates the guard's output from the measured q where motion starts::

    target ← target + q̇·dt                        (started at the measured q)
    target ← q_measured + clip(target − q_measured, ±lead)     lead = v_max·LEAD_S per joint
    target ← clip(target, lower, upper)         (or no further out than q_measured already is)

The lead bound is the anti-windup: an arm that cannot follow (blocked, saturated, slower than
planned) is never asked to jump more than LEAD_S seconds of full speed ahead of where it is.
For revolute joints the difference target − q_measured is taken the short way round (a
driver may report an angle wrapped into [−π, π]). `reset()` (the guard stopped the arm:
disarmed at rest, e-stop) forgets the target; the driver's stop() then holds the measured q.
"""

from __future__ import annotations

import math

import numpy as np

from taskctl.model.robot_model import RobotModel
from taskctl.robot.drivers.driver import FloatArray

LEAD_S = 0.1
"""How far ahead of the measured q the target may run, in seconds of full speed [s]."""


class PositionSetpoint:
    """The integrated position target [rad or m], per joint in the robot file's order."""

    def __init__(self, robot: RobotModel, lead_s: float = LEAD_S) -> None:
        if not (math.isfinite(lead_s) and lead_s > 0.0):
            raise ValueError(f"lead must be a positive number of seconds, got {lead_s}")
        self.lower = np.array(robot.lower, dtype=float)
        self.upper = np.array(robot.upper, dtype=float)
        self.lead = np.array(robot.velocity_limit, dtype=float) * lead_s
        self.revolute = np.asarray(robot.revolute, dtype=bool)
        self._target: FloatArray | None = None

    @property
    def target(self) -> FloatArray | None:
        """The last target (a copy), None after reset()."""
        return None if self._target is None else self._target.copy()

    def reset(self) -> None:
        """Forget the target: the next advance() starts from the measured q."""
        self._target = None

    def advance(self, q_measured: FloatArray, qdot: FloatArray, dt: float) -> FloatArray:
        """The target after dt [s] of q̇ [rad/s or m/s], bounded around q_measured [rad or m]."""
        q = np.asarray(q_measured, dtype=float)
        base = q if self._target is None else self._target
        ahead = base + np.asarray(qdot, dtype=float) * dt - q
        r = self.revolute
        ahead[r] = np.mod(ahead[r] + math.pi, 2.0 * math.pi) - math.pi
        # within the limits, or no further out than the arm already is
        lower, upper = np.minimum(self.lower, q), np.maximum(self.upper, q)
        target: FloatArray = np.clip(q + np.clip(ahead, -self.lead, self.lead), lower, upper)
        self._target = target
        return target.copy()

    def __repr__(self) -> str:
        return f"PositionSetpoint(lead={self.lead.tolist()}, target={self.target})"
