"""A backend-independent optimality certificate for one answer q̇ to a StackProblem.

Level k (taskctl.control.solvers.problem) minimises the convex

    f_k(x) = ‖J_k x − v_k‖²/r_k² + Σ_i dist(Ĝ_i x, [g_lower_i, g_upper_i])²
    over S_k: the box, the hard rows, J_j x = J_j q̇ and the achieved sides of Ĝ_j (j < k).

(ρ‖x‖² is left out: it only breaks ties, the levels below choose among the level's optima.)
For each level the certificate finds multipliers λ (sign-constrained on the rows active at q̇,
free on the held equalities) that make the stationarity residual s = ∇f_k(q̇) + Aᵀλ small
in the metric of Q = J_kᵀJ_k/r_k² (the quadratic part of f_k), by non-negative least squares.
Convexity then bounds the level's optimality gap: for every y in S_k, with d = y − q̇,

    f_k(y) − f_k(q̇) >= sᵀd + dᵀQd − Σ_i |λ_i|·slack_i
                     >= −¼ s_Rᵀ Q⁺ s_R − ‖s_N‖·D − Σ_i |λ_i|·slack_i =: −δ_k

(s_R, s_N: the parts of s in the range and the null space of Q; D = ‖upper − lower‖, the
box's size, bounds ‖d‖; slack_i: how far q̇ is from the bound of an active row, at most
ACTIVE_RTOL of it). As f_k is strongly convex along J_k (f_k(x) − f_k* >= ‖J_k(x − x*)‖²/r_k²),
the level's residual is then within r_k·sqrt(δ_k) of the optimal one: q̇ is certified when
that is at most half of RESIDUAL_RTOL·residual_scale on every level, so that two certified
answers agree.

What is certified is each level given q̇'s own values of the levels above. Where the levels
above are ill-conditioned (rows dependent to 1e-7 across levels) an error there within their
bound can move a lower level's optimum far: the multipliers of the held rows measure that
(first-order sensitivity ∂f_k*/∂(J_j q̇) = −λ_j), so each held level j adds
‖λ_j‖·r_j·sqrt(δ_j) to δ_k. An answer whose bound is too large is not certified.

An INFEASIBLE answer (no q̇ meets the box and the hard rows) is checked too: a feasibility
LP (`hard_rows_feasible`, HiGHS through scipy) that finds a point turns it into FAILED (osqp's
infeasibility detection called a harsh fuzz problem infeasible that daqp solved).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linprog, nnls

from taskctl.control.solvers.problem import (
    RESIDUAL_RTOL,
    Backend,
    LevelProblem,
    StackProblem,
    StackSolution,
    Status,
    level_scale2,
    residual_scale,
)

FloatArray = NDArray[np.float64]

ACTIVE_RTOL = 1e-6
KKT_RTOL = 1e-7
"""Stationarity off the range of Q and complementarity, relative to ‖∇f_k‖ + ‖Aᵀλ‖."""
_RANK_RTOL = 1e-12
"""Eigenvalues of Q below this, relative to the largest, count as its null space."""
_SPAN = 1e6
"""[rad/s or m/s]: the box size assumed where a side is infinite."""
"""A row is active when q̇ is within this of its bound, relative to max(1, |bound|)."""


class Certificate(NamedTuple):
    """Per level: the bound on its residual's distance to the optimum, and the allowance."""

    ok: bool
    level: int
    """The first level not certified (-1 when all are)."""
    bounds: tuple[float, ...]
    """r_k·sqrt(δ_k) per level [task units per second]."""
    allowed: tuple[float, ...]
    """½·RESIDUAL_RTOL·residual_scale per level."""

    def why(self) -> str:
        """One line: which level failed and by how much (empty when certified)."""
        if self.ok:
            return ""
        k = self.level
        return (
            f"level {k + 1} not certified: its residual is within {self.bounds[k]:.3g} of "
            f"optimal, {self.allowed[k]:.3g} needed"
        )


def _objective_gradient(problem: StackProblem, k: int, x: FloatArray) -> FloatArray:
    lv = problem.levels[k]
    g: FloatArray = np.zeros(x.size)
    s2 = level_scale2(lv.J)
    if s2 > 0.0:
        g = g + (2.0 / s2) * (lv.J.T @ (lv.J @ x - lv.v))
    if lv.G is not None and lv.g_lower is not None and lv.g_upper is not None:
        Gn, gl, gu = _normalised(lv.G, lv.g_lower, lv.g_upper)
        a = Gn @ x
        g = g + 2.0 * (Gn.T @ (a - np.clip(a, gl, gu)))
    return g


