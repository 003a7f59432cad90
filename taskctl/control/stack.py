"""Stack: priority levels of tasks plus limits, solved for q̇ by one of three solvers.

Every solver has the same interface, `Solver.solve(configuration, levels, limits, dt)` (or
`solve_problem` on an already assembled `StackProblem`), and returns a `StackSolution` (after
qpsolvers' `Solution`). Levels are ordered from highest to lowest priority; each level is a
sequence of tasks, stacked with the rows of task t scaled by sqrt(t.weight). Limits are boxes
on q̇ (see taskctl.control.limits), intersected into one box lower <= q̇ <= upper.

- `hqp` (HqpSolver, default): strict priorities. Level k minimises
  ‖J_k q̇ − ẋ*_k‖² + damping·‖q̇‖² subject to J_j q̇ = J_j q̇*_{k−1} for every higher level j
  (their achieved velocities, always feasible: q̇*_{k−1} satisfies them and the box) and to the
  box and the inequality rows. One OSQP problem per level (own API, fixed sparsity: rows
  [I; C; J_<k], updated and warm-started each tick).
  Exact fast path: the hierarchical damped least-squares solution is computed first, in closed
  form from one Cholesky factorisation of the stacked task Jacobians (J Jᵀ = L Lᵀ: the blocks of
  L give every level's damped solve in the null space of the levels above; SVD when J is
  rank-deficient or ill-conditioned). Every level whose intermediate solution satisfies the box
  and the rows is the QP's optimum and needs no QP; the others are solved exactly by a small
  dense primal active-set method on the level's KKT system (LAPACK, warm-started with the
  previous tick's active set and certified by its multipliers), and by OSQP only when that
  gives up (singular KKT, cycling). A level whose QP fails keeps the levels above it (the
  "slack": lower levels are not broken).
  Hot path (`taskctl.control._kernel.solve_stack`, C, when fast_path and active_set are on, as by
  default): every level is one dense QP solved exactly by the dual active-set method of
  Goldfarb and Idnani (equalities of the levels above first, then the box and the rows), in
  one call for the whole stack. It declines (returns −1) when a level's Hessian is not
  positive definite (damping 0 with fewer task rows than joints), when constraints are
  dependent or infeasible within round-off, and beyond 64 joints or 256 task rows; the
  general path above then solves the tick.
- `weighted` (WeightedSolver): one QP, min Σ_k 10^(−level_exponent·k)·‖J_k q̇ − ẋ*_k‖² +
  damping·‖q̇‖² over the box and the rows (qpsolvers G, h), through qpsolvers so any installed
  solver can be named.
- `pinv` (PinvSolver): the seed's J# block: SVD pseudo-inverse with singular-value-oriented
  regularization, chained by null-space projection. Limits are enforced by clipping q̇ into
  the box afterwards, then inequality rows by scaling q̇ uniformly (q̇ ← s·q̇, the largest
  s ∈ [0, 1] that satisfies them; rows whose range contains 0 are always satisfiable): only
  pinv clips, so only pinv can lose the priorities at a limit.

Near singular configurations the box (velocity limits) bounds q̇ for hqp and weighted; for
pinv the SVO regularization bounds it and the clipping enforces the box.
"""

from __future__ import annotations

import abc
import math
import time
import warnings
from collections.abc import Sequence
from typing import Any, ClassVar, NamedTuple

import daqp as _daqp  # the dense active-set QP solver of the hqp levels (OSQP: the fallback)
import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.linalg import lapack

from taskctl.control import _kernel  # the hot path: every level in C
from taskctl.control.limits.limit import Limit, inequality_rows, intersect_bounds
from taskctl.control.tasks.posture_task import PostureTask
from taskctl.control.tasks.task import Task
from taskctl.errors import SolverError, TaskDefinitionError
from taskctl.model.configuration import Configuration

FloatArray = NDArray[np.float64]

SOLVERS: tuple[str, ...] = ("hqp", "weighted", "pinv")
"""Solver names accepted by `make_solver`."""

_BOX_TOL = 1e-10
"""Slack [rad/s] when checking that a fast-path solution lies inside the box."""

_RCOND_MIN = 1e-7
"""Reciprocal condition number of the Cholesky factor of J Jᵀ under which the closed form
falls back to the SVD (rank truncation is then needed)."""

_KKT_MAX_ENTRY = 1e8
"""Largest |entry| of a level's KKT solution (q̇ and multipliers) that the dense active-set
method accepts; beyond it the KKT matrix is taken as singular (dependent constraints or a
singular Hessian) and OSQP takes the level."""

_dpotrf = lapack.dpotrf
_dposv = lapack.dposv
_dpotrs = lapack.dpotrs
_dtrtrs = lapack.dtrtrs
_dtrcon = lapack.dtrcon
_dgesv = lapack.dgesv


_blas_limited = False


