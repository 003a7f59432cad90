"""The pinv solver: the seed's J# block, SVO pseudo-inverse per level, null-space chained.

q̇_k = q̇_{k−1} + (J_k N_{k−1})^# (v_k − J_k q̇_{k−1}), N_k = N_{k−1} − V_r V_rᵀ (an exact
projector). The result is clipped into the box (the only solver that clips), then scaled
uniformly (q̇ ← s·q̇, s ∈ [0, 1] as large as possible) to meet the hard rows and every
level's inequality rows: it keeps the direction, not the priorities.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from taskctl.control.solvers.problem import Backend, StackProblem, StackSolution, Status
from taskctl.errors import TaskDefinitionError

FloatArray = NDArray[np.float64]


def svo_pinv(
    J: FloatArray, threshold: float, max_damping: float, rank_tol: float = 1e-9
) -> tuple[FloatArray, FloatArray]:
    """SVO-regularised pseudo-inverse of J and the row-space basis (rows of Vᵀ) kept.

    Each singular value σ maps to σ/(σ² + λ(σ)²), λ(σ)² = max_damping²·(1 − (σ/threshold)²)
    for σ < threshold and 0 above: the plain inverse away from singularities, a damping that
    rises smoothly to max_damping as σ falls to 0 (the gain stays <= 1/(2·λ)).
    """
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    smax = float(s[0]) if s.size else 0.0
    keep = s > rank_tol * max(1.0, smax)
    if threshold > 0.0:
        lam2 = np.where(s < threshold, max_damping**2 * (1.0 - (s / threshold) ** 2), 0.0)
    else:
        lam2 = np.zeros_like(s)
    denom = s * s + lam2
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(keep & (denom > 0.0), s / np.where(denom > 0.0, denom, 1.0), 0.0)
    return (Vt.T * inv) @ U.T, Vt[keep]


def _row_scale(c: FloatArray, lower: FloatArray, upper: FloatArray) -> float:
    """Largest s in [0, 1] with lower <= s·c <= upper (rows whose range holds 0; 0 if none)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        hi = np.where(c > upper, upper / c, 1.0)
        lo = np.where(c < lower, lower / c, 1.0)
    return float(
        np.clip(min(float(np.min(hi, initial=1.0)), float(np.min(lo, initial=1.0))), 0.0, 1.0)
    )


class PinvSolver(Backend):
    """SVO pseudo-inverse per level (see the module doc).

    svo_threshold: singular value under which the damping starts (0: plain pseudo-inverse);
    svo_damping: the damping at σ = 0.
    """

    name = "pinv"

    def __init__(self, *, svo_threshold: float = 0.05, svo_damping: float = 0.05) -> None:
        if not (math.isfinite(svo_threshold) and svo_threshold >= 0.0):
            raise TaskDefinitionError(f"pinv: svo_threshold must be >= 0, got {svo_threshold}")
        if not (math.isfinite(svo_damping) and svo_damping >= 0.0):
            raise TaskDefinitionError(f"pinv: svo_damping must be >= 0, got {svo_damping}")
        if svo_threshold > 0.0 and svo_damping == 0.0:
            raise TaskDefinitionError("pinv: svo_damping must be > 0 when svo_threshold > 0")
        self.svo_threshold = float(svo_threshold)
        self.svo_damping = float(svo_damping)

    def _solve(self, problem: StackProblem, start: float) -> StackSolution:
        n = problem.nv
        dq = np.zeros(n)
        N = np.eye(n)
        for lv in problem.levels:
            Jp, Vr = svo_pinv(lv.J @ N, self.svo_threshold, self.svo_damping)
            dq = dq + Jp @ (lv.v - lv.J @ dq)
            N = N - Vr.T @ Vr
        if not np.all(np.isfinite(dq)):
            return self.hold(problem, Status.FAILED, "pinv: non-finite q̇", start)
        dq = np.clip(dq, problem.lower, problem.upper)
        rows = [(problem.C, problem.c_lower, problem.c_upper)]
        rows += [(lv.G, lv.g_lower, lv.g_upper) for lv in problem.levels]
        for C, lo, up in rows:
            if C is not None and lo is not None and up is not None:
                dq = dq * _row_scale(C @ dq, lo, up)
        return self.optimal(problem, dq, start)

    def __repr__(self) -> str:
        return f"PinvSolver(svo_threshold={self.svo_threshold}, svo_damping={self.svo_damping})"
