"""Random stacks for differential testing of the backends (the tests and benchmarks/fuzz.py).

`random_stack` draws the hard cases on purpose: rows scaled by 10^±3, rows that repeat
another row (exactly, or to 1e-7), posture-like s·I levels, 1-6 levels over 1-50 joints, boxes
that are wide, tight, far on one side, empty, and hard rows that the box cannot meet. Boxes
are finite, as every controller problem's is: with an unbounded box a near-singular level's
optimum depends on the regularization, which daqp applies its own way (not settable), so such
a problem has no backend-independent answer. `compare` says
whether a set of answers to one problem is consistent with the seam's contract: every two
OPTIMAL answers agree on each level's residual (`problem.agree`), and no backend calls a
problem INFEASIBLE that another solved.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from taskctl.control.solvers.problem import (
    RESIDUAL_RTOL,
    LevelProblem,
    StackProblem,
    StackSolution,
    Status,
    agree,
)

FloatArray = NDArray[np.float64]


def random_stack(
    rng: np.random.Generator, max_joints: int = 50, max_levels: int = 6, *, harsh: bool = True
) -> StackProblem:
    """One random problem (see the module doc).

    harsh=False: rows scaled by 10^±1 and repeated rows exact copies only (no 1e-7 near-copies):
    problems whose optimal residuals do not hinge on a backend's regularization.
    """
    scale = 3.0 if harsh else 1.0
    near = [0.0, 1e-7] if harsh else [0.0]
    n = int(rng.integers(1, max_joints + 1))
    K = int(rng.integers(1, max_levels + 1))
    rows_so_far: list[FloatArray] = []
    levels: list[LevelProblem] = []
    for _ in range(K):
        if rng.random() < 0.15:  # a posture-like level s·I
            s = float(10.0 ** rng.uniform(-1, 1))
            levels.append(LevelProblem(s * np.eye(n), rng.normal(size=n), identity=True))
            continue
        m = int(rng.integers(1, min(n + 2, 8) + 1))
        J = rng.normal(size=(m, n)) * (10.0 ** rng.uniform(-scale, scale, size=(m, 1)))
        if rows_so_far and rng.random() < 0.3:  # repeat a row of a level above
            above = np.concatenate(rows_so_far)
            J[0] = above[int(rng.integers(above.shape[0]))] * (1.0 + rng.choice(near))
        if m > 1 and rng.random() < 0.3:  # dependent rows within the level
            J[-1] = J[0] * (1.0 + rng.choice(near))
        v = rng.normal(size=m) * (10.0 ** rng.uniform(-2, 2))
        rows_so_far.append(J)
        levels.append(LevelProblem(J, v))
    kind = rng.random()
    width = 10.0 ** rng.uniform(-2, 1, size=n)
    centre = rng.normal(size=n) * width * (0.5 if kind < 0.8 else 2.0)
    lower, upper = centre - width, centre + width
    if kind < 0.1:  # wide: nothing active
        lower, upper = np.full(n, -1e3), np.full(n, 1e3)
    elif kind < 0.2:  # one side far
        upper = np.full(n, 1e3)
    elif kind < 0.25:  # an empty box
        j = int(rng.integers(n))
        lower[j], upper[j] = upper[j], lower[j]
    C = c_lower = c_upper = None
    if rng.random() < 0.25:
        p = int(rng.integers(1, 4))
        C = rng.normal(size=(p, n))
        c_upper = np.abs(rng.normal(size=p)) * (10.0 if rng.random() < 0.8 else -10.0)
        c_lower = np.where(rng.random(p) < 0.5, -np.inf, c_upper - 5.0)
    return StackProblem(tuple(levels), lower, upper, C, c_lower, c_upper)


@dataclass(frozen=True)
class Verdict:
    """How a set of answers to one problem fared: solved, failed, and whether they disagree."""

    optimal: int
    failed: int
    disagree: bool
    why: str = ""


def compare(
    problem: StackProblem, solutions: Sequence[StackSolution], rtol: float = RESIDUAL_RTOL
) -> Verdict:
    """Check answers of several backends to one problem against the seam's contract."""
    optimal = [s for s in solutions if s.status is Status.OPTIMAL]
    failed = len(solutions) - len(optimal)
    infeasible = [s for s in solutions if s.status is Status.INFEASIBLE]
    if infeasible and optimal:
        names = f"{infeasible[0].backend} says infeasible, {optimal[0].backend} solved it"
        return Verdict(len(optimal), failed, True, names)
    for s in optimal[1:]:
        if not agree(problem, optimal[0].dq, s.dq, rtol):
            why = (
                f"{optimal[0].backend} {optimal[0].residuals.tolist()} vs "
                f"{s.backend} {s.residuals.tolist()}"
            )
            return Verdict(len(optimal), failed, True, why)
    return Verdict(len(optimal), failed, False)