def limit_blas_threads(threads: int = 1) -> list[str]:
    """Cap the threads of every OpenBLAS loaded in this process (numpy's and scipy's).

    The solvers' matrices are tiny (n <= ~50): a multi-threaded OpenBLAS wakes its thread
    pool for some LAPACK calls (getrf, trsm), which costs milliseconds on a busy 2-core
    machine and nothing is gained. Called once by the first solver built; returns the
    libraries changed (what threadpoolctl does, without the dependency; Linux only, a no-op
    elsewhere).
    """
    global _blas_limited
    _blas_limited = True
    import ctypes

    changed: list[str] = []
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower() and "/" in line}
    except OSError:
        return changed
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for symbol in (
            "openblas_set_num_threads",
            "openblas_set_num_threads64_",
            "scipy_openblas_set_num_threads",
            "scipy_openblas_set_num_threads64_",
        ):
            fn = getattr(lib, symbol, None)
            if fn is not None:
                fn(ctypes.c_int(threads))
                changed.append(path)
                break
    return changed


def _limit_blas_once() -> None:
    if not _blas_limited:
        limit_blas_threads(1)


class LevelProblem(NamedTuple):
    """One assembled priority level: J (m, nv) and ẋ* (m,), rows scaled by sqrt(weight).

    identity: True when J is a multiple of the identity, s·I with s = J[0, 0] (a posture
    level, s = sqrt(weight)): allows a cheaper exact update.
    """

    J: FloatArray
    v: FloatArray
    identity: bool = False


class StackProblem(NamedTuple):
    """Levels (highest priority first), the box lower <= q̇ <= upper and optional rows.

    C (p, nv), c_lower, c_upper (p,): general linear inequalities c_lower <= C q̇ <= c_upper
    (±inf allowed), honoured by every level like the box (None: none).
    """

    levels: tuple[LevelProblem, ...]
    lower: FloatArray
    upper: FloatArray
    C: FloatArray | None = None
    c_lower: FloatArray | None = None
    c_upper: FloatArray | None = None

    @property
    def nv(self) -> int:
        """Number of joint velocities."""
        return int(self.lower.size)

    @property
    def rows(self) -> int:
        """Number of inequality rows."""
        return 0 if self.C is None else int(self.C.shape[0])


class StackSolution:
    """Result of one solve.

    dq: joint velocities [rad/s or m/s] (zeros when not found); residuals: per level
    ‖J_k q̇ − ẋ*_k‖ (weighted rows; computed on first access when the solver passes the
    problem instead); found: False when the solver failed; solve_time: wall time [s];
    fast_path: levels solved in closed form without a QP (hqp); qp_levels: levels that needed
    OSQP; message: why a solve failed or degraded ("" when fine); extras: solver details.
    """

    __slots__ = (
        "_problem",
        "_residuals",
        "dq",
        "extras",
        "fast_path",
        "found",
        "message",
        "qp_levels",
        "solve_time",
    )

    def __init__(
        self,
        dq: FloatArray,
        residuals: FloatArray | None,
        found: bool,
        solve_time: float,
        fast_path: int = 0,
        qp_levels: int = 0,
        message: str = "",
        extras: dict[str, Any] | None = None,
        *,
        problem: StackProblem | None = None,
    ) -> None:
        if residuals is None and problem is None:
            raise SolverError("StackSolution needs residuals or the problem to compute them")
        self.dq = dq
        self._residuals = residuals
        self._problem = problem
        self.found = found
        self.solve_time = solve_time
        self.fast_path = fast_path
        self.qp_levels = qp_levels
        self.message = message
        self.extras: dict[str, Any] = {} if extras is None else extras

    @property
    def residuals(self) -> FloatArray:
        """‖J_k q̇ − ẋ*_k‖ per level."""
        if self._residuals is None:
            if self._problem is None:  # pragma: no cover - excluded by __init__
                raise SolverError("no residuals")
            self._residuals = residuals_of(self._problem, self.dq)
        return self._residuals

    def __repr__(self) -> str:
        return (
            f"StackSolution(dq={self.dq.tolist()}, found={self.found}, "
            f"solve_time={self.solve_time:.3g}, fast_path={self.fast_path}, "
            f"qp_levels={self.qp_levels}, message={self.message!r})"
        )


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
        # a posture task's Jacobian is I, scaled by sqrt(weight): s·I
        ident = J0.shape[0] == J0.shape[1] and (
            isinstance(tasks[0], PostureTask)
            or bool(np.array_equal(J0, J0[0, 0] * np.eye(J0.shape[0])))
        )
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
    rows = inequality_rows(tuple(limits), configuration, dt)
    if rows is None:
        return StackProblem(levels=built, lower=lower, upper=upper)
    return StackProblem(built, lower, upper, rows.C, rows.lower, rows.upper)


def residuals_of(problem: StackProblem, dq: FloatArray) -> FloatArray:
    """‖J_k q̇ − ẋ*_k‖ for each level."""
    out = np.empty(len(problem.levels))
    for k, lv in enumerate(problem.levels):
        r = lv.J @ dq - lv.v
        out[k] = math.sqrt(float(r @ r))
    return out


