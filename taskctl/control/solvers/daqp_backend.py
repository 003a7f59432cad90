"""The daqp backend: the whole hierarchy in one daqp call (the reference backend).

daqp solves a hierarchy natively: rows between two `break_points` form one priority level,
whose violation is minimised and then held by the levels below (daqp's hierarchical QP,
Arnström, Bemporad, Axehill 2021). One daqp workspace per problem structure is set up once
and updated each tick (A, bupper, blower); daqp keeps its working set between solves, so every
solve is warm-started. The workspace is driven from C (`_daqp.Model`, over daqp's C sources,
those of the pinned daqp wheel, as daqp's own `daqp.Model` drives it): daqp's Python binding
costs more than the solve itself on a 7-joint tick.

Rows: the box as simple bounds and the hard rows C form the first level; then each level's
task rows (bupper = blower = v) and its inequality rows. daqp normalises every row (in the
metric of H = I) before it weighs the violations, so a level's task rows are first rotated by
an orthogonal T (T J, T v, same least squares, see `equalize_rows`) to make their norms equal:
the level is then ‖J q̇ − v‖²/r² + ρ‖q̇‖² with daqp's `rho_soft` = ρ, exactly the problem's
definition (taskctl.control.solvers.problem).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from taskctl.control.solvers._daqp import Model as CModel
from taskctl.control.solvers._fast import equalize_rows as equalize_rows_c
from taskctl.control.solvers.certificate import CertifiedBackend
from taskctl.control.solvers.problem import LevelProblem, StackProblem, StackSolution, Status

FloatArray = NDArray[np.float64]

_INF = 1e30
"""daqp's infinity."""

PRIMAL_TOL = 1e-9
"""daqp's primal tolerance: tight, the levels above hold to 1e-9."""
ITER_LIMIT = 2000
"""daqp's iteration limit."""


