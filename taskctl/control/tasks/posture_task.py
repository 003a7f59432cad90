"""PostureTask: pull every joint toward a rest configuration (lowest priority)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from taskctl.control.tasks.task import Task
from taskctl.model.configuration import Configuration

FloatArray = NDArray[np.float64]


class PostureTask(Task):
    """Bring q to a rest configuration.

    Error: q_rest − q [rad or m]. Jacobian: the identity (nv, nv). Meant for the last level,
    where it acts only in the null space of every task above.
    """

    dim: ClassVar[int] = 0  # the rows are nv, known from the rest configuration
    identity_jacobian: ClassVar[bool] = True

    def __init__(
        self,
        rest_q: FloatArray,
        *,
        name: str = "posture",
        gain: float = 1.0,
        weight: float = 1.0,
        max_velocity: float | None = None,
    ) -> None:
        super().__init__(name, gain=gain, weight=weight, max_velocity=max_velocity)
        self.rest_q = np.array(rest_q, dtype=float)
        self._identity = np.eye(self.rest_q.size)

    def set_target(self, rest_q: FloatArray) -> None:
        """Change the rest configuration."""
        self.rest_q = np.array(rest_q, dtype=float).reshape(self._identity.shape[0])

    def compute_error(self, configuration: Configuration) -> FloatArray:
        """q_rest − q."""
        error: FloatArray = self.rest_q - configuration.q
        return error

    def compute_jacobian(self, configuration: Configuration) -> FloatArray:
        """The identity, (nv, nv)."""
        return self._identity

    def __repr__(self) -> str:
        return (
            f"PostureTask(rest_q={self.rest_q.tolist()}, name={self.name!r}, gain={self.gain}, "
            f"weight={self.weight}, max_velocity={self.max_velocity})"
        )
