"""The weighted solver: soft priorities in one QP, through qpsolvers (any installed solver).

min Σ_k 10^(−level_exponent·k)·‖J_k q̇ − v_k‖² + damping·‖q̇‖² over the box, the hard rows
and every level's inequality rows (here all hard). A lower level can trade a little of a
higher level's residual (about 10^(−level_exponent) of it) when they conflict.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from taskctl.control.solvers.problem import (
    Backend,
    StackProblem,
    StackSolution,
    Status,
    hard_feasible,
)
from taskctl.errors import SolverError, TaskDefinitionError

FloatArray = NDArray[np.float64]

_DEFAULT_QP_OPTIONS: dict[str, dict[str, Any]] = {
    "osqp": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 10000},
    "daqp": {"primal_tol": 1e-9},  # the default 1e-6 misses the hard rows by more than 1e-7
}


def _one_sided(
    C: FloatArray, lower: FloatArray, upper: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Lower <= C x <= upper as G x <= h (infinite sides dropped)."""
    up_ok = np.isfinite(upper)
    lo_ok = np.isfinite(lower)
    return np.concatenate([C[up_ok], -C[lo_ok]]), np.concatenate([upper[up_ok], -lower[lo_ok]])


class WeightedSolver(Backend):
    """Soft priorities, one QP (see the module doc). qp_solver: a qpsolvers name."""

    name = "weighted"

    def __init__(
        self,
        *,
        qp_solver: str = "daqp",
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

    def _solve(self, problem: StackProblem, start: float) -> StackSolution:
        import qpsolvers

        n = problem.nv
        P = self.damping * np.eye(n)
        c = np.zeros(n)
        rows: list[tuple[FloatArray, FloatArray]] = []
        if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
            rows.append(_one_sided(problem.C, problem.c_lower, problem.c_upper))
        for k, lv in enumerate(problem.levels):
            w = 10.0 ** (-self.level_exponent * k)
            P += w * (lv.J.T @ lv.J)
            c -= w * (lv.J.T @ lv.v)
            if lv.G is not None and lv.g_lower is not None and lv.g_upper is not None:
                rows.append(_one_sided(lv.G, lv.g_lower, lv.g_upper))
        sparse = self.qp_solver in qpsolvers.sparse_solvers
        G: Any = None
        h: FloatArray | None = None
        if rows and sum(r[1].size for r in rows):
            G_dense = np.concatenate([r[0] for r in rows])
            h = np.concatenate([r[1] for r in rows])
            G = sp.csc_matrix(G_dense) if sparse else G_dense
        P_in: Any = sp.csc_matrix(P) if sparse else P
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
            return self.hold(problem, Status.FAILED, f"weighted: {self.qp_solver}: {exc}", start)
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            self._x0 = None
            if not hard_feasible(problem):
                return self.hold(
                    problem, Status.INFEASIBLE, "weighted: the box and the rows admit no q̇", start
                )
            return self.hold(
                problem, Status.FAILED, f"weighted: {self.qp_solver} found no solution", start
            )
        dq = np.asarray(sol.x, dtype=float)
        self._x0 = dq
        return self.optimal(problem, dq, start)

    def __repr__(self) -> str:
        return (
            f"WeightedSolver(qp_solver={self.qp_solver!r}, damping={self.damping}, "
            f"level_exponent={self.level_exponent})"
        )