def equalize_rows(J: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(T J, T v) with T orthogonal and every row of T J of the same norm.

    Schur-Horn: the diagonal of T J Jᵀ Tᵀ can be made constant (the mean of its eigenvalues);
    Chan and Li's construction (1983) gets there with m − 1 plane rotations, each setting one
    diagonal entry to the mean. ‖T(J q̇ − v)‖ = ‖J q̇ − v‖, so the least squares is unchanged.
    The rotations act on the m×m Gram matrix G = J Jᵀ (plain floats: m is small), then T is
    applied once. The reference of `_fast.equalize_rows` (C, what the backend runs).
    """
    m = J.shape[0]
    if m < 2:
        return J, v
    G: list[list[float]] = (J @ J.T).tolist()
    d = [G[i][i] for i in range(m)]
    mu = sum(d) / m
    tol = 1e-12 * mu
    T = [[1.0 if r == c else 0.0 for c in range(m)] for r in range(m)]
    rotated = False
    for _ in range(m - 1):
        i = max(range(m), key=d.__getitem__)
        j = min(range(m), key=d.__getitem__)
        a_i, a_j = d[i] - mu, d[j] - mu
        if a_i <= tol or a_j >= -tol:
            break
        rotated = True
        g = G[i][j]
        # row j ← c·row j + s·row i with norm² μ: t = tan θ solves a_i t² + 2 g t + a_j = 0
        t = (-g + math.sqrt(g * g - a_i * a_j)) / a_i
        c = 1.0 / math.sqrt(1.0 + t * t)
        s = t * c
        gii, gjj = G[i][i], G[j][j]
        for k in range(m):  # rows i, j of G (then the columns, by symmetry)
            gik, gjk = G[i][k], G[j][k]
            G[j][k] = c * gjk + s * gik
            G[i][k] = c * gik - s * gjk
        for k in range(m):
            G[k][j] = G[j][k]
            G[k][i] = G[i][k]
        G[j][j] = c * c * gjj + 2.0 * c * s * g + s * s * gii
        G[i][i] = c * c * gii - 2.0 * c * s * g + s * s * gjj
        G[i][j] = G[j][i] = (c * c - s * s) * g + c * s * (gii - gjj)
        d[j], d[i] = mu, G[i][i]
        Ti, Tj = T[i], T[j]
        T[j] = [c * b + s * a for a, b in zip(Ti, Tj, strict=True)]
        T[i] = [c * a - s * b for a, b in zip(Ti, Tj, strict=True)]
    if not rotated:
        return J, v
    Tm = np.array(T)
    return Tm @ J, Tm @ v


class _Model:
    """daqp's workspace (`_daqp.Model`) for one structure: n, p hard rows, (m_k, r_k) per level.

    A, bu and bl are the problem's rows and bounds, which `solve` fills from a StackProblem
    in Python and `solve_levels` (a bound StackProblem of the fused tick) in C.
    """

    def __init__(self, n: int, p: int, shape: tuple[tuple[int, int], ...]) -> None:
        self.n, self.p, self.shape = n, p, shape
        rows = p + sum(m + r for m, r in shape)
        self.A = np.zeros((rows, n))
        self.bu = np.zeros(n + rows)
        self.bl = np.zeros(n + rows)
        breaks = [n + p]
        for m, r in shape:
            breaks.append(breaks[-1] + m + r)
        self.breaks = np.array(breaks, dtype=np.intc)
        self.sense = np.zeros(n + rows, dtype=np.intc)
        self.x = np.zeros(n)
        self.lam = np.zeros(n + rows)
        self.model = CModel(
            self.A, self.bu, self.bl, self.sense, self.breaks, PRIMAL_TOL, ITER_LIMIT
        )
        self.bound: StackProblem | None = None
        """The StackProblem `solve_levels` reads (its arrays are views the fused tick fills)."""

    def solve(self, problem: StackProblem) -> tuple[FloatArray, int, FloatArray]:
        """q̇, daqp's exit flag and the duals (n + rows) for `problem`."""
        n, p = self.n, self.p
        A, bu, bl = self.A, self.bu, self.bl
        np.clip(problem.upper, -_INF, _INF, out=bu[:n])
        np.clip(problem.lower, -_INF, _INF, out=bl[:n])
        if p and problem.C is not None and problem.c_lower is not None:
            if problem.c_upper is None:  # pragma: no cover - check_shapes guarantees it
                raise ValueError("rows without an upper bound")
            A[:p] = problem.C
            np.clip(problem.c_upper, -_INF, _INF, out=bu[n : n + p])
            np.clip(problem.c_lower, -_INF, _INF, out=bl[n : n + p])
        row = p
        for lv in problem.levels:
            m = self._task_rows(lv, row)
            bl[n + row : n + row + m] = bu[n + row : n + row + m]
            row += m
            if lv.G is not None and lv.g_lower is not None and lv.g_upper is not None:
                r = lv.G.shape[0]
                A[row : row + r] = lv.G
                np.clip(lv.g_upper, -_INF, _INF, out=bu[n + row : n + row + r])
                np.clip(lv.g_lower, -_INF, _INF, out=bl[n + row : n + row + r])
                row += r
        flag = self.model.solve(self.x, self.lam)
        return self.x.copy(), flag, self.lam.copy()

    def solve_levels(self, problem: StackProblem) -> tuple[FloatArray, int]:
        """`solve` in C for levels without inequality rows (the fused tick's).

        `problem` is bound once (the fused tick's StackProblems are views of its work array,
        refilled each tick); the answer is this model's x, overwritten by the next solve.
        """
        if problem is not self.bound:
            self.bind(problem)
        return self.x, self.model.solve_levels(self.x)

    def bind(self, problem: StackProblem) -> None:
        """Let the C model read `problem`'s box, hard rows and levels (views it keeps)."""
        levels = tuple((lv.J, lv.v, lv.identity) for lv in problem.levels)
        rows = None
        if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
            rows = (problem.C, problem.c_lower, problem.c_upper)
        self.model.bind(problem.upper, problem.lower, levels, rows)
        self.bound = problem

    def _task_rows(self, lv: LevelProblem, row: int) -> int:
        """A level's task rows at `row` of A and their targets into bu; returns their count."""
        n, m = self.n, lv.J.shape[0]
        if lv.identity:
            self.A[row : row + m] = lv.J
            self.bu[n + row : n + row + m] = lv.v
        else:  # T J, T v straight into the model's rows
            equalize_rows_c(lv.J, lv.v, self.A[row : row + m], self.bu[n + row : n + row + m])
        return int(m)

    def reset(self) -> None:
        """The next solve sets daqp up afresh (after a failure)."""
        self.model.reset()


class DaqpBackend(CertifiedBackend):
    """Strict hierarchy in one daqp call per tick (see the module doc); certify: see base."""

    name = "daqp"

    def __init__(self, *, certify: bool = True) -> None:
        super().__init__(certify=certify)
        self._models: dict[tuple[Any, ...], _Model] = {}
        self._fused: dict[int, tuple[StackProblem, _Model]] = {}
        """The model of each fused-tick StackProblem (kept: ids are not reused), by id."""

    def _model(self, problem: StackProblem) -> _Model:
        """The model of `problem`'s structure (n, hard rows, rows per level)."""
        shape = tuple((lv.J.shape[0], lv.rows) for lv in problem.levels)
        key = (problem.nv, problem.rows, shape)
        model = self._models.get(key)
        if model is None:
            if len(self._models) > 16:  # structures come and go (goals with/without rows)
                self._models.clear()
                self._fused.clear()
            model = self._models[key] = _Model(problem.nv, problem.rows, shape)
        return model

    def solve_levels(self, problem: StackProblem) -> FloatArray | None:
        """The fused tick's levels: one daqp call, no StackSolution (certify: `solve`'s)."""
        if self.certify:
            return super().solve_levels(problem)
        model = self._fused_model(problem)
        x, flag = model.solve_levels(problem)
        if flag < 0:
            model.reset()
            return None
        return x

    def bound(self, problem: StackProblem) -> CModel:
        """The C model bound to `problem`'s box, hard rows and levels, for _tick.solved."""
        model = self._fused_model(problem)
        if problem is not model.bound:
            model.bind(problem)
        return model.model

    def _fused_model(self, problem: StackProblem) -> _Model:
        """The model of a fused-tick StackProblem, by its identity (kept: ids are not reused)."""
        known = self._fused.get(id(problem))
        if known is not None and known[0] is problem:
            return known[1]
        model = self._model(problem)
        self._fused[id(problem)] = (problem, model)
        return model

    def _solve(self, problem: StackProblem, start: float) -> StackSolution:
        model = self._model(problem)
        x, flag, lam = model.solve(problem)
        if flag < 0 or not bool(np.isfinite(x).all()):
            model.reset()  # start the next tick from a fresh setup
            return self.hold(problem, Status.FAILED, f"daqp: exit flag {flag}", start)
        return self.optimal(problem, x, start, duals=lam)
