"""Tasks and Limit objects at a configuration → a StackProblem (apart from solving it).

Singularity robustness lives here, in the problem, so that every backend gets it: each task
level's target v = gain·e (+ feed-forward) is replaced by the task velocity J q̇_LM of its
constrained Levenberg-Marquardt step (`damp_levels`, `lm_step`)

    q̇_LM = argmin ‖J q̇ − v‖² + Λ‖q̇ − q̇_p‖² + (soft hold of the levels above)  over the box
    and the hard rows, λ = weight·(c·gain·max(dt, τ)·‖e‖ + λ₀) per level, Λ the sum of the λ
    down to it,

(Sugihara, "Solvability-unconcerned inverse kinematics by the Levenberg-Marquardt method",
IEEE T-RO 2011: damping that grows with the error), q̇_p the posture level's joint velocity.
Six causes of sign alternation at and beyond the workspace boundary, one term each:

- the step size. Near the closest reachable point the tick is the map q ← q + dt·q̇_LM(q),
  whose slope along a direction J cannot see is 1 − dt·gain·h/λ, h the curvature of ½‖e‖²
  there, at most ‖e‖ times a lever arm of the arm. It stays in (0, 1], so the joints creep
  to rest without flipping, once λ >= dt·gain·h: hence λ linear in dt·gain·‖e‖ with c = 1 m
  (measured curvatures h/‖e‖ of 0.1-0.2 m on iiwa14 and panda at the stretched pose). A
  λ ∝ ‖e‖² is too weak for goals just beyond reach (2 cm out: iiwa14 and panda alternate)
  and too strong far away (the arm crawls). As e → 0, λ → λ₀ and reachable goals are met.
- the box. The damping must act on the joints the box leaves free: with the closed form
  J Jᵀ(J Jᵀ + λ)⁻¹ v, a joint held at its limit left a target that the free joints could only
  meet through a near-singular direction, at their velocity limits, flipping every tick
  (puma560 with joint 1 at its limit). The step is therefore solved over the box.
- the levels below. A posture level acts in the null space of the level above, and at a
  singular pose that null space turns by O(1) for a step of O(σ): the posture's velocity
  swung with it (iiwa14, panda). Damping toward q̇_p instead of toward 0 gives
  q̇_LM = J#λ v + (I − J#λ J) q̇_p, Chiaverini's damped null-space projection (IEEE T-RA
  1997), smooth through the singularity; the exact hierarchy the backends then solve adds
  the posture only in the exact null space, which together is that same smooth step. Joint
  targets and centring are joint-space levels too: they give the prior, and one that drives
  only some joints is granted its share of the step above (joint_levels.py: a far wrist
  target under an out-of-reach goal alternated at ±v_max otherwise).
- the levels above. Held exactly, the alignment level could move only in the null space of
  the stretched arm's distance rows, which turns by O(1) per tick near the singularity (an
  algorithmic singularity): out-of-reach goals with an orientation alternated at up to v_max
  on every 6- and 7-DOF arm. A level above is held softly instead, hard where it can move
  its task and released where its own step is damped out (`damp_levels`), and the damping
  accumulates down the hierarchy.
- the hold's turn. Where a level above is half held (σ² ≈ κΛ_j: neither held nor released)
  the level below pushes against it, and the direction it pushes along turns with q, at
  ≈ ‖∂J_j‖/σ per rad: the tick's map then has a per-tick gain ≈ that rate times the level's
  own gain·dt·‖e‖/λ. Measured 2.4 on ur5 (a pose goal at the boundary, the tool toward the
  base: the elbow flipped through straight at v_max every tick). So a level below a damped
  level gets c = `Damping.nested` = 3 (gain 0.8; the orientation converges barely slower
  where σ² ≫ λ, and λ → λ₀ as e → 0).
- the loop's delay. With λ ∝ dt the per-tick gains above are the same at any rate and may
  reach 1, which a loop whose state is d ticks late does not tolerate (x ← x − g·x_{t−d} is
  stable only for g < 2 sin(π/(4d+2)): 0.62 for d = 2). Serve reads a state one or two ticks
  old: far pose goals at 2 ms with the state 2 ticks late alternated on 9 of 18 runs (panda,
  puma560, ur5, ur5_urdf). So λ uses max(dt, τ), τ = `Damping.time` = 10 ms: faster loops
  are damped like a 100 Hz one, per-tick gains ≤ dt/τ (0 of 18; the goal above at rest at
  1 ms with the state 8 ticks late). Not beyond ~20 ms: at 2 ms with the state 10 ticks late
  the goal above alternates again. τ = 50 ms cures that but damps the tested 10 ms loop too
  (reachable goals 4-6% slower, one ur5 goal of 200 not converged in 30 s), and a λ that
  follows the measured delay moves the damped rest point whenever the delay jitters: serve
  instead removes the delay of the commands in flight (taskctl/serve/in_flight.py).

Every damped level's new target is met exactly by the last level's q̇_LM, inside the limits,
so the backends solve a consistent hierarchy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import daqp
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from taskctl.control._kernel import velocity_box
from taskctl.control.limits.joint_limit import JointPositionLimit
from taskctl.control.limits.limit import Limit, inequality_rows, intersect_bounds
from taskctl.control.limits.velocity_limit import VelocityLimit
from taskctl.control.solvers._lm import damp_closed, lm_closed
from taskctl.control.solvers.joint_levels import JointLevels
from taskctl.control.solvers.problem import REGULARIZATION, LevelProblem, StackProblem
from taskctl.control.tasks.task import Task
from taskctl.errors import TaskDefinitionError
from taskctl.model.configuration import Configuration

FloatArray = NDArray[np.float64]

_dposv = lapack.dposv
_INF = 1e30
"""daqp's infinity."""
_EQUALITY = 5
"""daqp's sense of an equality row."""


