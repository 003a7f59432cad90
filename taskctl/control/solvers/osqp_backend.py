"""The osqp backend: one OSQP workspace per level, set up once, updated and warm-started.

Level k is the QP (taskctl.control.solvers.problem) over z = [q̇; t], t the slacks of its own
inequality rows (each normalised to unit norm):

    min ‖J_k q̇ − v_k‖²/r_k² + ‖t‖² + ρ‖q̇‖²
    s.t. lower <= q̇ <= upper, c_lower <= C q̇ <= c_upper,
         J_j q̇ = J_j q̇*_j and the achieved sides of G_j (every level j above),
         g_lower <= Ĝ_k q̇ − t <= g_upper.

Every entry that can be non-zero is allocated at setup (dense pattern), so each tick only
updates values (Px, Ax, q, l, u) and warm-starts from the level's previous primal and dual
solution. Tolerances are tight (1e-7, infeasibility 1e-9): OSQP's defaults (1e-3) give
steps visibly off the optimum (shared/NOTES.md). Polishing is on (3 refinement iterations:
the answer lands on its active set); osqp 1.1 prints "Polishing not needed" to stdout
whenever a problem has no active constraint, whatever `verbose` says, so every workspace
carries an always-active anchor variable (`_anchor`). A level OSQP does not solve to its
tolerances (inaccurate, iteration cap) makes the whole solve FAILED: never a silent
approximate answer.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from taskctl.control.solvers._fast import null_space, osqp_level
from taskctl.control.solvers.certificate import CertifiedBackend
from taskctl.control.solvers.problem import (
    LevelProblem,
    StackProblem,
    StackSolution,
    Status,
    level_scale2,
)

FloatArray = NDArray[np.float64]

_INF = 1e30
"""OSQP's infinity."""

_INFEASIBLE_WHY = "osqp: the box and the hard rows admit no q̇"

_NONE = np.zeros(0)
"""No rows' bounds."""

SETTINGS: dict[str, Any] = {
    "verbose": False,
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "eps_prim_inf": 1e-9,
    "eps_dual_inf": 1e-9,
    "polishing": True,
    "polish_refine_iter": 3,
    "warm_starting": True,
    "rho": 0.1,
    "max_iter": 20000,
    "check_termination": 10,
}
"""Tight tolerances, polishing on (see the module doc and `_anchor`)."""

_INFEASIBLE = {
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
}


def _anchor(P: FloatArray, q: FloatArray, A: FloatArray, lo: FloatArray, up: FloatArray) -> None:
    """The anchor: min ½(w − 1)² s.t. w = 0, a constraint active at every optimum (y = 1).

    OSQP's polishing prints "Polishing not needed" to stdout whenever it finds no active
    constraint, whatever `verbose` says; the anchor is always active, so it never prints.
    It changes nothing else (w is decoupled from q̇ and the slacks).
    """
    P[-1, -1] = 1.0
    q[-1] = -1.0
    A[-1, -1] = 1.0
    lo[-1] = up[-1] = 0.0


class _LevelQP:
    """One level's OSQP workspace: n joints, r own slacks, `rows` constraint rows."""

    def __init__(self, n: int, r: int, rows: int) -> None:
        self.n, self.r, self.rows = n, r, rows
        nz = n + r + 1  # the last variable is the anchor w (see _anchor)
        rows += 1
        iu, ju = np.triu_indices(nz)
        order = np.lexsort((iu, ju))  # CSC order: column by column
        self.p_rows, self.p_cols = iu[order], ju[order]
        P = sp.csc_matrix((np.ones(iu.size), (self.p_rows, self.p_cols)), shape=(nz, nz))
        A = sp.csc_matrix(np.ones((rows, nz)))
        if P.nnz != iu.size or A.nnz != rows * nz:  # pragma: no cover - a dense pattern
            raise RuntimeError("osqp: sparsity pattern lost entries")
        self.P = np.zeros((nz, nz))
        self.A = np.zeros((rows, nz))
        self.p_flat = self.p_rows * nz + self.p_cols  # P's values, in CSC order, in P.ravel()
        self.Px = np.zeros(iu.size)
        self.Ax = np.zeros(rows * nz)
        self.q = np.zeros(nz)
        self.l = np.zeros(rows)
        self.u = np.zeros(rows)
        _anchor(self.P, self.q, self.A, self.l, self.u)
        self._P_pattern, self._A_pattern = P, A
        self.solver = osqp.OSQP()
        self.solver.setup(P, self.q, A, -np.ones(rows), np.ones(rows), **SETTINGS)
        self.x0: FloatArray | None = None
        self.y0: FloatArray | None = None

    def _setup(self, Px: FloatArray, Ax: FloatArray) -> None:
        P, A = self._P_pattern.copy(), self._A_pattern.copy()
        P.data[:] = Px
        A.data[:] = Ax
        self.solver = osqp.OSQP()
        self.solver.setup(P, self.q, A, self.l, self.u, **SETTINGS)

    def solve(self) -> tuple[FloatArray | None, Any, Any]:
        """`solve_values` with Px and Ax taken from the dense P and A."""
        np.take(self.P.ravel(), self.p_flat, out=self.Px)
        self.Ax[:] = self.A.ravel(order="F")
        return self.solve_values()

    def solve_values(self) -> tuple[FloatArray | None, Any, Any]:
        """Update (Px, Ax, q, l, u) and solve, warm-started; retried once from zero on failure.

        Calls osqp's extension object (`OSQP._solver`: update_data_vec/mat, warm_start,
        solve, info, solution) directly: the Python wrapper's update and solve cost ~5x
        OSQP's own solve per level here (constant lookups, a derivative cache, an info
        namespace built per solve). l and u are within ±OSQP_INFTY by construction.
        """
        Px, Ax = self.Px, self.Ax
        ext = self.solver._solver
        ext.update_data_vec(q=self.q, l=self.l, u=self.u)
        ext.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
        if self.x0 is not None and self.y0 is not None:
            ext.warm_start(self.x0, self.y0)
        for attempt in range(2):
            ext.solve()
            status = ext.info.status_val
            if status == osqp.SolverStatus.OSQP_SOLVED:
                x = np.array(ext.solution.x, dtype=float)
                y = np.array(ext.solution.y, dtype=float)
                if bool(np.isfinite(x).all()):
                    self.x0, self.y0 = x, y
                    return x, y, status
            if attempt:
                break
            # the state a workspace keeps from other problems of this shape (iterate, adapted
            # ρ) can stall ADMM: solve once more in a workspace set up on this problem
            self._setup(Px, Ax)
            ext = self.solver._solver
        self.x0 = self.y0 = None
        return None, None, status


