"""The daqp backend: the whole hierarchy in one daqp call (the reference backend).

daqp solves a hierarchy natively: rows between two `break_points` form one priority level,
whose violation is minimised and then held by the levels below (daqp's hierarchical QP,
Arnström, Bemporad, Axehill 2021). One `daqp.Model` per problem structure is set up once and
updated each tick (A, bupper, blower); daqp keeps its working set between solves, so every
solve is warm-started.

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

import daqp
import numpy as np
from numpy.typing import NDArray

from taskctl.control.solvers._fast import equalize_rows as equalize_rows_c
from taskctl.control.solvers.certificate import CertifiedBackend
from taskctl.control.solvers.problem import LevelProblem, StackProblem, StackSolution, Status

FloatArray = NDArray[np.float64]

_INF = 1e30
"""daqp's infinity."""

_SETTINGS: dict[str, Any] = {"primal_tol": 1e-9, "iter_limit": 2000}
"""Tight primal tolerance: the levels above hold to 1e-9."""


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
    """A daqp.Model for one structure: n, p hard rows, (m_k, r_k) per level."""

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
        self.model = daqp.Model()
        self.model.settings = dict(_SETTINGS)
        self.ready = False

    def solve(self, problem: StackProblem) -> tuple[FloatArray, int, Any]:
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
        return self._solved()

    def solve_levels(self, problem: StackProblem) -> tuple[FloatArray, int, Any]:
        """`solve` for levels without hard or inequality rows over a finite box (fused tick)."""
        n, bu, bl = self.n, self.bu, self.bl
        bu[:n] = problem.upper
        bl[:n] = problem.lower
        row = 0
        for lv in problem.levels:
            row += self._task_rows(lv, row)
        bl[n:] = bu[n:]
        return self._solved()

    def _task_rows(self, lv: LevelProblem, row: int) -> int:
        """A level's task rows at `row` of A and their targets into bu; returns their count."""
        n, m = self.n, lv.J.shape[0]
        if lv.identity:
            self.A[row : row + m] = lv.J
            self.bu[n + row : n + row + m] = lv.v
        else:  # T J, T v straight into the model's rows
            equalize_rows_c(lv.J, lv.v, self.A[row : row + m], self.bu[n + row : n + row + m])
        return int(m)

    def _solved(self) -> tuple[FloatArray, int, Any]:
        """Set up (first time) or update the model with A, bu, bl, then solve."""
        n, A, bu, bl = self.n, self.A, self.bu, self.bl
        if not self.ready:
            flag, _ = self.model.setup(np.eye(n), np.zeros(n), A, bu, bl, self.sense, self.breaks)
            if flag < 0:
                return np.zeros(n), int(flag), None
            self.ready = True
        else:
            flag = self.model.update(A=A, bupper=bu, blower=bl)
            if flag < 0:
                return np.zeros(n), int(flag), None
        x, _f, exitflag, info = self.model.solve()
        return np.asarray(x, dtype=float), int(exitflag), info.get("lam")


class DaqpBackend(CertifiedBackend):
    """Strict hierarchy in one daqp call per tick (see the module doc); certify: see base."""

    name = "daqp"

    def __init__(self, *, certify: bool = True) -> None:
        super().__init__(certify=certify)
        self._models: dict[tuple[Any, ...], _Model] = {}

    def _model(self, problem: StackProblem) -> _Model:
        shape = tuple((lv.J.shape[0], lv.rows) for lv in problem.levels)
        key = (problem.nv, problem.rows, shape)
        model = self._models.get(key)
        if model is None:
            if len(self._models) > 16:  # structures come and go (goals with/without rows)
                self._models.clear()
            model = self._models[key] = _Model(problem.nv, problem.rows, shape)
        return model

    def solve_levels(self, problem: StackProblem) -> FloatArray | None:
        """The fused tick's levels: one daqp call, no StackSolution (certify: `solve`'s)."""
        if self.certify:
            return super().solve_levels(problem)
        model = self._model(problem)
        x, flag, _ = model.solve(problem) if problem.rows else model.solve_levels(problem)
        if flag < 0:
            model.ready = False
            return None
        return x

    def _solve(self, problem: StackProblem, start: float) -> StackSolution:
        model = self._model(problem)
        x, flag, lam = model.solve(problem)
        if flag < 0 or not bool(np.isfinite(x).all()):
            model.ready = False  # start the next tick from a fresh setup
            return self.hold(problem, Status.FAILED, f"daqp: exit flag {flag}", start)
        return self.optimal(problem, x, start, duals=None if lam is None else np.array(lam))