class Damping(NamedTuple):
    """λ = error·gain·max(dt, time)·‖e‖·(nested below a damped level) + bias.

    [task units², m² for a distance task]; error [m]; time [s]: the damping time τ, the loop
    is damped as if it ran no faster than 1/τ; nested: the factor for a level below another
    damped level (`level_damping`).
    """

    error: float = 1.0
    bias: float = 1e-4
    time: float = 0.01
    nested: float = 3.0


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


def lm_step(
    J: FloatArray,
    v: FloatArray,
    lam: float,
    problem: StackProblem,
    held: Sequence[tuple[FloatArray, FloatArray]] = (),
    prior: FloatArray | None = None,
    hold: tuple[FloatArray, FloatArray] | None = None,
) -> FloatArray | None:
    """The constrained Levenberg-Marquardt step argmin ‖J q̇ − v‖² + λ‖q̇ − prior‖² [rad/s or m/s].

    Subject to the problem's box and hard rows (its levels are ignored) and J_j q̇ = v_j for
    each (J_j, v_j) in `held`; prior None: 0. hold (Q, x₀) adds (q̇ − x₀)ᵀQ(q̇ − x₀), the soft
    hold of the damped levels above (`damp_levels`). None when daqp finds no such step
    (infeasible or failed). One dense daqp solve, H = JᵀJ + λI + Q (positive definite, λ > 0).
    """
    n = problem.nv
    H = J.T @ J
    H.flat[:: n + 1] += lam
    f = -(J.T @ v) if prior is None else -(J.T @ v + lam * prior)
    if hold is not None:
        H += hold[0]
        f -= hold[0] @ hold[1]
    blocks = [] if problem.C is None else [problem.C]
    upper = [np.clip(problem.upper, -_INF, _INF)]
    lower = [np.clip(problem.lower, -_INF, _INF)]
    sense = [np.zeros(n + problem.rows, dtype=np.intc)]
    if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
        upper.append(np.clip(problem.c_upper, -_INF, _INF))
        lower.append(np.clip(problem.c_lower, -_INF, _INF))
    for Jh, vh in held:
        blocks.append(Jh)
        upper.append(vh)
        lower.append(vh)
        sense.append(np.full(vh.size, _EQUALITY, dtype=np.intc))
    A = np.concatenate(blocks) if blocks else np.zeros((0, n))
    x, _f, flag, _info = daqp.solve(
        H, f, A, np.concatenate(upper), np.concatenate(lower), np.concatenate(sense)
    )
    dq = np.asarray(x, dtype=float)
    if flag < 1 or not bool(np.isfinite(dq).all()):
        return None
    return dq


