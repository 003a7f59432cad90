"""Stack: priority levels of tasks plus limits, solved for q̇ by one of three solvers.

Every solver has the same interface, `Solver.solve(configuration, levels, limits, dt)` (or
`solve_problem` on an already assembled `StackProblem`), and returns a `StackSolution` (after
qpsolvers' `Solution`). Levels are ordered from highest to lowest priority; each level is a
sequence of tasks, stacked with the rows of task t scaled by sqrt(t.weight). Limits are boxes
on q̇ (see taskctl.limits), intersected into one box lower <= q̇ <= upper.

- `hqp` (HqpSolver, default): strict priorities. Level k minimises
  ‖J_k q̇ − ẋ*_k‖² + damping·‖q̇‖² subject to J_j q̇ = J_j q̇*_{k−1} for every higher level j
  (their achieved velocities, always feasible: q̇*_{k−1} satisfies them and the box) and to the
  box. One OSQP problem per level (own API, fixed sparsity, updated and warm-started each tick).
  Exact fast path: the hierarchical damped least-squares solution (damped pseudo-inverse with
  null-space projection) is computed first; every level whose intermediate solution lies inside
  the box is the QP's optimum and needs no QP; the QPs start at the first level that leaves it.
  A level whose QP fails keeps the levels above it (the "slack": lower levels are not broken).
- `weighted` (WeightedSolver): one QP, min Σ_k 10^(−level_exponent·k)·‖J_k q̇ − ẋ*_k‖² +
  damping·‖q̇‖² over the box, through qpsolvers so any installed solver can be named.
- `pinv` (PinvSolver): the seed's J# block: SVD pseudo-inverse with singular-value-oriented
  regularization, chained by null-space projection. Limits are enforced by clipping q̇ into
  the box afterwards: only pinv clips, so only pinv can lose the priorities at a limit.

Near singular configurations the box (velocity limits) bounds q̇ for hqp and weighted; for
pinv the SVO regularization bounds it and the clipping enforces the box.
"""

from __future__ import annotations

import abc
import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from taskctl.configuration import Configuration
from taskctl.errors import SolverError, TaskDefinitionError
from taskctl.limits.limit import Limit, intersect_bounds
from taskctl.tasks.task import Task

FloatArray = NDArray[np.float64]

SOLVERS: tuple[str, ...] = ("hqp", "weighted", "pinv")
"""Solver names accepted by `make_solver`."""

_BOX_TOL = 1e-10
"""Slack [rad/s] when checking that a fast-path solution lies inside the box."""


@dataclass(frozen=True)
class LevelProblem:
    """One assembled priority level: J (m, nv) and ẋ* (m,), rows scaled by sqrt(weight)."""

    J: FloatArray
    v: FloatArray
    identity: bool = False
    """True when J is the identity (a posture level): allows a cheaper exact update."""


@dataclass(frozen=True)
class StackProblem:
    """Levels (highest priority first) and the box lower <= q̇ <= upper."""

    levels: tuple[LevelProblem, ...]
    lower: FloatArray
    upper: FloatArray

    @property
    def nv(self) -> int:
        """Number of joint velocities."""
        return int(self.lower.size)


@dataclass
class StackSolution:
    """Result of one solve.

    dq: joint velocities [rad/s or m/s] (zeros when not found); residuals: per level
    ‖J_k q̇ − ẋ*_k‖ (weighted rows); found: False when the solver failed; solve_time: wall
    time [s]; fast_path: levels solved in closed form without a QP (hqp); qp_levels: levels
    that needed a QP; message: why a solve failed or degraded ("" when fine).
    """

    dq: FloatArray
    residuals: FloatArray
    found: bool
    solve_time: float
    fast_path: int = 0
    qp_levels: int = 0
    message: str = ""
    extras: dict[str, Any] = field(default_factory=dict)


def assemble_level(tasks: Sequence[Task], configuration: Configuration) -> LevelProblem:
    """Stack the tasks of one level, rows of task t scaled by sqrt(t.weight)."""
    Js: list[FloatArray] = []
    vs: list[FloatArray] = []
    for task in tasks:
        J = task.compute_jacobian(configuration)
        v = task.compute_target_velocity(configuration)
        if task.weight != 1.0:
            s = math.sqrt(task.weight)
            J, v = s * J, s * v
        Js.append(J)
        vs.append(v)
    if len(Js) == 1:
        J0 = Js[0]
        ident = J0.shape[0] == J0.shape[1] and bool(np.array_equal(J0, np.eye(J0.shape[0])))
        return LevelProblem(J=J0, v=vs[0], identity=ident)
    return LevelProblem(J=np.vstack(Js), v=np.concatenate(vs))


