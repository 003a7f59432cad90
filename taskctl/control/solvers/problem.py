"""The solver seam: StackProblem in, StackSolution out, one failure contract for every backend.

A StackProblem is a strict hierarchy on q̇ ∈ Rⁿ [rad/s or m/s]:

- level 0 (hard): the box lower <= q̇ <= upper and the rows c_lower <= C q̇ <= c_upper
  (±inf: no bound). No point satisfies them: status INFEASIBLE, q̇ = 0.
- level k = 1..K (LevelProblem, highest priority first): minimise
      ‖J_k q̇ − v_k‖² / r_k² + Σ_i dist(G_k,i q̇, [g_lower_i, g_upper_i])² / ‖G_k,i‖²
      + ρ·‖q̇‖²,        r_k² = ‖J_k‖_F² / m_k (the mean squared row norm of J_k),
  over the q̇ that keep every higher level's optimum: its task velocity J_j q̇ and the
  achieved side of each of its inequality rows. The inequality rows G_k (optional) are soft at
  their own level (their violation is minimised, each row normalised to unit norm) and hard
  below it: a collision row at level 1 is met whenever it can be. ρ (`regularization`,
  dimensionless) is relative to the level's own scale, so that rows scaled by 10^±3 change
  nothing but the units; it keeps every level's optimum unique.

The residual of level k is ‖J_k q̇ − v_k‖ (Euclidean, task units per second): backends agree
on it to RESIDUAL_RTOL relative to the level's scale (see `residual_scale`) or say they
failed.

Failure contract: `Backend.solve` never raises on numbers. Bad shapes raise SolverError (a
programming error). Non-finite entries give NON_FINITE, an infeasible level 0 INFEASIBLE, a
backend that cannot answer (iteration cap, numerical breakdown) or cannot certify its
answer (daqp, osqp: certificate.py) FAILED; in each of these q̇ = 0 (hold) and `message`
says why. OPTIMAL always carries a finite q̇ inside the box.
"""

from __future__ import annotations

import abc
import enum
import math
import time
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

from taskctl.control.solvers._fast import all_finite, ordered, residual, violation
from taskctl.errors import SolverError

FloatArray = NDArray[np.float64]

REGULARIZATION = 1e-9
"""Default ρ: the relative ‖q̇‖² weight of every level (see the module doc)."""

FEASIBILITY_TOL = 1e-7
"""Violation of the box or the hard rows [relative to max(1, |bound|)] that is infeasible."""

RESIDUAL_RTOL = 1e-4
"""Backends agree on each level's residual to this, relative to `residual_scale`."""