def _bounded_prior(level: LevelProblem, prior: FloatArray) -> FloatArray:
    """The posture velocity q̇_p scaled so that its task velocity ‖J q̇_p‖ is at most ‖v‖.

    Damping toward q̇_p moves the level's target by λ (J Jᵀ + λI)⁻¹ J q̇_p (the posture leaks
    into the task). Unscaled, that leak held reachable goals 1e-4 m or 2 mrad away from
    converging while the posture drifted on (panda, iiwa14: 8 and 15 of 200 goals). Scaled,
    the leak is below the fraction λ/(σ² + λ) of the task's own demand and vanishes with it
    as e → 0 (faster than ‖e‖), while far from the goal (‖v‖ large, the workspace boundary)
    the full damped null-space projection is kept.
    """
    leak = level.J @ prior
    size = math.sqrt(float(leak @ leak))
    demand = math.sqrt(float(level.v @ level.v))
    if size <= demand:
        return prior
    scaled: FloatArray = prior * (demand / size)
    return scaled


HOLD_RELEASE = 1.0
"""κ of the soft hold: a level above is released where σ² < κ·Λ (`damp_levels`)."""
HOLD_CAP = 1e6
"""The soft hold's largest eigenvalue is at most HOLD_CAP·tr(JᵀJ) (`hold_matrix`)."""


def hold_matrix(J: FloatArray, total: float) -> FloatArray:
    """Q = w·(JᵀJ)², w = min(1/(κΛ)², HOLD_CAP/tr(JᵀJ)): a damped level's soft hold.

    Λ: the level's cumulative damping. The cap keeps the step's H = JᵀJ + ΛI + Q within a
    condition number ~1e10 (Λ >= 1e-4), where daqp and the Cholesky factor agree to ~1e-8;
    at 1e12 (Λ = 1e-4 uncapped) daqp's step was off by 0.3 rad/s. The cap still leaves the
    level above less than ~1e-6 of the pull of the level below in its strong directions.
    """
    G = J.T @ J
    trace = float(G.trace())
    w = 1.0 / (HOLD_RELEASE * total) ** 2
    if trace > 0.0:
        w = min(w, HOLD_CAP / trace)
    Q: FloatArray = (G @ G) * w
    return Q


