"""The `kinematic` driver: an exact integrator (the seed's R,DCL block) behind RobotDriver.

Velocity interface (the default): q ← q + q̇·dt each step, saturated at the limits and
wrapped like taskctl.robot.sim.SimulatedRobot. Position interface (``interface=position``): each
step moves q straight to the target, at most velocity_limit·dt per joint. No dynamics:
every command is tracked exactly, so the measured q̇ is the applied one (zero where a limit
stops the joint).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from taskctl.errors import TaskDefinitionError
from taskctl.robot.drivers.driver import (
    DriverContext,
    FloatArray,
    Interface,
    MeasuredState,
    RobotDriver,
)
from taskctl.robot.drivers.options import DriverOptions
from taskctl.robot.sim import TWO_PI, SimulatedRobot


class KinematicDriver(RobotDriver):
    """Integrates commands exactly; health reports nothing beyond the step count."""

    name: ClassVar[str] = "kinematic"

    def __init__(self, context: DriverContext) -> None:
        options = DriverOptions(self.name, context.options)
        interface = options.choice("interface", "velocity", ("velocity", "position"))
        options.finish()
        self.interface: Interface = "position" if interface == "position" else "velocity"
        self.robot = context.robot
        self._clock = context.clock
        self.sim = SimulatedRobot(context.robot)
        nq = context.robot.nq
        self._qdot_cmd = np.zeros(nq)
        self._q_target: FloatArray | None = None
        self._qdot = np.zeros(nq)
        self._steps = 0

    def _check(self, what: str, x: FloatArray) -> FloatArray:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.robot.nq,) or not np.all(np.isfinite(x)):
            raise TaskDefinitionError(
                f"{what} must be {self.robot.nq} finite numbers, got {x.tolist()}"
            )
        return x

    def read(self) -> MeasuredState:
        """The q and q̇ of the last step; no effort (there are no dynamics)."""
        return MeasuredState(self.sim.q, self._qdot.copy(), None, self._clock())

    def command_velocity(self, qdot: FloatArray) -> None:
        """Integrate q̇ [rad/s or m/s] from the next step on."""
        self._qdot_cmd = self._check("qdot", qdot).copy()
        self._q_target = None

    def command_position(self, q: FloatArray) -> None:
        """Move to q [rad or m] from the next step on, at most velocity_limit·dt per step."""
        self._q_target = self._check("q", q).copy()

    def stop(self) -> None:
        """Zero velocity, which holds the position exactly."""
        self._qdot_cmd = np.zeros(self.robot.nq)
        self._q_target = None

    def step(self, dt: float) -> None:
        """Advance dt [s]."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise TaskDefinitionError(f"dt must be a positive number of seconds, got {dt}")
        before = self.sim.q
        if self._q_target is None:
            qdot = self._qdot_cmd
        else:
            error = self._q_target - before
            w = self.sim.wrapped
            error[w] = np.mod(error[w] + math.pi, TWO_PI) - math.pi  # the short way round
            reach = self.robot.velocity_limit * dt
            qdot = np.clip(error, -reach, reach) / dt
        after = self.sim.step(qdot, dt)
        moved = after - before
        w = self.sim.wrapped
        moved[w] = np.mod(moved[w] + math.pi, TWO_PI) - math.pi
        self._qdot = moved / dt
        self._steps += 1

    def health(self) -> dict[str, Any]:
        """{"steps": n}: an exact integrator has no saturation or tracking error."""
        return {"steps": self._steps}

    def __repr__(self) -> str:
        return f"KinematicDriver(robot={self.robot.name!r}, interface={self.interface!r})"