def rows_violation(problem: StackProblem, dq: FloatArray) -> float:
    """Largest violation of the inequality rows by dq (0 when satisfied or without rows)."""
    if problem.C is None or problem.c_lower is None or problem.c_upper is None:
        return 0.0
    c = problem.C @ dq
    return max(0.0, float(np.max(c - problem.c_upper)), float(np.max(problem.c_lower - c)))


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
    """One level's OSQP problem: variables q̇ (n), constraints [I; C; J_<k] (box, rows, equalities).

    Set up once with a dense pattern (every entry that can be non-zero is allocated), then
    updated with new values and warm-started from the previous tick's solution.
    """

    def __init__(self, n: int, p: int, m_higher: int, settings: dict[str, Any]) -> None:
        self.n, self.p, self.m_higher = n, p, m_higher
        rows, cols = np.triu_indices(n)
        # CSC order of the dense upper triangle: column by column, rows 0..j
        order = np.lexsort((rows, cols))
        self._p_rows, self._p_cols = rows[order], cols[order]
        P = sp.csc_matrix((np.ones(self._p_rows.size), (self._p_rows, self._p_cols)), shape=(n, n))
        # A = [I_n; C; J_<k]: in CSC each column j holds row j then rows n..n+p+m-1
        m = n + p + m_higher
        a_rows = np.concatenate(
            [np.concatenate([[j], n + np.arange(p + m_higher)]) for j in range(n)]
        ).astype(np.int64)
        a_cols = np.repeat(np.arange(n), 1 + p + m_higher)
        A = sp.csc_matrix((np.ones(a_rows.size), (a_rows, a_cols)), shape=(m, n))
        if P.nnz != self._p_rows.size or A.nnz != a_rows.size:  # pragma: no cover
            raise SolverError("hqp: internal error building the sparsity pattern")
        self._A_block = np.ones((1 + p + m_higher, n))
        self.l = np.zeros(m)
        self.u = np.zeros(m)
        self.solver = osqp.OSQP()
        self.solver.setup(P, np.zeros(n), A, -np.ones(m), np.ones(m), **settings)

    def solve(
        self,
        P: FloatArray,
        c: FloatArray,
        J_higher: FloatArray | None,
        b_higher: FloatArray | None,
        problem: StackProblem,
        x0: FloatArray,
    ) -> tuple[FloatArray | None, str]:
        n, p = self.n, self.p
        self.l[:n] = problem.lower
        self.u[:n] = problem.upper
        if p and problem.C is not None and problem.c_lower is not None:
            if problem.c_upper is None:  # pragma: no cover - rows come with both bounds
                raise SolverError("hqp: inequality rows without upper bounds")
            self._A_block[1 : 1 + p] = problem.C
            # ±inf: no bound (OSQP_INFTY is 1e30)
            np.clip(problem.c_lower, -1e30, 1e30, out=self.l[n : n + p])
            np.clip(problem.c_upper, -1e30, 1e30, out=self.u[n : n + p])
        if J_higher is not None and b_higher is not None:
            self._A_block[1 + p :] = J_higher
            self.l[n + p :] = b_higher
            self.u[n + p :] = b_higher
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
    """Exact box-constrained level solve by SVD: a primal active-set method with a KKT check.

    The rank-revealing fallback of `_kkt_level` (box only, no inequality rows). x_start must
    be feasible (C x = b, inside the box): the previous level's solution is.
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


WorkingSet = tuple[tuple[int, ...], tuple[int, ...]]
"""Active constraints of a level: (indices into the rows [I; C], sides +1 upper / −1 lower)."""


def _kkt_solve(
    H: FloatArray,
    g: FloatArray,
    E: FloatArray | None,
    e: FloatArray | None,
    D: FloatArray,
    dlo: FloatArray,
    dhi: FloatArray,
    idx: list[int],
    side: list[int],
) -> tuple[FloatArray, FloatArray] | None:
    """Solve min ½xᵀHx − gᵀx s.t. E x = e and the working set's rows at their bounds.

    Returns (x, ν) with H x + Eᵀμ + Aᵀν = g (A: the working set's rows of D), or None when
    the KKT matrix is singular or ill-conditioned.
    """
    n = H.shape[0]
    me = 0 if E is None else E.shape[0]
    na = len(idx)
    size = n + me + na
    K = np.zeros((size, size))
    K[:n, :n] = H
    rhs = np.empty(size)
    rhs[:n] = g
    if E is not None and e is not None and me:
        K[n : n + me, :n] = E
        K[:n, n : n + me] = E.T
        rhs[n : n + me] = e
    if na:
        A = D[idx]
        K[n + me :, :n] = A
        K[:n, n + me :] = A.T
        rhs[n + me :] = np.where(np.asarray(side) > 0, dhi[idx], dlo[idx])
    _lu, _piv, z, info = _dgesv(K, rhs)
    # a near-singular K (dependent rows, singular H) shows as huge or non-finite entries; a
    # bounded z solves K z = rhs to round-off, so it is a KKT point whatever K's condition
    if info != 0 or not float(np.max(np.abs(z))) < _KKT_MAX_ENTRY:
        return None
    return z[:n], z[n + me :]


def _kkt_level(
    H: FloatArray,
    g: FloatArray,
    E: FloatArray | None,
    e: FloatArray | None,
    D: FloatArray,
    dlo: FloatArray,
    dhi: FloatArray,
    x_start: FloatArray,
    guess: WorkingSet | None,
) -> tuple[FloatArray, WorkingSet] | None:
    """Exact level solve: min ½xᵀHx − gᵀx s.t. E x = e, dlo <= D x <= dhi (D = [I; C]).

    First tries `guess` (last tick's working set): one KKT solve, accepted when the point is
    feasible and every multiplier has the right sign (the KKT conditions of this convex QP:
    the exact optimum). Otherwise a primal active-set method from x_start (feasible: the
    previous level's solution): solve with the working set's rows held at their bounds, walk
    toward that point until another row meets its bound (it joins the set; a blocking row is
    never dependent on the set), and at a stationary point release the row whose multiplier
    has the wrong sign. Returns None (OSQP takes over) on a singular KKT matrix, an infeasible
    x_start or too many iterations.
    """
    gscale = 1.0 + float(np.max(np.abs(g)))
    tol = 1e-9

    def dual_ok(nu: FloatArray, side: list[int]) -> int:
        """-1 when every multiplier has its sign, else the index of the most wrong one."""
        if not side:
            return -1
        wrong = np.where(np.asarray(side) > 0, -nu, nu)
        i = int(np.argmax(wrong))
        return -1 if wrong[i] <= 1e-9 * gscale else i

    if guess is not None and guess[0]:
        idx, side = list(guess[0]), list(guess[1])
        sol = _kkt_solve(H, g, E, e, D, dlo, dhi, idx, side)
        if sol is not None:
            x, nu = sol
            Dx = D @ x
            if (
                float(np.max(dlo - Dx)) <= tol
                and float(np.max(Dx - dhi)) <= tol
                and dual_ok(nu, side) < 0
            ):
                return x, guess
    n = H.shape[0]
    me = 0 if E is None else E.shape[0]
    x = x_start
    Dx = D @ x
    if float(np.max(dlo - Dx)) > 1e-7 or float(np.max(Dx - dhi)) > 1e-7:
        return None
    idx, side = [], []
    for _ in range(2 * D.shape[0] + 4):
        sol = _kkt_solve(H, g, E, e, D, dlo, dhi, idx, side)
        if sol is None:
            return None
        xs, nu = sol
        p = xs - x
        # with n independent active rows xs is x itself (p is round-off): stationary
        if len(idx) + me < n and float(np.max(np.abs(p))) > 1e-10 * (
            1.0 + float(np.max(np.abs(xs)))
        ):
            Dx = D @ x
            Dp = D @ p
            if idx:
                Dp[idx] = 0.0
            # a row that p moves by less than 1e-8·|p| is not blocking: in exact arithmetic it
            # depends on the working set (D p = 0, round-off of an ill-conditioned KKT solve
            # says otherwise), and the step moves it by 1e-8·|p| at most (clipped afterwards)
            eps = 1e-8 * float(np.max(np.abs(p)))
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(
                    Dp > eps, (dhi - Dx) / Dp, np.where(Dp < -eps, (dlo - Dx) / Dp, np.inf)
                )
            j = int(np.argmin(ratio))
            alpha = float(ratio[j])
            if alpha < 1.0:
                x = x + max(alpha, 0.0) * p
                idx.append(j)
                side.append(1 if Dp[j] > 0 else -1)
                continue
            x = xs
        i = dual_ok(nu, side)
        if i < 0:
            return x, (tuple(idx), tuple(side))
        del idx[i], side[i]
    return None


_DAQP_SETTINGS: dict[str, Any] = {"primal_tol": 1e-9, "eq_reduction": 1}
"""daqp's defaults but a tight primal tolerance (the higher levels' equalities and the bounds
hold to 1e-9; its dual tolerance, 1e-12, makes the active set exact) and the equalities
eliminated first: with damping 1e-6 a level's Hessian has eigenvalues of 1e-6 and, without
the reduction, daqp's dual iterations report about 5% of the equality-constrained levels
infeasible (measured on the iiwa14 step trajectory; with it, 1 in 1800)."""


_NO_ROWS: dict[int, FloatArray] = {}


def _no_rows(n: int) -> FloatArray:
    """A (0, n) matrix: a QP with bounds only."""
    out = _NO_ROWS.get(n)
    if out is None:
        out = _NO_ROWS[n] = np.zeros((0, n))
    return out


def _daqp_level(
    H: FloatArray,
    g: FloatArray,
    E: FloatArray | None,
    e: FloatArray | None,
    problem: StackProblem,
    sense: NDArray[np.int32],
) -> FloatArray | None:
    """One level on daqp (dual active set, C): box as simple bounds, [C; E] rows, E equalities.

    daqp's active-set solution is the QP's exact optimum up to its tolerances (primal 1e-10,
    dual 1e-12). None when daqp does not report optimal (exitflag 1): the caller then tries
    the Python active-set method, then OSQP.
    """
    if problem.C is None:  # the common case, lean: bounds, then the equalities
        if E is None or e is None:
            x, _f, flag, _info = _daqp.solve(
                H, -g, _no_rows(problem.nv), problem.upper, problem.lower, sense, **_DAQP_SETTINGS
            )
        else:
            bu = np.concatenate((problem.upper, e))
            bl = np.concatenate((problem.lower, e))
            x, _f, flag, _info = _daqp.solve(H, -g, E, bu, bl, sense, **_DAQP_SETTINGS)
        if flag != 1:
            return None
        lean: FloatArray = x
        return lean
    n = problem.nv
    parts_A: list[FloatArray] = []
    parts_u: list[FloatArray] = [problem.upper]
    parts_l: list[FloatArray] = [problem.lower]
    if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
        parts_A.append(problem.C)
        parts_u.append(np.minimum(problem.c_upper, 1e30))
        parts_l.append(np.maximum(problem.c_lower, -1e30))
    if E is not None and e is not None:
        parts_A.append(E)
        parts_u.append(e)
        parts_l.append(e)
    if not parts_A:
        A = np.zeros((0, n))
    elif len(parts_A) == 1:
        A = parts_A[0]
    else:
        A = np.concatenate(parts_A)
    bu = np.concatenate(parts_u)
    bl = np.concatenate(parts_l)
    x, _f, exitflag, _info = _daqp.solve(H, -g, A, bu, bl, sense, **_DAQP_SETTINGS)
    if exitflag != 1:
        return None
    out: FloatArray = x
    return out


def _level_hessian(lv: LevelProblem, n: int, lam: float) -> tuple[FloatArray, FloatArray]:
    """H = JᵀJ + lam·I and g = Jᵀẋ* of a level (min ‖J x − ẋ*‖² + lam‖x‖² = xᵀHx − 2gᵀx + c)."""
    if lv.identity:
        s = float(lv.J[0, 0])
        H = np.zeros((n, n))
        H.flat[:: n + 1] = s * s + lam
        return H, s * lv.v
    H = lv.J.T @ lv.J
    H.flat[:: n + 1] += lam
    return H, lv.J.T @ lv.v


class HqpSolver(Solver):
    """Strict hierarchy of QPs: the C kernel, else closed form, daqp, KKT, OSQP (module doc).

    damping [dimensionless, ≥ 0]: the ‖q̇‖² weight at every level. eps: OSQP's eps_abs and
    eps_rel (tight: 1e-3 gives visibly inexact steps); polish refines the active set.
    fast_path=False always solves every level's QP on OSQP (for tests and comparisons).
    active_set (default: as fast_path): before OSQP, solve the level exactly by a dense primal
    active-set method (LAPACK KKT solves, warm-started with the previous tick's active set,
    then the SVD variant for rank-deficient levels); its KKT check makes the result the QP's
    exact optimum, and OSQP (warm-started) only runs when it gives up.
    kernel (default True, used only with fast_path and active_set): try the C hot path
    (`taskctl.control._kernel.solve_stack`) first; False runs the Python paths alone (for tests and
    comparisons).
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
        kernel: bool = True,
    ) -> None:
        if not (math.isfinite(damping) and damping >= 0.0):
            raise TaskDefinitionError(f"hqp: damping must be >= 0, got {damping}")
        _limit_blas_once()
        self.damping = float(damping)
        self.fast_path = fast_path
        self.active_set = fast_path if active_set is None else active_set
        self.rank_tol = float(rank_tol)
        self.kernel = kernel and self.fast_path and self.active_set
        self.settings: dict[str, Any] = {
            "verbose": False,
            "eps_abs": eps,
            "eps_rel": eps,
            "polishing": polish,
            "warm_starting": True,
            "max_iter": max_iter,
        }
        self._qps: dict[tuple[int, int, int], _LevelQP] = {}
        self._last: dict[tuple[int, ...], FloatArray] = {}
        self._working: dict[tuple[int, ...], WorkingSet] = {}
        self._eyes: dict[int, FloatArray] = {}
        self._constrained = False
        """The last tick had active constraints: skip the closed form this tick."""
        self._senses: dict[tuple[int, int, int], NDArray[np.int32]] = {}
        self._lam_eyes: dict[int, FloatArray] = {}

    def _qp(self, n: int, p: int, m_higher: int) -> _LevelQP:
        key = (n, p, m_higher)
        qp = self._qps.get(key)
        if qp is None:
            qp = _LevelQP(n, p, m_higher, self.settings)
            self._qps[key] = qp
        return qp

    def _lam_eye(self, m: int) -> FloatArray:
        """damping·I (m, m), cached."""
        out = self._lam_eyes.get(m)
        if out is None:
            out = self._lam_eyes[m] = self.damping * np.eye(m)
            out.setflags(write=False)
        return out

    def _eye(self, n: int) -> FloatArray:
        eye = self._eyes.get(n)
        if eye is None:
            eye = self._eyes[n] = np.eye(n)
            eye.setflags(write=False)
        return eye

    def _daqp_levels(
        self, problem: StackProblem, first: int, dq: FloatArray, J_higher: FloatArray | None
    ) -> tuple[int, FloatArray, FloatArray | None, int]:
        """Levels first.. on daqp until one fails; returns (next level, q̇, J_<next, its rows)."""
        n = problem.nv
        p = problem.rows
        levels = problem.levels
        m_higher = 0 if J_higher is None else int(J_higher.shape[0])
        for k in range(first, len(levels)):
            lv = levels[k]
            H, g = _level_hessian(lv, n, self.damping)
            b = None if J_higher is None else J_higher @ dq
            x = _daqp_level(H, g, J_higher, b, problem, self._sense(n, p, m_higher))
            if x is None:
                return k, dq, J_higher, m_higher
            dq = x
            J_higher = lv.J if J_higher is None else np.concatenate((J_higher, lv.J))
            m_higher += lv.J.shape[0]
        return len(levels), dq, J_higher, m_higher

    def _sense(self, n: int, p: int, m: int) -> NDArray[np.int32]:
        """Constraint types for daqp: n bounds, p rows inequalities (0), m equalities (5)."""
        key = (n, p, m)
        sense = self._senses.get(key)
        if sense is None:
            sense = np.concatenate([np.zeros(n + p, dtype=np.int32), np.full(m, 5, np.int32)])
            self._senses[key] = sense
        return sense

    def _keys(self, problem: StackProblem) -> list[tuple[int, ...]]:
        """Cache keys of the levels: (inequality rows, rows of each level up to this one)."""
        out: list[tuple[int, ...]] = []
        key: tuple[int, ...] = (problem.rows,)
        for lv in problem.levels:
            key = (*key, lv.J.shape[0])
            out.append(key)
        return out

    def _rows_of(self, problem: StackProblem) -> tuple[FloatArray, FloatArray, FloatArray]:
        """D = [I; C] and its bounds (the box, then the rows')."""
        n = problem.nv
        if problem.C is None or problem.c_lower is None or problem.c_upper is None:
            return self._eye(n), problem.lower, problem.upper
        return (
            np.concatenate([self._eye(n), problem.C]),
            np.concatenate([problem.lower, problem.c_lower]),
            np.concatenate([problem.upper, problem.c_upper]),
        )

    def _count_inside(self, problem: StackProblem, dqs: FloatArray) -> int:
        """How many leading columns of dqs (n, K) satisfy the box and the rows."""
        lo = problem.lower[:, None]
        up = problem.upper[:, None]
        if problem.C is None and (dqs - up).max() <= _BOX_TOL and (lo - dqs).max() <= _BOX_TOL:
            return int(dqs.shape[1])  # the common case first: every level inside
        ok = ((dqs >= lo - _BOX_TOL) & (dqs <= up + _BOX_TOL)).all(axis=0)
        if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
            c = problem.C @ dqs
            ok &= (
                (c >= (problem.c_lower - _BOX_TOL)[:, None])
                & (c <= (problem.c_upper + _BOX_TOL)[:, None])
            ).all(axis=0)
        if bool(ok.all()):
            return int(ok.size)
        return int(np.argmin(ok))

    def _closed_form_cholesky(self, problem: StackProblem) -> FloatArray | None:
        """Per-level hierarchical damped least squares as columns (n, K), or None (use SVD).

        J (the task levels stacked, m <= n rows) = L Q with J Jᵀ = L Lᵀ (Cholesky) and Q with
        orthonormal rows; in the coordinates y = Q q̇ level k reads L_kk y_k = ẋ*_k − L_k,<k y_<k
        and its damped solve in the null space of the levels above is
        y_k = L_kkᵀ (L_kk L_kkᵀ + λI)⁻¹ (ẋ*_k − L_k,<k y_<k). A last posture level (s·I) adds
        s·N ẋ*/(s² + λ), N = I − Jᵀ(J Jᵀ)⁻¹J. Needs J of full row rank (checked: rcond of L).
        """
        levels = problem.levels
        n = problem.nv
        lam = self.damping
        posture = levels[-1] if levels[-1].identity else None
        tasks = levels[:-1] if posture is not None else levels
        K = len(tasks)
        out = np.empty((n, len(levels)))
        if K == 0:
            if posture is None:  # pragma: no cover - solve_problem returns before
                return None
            s = float(posture.J[0, 0])
            out[:, 0] = posture.v * (s / (s * s + lam))
            return out
        for lv in tasks:
            if lv.identity:
                return None
        if K == 1:
            J, v = tasks[0].J, tasks[0].v
        else:
            J = np.concatenate([lv.J for lv in tasks])
            v = np.concatenate([lv.v for lv in tasks])
        m = J.shape[0]
        if m > n:
            return None
        L, info = _dpotrf(J @ J.T, lower=1, clean=1)
        if info != 0:
            return None
        rcond, info = _dtrcon(L, uplo="L")
        if info != 0 or not rcond >= _RCOND_MIN:
            return None
        y = np.zeros(m)
        Y = np.zeros((m, K))
        a = 0
        for k, lv in enumerate(tasks):
            b = a + lv.J.shape[0]
            r = v[a:b] - L[a:b, :a] @ y[:a] if a else v[a:b]
            Lkk = L[a:b, a:b]
            if lam > 0.0:
                _c, w, info = _dposv(Lkk @ Lkk.T + self._lam_eye(b - a), r)
                yk = Lkk.T @ w
            else:
                yk, info = _dtrtrs(Lkk, r, lower=1)
            if info != 0:
                return None
            y[a:b] = yk
            Y[:b, k] = y[:b]
            a = b
        Z, info = _dtrtrs(L, Y, lower=1, trans=1)
        if info != 0:
            return None
        out[:, :K] = J.T @ Z
        if posture is not None:
            s = float(posture.J[0, 0])
            pv = posture.v
            w2, info = _dpotrs(L, J @ pv, lower=1)
            if info != 0:
                return None
            out[:, K] = out[:, K - 1] + (pv - J.T @ w2) * (s / (s * s + lam))
        return out

    def _closed_form(self, problem: StackProblem) -> tuple[list[FloatArray], int]:
        """Hierarchical damped least squares; returns the per-level q̇ and how many fit.

        Cholesky form when the stacked task Jacobian has full row rank, else SVDs with rank
        truncation (damped pseudo-inverse with null-space projection, level by level).
        """
        fast = self._closed_form_cholesky(problem)
        if fast is None:
            fast = self._closed_form_svd(problem)
        return [fast[:, k] for k in range(fast.shape[1])], self._count_inside(problem, fast)

    def _closed_form_svd(self, problem: StackProblem) -> FloatArray:
        n = problem.nv
        lam = self.damping
        dq = np.zeros(n)
        N: FloatArray | None = None  # projector onto the null space of the levels above
        out = np.empty((n, len(problem.levels)))
        last = len(problem.levels) - 1
        for k, lv in enumerate(problem.levels):
            if lv.identity:
                s = float(lv.J[0, 0])
                r = lv.v - s * dq
                if N is None:
                    step = r * (s / (s * s + lam))
                    N = np.zeros((n, n))
                else:
                    step = (N @ r) * (s / (s * s + lam))
                    N = np.zeros((n, n)) if k < last else N
                dq = dq + step
            else:
                r = lv.v - lv.J @ dq
                Jt = lv.J if N is None else lv.J @ N
                U, s_, Vt = np.linalg.svd(Jt, full_matrices=False)
                smax = float(s_[0]) if s_.size else 0.0
                keep = s_ > self.rank_tol * max(1.0, smax)
                with np.errstate(divide="ignore", invalid="ignore"):
                    inv = (
                        np.where(keep, s_ / (s_ * s_ + lam), 0.0)
                        if lam > 0
                        else np.where(keep, 1.0 / np.where(keep, s_, 1.0), 0.0)
                    )
                dq = dq + Vt.T @ (inv * (U.T @ r))
                if k < last:
                    Vr = Vt[keep]
                    N = (np.eye(n) if N is None else N) - Vr.T @ Vr
            out[:, k] = dq
        return out

    def solve_problem(self, problem: StackProblem) -> StackSolution:
        """Solve the hierarchy level by level (closed form, active set, then OSQP)."""
        start = time.perf_counter()
        if self.kernel and problem.levels:
            dq_c = np.empty(problem.nv)
            leading = _kernel.solve_stack(
                problem.levels,
                problem.lower,
                problem.upper,
                self.damping,
                dq_c,
                problem.C,
                problem.c_lower,
                problem.c_upper,
            )
            if leading >= 0:
                K = len(problem.levels)
                return StackSolution(
                    dq_c,
                    None,
                    True,
                    time.perf_counter() - start,
                    leading,
                    0,
                    "",
                    {"active_set_levels": K - leading},
                    problem=problem,
                )
        n = problem.nv
        levels = problem.levels
        lower, upper = problem.lower, problem.upper
        if not levels:
            dq0 = np.clip(np.zeros(n), lower, upper)
            return StackSolution(dq0, np.zeros(0), True, time.perf_counter() - start)
        if not all(np.isfinite(lv.J).all() and np.isfinite(lv.v).all() for lv in levels):
            return StackSolution(
                dq=np.zeros(n),
                residuals=np.full(len(levels), np.nan),  # not defined on such a problem
                found=False,
                solve_time=time.perf_counter() - start,
                message="hqp: a task Jacobian or target is not finite",
            )
        inside = 0
        dq = np.minimum(np.maximum(lower, 0.0), upper)  # q̇ = 0 clipped into the box
        p = problem.rows
        if self.fast_path and not (self._constrained and self.active_set):
            partial, inside = self._closed_form(problem)
            if inside == len(levels):
                dq = partial[-1]
                self._constrained = False
                return StackSolution(
                    dq,
                    None,
                    True,
                    time.perf_counter() - start,
                    inside,
                    problem=problem,
                )
            if inside > 0:
                dq = np.minimum(np.maximum(partial[inside - 1], lower), upper)
        message = ""
        m_higher = sum(lv.J.shape[0] for lv in levels[:inside])
        J_higher: FloatArray | None = None
        if inside == 1:
            J_higher = levels[0].J
        elif inside > 1:
            J_higher = np.concatenate([lv.J for lv in levels[:inside]])
        first = inside
        active_levels = 0
        if self.active_set:
            first, dq, J_higher, m_higher = self._daqp_levels(problem, inside, dq, J_higher)
            active_levels = first - inside
            if first == len(levels):  # every remaining level solved on daqp
                dq = np.minimum(np.maximum(dq, lower), upper)
                self._constrained = bool(
                    p > 0 or (dq <= lower + 1e-9).any() or (dq >= upper - 1e-9).any()
                )
                return StackSolution(
                    dq,
                    None,
                    True,
                    time.perf_counter() - start,
                    inside,
                    0,
                    "",
                    {"active_set_levels": active_levels},
                    problem=problem,
                )
        D, dlo, dhi = self._rows_of(problem)
        keys_all = self._keys(problem)
        for k in range(inside):  # closed-form levels: nothing active
            self._working[keys_all[k]] = ((), ())
        qp_levels = 0
        constrained = first > inside
        for k in range(first, len(levels)):
            lv = levels[k]
            H, g = _level_hessian(lv, n, self.damping)
            b = None if J_higher is None else J_higher @ dq
            key = keys_all[k]
            x: FloatArray | None = None
            status = ""
            if self.active_set:
                res = _kkt_level(H, g, J_higher, b, D, dlo, dhi, dq, self._working.get(key))
                if res is not None:
                    x, self._working[key] = res
                    constrained |= bool(res[1][0])
                elif p == 0:
                    x = _level_active_set(
                        lv.J, lv.v, J_higher, b, self.damping, lower, upper, self.rank_tol, dq
                    )
                if x is not None:
                    active_levels += 1
            if x is None:
                constrained = True
                self._working.pop(key, None)
                x0 = self._last.get(key, dq)
                x, status = self._qp(n, p, m_higher).solve(H, -g, J_higher, b, problem, x0)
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
            dq = np.minimum(np.maximum(x, lower), upper)
            J_higher = lv.J if J_higher is None else np.concatenate([J_higher, lv.J])
            m_higher += lv.J.shape[0]
        self._constrained = constrained
        return StackSolution(
            dq,
            None,
            True,
            time.perf_counter() - start,
            inside,
            qp_levels,
            message,
            {"active_set_levels": active_levels},
            problem=problem,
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
        _limit_blas_once()
        self.qp_solver = qp_solver
        self.damping = float(damping)
        self.level_exponent = float(level_exponent)
        self.qp_options = dict(_DEFAULT_QP_OPTIONS.get(qp_solver, {}))
        if qp_options:
            self.qp_options.update(qp_options)
        self._x0: FloatArray | None = None

    def solve_problem(self, problem: StackProblem) -> StackSolution:
        """Solve the weighted QP over the box and the inequality rows (G q̇ <= h)."""
        import qpsolvers

        start = time.perf_counter()
        n = problem.nv
        P = self.damping * np.eye(n)
        c = np.zeros(n)
        for k, lv in enumerate(problem.levels):
            w = 10.0 ** (-self.level_exponent * k)
            P += w * (lv.J.T @ lv.J)
            c -= w * (lv.J.T @ lv.v)
        sparse = self.qp_solver in qpsolvers.sparse_solvers
        P_in: Any = sp.csc_matrix(P) if sparse else P
        G: Any = None
        h: FloatArray | None = None
        if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
            up_ok = np.isfinite(problem.c_upper)
            lo_ok = np.isfinite(problem.c_lower)
            G_dense = np.concatenate([problem.C[up_ok], -problem.C[lo_ok]])
            h = np.concatenate([problem.c_upper[up_ok], -problem.c_lower[lo_ok]])
            if h.size:
                G = sp.csc_matrix(G_dense) if sparse else G_dense
            else:
                h = None
        qp = qpsolvers.Problem(P_in, c, G, h, lb=problem.lower, ub=problem.upper)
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


def _row_scale(c: FloatArray, lower: FloatArray, upper: FloatArray) -> float:
    """Largest s in [0, 1] with lower <= s·c <= upper (rows whose range holds 0; 0 if none)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        hi = np.where(c > upper, upper / c, 1.0)
        lo = np.where(c < lower, lower / c, 1.0)
    return float(
        np.clip(min(float(np.min(hi, initial=1.0)), float(np.min(lo, initial=1.0))), 0.0, 1.0)
    )


class PinvSolver(Solver):
    """The seed's J# block: SVO pseudo-inverse per level, chained by null-space projection.

    q̇_k = q̇_{k−1} + (J_k N_{k−1})^# (ẋ*_k − J_k q̇_{k−1}), N_k = N_{k−1} − V_r V_rᵀ (exact
    projector). svo_threshold: singular value under which the damping starts (0: plain
    pseudo-inverse); svo_damping: the damping at σ = 0. The result is clipped into the limits'
    box (the only solver that clips), then scaled uniformly (q̇ ← s·q̇, s ∈ [0, 1] as large as
    possible) to satisfy the inequality rows, which keeps its direction but not the priorities.
    """

    name = "pinv"

    def __init__(self, *, svo_threshold: float = 0.05, svo_damping: float = 0.05) -> None:
        if not (math.isfinite(svo_threshold) and svo_threshold >= 0.0):
            raise TaskDefinitionError(f"pinv: svo_threshold must be >= 0, got {svo_threshold}")
        if not (math.isfinite(svo_damping) and svo_damping >= 0.0):
            raise TaskDefinitionError(f"pinv: svo_damping must be >= 0, got {svo_damping}")
        if svo_threshold > 0.0 and svo_damping == 0.0:
            raise TaskDefinitionError("pinv: svo_damping must be > 0 when svo_threshold > 0")
        _limit_blas_once()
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
        if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
            dq = dq * _row_scale(problem.C @ dq, problem.c_lower, problem.c_upper)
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