class Status(enum.Enum):
    """Outcome of one solve."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    NON_FINITE = "non_finite"
    FAILED = "failed"


class LevelProblem(NamedTuple):
    """One priority level: J (m, n), v (m,), optional soft inequality rows G (r, n).

    identity: J is s·I (a posture level, s = J[0, 0]): backends may take a cheaper path.
    g_lower, g_upper (r,): the bounds of G q̇ (±inf: none); None with G None.
    """

    J: FloatArray
    v: FloatArray
    identity: bool = False
    G: FloatArray | None = None
    g_lower: FloatArray | None = None
    g_upper: FloatArray | None = None

    @property
    def rows(self) -> int:
        """Number of inequality rows of this level."""
        return 0 if self.G is None else int(self.G.shape[0])


class StackProblem(NamedTuple):
    """Levels (highest priority first) over the hard box and rows (see the module doc)."""

    levels: tuple[LevelProblem, ...]
    lower: FloatArray
    upper: FloatArray
    C: FloatArray | None = None
    c_lower: FloatArray | None = None
    c_upper: FloatArray | None = None
    regularization: float = REGULARIZATION

    @property
    def nv(self) -> int:
        """Number of joint velocities."""
        return int(self.lower.size)

    @property
    def rows(self) -> int:
        """Number of hard inequality rows."""
        return 0 if self.C is None else int(self.C.shape[0])


class StackSolution:
    """Result of one solve: status, q̇, per-level residuals and the backend's duals.

    dq: joint velocities (zeros unless OPTIMAL); residuals: ‖J_k q̇ − v_k‖ per level;
    duals: the backend's multipliers (daqp: one per constraint row; osqp: per level; None
    when a backend has none); solve_time [s]; backend: the name of the backend that produced
    this answer; message: why it failed or degraded ("" when fine). residuals: given by a
    backend that computed them with dq (else computed here).
    """

    __slots__ = (
        "backend",
        "dq",
        "duals",
        "message",
        "problem",
        "residuals",
        "solve_time",
        "status",
    )

    def __init__(
        self,
        status: Status,
        dq: FloatArray,
        problem: StackProblem,
        *,
        backend: str,
        solve_time: float = 0.0,
        duals: Any = None,
        message: str = "",
        residuals: FloatArray | None = None,
    ) -> None:
        self.status = status
        self.dq = dq
        self.problem = problem
        self.backend = backend
        self.solve_time = solve_time
        self.duals = duals
        self.message = message
        self.residuals = residuals_of(problem, dq) if residuals is None else residuals

    @property
    def found(self) -> bool:
        """True when status is OPTIMAL."""
        return self.status is Status.OPTIMAL

    def __repr__(self) -> str:
        return (
            f"StackSolution(status={self.status.value}, backend={self.backend!r}, "
            f"dq={self.dq.tolist()}, residuals={self.residuals.tolist()}, "
            f"message={self.message!r})"
        )


def residuals_of(problem: StackProblem, dq: FloatArray) -> FloatArray:
    """‖J_k q̇ − v_k‖ for each level (nan where the level is not finite)."""
    return np.array([residual(lv.J, lv.v, dq) for lv in problem.levels])


def agree(
    problem: StackProblem, a: FloatArray, b: FloatArray, rtol: float = RESIDUAL_RTOL
) -> bool:
    """Whether two q̇ give every level the same residual, to rtol of `residual_scale`."""
    ra, rb = residuals_of(problem, a), residuals_of(problem, b)
    dq_norm = max(float(np.linalg.norm(a)), float(np.linalg.norm(b)))
    return all(
        abs(float(x) - float(y)) <= rtol * residual_scale(lv, dq_norm)
        for x, y, lv in zip(ra, rb, problem.levels, strict=True)
    )


def hard_feasible(problem: StackProblem) -> bool:
    """Whether some q̇ meets the box and the hard rows (one small daqp QP: min ‖q̇‖²)."""
    import daqp

    if (problem.lower > problem.upper).any():
        return False
    n = problem.nv
    if problem.C is None or problem.c_lower is None or problem.c_upper is None:
        return True
    bu = np.clip(np.concatenate([problem.upper, problem.c_upper]), -1e30, 1e30)
    bl = np.clip(np.concatenate([problem.lower, problem.c_lower]), -1e30, 1e30)
    sense = np.zeros(bu.size, dtype=np.intc)
    x, _f, flag, _info = daqp.solve(np.eye(n), np.zeros(n), problem.C, bu, bl, sense)
    return flag > 0 and rows_violation(problem, np.asarray(x)) <= FEASIBILITY_TOL


def residual_scale(level: LevelProblem, dq_norm: float) -> float:
    """The scale a residual of this level is compared at: ‖v‖ + r·‖q̇‖ + r (task units)."""
    r = math.sqrt(float(np.sum(level.J * level.J)) / max(1, level.J.shape[0]))
    return float(np.linalg.norm(level.v)) + r * dq_norm + r


def level_scale2(J: FloatArray) -> float:
    """r² = ‖J‖_F² / m, the mean squared row norm (0 for an empty or zero J)."""
    m = J.shape[0]
    return float(np.vdot(J, J)) / m if m else 0.0


def rows_violation(problem: StackProblem, dq: FloatArray) -> float:
    """Largest relative violation of the box and the hard rows by dq (0 when satisfied).

    A side's violation is (bound − value)/max(1, |bound|); infinite sides are never violated,
    a nan value is an infinite violation. C (`_fast.violation`); `rows_violation_reference`
    is the numpy statement of the same.
    """
    if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
        return float(
            violation(
                problem.lower, problem.upper, dq, problem.C, problem.c_lower, problem.c_upper
            )
        )
    return float(violation(problem.lower, problem.upper, dq))


def rows_violation_reference(problem: StackProblem, dq: FloatArray) -> float:
    """Numpy reference of `rows_violation` (tests compare the two)."""
    if not np.all(np.isfinite(dq)):
        return math.inf
    lo, up = problem.lower, problem.upper
    with np.errstate(invalid="ignore"):  # ±inf sides: never violated
        below = np.where(np.isfinite(lo), (lo - dq) / np.maximum(1.0, np.abs(lo)), 0.0)
        above = np.where(np.isfinite(up), (dq - up) / np.maximum(1.0, np.abs(up)), 0.0)
    worst = max(0.0, float(np.max(below, initial=0.0)), float(np.max(above, initial=0.0)))
    if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
        c = problem.C @ dq
        with np.errstate(invalid="ignore"):
            a = np.where(np.isfinite(problem.c_lower), problem.c_lower - c, 0.0)
            b = np.where(np.isfinite(problem.c_upper), c - problem.c_upper, 0.0)
        sl = np.maximum(1.0, np.abs(np.where(np.isfinite(problem.c_lower), problem.c_lower, 0)))
        su = np.maximum(1.0, np.abs(np.where(np.isfinite(problem.c_upper), problem.c_upper, 0)))
        worst = max(worst, float(np.max(a / sl, initial=0.0)), float(np.max(b / su, initial=0.0)))
    return worst


def check_shapes(problem: StackProblem) -> None:
    """Raise SolverError when the arrays do not fit together (a programming error)."""
    n = problem.nv
    if problem.upper.shape != (n,):
        raise SolverError(f"upper has shape {problem.upper.shape}, expected ({n},)")
    if problem.C is not None:
        p = problem.C.shape[0]
        if (
            problem.C.shape != (p, n)
            or problem.c_lower is None
            or problem.c_upper is None
            or problem.c_lower.shape != (p,)
            or problem.c_upper.shape != (p,)
        ):
            raise SolverError(f"C must be (p, {n}) with c_lower and c_upper of shape (p,)")
    for k, lv in enumerate(problem.levels):
        m = lv.J.shape[0] if lv.J.ndim == 2 else -1
        if lv.J.ndim != 2 or lv.J.shape[1] != n or lv.v.shape != (m,):
            raise SolverError(
                f"level {k + 1}: J must be (m, {n}) and v (m,), got {lv.J.shape} and {lv.v.shape}"
            )
        if lv.G is not None:
            r = lv.G.shape[0]
            if (
                lv.G.shape != (r, n)
                or lv.g_lower is None
                or lv.g_upper is None
                or lv.g_lower.shape != (r,)
                or lv.g_upper.shape != (r,)
            ):
                raise SolverError(
                    f"level {k + 1}: G must be (r, {n}) with g_lower and g_upper of shape (r,)"
                )


def _finite(*arrays: FloatArray | None) -> bool:
    return all(a is None or bool(np.isfinite(a).all()) for a in arrays)


def precheck(problem: StackProblem) -> tuple[Status, str] | None:
    """The failures every backend reports the same way, found before solving (None: none).

    NON_FINITE: a nan/inf in a J, v, G, C or in the box (±inf box sides are allowed), or nan
    in a bound. INFEASIBLE: an empty box or a hard row with c_lower > c_upper. One pass in C
    answers the common case (nothing wrong); only a problem with a fault is examined here.
    """
    levels = problem.levels
    if all_finite(problem.C, *[a for lv in levels for a in (lv.J, lv.v, lv.G)]) and (
        ordered(
            problem.lower,
            problem.upper,
            problem.c_lower,
            problem.c_upper,
            *[b for lv in levels for b in (lv.g_lower, lv.g_upper)],
        )
    ):
        return None
    for k, lv in enumerate(problem.levels):
        if not _finite(lv.J, lv.v, lv.G):
            return Status.NON_FINITE, f"level {k + 1}: a Jacobian, target or row is not finite"
        for b in (lv.g_lower, lv.g_upper):
            if b is not None and bool(np.isnan(b).any()):
                return Status.NON_FINITE, f"level {k + 1}: a row bound is nan"
        if lv.g_lower is not None and lv.g_upper is not None and (lv.g_lower > lv.g_upper).any():
            return Status.INFEASIBLE, f"level {k + 1}: a row's lower bound is above its upper"
    if not _finite(problem.C) or bool(
        np.isnan(problem.lower).any() | np.isnan(problem.upper).any()
    ):
        return Status.NON_FINITE, "the box or the hard rows are not finite"
    if (problem.lower > problem.upper).any():
        j = int(np.argmax(problem.lower > problem.upper))
        return Status.INFEASIBLE, f"joint {j + 1}: empty box (lower > upper)"
    if problem.c_lower is not None and problem.c_upper is not None:
        if bool(np.isnan(problem.c_lower).any() | np.isnan(problem.c_upper).any()):
            return Status.NON_FINITE, "a hard row bound is nan"
        if (problem.c_lower > problem.c_upper).any():
            return Status.INFEASIBLE, "a hard row's lower bound is above its upper"
    return None


class Backend(abc.ABC):
    """Solves a StackProblem: `solve(problem) -> StackSolution` (the one failure contract)."""

    name: ClassVar[str]

    def solve(self, problem: StackProblem) -> StackSolution:
        """Check the problem, solve it, and hold (q̇ = 0) on any failure."""
        start = time.perf_counter()
        check_shapes(problem)
        early = precheck(problem)
        if early is not None:
            return self.hold(problem, early[0], early[1], start)
        if not problem.levels:
            dq = np.clip(np.zeros(problem.nv), problem.lower, problem.upper)
            if rows_violation(problem, dq) > FEASIBILITY_TOL:
                return self._solve_checked(problem, start)
            return StackSolution(
                Status.OPTIMAL, dq, problem, backend=self.name, solve_time=_since(start)
            )
        return self._solve_checked(problem, start)

    def _solve_checked(self, problem: StackProblem, start: float) -> StackSolution:
        solution = self._solve(problem, start)
        if solution.status is Status.OPTIMAL:
            dq = solution.dq
            if not bool(np.isfinite(dq).all()):
                return self.hold(problem, Status.FAILED, f"{self.name}: non-finite q̇", start)
            if rows_violation(problem, dq) > FEASIBILITY_TOL:
                return self.hold(
                    problem,
                    Status.INFEASIBLE,
                    f"{self.name}: the box and the hard rows admit no q̇",
                    start,
                )
        return solution

    def solve_levels(self, problem: StackProblem) -> FloatArray | None:
        """q̇ for the fused tick's levels (finite, a non-empty box, no hard rows), or None.

        None where the answer is not OPTIMAL (the general tick then decides, and reports).
        This default is `solve`; a backend may skip the checks those levels do not need.
        """
        solution = self.solve(problem)
        return solution.dq if solution.status is Status.OPTIMAL else None

    @abc.abstractmethod
    def _solve(self, problem: StackProblem, start: float) -> StackSolution:
        """Solve a checked problem (finite, non-empty box, at least one level)."""

    def hold(
        self, problem: StackProblem, status: Status, message: str, start: float
    ) -> StackSolution:
        """The failure answer: q̇ = 0 with the status and why."""
        return StackSolution(
            status,
            np.zeros(problem.nv),
            problem,
            backend=self.name,
            solve_time=_since(start),
            message=message,
        )

    def optimal(
        self, problem: StackProblem, dq: FloatArray, start: float, duals: Any = None
    ) -> StackSolution:
        """The success answer, q̇ clipped into the box (round-off of the backend)."""
        return StackSolution(
            Status.OPTIMAL,
            np.minimum(np.maximum(dq, problem.lower), problem.upper),
            problem,
            backend=self.name,
            solve_time=_since(start),
            duals=duals,
        )


def _since(start: float) -> float:
    return time.perf_counter() - start
