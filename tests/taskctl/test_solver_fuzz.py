"""Differential fuzzing of the QP backends: they agree on every level's residual or fail.

Random stacks (taskctl.control.solvers.fuzz.random_stack, harsh=False: rows scaled by 10^±1,
repeated rows, posture levels, 1-6 levels, 1-50 joints, tight, empty and infeasible boxes)
from seeds drawn by hypothesis and from a fixed seed sequence. No backend may call a problem
infeasible that another solved, every OPTIMAL q̇ is feasible, and two OPTIMAL answers give
every level the same residual to RESIDUAL_RTOL of its scale on all but a measured few.
benchmarks/fuzz.py runs the same check on many problems, harsh ones too, and prints the
disagreement counts.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from taskctl.control.solvers import QP_BACKENDS, Status, make_backend
from taskctl.control.solvers.fuzz import compare, random_stack
from taskctl.control.solvers.problem import FEASIBILITY_TOL, rows_violation

BACKENDS = [make_backend(name) for name in QP_BACKENDS]


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(min_value=0, max_value=2**32 - 1))
def test_no_backend_calls_infeasible_what_another_solved(seed: int) -> None:
    """One random stack per example: the statuses are consistent, every OPTIMAL q̇ feasible."""
    problem = random_stack(np.random.default_rng(seed), max_joints=20, harsh=False)
    solutions = [b.solve(problem) for b in BACKENDS]
    infeasible = [s.backend for s in solutions if s.status is Status.INFEASIBLE]
    optimal = [s for s in solutions if s.status is Status.OPTIMAL]
    assert not (infeasible and optimal), (infeasible, [s.backend for s in optimal])
    for s in optimal:
        assert rows_violation(problem, s.dq) <= FEASIBILITY_TOL


@pytest.mark.slow
def test_backends_agree_on_a_seeded_batch() -> None:
    """200 stacks up to 50 joints: disagreements stay under 4% (measured: 2 in 150, 1.3%).

    Not zero: daqp's hierarchy applies a regularization of its own (not settable) and OSQP
    stops at eps 1e-7; on levels with singular values near 1e-3 of their largest the optimal
    residuals then differ by more than RESIDUAL_RTOL (docs/benchmarks.md: the fuzz counts).
    """
    rng = np.random.default_rng(20261217)
    solved = disagree = 0
    for _ in range(200):
        problem = random_stack(rng, harsh=False)
        solutions = [b.solve(problem) for b in BACKENDS]
        disagree += compare(problem, solutions).disagree
        solved += all(s.status is Status.OPTIMAL for s in solutions)
    assert disagree <= 8
    assert solved >= 100