def damp_levels(
    problem: StackProblem, damping: Sequence[float]
) -> tuple[StackProblem, tuple[bool, ...]]:
    """Each damped level's target → the task velocity J q̇ of the last damped level's LM step.

    damping: λ per level (0: undamped, the level is left as it is). Level k's step, in order,

        q̇_k = argmin ‖J_k q̇ − v_k‖² + Λ_k‖q̇ − q̇_p‖² + Σ_{j<k} w_j ‖J_jᵀJ_j (q̇ − q̇_{k−1})‖²

    over the box and the hard rows (`lm_step`), Λ_k = Σ_{j<=k} λ_j, w_j = 1/(κΛ_j)² capped
    (`hold_matrix`), then every damped level's
    target is J q̇_K of the last step: the new targets are met together, inside the limits, so
    the backends solve a consistent hierarchy. A level whose free joints are fewer than its
    Jacobian's (a joint at a limit, a velocity saturated) is damped for the joints it has.

    The levels above are held softly, in each singular direction of J_j with weight
    σ⁴/(κΛ_j)²: where level j can move its task (σ² >> κΛ_j) the hold is all but exact, where
    it cannot (σ² << κΛ_j, its own step is damped out there) the level below may use that
    direction. Held exactly instead, as before, an out-of-reach goal WITH an orientation
    alternated at up to v_max on every 6- and 7-DOF arm in robots/ (35 of 36 runs: the null
    space of the stretched arm's distance rows turns by O(1) per tick, an algorithmic
    singularity of the alignment level); the damping Λ accumulates down the hierarchy for the
    same reason (a level below that moves a level's damped direction is damped at least as
    much: with λ_k alone, 15 of 48 runs alternated). Measured after: 0 of 48 (8 arms x 6 far
    pose goals, dt 10 ms) and 0 of 24 at serve's dt 2 ms with 20 rad/s² (probe of
    tests/taskctl/test_settle.py).

    q̇_p is the joint velocity of the joint-space levels below (`joint_prior`: a posture
    J = s·I gives q̇_p = v/s; scaled by `_bounded_prior` against the level's own J and v),
    else 0; a joint-space level driving some joints only, below a damped level, is granted
    its share of that step and then held exactly (`JointLevels`, joint_levels.py). Where
    daqp finds no step the closed form `damped_target` (no box) is used and the levels below
    do not hold that level. Returns the problem with the new targets and, per level, whether
    its target is a constrained step's. A stack whose joint-space levels are postures is done
    in one C call where every step settles in closed form (`_lm.damp_closed`, certified by its
    KKT conditions); else each step is `lm_closed`, else daqp's `lm_step`.
    """
    P, n = problem, problem.nv
    joint = JointLevels(problem)  # joint-space levels: priors and grants (joint_levels.py)
    box = (P.lower, P.upper, P.C, P.c_lower, P.c_upper)
    if joint.postures_only:
        vout = np.empty(sum(lv.J.shape[0] for lv in P.levels))
        if damp_closed(P.levels, damping, HOLD_RELEASE, HOLD_CAP, *box, vout):
            levels, row = [], 0
            for lv, lam in zip(P.levels, damping, strict=True):
                m = lv.J.shape[0]
                if lam > 0.0:
                    v = vout[row : row + m]
                    lv = LevelProblem(lv.J, v, lv.identity, lv.G, lv.g_lower, lv.g_upper)
                levels.append(lv)
                row += m
            return problem._replace(levels=tuple(levels)), tuple(lam > 0.0 for lam in damping)
    out: list[LevelProblem] = []
    exact: list[bool] = []
    stepped: list[int] = []  # the damped levels whose targets J q̇_K become
    A, b = np.zeros((0, n)), np.zeros(0)  # granted joint levels, held exactly
    Q: FloatArray | None = None
    last: FloatArray | None = None
    total = 0.0
    for k, (lv, lam) in enumerate(zip(P.levels, damping, strict=True)):
        granted = joint.target(k, lv.v)
        if granted is not None:  # a joint subset below a damped level: its share of the step
            lv = lv._replace(v=granted)
            if joint.whole:
                A, b = np.concatenate((A, lv.J)), np.concatenate((b, lv.v))
                out.append(lv)
                exact.append(True)
                continue
        if lam <= 0.0:
            out.append(lv)
            exact.append(False)
            continue
        total += lam
        prior = joint.prior(k)
        step = np.empty(n)
        dq: FloatArray | None = step
        if not lm_closed(lv.J, lv.v, total, prior, A, b, Q, last, *box, step):
            bounded = None if prior is None else _bounded_prior(lv, prior)
            hold = None if Q is None or last is None else (Q, last)
            dq = lm_step(lv.J, lv.v, total, problem, _rows(A, b), bounded, hold)
        if dq is None:
            out.append(lv._replace(v=damped_target(lv.J, lv.v, total)))
            exact.append(False)
            continue
        joint.record(k, dq, prior)
        held = hold_matrix(lv.J, total)
        Q = held if Q is None else Q + held
        last = dq
        stepped.append(k)
        out.append(lv)
        exact.append(True)
    if last is not None:
        for k in stepped:
            out[k] = out[k]._replace(v=out[k].J @ last)
    return problem._replace(levels=tuple(out)), tuple(exact)


def _rows(A: FloatArray, b: FloatArray) -> tuple[tuple[FloatArray, FloatArray], ...]:
    """The exactly held rows A q̇ = b as `lm_step`'s `held` (none: empty)."""
    return ((A, b),) if b.size else ()


def level_damping(
    task: Task, error: FloatArray, damping: Damping | None, dt: float, nested: bool = False
) -> float:
    """λ = weight·(error·gain·max(dt, τ)·‖e‖·c + bias) of the task's level (0: undamped).

    c = `Damping.nested` if a damped level is above the task's (nested), else 1. Tasks with
    J = I (`identity_jacobian`: posture, manipulability) have no singularity.
    """
    if damping is None or task.identity_jacobian:
        return 0.0
    size = math.sqrt(float(error @ error))
    length = damping.error * (damping.nested if nested else 1.0)
    return task.weight * (length * task.gain * max(dt, damping.time) * size + damping.bias)


