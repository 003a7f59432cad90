"""Task and Objective: the common interface of every task (after pink's `Task`)."""

from __future__ import annotations

import abc
import math
from typing import ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

from taskctl.errors import TaskDefinitionError
from taskctl.model.configuration import Configuration

FloatArray = NDArray[np.float64]


class TargetNotSet(TaskDefinitionError):
    """A task was evaluated before its target was set."""

    def __init__(self, task: Task) -> None:
        self.task = task
        super().__init__(f"task {task.name!r}: target not set; call set_target() first")


class Objective(NamedTuple):
    """Quadratic cost ½ dqᵀ H dq + cᵀ dq of one task (mink's Objective)."""

    H: FloatArray
    c: FloatArray


class Task(abc.ABC):
    """Drive e(q) to zero: J(q) q̇ = ẋ* with ẋ* = gain·e(q) + feed-forward, e.g. e = goal − x(q).

    gain [1/s] > 0; weight > 0 scales the task inside its priority level (and in the weighted
    solver); max_velocity, when given, saturates ‖ẋ*‖ to that norm (task units per second).
    The Jacobian is the map from q̇ to the task velocity, so that e(q + q̇·dt) ≈ e(q) − J q̇·dt.
    """

    dim: ClassVar[int]
    identity_jacobian: ClassVar[bool] = False
    """True when J is the identity (the solvers then take a cheaper path, and never damp)."""

    def __init__(
        self,
        name: str,
        *,
        gain: float = 1.0,
        weight: float = 1.0,
        max_velocity: float | None = None,
    ) -> None:
        cls = type(self).__name__
        if not (math.isfinite(gain) and gain > 0.0):
            raise TaskDefinitionError(f"{cls} {name!r}: gain must be positive, got {gain}")
        if not (math.isfinite(weight) and weight > 0.0):
            raise TaskDefinitionError(f"{cls} {name!r}: weight must be positive, got {weight}")
        if max_velocity is not None and not (math.isfinite(max_velocity) and max_velocity > 0):
            raise TaskDefinitionError(
                f"{cls} {name!r}: max_velocity must be positive or None, got {max_velocity}"
            )
        self.name = name
        self.gain = float(gain)
        self.weight = float(weight)
        self.max_velocity = max_velocity

    @abc.abstractmethod
    def compute_error(self, configuration: Configuration) -> FloatArray:
        """Task error e(q), shape (dim,)."""

    @abc.abstractmethod
    def compute_jacobian(self, configuration: Configuration) -> FloatArray:
        """Task Jacobian J(q), shape (dim, nv)."""

    def feed_forward(self) -> FloatArray | None:
        """Feed-forward task velocity added to gain·e (None: none)."""
        return None

    def compute_target_velocity(self, configuration: Configuration) -> FloatArray:
        """ẋ* = gain·e + feed-forward, saturated to max_velocity when set."""
        return self.target_velocity_from_error(self.compute_error(configuration))

    def target_velocity_from_error(self, error: FloatArray) -> FloatArray:
        """ẋ* for a given error vector (lets callers reuse an error they computed)."""
        v = self.gain * error
        ff = self.feed_forward()
        if ff is not None:
            v = v + ff
        if self.max_velocity is not None:
            norm = math.sqrt(float(v @ v))
            if norm > self.max_velocity:
                v = v * (self.max_velocity / norm)
        return v

    def compute_objective(self, configuration: Configuration) -> Objective:
        """Weighted least squares weight·‖J q̇ − ẋ*‖² as ½ q̇ᵀ H q̇ + cᵀ q̇ (constant dropped)."""
        J = self.compute_jacobian(configuration)
        v = self.compute_target_velocity(configuration)
        w = self.weight
        return Objective(H=2.0 * w * (J.T @ J), c=-2.0 * w * (J.T @ v))
