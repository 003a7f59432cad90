"""The kernel backend: the strict hierarchy over a box in one C call, certified, else daqp.

The fast path (`_hqp.solve`, taskctl/control/solvers/_hqp.c) solves the hierarchy of
problem.py for problems without hard rows C and without inequality rows G: a primal active
set on the box per level, in the null space of the levels above, each level exact in the
limit ρ → 0 (ρ only breaks ties; where a level is ill-conditioned, 1e-5·ρ). Every
answer it returns carries its own KKT certificate, computed in C at the final q̇ with scaled
tolerances (RESIDUAL_RTOL, and certificate.py's KKT_RTOL and ACTIVE_RTOL): each level's
residual within ½·RESIDUAL_RTOL·residual_scale of the level's optimum given the levels above,
the held levels' own errors added through their multipliers. Anything the fast path declines
(C, G, more than 64 joints, 16 levels or 256 rows), cannot solve (iteration cap) or cannot
certify goes to a DaqpBackend held here; its answer says so by its `backend` ("daqp"), and
`fallbacks` counts them (`reasons`: by cause).

certify=True also runs certificate.py on every fast-path answer (an independent check in
Python: an answer it rejects goes to daqp too) and makes the daqp fallback certify its own.
"""

from __future__ import annotations

import time
from collections import Counter

import numpy as np
from numpy.typing import NDArray

from taskctl.control.solvers._hqp import solve as hqp_solve
from taskctl.control.solvers.certificate import ACTIVE_RTOL, KKT_RTOL, certify
from taskctl.control.solvers.daqp_backend import DaqpBackend
from taskctl.control.solvers.problem import (
    RESIDUAL_RTOL,
    Backend,
    StackProblem,
    StackSolution,
    Status,
)

FloatArray = NDArray[np.float64]

CERTIFIED, UNCERTIFIED, DECLINED, BROKE, NON_FINITE, EMPTY_BOX = range(6)
"""Return codes of `_hqp.solve`."""

_OPTIMAL = Status.OPTIMAL
_clock = time.perf_counter

REASONS = {
    UNCERTIFIED: "not certified",
    DECLINED: "declined (rows or sizes)",
    BROKE: "iteration cap or breakdown",
}
"""Why a problem went to daqp, by return code."""


class KernelBackend(Backend):
    """Certified C fast path, daqp for the rest (see the module doc)."""

    name = "kernel"

    def __init__(self, *, certify: bool = True) -> None:
        self.certify = bool(certify)
        self.fallback = DaqpBackend(certify=certify)
        self.solves = 0
        """Problems seen by `solve`."""
        self.fallbacks = 0
        """Problems answered by the daqp fallback."""
        self.reasons: Counter[str] = Counter()
        """Fallbacks by cause (REASONS, and "python certificate")."""
        self.info: FloatArray = np.zeros(2)
        """The last fast-path call's iterations, first uncertified level, (bound, allowed)s."""
        self._infos: dict[int, FloatArray] = {}

    def solve(self, problem: StackProblem) -> StackSolution:
        """The fast path when it certifies its answer, else daqp (the failure contract holds)."""
        start = _clock()
        self.solves += 1
        levels = problem.levels
        if problem.C is not None or not levels:
            return self._fall_back(problem, start, DECLINED)
        K = len(levels)
        info = self._infos.get(K)
        if info is None:
            info = self._infos[K] = np.zeros(2 + 2 * K)
        self.info = info
        n = problem.lower.shape[0] if problem.lower.ndim == 1 else 0
        out = np.empty(n + K)  # one allocation: q̇ and the residuals are views of it
        dq, residuals = out[:n], out[n:]
        try:
            code = hqp_solve(
                levels,
                problem.lower,
                problem.upper,
                dq,
                info,
                residuals,
                problem.regularization,
                RESIDUAL_RTOL,
                KKT_RTOL,
                ACTIVE_RTOL,
            )
        except (TypeError, ValueError):
            code = NON_FINITE  # bad shapes: the base class raises SolverError with the reason
        if code == CERTIFIED:
            if self.certify and not certify(problem, dq).ok:
                self.reasons["python certificate"] += 1
                return self._daqp(problem)
            return StackSolution(
                _OPTIMAL,
                dq,
                problem,
                backend="kernel",
                solve_time=_clock() - start,
                residuals=residuals,
            )
        if code in (NON_FINITE, EMPTY_BOX):  # the common checks say what is wrong
            self.solves -= 1
            return super().solve(problem)
        return self._fall_back(problem, start, code)

    def solve_levels(self, problem: StackProblem) -> FloatArray | None:
        """The fused tick's levels: with hard rows (the speed caps) straight to daqp.

        The fast path declines hard rows; this counts them as `solve` counts its fallbacks.
        """
        if problem.C is None or self.certify:
            return super().solve_levels(problem)
        self.count_declined()
        return self.fallback.solve_levels(problem)

    def count_declined(self) -> None:
        """One problem with hard rows handed to daqp untried (also by _tick.solved's caller)."""
        self.solves += 1
        self._count_fallback(DECLINED)

    def _fall_back(self, problem: StackProblem, start: float, code: int) -> StackSolution:
        self._count_fallback(code)
        return self.fallback.solve(problem)

    def _count_fallback(self, code: int) -> None:
        """One problem handed to daqp, by the fast path's return code."""
        self.reasons[REASONS.get(code, "declined (rows or sizes)")] += 1
        self.fallbacks += 1

    def _daqp(self, problem: StackProblem) -> StackSolution:
        self.fallbacks += 1
        return self.fallback.solve(problem)

    def _solve(self, problem: StackProblem, start: float) -> StackSolution:
        """Reached only through the base class's checks (a problem they let through)."""
        return self._fall_back(problem, start, DECLINED)