class OsqpBackend(CertifiedBackend):
    """Strict hierarchy, one OSQP solve per level (see the module doc); certify: see base."""

    name = "osqp"

    def __init__(self, *, certify: bool = True) -> None:
        super().__init__(certify=certify)
        self._qps: dict[tuple[int, ...], _LevelQP] = {}

    def _qp(self, key: tuple[int, ...], n: int, r: int, rows: int) -> _LevelQP:
        qp = self._qps.get(key)
        if qp is None:
            if len(self._qps) > 64:
                self._qps.clear()
            qp = self._qps[key] = _LevelQP(n, r, rows)
        return qp

    def _solve(self, problem: StackProblem, start: float) -> StackSolution:
        x, duals, failure = self._hierarchy(problem)
        if x is None:
            return self.hold(problem, failure[0], failure[1], start)
        return self.optimal(problem, x, start, duals=duals)

    def solve_levels(self, problem: StackProblem) -> FloatArray | None:
        """The fused tick's levels: the hierarchy, no StackSolution (certify: `solve`'s)."""
        if self.certify:
            return super().solve_levels(problem)
        return self._hierarchy(problem)[0]

    def _hierarchy(
        self, problem: StackProblem
    ) -> tuple[FloatArray | None, list[FloatArray], tuple[Status, str]]:
        """q̇ (None: failed), the levels' duals, and the failure's status and why."""
        n, p = problem.nv, problem.rows
        rho = problem.regularization
        # inequality rows kept from above: (matrix, lower, upper); equalities as a basis
        kept_A: list[FloatArray] = []
        kept_l: list[FloatArray] = []
        kept_u: list[FloatArray] = []
        if p and problem.C is not None and problem.c_lower is not None:
            if problem.c_upper is None:  # pragma: no cover - check_shapes guarantees it
                raise ValueError("rows without an upper bound")
            kept_A.append(problem.C)
            kept_l.append(problem.c_lower)
            kept_u.append(problem.c_upper)
        equalities: list[FloatArray] = []
        Z = np.eye(n)  # q̇ = x + Z y: Z spans the null space of the levels' task rows above
        levels: list[LevelProblem] = list(problem.levels)
        if not levels:  # only the hard level: any feasible q̇ (the smallest)
            levels = [LevelProblem(np.zeros((0, n)), np.zeros(0))]
        x = np.zeros(n)
        first = True
        duals: list[FloatArray] = []
        for k, lv in enumerate(levels):
            m, r = lv.J.shape[0], lv.rows
            s2 = level_scale2(lv.J)
            d = Z.shape[1]
            if (s2 == 0.0 and r == 0 and k < len(levels) - 1) or (d == 0 and r == 0):
                continue  # a zero level, or no freedom left: keeps nothing new
            higher = sum(a.shape[0] for a in kept_A)
            qp = self._qp((n, d, r, higher), d, r, n + higher + r)
            if not r and not higher:  # the common level: its data in one C call
                osqp_level(
                    lv.J, lv.v, Z, x, problem.lower, problem.upper, rho, s2, first,
                    qp.Px, qp.q, qp.Ax, qp.l, qp.u,
                )  # fmt: skip
                z, y, status = qp.solve_values()
                Gn, gl, gu = None, _NONE, _NONE
            else:
                z, y, status, Gn, gl, gu = self._assembled(
                    qp, problem, lv, s2, Z, x, first, (kept_A, kept_l, kept_u)
                )
            if z is None:
                if status in _INFEASIBLE and first:  # the first level: the hard rows
                    return None, duals, (Status.INFEASIBLE, _INFEASIBLE_WHY)
                return None, duals, (Status.FAILED, f"osqp: level {k + 1} not solved ({status})")
            first = False
            x = x + Z @ z[:d]
            duals.append(y)
            if m and s2 > 0.0 and d and k < len(levels) - 1:  # the last needs no Z after it
                equalities.append(lv.J)
                Z = _null_space(np.concatenate(equalities), n)
            if Gn is not None:
                a = Gn @ x
                kept_A.append(Gn)
                kept_l.append(np.minimum(gl, a))
                kept_u.append(np.maximum(gu, a))
        return x, duals, (Status.OPTIMAL, "")

    @staticmethod
    def _assembled(
        qp: _LevelQP,
        problem: StackProblem,
        lv: LevelProblem,
        s2: float,
        Z: FloatArray,
        x: FloatArray,
        first: bool,
        kept: tuple[list[FloatArray], list[FloatArray], list[FloatArray]],
    ) -> tuple[FloatArray | None, Any, Any, FloatArray | None, FloatArray, FloatArray]:
        """A level with inequality rows (its own, or kept from above) assembled and solved.

        s2: the level's scale r_k² (problem.level_scale2). Returns (z, y, status) of
        `_LevelQP.solve`, then the level's normalised rows Ĝ (None: none) and their bounds.
        """
        n, d, r, rho = problem.nv, Z.shape[1], lv.rows, problem.regularization
        kept_A, kept_l, kept_u = kept
        P, q, A = qp.P, qp.q, qp.A
        P.fill(0.0)
        q.fill(0.0)
        A.fill(0.0)
        _anchor(P, q, A, qp.l, qp.u)
        # ‖J(x + Zy) − v‖²/s2 + ρ‖x + Zy‖² + ‖t‖², as ½ zᵀPz + qᵀz
        P[:d, :d] = (2.0 * rho) * np.eye(d)
        q[:d] = (2.0 * rho) * (Z.T @ x)
        if s2 > 0.0:
            JZ = lv.J @ Z
            P[:d, :d] += (JZ.T @ JZ) * (2.0 / s2)
            q[:d] += (JZ.T @ (lv.J @ x - lv.v)) * (2.0 / s2)
        if r:
            P[d : d + r, d : d + r] = 2.0 * np.eye(r)
        A[:n, :d] = Z
        # below the first level, y = 0 (the point found above) stays feasible: the bounds
        # are widened by what the levels above missed them by (OSQP's tolerance)
        slack = _INF if first else 0.0
        np.minimum(problem.lower - x, slack, out=qp.l[:n])
        np.maximum(problem.upper - x, -slack, out=qp.u[:n])
        row = n
        for Ak, lk, uk in zip(kept_A, kept_l, kept_u, strict=True):
            h = Ak.shape[0]
            A[row : row + h, :d] = Ak @ Z
            c = Ak @ x
            np.clip(np.minimum(lk - c, slack), -_INF, _INF, out=qp.l[row : row + h])
            np.clip(np.maximum(uk - c, -slack), -_INF, _INF, out=qp.u[row : row + h])
            row += h
        Gn: FloatArray | None = None
        gl = gu = np.zeros(0)
        if r and lv.G is not None and lv.g_lower is not None and lv.g_upper is not None:
            norms = np.linalg.norm(lv.G, axis=1)
            norms[norms == 0.0] = 1.0
            Gn = lv.G / norms[:, None]
            gl, gu = lv.g_lower / norms, lv.g_upper / norms
            c = Gn @ x
            A[row : row + r, :d] = Gn @ Z
            A[row : row + r, d : d + r] = -np.eye(r)
            np.clip(gl - c, -_INF, _INF, out=qp.l[row : row + r])
            np.clip(gu - c, -_INF, _INF, out=qp.u[row : row + r])
        z, y, status = qp.solve()
        return z, y, status, Gn, gl, gu


def _null_space(E: FloatArray, n: int) -> FloatArray:
    """An orthonormal basis (n, d) of {y : E y = 0} (`_fast.null_space`: pivoted QR)."""
    out = np.empty((n, n))
    return out[:, : null_space(E, out)]


def null_space_reference(E: FloatArray, n: int) -> FloatArray:
    """`_null_space` by SVD: rank by singular values > 1e-10·σ_max (the tests' reference)."""
    _u, s, Vt = np.linalg.svd(E, full_matrices=True)
    rank = int(np.count_nonzero(s > 1e-10 * (float(s[0]) if s.size else 0.0)))
    out: FloatArray = Vt[rank:].T
    return out