def _gradient_scale(lv: LevelProblem, s2: float, x_norm: float) -> float:
    """The size of the terms of ∇f_k before they cancel: 2‖J‖(‖J‖‖x‖ + ‖v‖)/r² (+ rows)."""
    out = 0.0
    if s2 > 0.0:
        nJ = math.sqrt(s2 * lv.J.shape[0])
        out = 2.0 * nJ * (nJ * x_norm + float(np.linalg.norm(lv.v))) / s2
    if lv.G is not None:
        out += 2.0 * math.sqrt(lv.G.shape[0]) * (math.sqrt(lv.G.shape[0]) * x_norm + 1.0)
    return out


def _normalised(
    G: FloatArray, lower: FloatArray, upper: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    norms = np.linalg.norm(G, axis=1)
    norms[norms == 0.0] = 1.0
    return G / norms[:, None], lower / norms, upper / norms


class _Active(NamedTuple):
    """Active rows: A (m, n), the sign of their multipliers (1: upper, −1: lower, 0: free)."""

    A: FloatArray
    sign: NDArray[np.int8]
    slack: FloatArray


def _rows(A: FloatArray, lower: FloatArray, upper: FloatArray, x: FloatArray) -> _Active:
    """The rows of lower <= A x <= upper active at x, with their slacks."""
    a = A @ x
    with np.errstate(invalid="ignore"):
        su = upper - a
        sl = a - lower
        at_u = np.isfinite(upper) & (su <= ACTIVE_RTOL * np.maximum(1.0, np.abs(upper)))
        at_l = np.isfinite(lower) & (sl <= ACTIVE_RTOL * np.maximum(1.0, np.abs(lower)))
    idx = np.nonzero(at_u | at_l)[0]
    up, lo = at_u[idx], at_l[idx]
    sign = np.where(up & lo, 0, np.where(up, 1, -1)).astype(np.int8)
    slack = np.where(up, np.abs(su[idx]), 0.0) + np.where(lo & ~up, np.abs(sl[idx]), 0.0)
    return _Active(A[idx], sign, slack)


def certify(problem: StackProblem, x: FloatArray, rtol: float = RESIDUAL_RTOL) -> Certificate:
    """Certify q̇ = x level by level (see the module doc); x must be finite."""
    n = problem.nv
    span = np.minimum(problem.upper - problem.lower, _SPAN)
    D = float(np.linalg.norm(np.where(np.isfinite(span), span, _SPAN)))
    fixed = [_rows(np.eye(n), problem.lower, problem.upper, x)]
    if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
        fixed.append(_rows(problem.C, problem.c_lower, problem.c_upper, x))
    held: list[tuple[_Active, int]] = []
    bounds: list[float] = []
    allowed: list[float] = []
    errors: list[float] = []
    x_norm = float(np.linalg.norm(x))
    first_bad = -1
    for k, lv in enumerate(problem.levels):
        s2 = level_scale2(lv.J)
        r = math.sqrt(s2)
        g = _objective_gradient(problem, k, x)
        parts = fixed + [h for h, _ in held]
        A = np.concatenate([p.A for p in parts])
        sign = np.concatenate([p.sign for p in parts])
        slack = np.concatenate([p.slack for p in parts])
        # the metric: range of Q weighted by 1/sqrt(w), its null space by D (as in δ_k)
        w, U = np.linalg.eigh((lv.J.T @ lv.J) / s2 if s2 > 0.0 else np.zeros((n, n)))
        rng = w > _RANK_RTOL * max(float(w[-1]), 0.0)
        weight = np.where(rng, 1.0 / np.sqrt(np.where(rng, w, 1.0)), 0.0)
        weight[~rng] = max(math.sqrt(D), 1.0) * max(1.0, float(np.max(weight, initial=0.0)))
        M = weight[:, None] * U.T
        lam = _multipliers(M @ A.T, -(M @ g), sign)
        s = U.T @ (g + A.T @ lam)
        # KKT, scaled: stationarity off Q's range and complementarity are tolerances ...
        # (the scale of the terms that cancel in s: not ‖∇f_k‖, which is round-off at a
        # level met exactly)
        size = (
            float(np.linalg.norm(g))
            + _gradient_scale(lv, s2, x_norm)
            + float(np.linalg.norm(A, axis=1) @ np.abs(lam))
            + 1e-300
        )
        kkt = float(np.linalg.norm(s[~rng])) <= KKT_RTOL * size and bool(
            np.all(np.abs(lam) * slack <= KKT_RTOL * size * (1.0 + x_norm))
        )
        # ... and the residual's first-order error: from the stationarity on Q's range
        res = float(np.linalg.norm(lv.J @ x - lv.v))
        err = r * math.sqrt(0.25 * float(np.sum(s[rng] ** 2 / w[rng])))
        # x along Q's (near-)null directions u is not fixed by this level: anywhere in the
        # box, it moves J_k x by up to ‖J_k u‖·D
        err += float(np.linalg.norm(lv.J @ U[:, ~rng])) * D
        row = sum(p.A.shape[0] for p in fixed)
        for h, j in held:  # and from the held levels' own errors, through their multipliers
            m = h.A.shape[0]
            push = float(np.linalg.norm(lam[row : row + m])) * errors[j]  # Δf_k, first order
            err += (
                math.inf
                if math.isinf(errors[j])
                else min(
                    r * r * push / (2.0 * res) if res > 0.0 else math.inf, r * math.sqrt(push)
                )
            )
            row += m
        errors.append(err if kkt else math.inf)
        bounds.append(errors[-1])
        allowed.append(0.5 * rtol * residual_scale(lv, x_norm))
        if first_bad < 0 and not bounds[-1] <= allowed[-1]:
            first_bad = k
        if r > 0.0:
            m = lv.J.shape[0]
            held.append((_Active(lv.J, np.zeros(m, dtype=np.int8), np.zeros(m)), k))
        if lv.G is not None and lv.g_lower is not None and lv.g_upper is not None:
            Gn, gl, gu = _normalised(lv.G, lv.g_lower, lv.g_upper)
            a = Gn @ x
            held.append((_rows(Gn, np.minimum(gl, a), np.maximum(gu, a), x), k))
    return Certificate(first_bad < 0, first_bad, tuple(bounds), tuple(allowed))


def _multipliers(M: FloatArray, b: FloatArray, sign: NDArray[np.int8]) -> FloatArray:
    """The λ minimising ‖M λ − b‖, λ_i >= 0 (sign 1), <= 0 (sign −1), free (sign 0): NNLS."""
    m = M.shape[1]
    if m == 0:
        return np.zeros(0)
    free = sign == 0
    cols = np.concatenate([M * np.where(free, 1.0, sign), -M[:, free]], axis=1)
    y, _ = nnls(cols, b, maxiter=50 * cols.shape[1])
    lam = y[:m] * np.where(free, 1.0, sign)
    lam[free] -= y[m:]
    return np.asarray(lam, dtype=float)


class CertifiedBackend(Backend):
    """A strict-priority backend that certifies every OPTIMAL answer (see the module doc).

    certify=True: an answer that `certify` rejects becomes FAILED (q̇ = 0) with the reason,
    never a silent wrong answer. certify=False skips the check (its cost: a bounded least
    squares per level, about 1-50 ms in Python from 7 to 50 joints).
    """

    def __init__(self, *, certify: bool = True) -> None:
        self.certify = bool(certify)

    def _solve_checked(self, problem: StackProblem, start: float) -> StackSolution:
        solution = super()._solve_checked(problem, start)
        if self.certify and solution.status is Status.INFEASIBLE and hard_rows_feasible(problem):
            why = "called the box and the hard rows infeasible; a feasibility LP found a point"
            return self.hold(problem, Status.FAILED, f"{self.name}: {why}", start)
        if not self.certify or solution.status is not Status.OPTIMAL:
            return solution
        verdict = certify(problem, solution.dq)
        if verdict.ok:
            return solution
        return self.hold(problem, Status.FAILED, f"{self.name}: {verdict.why()}", start)


def hard_rows_feasible(problem: StackProblem) -> bool:
    """Whether a q̇ meets the box and the hard rows, by HiGHS's feasibility LP (its 1e-7)."""
    C, lo, up = problem.C, problem.c_lower, problem.c_upper
    A_ub: FloatArray | None = None
    b_ub: FloatArray | None = None
    if C is not None and lo is not None and up is not None and C.shape[0]:
        rows = np.vstack([C, -C])
        bounds = np.concatenate([up, -lo])
        finite = np.isfinite(bounds) & (np.abs(bounds) < 1e29)
        A_ub, b_ub = rows[finite], bounds[finite]
    box = [
        (None if not math.isfinite(a) or a <= -1e29 else float(a),
         None if not math.isfinite(b) or b >= 1e29 else float(b))
        for a, b in zip(problem.lower, problem.upper, strict=True)
    ]  # fmt: skip
    result = linprog(np.zeros(problem.nv), A_ub=A_ub, b_ub=b_ub, bounds=box, method="highs")
    return bool(result.status == 0)
