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


_LATER: dict[int, FloatArray] = {}
"""The (n, 1, n) masks of joint pairs k < i, by joint count (built once)."""


def _skews(V: FloatArray) -> FloatArray:
    """[V[:, k]]× for every column k of V (3, n): an (n, 3, 3) stack of cross-product matrices."""
    x, y, z = V
    S = np.zeros((V.shape[1], 3, 3))
    S[:, 0, 1], S[:, 0, 2] = -z, y
    S[:, 1, 0], S[:, 1, 2] = z, -x
    S[:, 2, 0], S[:, 2, 1] = -y, x
    return S


def jacobian_derivatives(configuration: Configuration, frame_id: int) -> FloatArray:
    """∂J/∂q_k of the frame's LOCAL_WORLD_ALIGNED Jacobian J (6, nv), as an (nv, 6, nv) array.

    For a serial chain the WORLD Jacobian's column i is the spatial twist ξ_i of joint i, which
    only the joints k before it move: ∂ξ_i/∂q_k = ξ_k × ξ_i (the motion cross product
    [ω_k × v_i + v_k × ω_i; ω_k × ω_i]) for k < i, else 0. J = X J_w with X = [[I, −[p]×],
    [0, I]] (p: the frame origin [m], world), so ∂J/∂q_k = X ∂J_w/∂q_k − [[∂p/∂q_k]× J_w,ω; 0]
    with ∂p/∂q_k = J[:3, k]. Batched 3×3 products, no Python loop over joints.
    """
    Jw, J = _frame_jacobians(configuration, frame_id)
    n = J.shape[1]
    v, w = Jw[:3], Jw[3:]
    Sw = _skews(w)
    later = _LATER.get(n)
    if later is None:  # [k, :, i] = 1 where i > k
        later = _LATER.setdefault(n, np.triu(np.ones((n, n)), k=1)[:, None, :])
    ang = (Sw @ w) * later  # [k, :, i] = ω_k × ω_i
    lin = (Sw @ v + _skews(v) @ w) * later  # ω_k × v_i + v_k × ω_i
    p = configuration.data.oMf[frame_id].translation
    out = np.empty((n, 6, n))
    out[:, 3:, :] = ang
    out[:, :3, :] = lin - _skews(p.reshape(3, 1))[0] @ ang - _skews(J[:3]) @ w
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
    left = np.concatenate(([1.0], np.cumprod(s[:-1])))  # Π_{j<i} σ_j
    right = np.concatenate((np.cumprod(s[:0:-1])[::-1], [1.0]))  # Π_{j>i} σ_j
    wJpinv = (Vt.T * (left * right)) @ U.T  # (nv, m)
    gradient: FloatArray = np.tensordot(dJ, wJpinv.T, axes=([1, 2], [0, 1]))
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
