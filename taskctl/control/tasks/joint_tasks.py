"""Joint-space tasks: JointTargetTask (some joints to targets), JointCentringTask (mid-range)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from taskctl.control.tasks.task import Task
from taskctl.errors import TaskDefinitionError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel

FloatArray = NDArray[np.float64]


class JointTargetTask(Task):
    """Bring the named joints to target positions, leaving the others free.

    Error: q_target − q[joints] [rad or m]. Jacobian: the rows of the identity for those
    joints, (len(joints), nv). Targets must lie within the joints' limits.
    """

    dim: ClassVar[int] = 0  # the rows are len(joints)

    def __init__(
        self,
        robot: RobotModel,
        joints: Sequence[str],
        targets: Sequence[float],
        *,
        name: str = "joints",
        gain: float = 1.0,
        weight: float = 1.0,
        max_velocity: float | None = None,
    ) -> None:
        super().__init__(name, gain=gain, weight=weight, max_velocity=max_velocity)
        if not joints or len(joints) != len(targets):
            raise TaskDefinitionError(
                f"JointTargetTask {name!r}: give one target per joint, got {len(joints)} joints "
                f"and {len(targets)} targets"
            )
        index = []
        for joint in joints:
            if joint not in robot.joint_names:
                raise TaskDefinitionError(
                    f"JointTargetTask {name!r}: joint {joint!r} is not in the robot; "
                    f"joints: {list(robot.joint_names)}"
                )
            index.append(robot.joint_names.index(joint))
        if len(set(index)) != len(index):
            raise TaskDefinitionError(f"JointTargetTask {name!r}: a joint is given twice")
        self.joints = tuple(joints)
        self.index = np.array(index, dtype=np.intp)
        self._lower = robot.lower[self.index]
        self._upper = robot.upper[self.index]
        self._J = np.eye(robot.nq)[self.index]
        self.target = np.zeros(len(index))
        self.set_target(targets)

    def set_target(self, targets: Sequence[float] | FloatArray) -> None:
        """New targets [rad or m], one per joint, within the limits."""
        values = np.asarray(targets, dtype=float).reshape(self.index.size)
        if not (np.isfinite(values).all() and (values >= self._lower).all()):
            raise TaskDefinitionError(f"JointTargetTask {self.name!r}: targets below limits")
        if not (values <= self._upper).all():
            raise TaskDefinitionError(f"JointTargetTask {self.name!r}: targets above limits")
        self.target = values

    def compute_error(self, configuration: Configuration) -> FloatArray:
        """q_target − q[joints]."""
        return self.target - configuration.q[self.index]

    def compute_jacobian(self, configuration: Configuration) -> FloatArray:
        """Identity rows of the joints, (k, nv)."""
        return self._J

    def __repr__(self) -> str:
        return (
            f"JointTargetTask(joints={list(self.joints)}, target={self.target.tolist()}, "
            f"name={self.name!r}, gain={self.gain}, weight={self.weight})"
        )


class JointCentringTask(Task):
    """Keep every joint near the middle of its range (a secondary task for the last level).

    Error: e_i = (q_mid,i − q_i) / h_i, dimensionless, with q_mid the middle of joint i's range
    and h_i half its width; Jacobian: diag(1/h), (nv, nv). Minimising ‖e‖² is the classic
    joint-range availability criterion: joints near a limit count most.
    """

    dim: ClassVar[int] = 0

    def __init__(
        self,
        robot: RobotModel,
        *,
        name: str = "centring",
        gain: float = 1.0,
        weight: float = 1.0,
        max_velocity: float | None = None,
    ) -> None:
        super().__init__(name, gain=gain, weight=weight, max_velocity=max_velocity)
        self.middle = (robot.lower + robot.upper) / 2.0
        half = (robot.upper - robot.lower) / 2.0
        self._inverse = 1.0 / np.maximum(half, 1e-9)
        self._J = np.diag(self._inverse)

    def compute_error(self, configuration: Configuration) -> FloatArray:
        """(q_mid − q) / h."""
        return (self.middle - configuration.q) * self._inverse

    def compute_jacobian(self, configuration: Configuration) -> FloatArray:
        """diag(1/h)."""
        return self._J

    def __repr__(self) -> str:
        return f"JointCentringTask(name={self.name!r}, gain={self.gain}, weight={self.weight})"


__all__ = ["JointCentringTask", "JointTargetTask"]
