"""ManipulabilityTask: climb the gradient of Yoshikawa's manipulability measure (secondary)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.control.tasks.task import Task
from taskctl.model.configuration import Configuration

FloatArray = NDArray[np.float64]


def _frame_jacobians(configuration: Configuration, frame_id: int) -> tuple[FloatArray, FloatArray]:
    """The frame's WORLD Jacobian (spatial twists, [v_O; ω]) and LOCAL_WORLD_ALIGNED one."""
    model, data = configuration.robot.model, configuration.data
    world = pin.getFrameJacobian(model, data, frame_id, pin.ReferenceFrame.WORLD)
    return np.asarray(world), configuration.jacobian(frame_id)


def jacobian_derivatives(configuration: Configuration, frame_id: int) -> FloatArray:
    """∂J/∂q_k of the frame's LOCAL_WORLD_ALIGNED Jacobian J (6, nv), as an (nv, 6, nv) array.

    For a serial chain the WORLD Jacobian's column i is the spatial twist ξ_i of joint i, which
    only the joints k before it move: ∂ξ_i/∂q_k = ξ_k × ξ_i (the motion cross product
    [ω_k × v_i + v_k × ω_i; ω_k × ω_i]) for k < i, else 0. J = X J_w with X = [[I, −[p]×],
    [0, I]] (p: the frame origin [m], world), so ∂J/∂q_k = X ∂J_w/∂q_k − [[∂p/∂q_k]× J_w,ω; 0]
    with ∂p/∂q_k = J[:3, k].
    """
    Jw, J = _frame_jacobians(configuration, frame_id)
    p = configuration.data.oMf[frame_id].translation
    n = J.shape[1]
    v, w = Jw[:3], Jw[3:]
    # cross(a[:, k], b[:, i]) for every (k, i): shape (n, n, 3)
    wk = w.T[:, None, :]
    lin = np.cross(wk, v.T[None, :, :]) + np.cross(v.T[:, None, :], w.T[None, :, :])
    ang = np.cross(wk, w.T[None, :, :])
    later = np.triu(np.ones((n, n), dtype=bool), k=1)[:, :, None]  # i > k
    lin = np.where(later, lin, 0.0)
    ang = np.where(later, ang, 0.0)
    # dJ_w[k] = [lin[k].T; ang[k].T] (6, n); then X and the moving-origin term
    dp = J[:3].T  # (n, 3): ∂p/∂q_k
    out = np.empty((n, 6, n))
    out[:, 3:, :] = np.transpose(ang, (0, 2, 1))
    lin_t = np.transpose(lin, (0, 2, 1))  # (n, 3, n)
    # −[p]× a = a × p ; −[dp]× ω = ω × dp
    out[:, :3, :] = (
        lin_t
        + np.cross(ang, p[None, None, :]).transpose(0, 2, 1)
        + np.cross(w.T[None, :, :], dp[:, None, :]).transpose(0, 2, 1)
    )
    return out


def manipulability(J: FloatArray) -> float:
    """Yoshikawa's measure: the product of J's singular values.

    That is sqrt(det(J Jᵀ)) when J has at least as many columns as rows, else sqrt(det(Jᵀ J)).
    """
    return float(np.prod(np.linalg.svd(J, compute_uv=False)))


def manipulability_gradient(J: FloatArray, dJ: FloatArray) -> tuple[float, FloatArray]:
    """The measure w and its gradient ∇w [w per rad or m], from J and dJ = ∂J/∂q (nv, m, nv).

    ∂w/∂q_k = w·tr(J⁺ ∂J/∂q_k), with w·J⁺ = V diag(Π_{j≠i} σ_j) Uᵀ (no division, so it stays
    finite at singularities).
    """
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    w = float(np.prod(s))
    others = np.array([np.prod(np.delete(s, i)) for i in range(s.size)])
    wJpinv = (Vt.T * others) @ U.T  # (nv, m)
    gradient = np.einsum("jm,kmj->k", wJpinv, dJ)
    return w, gradient


class ManipulabilityTask(Task):
    """Move the joints up the gradient of the manipulability w(q) of `frame` (a secondary task).

    w(q) = sqrt(det(J Jᵀ)) of the frame's 6×nv LOCAL_WORLD_ALIGNED Jacobian (Yoshikawa 1985;
    sqrt(det(Jᵀ J)) for arms of fewer than 6 joints): the product of J's singular values, a
    measure of mixed units (lever arms [m] times dimensionless angular rows).
    Joint-velocity task: "error" e = ∇w(q) [w per rad], Jacobian the identity (nv, nv), so the
    level asks q̇ = gain·∇w; as w rises the arm moves away from singular configurations. Meant
    for the last level, where it acts in the null space of every task above.
    """

    dim: ClassVar[int] = 0
    identity_jacobian: ClassVar[bool] = True

    def __init__(
        self,
        frame: str,
        nv: int,
        *,
        name: str = "manipulability",
        gain: float = 1.0,
        weight: float = 1.0,
        max_velocity: float | None = None,
    ) -> None:
        super().__init__(name, gain=gain, weight=weight, max_velocity=max_velocity)
        self.frame = frame
        self._identity = np.eye(nv)
        self._frame_id: int | None = None
        self.value = float("nan")
        """w at the configuration of the latest compute_error."""

    def frame_id(self, configuration: Configuration) -> int:
        """Pinocchio id of the frame (resolved once)."""
        if self._frame_id is None:
            self._frame_id = configuration.robot.frame_id(self.frame)
        return self._frame_id

    def compute_error(self, configuration: Configuration) -> FloatArray:
        """∇w(q), shape (nv,); also sets `value` = w(q)."""
        fid = self.frame_id(configuration)
        J = configuration.jacobian(fid)
        self.value, gradient = manipulability_gradient(J, jacobian_derivatives(configuration, fid))
        return gradient

    def compute_jacobian(self, configuration: Configuration) -> FloatArray:
        """The identity, (nv, nv)."""
        return self._identity

    def __repr__(self) -> str:
        return (
            f"ManipulabilityTask(frame={self.frame!r}, name={self.name!r}, gain={self.gain}, "
            f"weight={self.weight}, max_velocity={self.max_velocity})"
        )


__all__ = [
    "ManipulabilityTask",
    "jacobian_derivatives",
    "manipulability",
    "manipulability_gradient",
]