def assemble_level(
    task: Task,
    configuration: Configuration,
    error: FloatArray,
    *,
    moving: bool = True,
) -> LevelProblem:
    """One task's level at the configuration, rows scaled by sqrt(weight), target undamped.

    error: the task's e(q) (computed by the caller, who reports it). moving=False skips the
    feed-forward path (ẋ* = gain·e). The damping (`level_damping`, `damp_levels`) is applied
    once the box is known.
    """
    scale = math.sqrt(task.weight) if task.weight != 1.0 else 1.0
    J = task.compute_jacobian(configuration)
    if moving or task.max_velocity is not None:
        v = task.target_velocity_from_error(error)
    else:
        v = task.gain * error
    if scale != 1.0:
        J, v = scale * J, scale * v
    return LevelProblem(J, v, task.identity_jacobian)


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


Constraints = tuple[
    FloatArray, FloatArray, FloatArray | None, FloatArray | None, FloatArray | None
]
"""(lower, upper, C, c_lower, c_upper): the box and the hard rows of a StackProblem."""


class LimitConstraints:
    """`limit_constraints` of fixed limits, in C (`_kernel.velocity_box`) where it can be.

    For exactly a JointPositionLimit then a VelocityLimit (the Controller's default) the box
    max(gain·(lower − q)/dt, −v_max) <= q̇ <= min(gain·(upper − q)/dt, v_max) is computed in one
    call; where it is empty (a joint beyond its range) or q has a nan, and for any other
    limits, `limit_constraints` decides (it keeps the velocity box on empty joints).
    """

    def __init__(self, limits: Sequence[Limit]) -> None:
        self.limits = tuple(limits)
        pair = self.limits
        self._pair: tuple[JointPositionLimit, VelocityLimit] | None = None
        if len(pair) == 2 and type(pair[0]) is JointPositionLimit:
            if type(pair[1]) is VelocityLimit:
                self._pair = (pair[0], pair[1])
        self._scaled: dict[float, tuple[float, FloatArray, FloatArray]] = {}

    def __call__(self, configuration: Configuration, dt: float) -> Constraints:
        """The box and rows at the configuration for a step of dt [s]."""
        if self._pair is None or not (math.isfinite(dt) and dt > 0.0):
            return limit_constraints(self.limits, configuration, dt)
        position, velocity = self._pair
        scaled = self._scaled.get(dt)
        if scaled is None:
            if len(self._scaled) > 8:  # a loop keeps one dt; `run` and tests may change it
                self._scaled.clear()
            k = position.gain / dt
            scaled = self._scaled[dt] = (k, k * position.lower, k * position.upper)
        lower, upper = np.empty_like(position.lower), np.empty_like(position.lower)
        vmax = velocity.velocity_limit
        k, k_lower, k_upper = scaled
        if not velocity_box(configuration.q, k, k_lower, k_upper, -vmax, vmax, lower, upper):
            return limit_constraints(self.limits, configuration, dt)
        return lower, upper, None, None, None


def build_problem(
    configuration: Configuration,
    levels: Sequence[Sequence[Task]],
    limits: Sequence[Limit],
    dt: float,
    *,
    damping: Damping | None = None,
    regularization: float = REGULARIZATION,
) -> StackProblem:
    """Every level (tasks stacked, rows scaled by sqrt(weight)) over the limits' box and rows.

    A level's damping is the sum of its tasks' (`level_damping`), applied by `damp_levels`.
    """
    lower, upper, C, c_lower, c_upper = limit_constraints(limits, configuration, dt)
    built: list[LevelProblem] = []
    lambdas: list[float] = []
    for tasks in levels:
        errors = [t.compute_error(configuration) for t in tasks]
        parts = [assemble_level(t, configuration, e) for t, e in zip(tasks, errors, strict=True)]
        if not parts:
            continue
        nested = any(lam > 0.0 for lam in lambdas)
        lambdas.append(
            sum(
                level_damping(t, e, damping, dt, nested)
                for t, e in zip(tasks, errors, strict=True)
            )
        )
        if len(parts) == 1:
            built.append(parts[0])
        else:
            built.append(
                LevelProblem(np.vstack([p.J for p in parts]), np.concatenate([p.v for p in parts]))
            )
    problem = StackProblem(tuple(built), lower, upper, C, c_lower, c_upper, regularization)
    return damp_levels(problem, lambdas)[0] if damping is not None else problem
