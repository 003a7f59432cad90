"""Tasks and Limit objects at a configuration → a StackProblem (apart from solving it).

Singularity robustness lives here, in the problem, so that every backend gets it: a task
level's target v = gain·e (+ feed-forward) is replaced by the task velocity of its
Levenberg-Marquardt step,

    v' = J Jᵀ (J Jᵀ + λ I)⁻¹ v = v − λ (J Jᵀ + λ I)⁻¹ v,   λ = w_e·dt·‖e‖² + w_n,

the damping growing with the task error (Sugihara, "Solvability-unconcerned inverse
kinematics by the Levenberg-Marquardt method", IEEE T-RO 2011) and with the tick dt: a step
along a near-singular direction overshoots (and the next one flips sign) once
dt·gain·σ·‖e‖ exceeds σ² + λ, so λ must grow with dt·‖e‖ (measured: w_e = 50/s settles every
arm at dt = 2 ms and 10 ms). Along singular directions
of J (σ² ≪ λ) the target fades to σ²/λ of itself, elsewhere it is unchanged: near and beyond
the workspace boundary the arm moves toward the reachable point closest to the goal (where
Jᵀe = 0) with velocities that decay instead of saturating and flipping sign, and as e → 0 the
damping falls to w_n, so reachable goals are met exactly (v' ∈ range J, a solver then
reproduces the damped least-squares step J#λ v for that level).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from taskctl.control.limits.limit import Limit, inequality_rows, intersect_bounds
from taskctl.control.solvers.problem import REGULARIZATION, LevelProblem, StackProblem
from taskctl.control.tasks.task import Task
from taskctl.errors import TaskDefinitionError
from taskctl.model.configuration import Configuration

FloatArray = NDArray[np.float64]

_dposv = lapack.dposv


class Damping(NamedTuple):
    """λ = error·dt·‖e‖² + bias [task units², m² for a distance task]; error in 1/s."""

    error: float = 50.0
    bias: float = 1e-4


def damped_target(J: FloatArray, v: FloatArray, lam: float) -> FloatArray:
    """V − λ (J Jᵀ + λI)⁻¹ v: the task velocity of the damped least-squares step J#λ v."""
    if lam <= 0.0:
        return v
    m = J.shape[0]
    M = J @ J.T
    M.flat[:: m + 1] += lam
    _c, w, info = _dposv(M, v)
    if info != 0:  # pragma: no cover - J Jᵀ + λI is positive definite for λ > 0
        return v
    out: FloatArray = v - lam * w
    return out


def assemble_level(
    task: Task,
    configuration: Configuration,
    error: FloatArray,
    *,
    moving: bool = True,
    damping: Damping | None = None,
    dt: float = 0.002,
) -> LevelProblem:
    """One task's level at the configuration: rows scaled by sqrt(weight), target damped.

    error: the task's e(q) (computed by the caller, who reports it). moving=False skips the
    feed-forward path (ẋ* = gain·e). dt: the tick [s] (the damping grows with it). Tasks
    with J = I (`identity_jacobian`: posture, manipulability) are never damped: they have no
    singularity.
    """
    scale = math.sqrt(task.weight) if task.weight != 1.0 else 1.0
    J = task.compute_jacobian(configuration)
    if moving or task.max_velocity is not None:
        v = task.target_velocity_from_error(error)
    else:
        v = task.gain * error
    identity = task.identity_jacobian
    if damping is not None and not identity:
        v = damped_target(J, v, damping.error * dt * float(error @ error) + damping.bias)
    if scale != 1.0:
        J, v = scale * J, scale * v
    return LevelProblem(J, v, identity)


def limit_constraints(
    limits: Sequence[Limit], configuration: Configuration, dt: float
) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None, FloatArray | None]:
    """The limits' box and rows at the configuration: (lower, upper, C, c_lower, c_upper)."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise TaskDefinitionError(f"dt must be a positive number of seconds, got {dt}")
    lower, upper = intersect_bounds(tuple(limits), configuration, dt)
    rows = inequality_rows(tuple(limits), configuration, dt)
    if rows is None:
        return lower, upper, None, None, None
    return lower, upper, rows.C, rows.lower, rows.upper


def build_problem(
    configuration: Configuration,
    levels: Sequence[Sequence[Task]],
    limits: Sequence[Limit],
    dt: float,
    *,
    damping: Damping | None = None,
    regularization: float = REGULARIZATION,
) -> StackProblem:
    """Every level (tasks stacked, rows scaled by sqrt(weight)) over the limits' box and rows."""
    lower, upper, C, c_lower, c_upper = limit_constraints(limits, configuration, dt)
    built: list[LevelProblem] = []
    for tasks in levels:
        parts = [
            assemble_level(
                t, configuration, t.compute_error(configuration), damping=damping, dt=dt
            )
            for t in tasks
        ]
        if not parts:
            continue
        if len(parts) == 1:
            built.append(parts[0])
        else:
            built.append(
                LevelProblem(np.vstack([p.J for p in parts]), np.concatenate([p.v for p in parts]))
            )
    return StackProblem(tuple(built), lower, upper, C, c_lower, c_upper, regularization)