def build_problem(
    configuration: Configuration,
    levels: Sequence[Sequence[Task]],
    limits: Sequence[Limit],
    dt: float,
) -> StackProblem:
    """Assemble every level and the limits' box at the configuration (apart from solving)."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise TaskDefinitionError(f"dt must be a positive number of seconds, got {dt}")
    lower, upper = intersect_bounds(tuple(limits), configuration, dt)
    built = tuple(assemble_level(tasks, configuration) for tasks in levels if tasks)
    return StackProblem(levels=built, lower=lower, upper=upper)


def residuals_of(problem: StackProblem, dq: FloatArray) -> FloatArray:
    """‖J_k q̇ − ẋ*_k‖ for each level."""
    return np.array([float(np.linalg.norm(lv.J @ dq - lv.v)) for lv in problem.levels])


class Solver(abc.ABC):
    """Turns a stack of levels and limits into q̇."""

    name: ClassVar[str]

    def solve(
        self,
        configuration: Configuration,
        levels: Sequence[Sequence[Task]],
        limits: Sequence[Limit],
        dt: float,
    ) -> StackSolution:
        """Assemble the problem at the configuration and solve it."""
        return self.solve_problem(build_problem(configuration, levels, limits, dt))

    @abc.abstractmethod
    def solve_problem(self, problem: StackProblem) -> StackSolution:
        """Solve an assembled problem."""


def _hold(problem: StackProblem, start: float, message: str) -> StackSolution:
    dq = np.zeros(problem.nv)
    return StackSolution(
        dq=dq,
        residuals=residuals_of(problem, dq),
        found=False,
        solve_time=time.perf_counter() - start,
        message=message,
    )


# --- hqp --------------------------------------------------------------------------------------


_OSQP_USABLE = (osqp.SolverStatus.OSQP_SOLVED,)
"""Other statuses (inaccurate, max iterations: their iterate can break the higher levels'
equalities by ~1e-3) count as failures: the level is skipped and the levels above are kept."""


class _LevelQP:
    """OSQP problem of one level: variables q̇ (n), constraints [I; J_<k] (box; equalities).

    Set up once with a dense pattern (every entry that can be non-zero is allocated), then
    updated with new values and warm-started from the previous tick's solution.
    """

    def __init__(self, n: int, m_higher: int, settings: dict[str, Any]) -> None:
        self.n, self.m_higher = n, m_higher
        rows, cols = np.triu_indices(n)
        # CSC order of the dense upper triangle: column by column, rows 0..j
        order = np.lexsort((rows, cols))
        self._p_rows, self._p_cols = rows[order], cols[order]
        P = sp.csc_matrix((np.ones(self._p_rows.size), (self._p_rows, self._p_cols)), shape=(n, n))
        # A = [I_n; J_<k]: in CSC each column j holds row j then rows n..n+m-1
        a_rows = np.concatenate(
            [np.concatenate([[j], n + np.arange(m_higher)]) for j in range(n)]
        ).astype(np.int64)
        a_cols = np.repeat(np.arange(n), 1 + m_higher)
        A = sp.csc_matrix((np.ones(a_rows.size), (a_rows, a_cols)), shape=(n + m_higher, n))
        if P.nnz != self._p_rows.size or A.nnz != a_rows.size:  # pragma: no cover
            raise SolverError("hqp: internal error building the sparsity pattern")
        self._A_block = np.ones((1 + m_higher, n))
        self.l = np.zeros(n + m_higher)
        self.u = np.zeros(n + m_higher)
        self.solver = osqp.OSQP()
        self.solver.setup(
            P, np.zeros(n), A, -np.ones(n + m_higher), np.ones(n + m_higher), **settings
        )
        self.has_solution = False

    def solve(
        self,
        P: FloatArray,
        c: FloatArray,
        J_higher: FloatArray | None,
        b_higher: FloatArray | None,
        lower: FloatArray,
        upper: FloatArray,
        x0: FloatArray,
    ) -> tuple[FloatArray | None, str]:
        n = self.n
        self.l[:n] = lower
        self.u[:n] = upper
        if J_higher is not None and b_higher is not None:
            self._A_block[1:] = J_higher
            self.l[n:] = b_higher
            self.u[n:] = b_higher
        Px = P[self._p_rows, self._p_cols]
        Ax = self._A_block.ravel(order="F")
        self.solver.update(q=c, l=self.l, u=self.u, Px=Px, Ax=Ax)
        self.solver.warm_start(x=x0)
        result = self.solver.solve(raise_error=False)
        status = result.info.status_val
        if status in _OSQP_USABLE:
            x = np.asarray(result.x, dtype=float)
            if np.all(np.isfinite(x)):
                return x, ""
        return None, str(result.info.status)


def _svd_rank(s: FloatArray, rank_tol: float) -> int:
    if s.size == 0:
        return 0
    return int(np.count_nonzero(s > rank_tol * max(1.0, float(s[0]))))


def _solve_fixed(
    J: FloatArray,
    v: FloatArray,
    C: FloatArray | None,
    b: FloatArray | None,
    lam: float,
    state: NDArray[np.int8],
    lower: FloatArray,
    upper: FloatArray,
    rank_tol: float,
) -> FloatArray | None:
    """Return argmin ‖J x − v‖² + lam‖x‖² s.t. C x = b, x_i fixed at its bound where state_i ≠ 0.

    state: 0 free, −1 at lower, +1 at upper. None when the fixed joints make C x = b
    unsatisfiable.
    """
    n = J.shape[1]
    x = np.where(state < 0, lower, np.where(state > 0, upper, 0.0))
    free = state == 0
    nF = int(np.count_nonzero(free))
    if nF == 0:
        if C is not None and b is not None and not np.allclose(C @ x, b, rtol=0, atol=1e-9):
            return None
        return x
    JF = J[:, free] if nF < n else J
    r = v - J @ x
    if C is not None and b is not None:
        CF = C[:, free] if nF < n else C
        bp = b - C @ x
        U, s, Vt = np.linalg.svd(CF, full_matrices=True)
        rank = _svd_rank(s, rank_tol)
        xp = Vt[:rank].T @ ((U[:, :rank].T @ bp) / s[:rank])
        if float(np.linalg.norm(CF @ xp - bp)) > 1e-9 * (1.0 + float(np.linalg.norm(bp))):
            return None
        Z = Vt[rank:].T
    else:
        xp = np.zeros(nF)
        Z = None
    res = r - JF @ xp
    if Z is None:
        M = JF
    elif Z.shape[1] == 0:
        x[free] = xp
        return x
    else:
        M = JF @ Z
    U2, s2, Vt2 = np.linalg.svd(M, full_matrices=False)
    rank2 = _svd_rank(s2, rank_tol)
    s2 = s2[:rank2]
    coef = (U2[:, :rank2].T @ res) * (s2 / (s2 * s2 + lam))
    z = Vt2[:rank2].T @ coef
    x[free] = xp + (z if Z is None else Z @ z)
    return x


def _level_active_set(
    J: FloatArray,
    v: FloatArray,
    C: FloatArray | None,
    b: FloatArray | None,
    lam: float,
    lower: FloatArray,
    upper: FloatArray,
    rank_tol: float,
    x_start: FloatArray,
    max_iter: int = 0,
) -> FloatArray | None:
    """Exact box-constrained level solve: a primal active-set method with a KKT check.

    x_start must be feasible (C x = b, inside the box): the previous level's solution is.
    Each iteration solves the level with the working set's joints fixed at their bounds,
    walks toward that solution until a free joint meets a bound (which joins the set), and at
    a stationary point drops the bound whose multiplier has the wrong sign. The objective
    never increases. Returns None (the caller falls back to OSQP) on rank trouble, ambiguous
    multipliers or too many iterations.
    """
    n = J.shape[1]
    x = np.clip(x_start, lower, upper)
    st = np.zeros(n, dtype=np.int8)
    st[x <= lower] = -1
    st[x >= upper] = 1
    st[lower >= upper] = 1  # a degenerate box: fixed
    for _ in range(max_iter or 4 * n + 4):
        target = _solve_fixed(J, v, C, b, lam, st, lower, upper, rank_tol)
        if target is None:
            return None
        p = target - x
        scale = 1.0 + float(np.max(np.abs(target)))
        if float(np.max(np.abs(p))) > 1e-12 * scale:
            free = st == 0
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(
                    free & (p > 0), (upper - x) / p, np.where(free & (p < 0), (lower - x) / p, 2.0)
                )
            i = int(np.argmin(ratio))
            alpha = float(ratio[i])
            if alpha >= 1.0:
                x = target
            else:
                x = x + max(alpha, 0.0) * p
                st[i] = 1 if p[i] > 0 else -1
                x[i] = upper[i] if p[i] > 0 else lower[i]
                continue
        else:
            x = target
        g = 2.0 * (J.T @ (J @ x - v) + lam * x)
        free = st == 0
        gscale = 1.0 + float(np.max(np.abs(g)))
        if C is not None and np.any(free):
            CF = C[:, free]
            mu, *_ = np.linalg.lstsq(CF.T, -g[free], rcond=None)
            if float(np.linalg.norm(CF.T @ mu + g[free])) > 1e-7 * gscale:
                return None
            nu = -(g + C.T @ mu)
        elif C is None:
            if np.any(np.abs(g[free]) > 1e-7 * gscale):
                return None
            nu = -g
        else:  # every joint fixed: multipliers of C are not identifiable here
            return x if lam == 0.0 and J.shape[0] == 0 else None
        # at an upper bound the objective must push up (nu >= 0), at a lower bound down
        wrong = np.where(st > 0, -nu, np.where(st < 0, nu, 0.0))
        wrong[lower >= upper] = 0.0
        i = int(np.argmax(wrong))
        if wrong[i] <= 1e-9 * gscale:
            return x
        st[i] = 0
    return None


class HqpSolver(Solver):
    """Strict hierarchy of QPs on OSQP, with an exact closed-form fast path (see module doc).

    damping [dimensionless, ≥ 0]: the ‖q̇‖² weight at every level. eps: OSQP's eps_abs and
    eps_rel (tight: 1e-3 gives visibly inexact steps); polish refines the active set.
    fast_path=False always solves every level's QP on OSQP (for tests and comparisons).
    active_set (default: as fast_path): before OSQP, try an exact primal active-set solve of
    the level (clamp the worst violated joint at its bound, release a bound whose multiplier
    has the wrong sign, repeat); its KKT check makes the result the QP's exact optimum, and
    OSQP (warm-started) only runs when it gives up.
    """

    name = "hqp"

    def __init__(
        self,
        *,
        damping: float = 1e-6,
        eps: float = 1e-8,
        polish: bool = False,
        max_iter: int = 4000,
        fast_path: bool = True,
        active_set: bool | None = None,
        rank_tol: float = 1e-9,
    ) -> None:
        if not (math.isfinite(damping) and damping >= 0.0):
            raise TaskDefinitionError(f"hqp: damping must be >= 0, got {damping}")
        self.damping = float(damping)
        self.fast_path = fast_path
        self.active_set = fast_path if active_set is None else active_set
        self.rank_tol = float(rank_tol)
        self.settings: dict[str, Any] = {
            "verbose": False,
            "eps_abs": eps,
            "eps_rel": eps,
            "polishing": polish,
            "warm_starting": True,
            "max_iter": max_iter,
        }
        self._qps: dict[tuple[int, int], _LevelQP] = {}
        self._last: dict[tuple[int, ...], FloatArray] = {}

    def _qp(self, n: int, m_higher: int) -> _LevelQP:
        key = (n, m_higher)
        qp = self._qps.get(key)
        if qp is None:
            qp = _LevelQP(n, m_higher, self.settings)
            self._qps[key] = qp
        return qp

    def _closed_form(self, problem: StackProblem) -> tuple[list[FloatArray], int]:
        """Hierarchical damped least squares; returns the per-level q̇ and how many fit the box."""
        n = problem.nv
        lam = self.damping
        dq = np.zeros(n)
        N: FloatArray | None = None  # projector onto the null space of the levels above
        out: list[FloatArray] = []
        inside = 0
        counting = True
        lo, up = problem.lower - _BOX_TOL, problem.upper + _BOX_TOL
        last = len(problem.levels) - 1
        for k, lv in enumerate(problem.levels):
            r = lv.v - lv.J @ dq
            if lv.identity:
                if N is None:
                    step = r / (1.0 + lam)
                    N = np.zeros((n, n))
                else:
                    step = (N @ r) / (1.0 + lam)
                    N = np.zeros((n, n)) if k < last else N
                dq = dq + step
            else:
                Jt = lv.J if N is None else lv.J @ N
                U, s, Vt = np.linalg.svd(Jt, full_matrices=False)
                smax = float(s[0]) if s.size else 0.0
                keep = s > self.rank_tol * max(1.0, smax)
                with np.errstate(divide="ignore", invalid="ignore"):
                    inv = (
                        np.where(keep, s / (s * s + lam), 0.0)
                        if lam > 0
                        else np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
                    )
                dq = dq + Vt.T @ (inv * (U.T @ r))
                if k < last:
                    Vr = Vt[keep]
                    N = (np.eye(n) if N is None else N) - Vr.T @ Vr
            out.append(dq)
            if counting and bool(np.all(dq >= lo) and np.all(dq <= up)):
                inside += 1
            else:
                counting = False
        return out, inside

    def solve_problem(self, problem: StackProblem) -> StackSolution:
        """Solve the hierarchy level by level (closed form, active set, then OSQP)."""
        start = time.perf_counter()
        n = problem.nv
        levels = problem.levels
        if not levels:
            dq0 = np.clip(np.zeros(n), problem.lower, problem.upper)
            return StackSolution(dq0, np.zeros(0), True, time.perf_counter() - start)
        inside = 0
        dq = np.clip(np.zeros(n), problem.lower, problem.upper)
        if self.fast_path:
            partial, inside = self._closed_form(problem)
            if inside == len(levels):
                dq = partial[-1]
                return StackSolution(
                    dq=dq,
                    residuals=residuals_of(problem, dq),
                    found=True,
                    solve_time=time.perf_counter() - start,
                    fast_path=inside,
                )
            if inside > 0:
                dq = np.clip(partial[inside - 1], problem.lower, problem.upper)
        message = ""
        m_higher = sum(lv.J.shape[0] for lv in levels[:inside])
        J_higher = np.vstack([lv.J for lv in levels[:inside]]) if inside else None
        qp_levels = 0
        active_levels = 0
        lam_eye = self.damping * np.eye(n)
        for k in range(inside, len(levels)):
            lv = levels[k]
            P = lv.J.T @ lv.J + lam_eye
            c = -(lv.J.T @ lv.v)
            b = None if J_higher is None else J_higher @ dq
            x: FloatArray | None = None
            status = ""
            if self.active_set:
                x = _level_active_set(
                    lv.J,
                    lv.v,
                    J_higher,
                    b,
                    self.damping,
                    problem.lower,
                    problem.upper,
                    self.rank_tol,
                    dq,
                )
                if x is not None:
                    active_levels += 1
            if x is None:
                key = tuple(lv2.J.shape[0] for lv2 in levels[: k + 1])
                x0 = self._last.get(key, dq)
                x, status = self._qp(n, m_higher).solve(
                    P, c, J_higher, b, problem.lower, problem.upper, x0
                )
                qp_levels += 1
                if x is not None:
                    self._last[key] = x
            if x is None:
                message = (
                    f"priority level {k + 1}: OSQP found no solution ({status}); kept levels above"
                )
                if k == 0:
                    return _hold(problem, start, message)
                continue
            dq = np.clip(x, problem.lower, problem.upper)
            J_higher = lv.J if J_higher is None else np.vstack([J_higher, lv.J])
            m_higher += lv.J.shape[0]
        return StackSolution(
            dq=dq,
            residuals=residuals_of(problem, dq),
            found=True,
            solve_time=time.perf_counter() - start,
            fast_path=inside,
            qp_levels=qp_levels,
            message=message,
            extras={"active_set_levels": active_levels},
        )

    def __repr__(self) -> str:
        return (
            f"HqpSolver(damping={self.damping}, eps={self.settings['eps_abs']}, "
            f"polish={self.settings['polishing']}, fast_path={self.fast_path})"
        )


# --- weighted ---------------------------------------------------------------------------------


_DEFAULT_QP_OPTIONS: dict[str, dict[str, Any]] = {
    "osqp": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 10000},
}


class WeightedSolver(Solver):
    """Soft priorities: one QP, level k weighted 10^(−level_exponent·k), through qpsolvers.

    qp_solver: any name in qpsolvers.available_solvers. qp_options go to that solver
    (defaults: tight tolerances for osqp). A lower level can trade a little of a higher
    level's residual (about 10^(−level_exponent) of it) when they conflict.
    """

    name = "weighted"

    def __init__(
        self,
        *,
        qp_solver: str = "osqp",
        damping: float = 1e-6,
        level_exponent: float = 3.0,
        qp_options: dict[str, Any] | None = None,
    ) -> None:
        import qpsolvers

        if qp_solver not in qpsolvers.available_solvers:
            raise SolverError(
                f"unknown QP solver {qp_solver!r}; installed: "
                f"{sorted(qpsolvers.available_solvers)}"
            )
        if not (math.isfinite(damping) and damping >= 0.0):
            raise TaskDefinitionError(f"weighted: damping must be >= 0, got {damping}")
        self.qp_solver = qp_solver
        self.damping = float(damping)
        self.level_exponent = float(level_exponent)
        self.qp_options = dict(_DEFAULT_QP_OPTIONS.get(qp_solver, {}))
        if qp_options:
            self.qp_options.update(qp_options)
        self._x0: FloatArray | None = None

    def solve_problem(self, problem: StackProblem) -> StackSolution:
        """Solve the weighted QP over the box."""
        import qpsolvers

        start = time.perf_counter()
        n = problem.nv
        P = self.damping * np.eye(n)
        c = np.zeros(n)
        for k, lv in enumerate(problem.levels):
            w = 10.0 ** (-self.level_exponent * k)
            P += w * (lv.J.T @ lv.J)
            c -= w * (lv.J.T @ lv.v)
        P_in: Any = sp.csc_matrix(P) if self.qp_solver in qpsolvers.sparse_solvers else P
        qp = qpsolvers.Problem(P_in, c, lb=problem.lower, ub=problem.upper)
        try:
            with warnings.catch_warnings():
                # osqp 1.x warns on every solve() that qpsolvers 4.13 makes without
                # raise_error; the status is checked below through Solution.found
                warnings.filterwarnings(
                    "ignore",
                    message="The default value of raise_error",
                    category=PendingDeprecationWarning,
                )
                sol = qpsolvers.solve_problem(
                    qp, solver=self.qp_solver, initvals=self._x0, **self.qp_options
                )
        except Exception as exc:  # any backend failure: hold, say why
            return _hold(problem, start, f"weighted: {self.qp_solver} failed: {exc}")
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            return _hold(problem, start, f"weighted: {self.qp_solver} found no solution")
        dq = np.clip(np.asarray(sol.x, dtype=float), problem.lower, problem.upper)
        self._x0 = dq
        return StackSolution(
            dq=dq,
            residuals=residuals_of(problem, dq),
            found=True,
            solve_time=time.perf_counter() - start,
            qp_levels=1,
        )

    def __repr__(self) -> str:
        return (
            f"WeightedSolver(qp_solver={self.qp_solver!r}, damping={self.damping}, "
            f"level_exponent={self.level_exponent})"
        )


# --- pinv -------------------------------------------------------------------------------------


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


class PinvSolver(Solver):
    """The seed's J# block: SVO pseudo-inverse per level, chained by null-space projection.

    q̇_k = q̇_{k−1} + (J_k N_{k−1})^# (ẋ*_k − J_k q̇_{k−1}), N_k = N_{k−1} − V_r V_rᵀ (exact
    projector). svo_threshold: singular value under which the damping starts (0: plain
    pseudo-inverse); svo_damping: the damping at σ = 0. The result is clipped into the limits'
    box (the only solver that clips).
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

    def solve_problem(self, problem: StackProblem) -> StackSolution:
        """Chain the levels by null-space projection, then clip into the box."""
        start = time.perf_counter()
        n = problem.nv
        dq = np.zeros(n)
        N = np.eye(n)
        for lv in problem.levels:
            Jt = lv.J @ N
            Jp, Vr = svo_pinv(Jt, self.svo_threshold, self.svo_damping)
            dq = dq + Jp @ (lv.v - lv.J @ dq)
            N = N - Vr.T @ Vr
        if not np.all(np.isfinite(dq)):
            return _hold(problem, start, "pinv: non-finite q̇")
        dq = np.clip(dq, problem.lower, problem.upper)
        return StackSolution(
            dq=dq,
            residuals=residuals_of(problem, dq),
            found=True,
            solve_time=time.perf_counter() - start,
        )

    def __repr__(self) -> str:
        return f"PinvSolver(svo_threshold={self.svo_threshold}, svo_damping={self.svo_damping})"


def make_solver(name: str = "hqp", *, damping: float = 1e-6, **options: Any) -> Solver:
    """Build a solver by name: "hqp" | "weighted" | "pinv"; options go to its constructor.

    `damping` is the ‖q̇‖² weight of hqp and weighted; pinv's regularization is SVO
    (`svo_threshold`, `svo_damping`).
    """
    if name == "hqp":
        return HqpSolver(damping=damping, **options)
    if name == "weighted":
        return WeightedSolver(damping=damping, **options)
    if name == "pinv":
        return PinvSolver(**options)
    raise SolverError(f"unknown solver {name!r}; solvers: {list(SOLVERS)}")
