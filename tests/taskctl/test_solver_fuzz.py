"""Differential fuzzing of the QP backends: they agree on every level's residual or fail.

Random stacks (taskctl.control.solvers.fuzz.random_stack: rows scaled by 10^±1, or 10^±3 and
repeated to 1e-7 when harsh; posture levels; 1-6 levels; 1-20 joints here, 50 in the
benchmark; tight, empty and infeasible boxes and hard rows) from seeds drawn by hypothesis
and from a fixed seed sequence. Every backend certifies its own answers
(taskctl.control.solvers.certificate): the contract is that no backend calls a problem
infeasible that another solved, every OPTIMAL q̇ is feasible, and two OPTIMAL answers give
every level the same residual to RESIDUAL_RTOL of its scale, with no exception. Failures
(FAILED: not certified) are allowed and counted. benchmarks/fuzz.py runs the same check on
many more problems.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from taskctl.control.solvers import (
    QP_BACKENDS,
    LevelProblem,
    StackProblem,
    StackSolution,
    Status,
    make_backend,
)
from taskctl.control.solvers.certificate import certify, hard_rows_feasible
from taskctl.control.solvers.daqp_backend import DaqpBackend
from taskctl.control.solvers.fuzz import compare, random_stack
from taskctl.control.solvers.osqp_backend import OsqpBackend
from taskctl.control.solvers.problem import FEASIBILITY_TOL, rows_violation

BACKENDS = [make_backend(name) for name in QP_BACKENDS]
KERNEL_C = make_backend("kernel", certify=False)
"""The kernel on its C certificate alone (as the controller runs it): its own answers join."""


def _check(problem: StackProblem) -> list[Status]:
    solutions = [b.solve(problem) for b in BACKENDS]
    own = KERNEL_C.solve(problem)
    if own.backend == "kernel":  # else daqp's (uncertified) answer: not the kernel's to check
        verdict = compare(problem, [*solutions, own])
        assert not verdict.disagree, verdict.why
        assert not own.found or rows_violation(problem, own.dq) <= FEASIBILITY_TOL
    verdict = compare(problem, solutions)
    assert not verdict.disagree, verdict.why
    for s in solutions:
        if s.found:
            assert rows_violation(problem, s.dq) <= FEASIBILITY_TOL
            assert certify(problem, s.dq).ok
        if s.status is Status.FAILED:
            assert s.message and not s.dq.any()
    return [s.status for s in solutions]


@settings(max_examples=12, deadline=None, derandomize=True)
@given(seed=st.integers(min_value=0, max_value=2**32 - 1), harsh=st.booleans())
def test_backends_agree_or_fail_on_random_stacks(seed: int, harsh: bool) -> None:
    """One random stack per example: consistent statuses, certified answers agree."""
    _check(random_stack(np.random.default_rng(seed), max_joints=8, harsh=harsh))


def test_backends_agree_or_fail_on_a_small_seeded_batch() -> None:
    """16 stacks up to 6 joints, half of them harsh: no disagreement."""
    rng = np.random.default_rng(18)
    for i in range(16):
        _check(random_stack(rng, max_joints=6, harsh=i % 2 == 1))


@pytest.mark.slow
def test_backends_agree_or_fail_on_a_seeded_batch() -> None:
    """120 stacks up to 20 joints, half of them harsh: no disagreement, most certified."""
    rng = np.random.default_rng(20261218)
    statuses: list[Status] = []
    for i in range(120):
        statuses += _check(random_stack(rng, max_joints=20, harsh=i % 2 == 1))
    assert statuses.count(Status.OPTIMAL) >= 0.5 * len(statuses)


def test_the_certificate_accepts_the_optimum_and_rejects_a_perturbed_answer() -> None:
    """One level, box inactive: the least-squares solution is certified; moved by 1e-3, not."""
    rng = np.random.default_rng(3)
    J = rng.normal(size=(3, 6))
    v = rng.normal(size=3)
    x = np.asarray(np.linalg.lstsq(J, v, rcond=None)[0], dtype=np.float64)
    problem = StackProblem((LevelProblem(J, v),), np.full(6, -10.0), np.full(6, 10.0))
    assert certify(problem, x).ok
    assert not certify(problem, x + 1e-3 * rng.normal(size=6)).ok


def test_the_certificate_checks_a_lower_level_within_the_held_one() -> None:
    """Two levels: x* (level 2's least squares in level 1's null space) passes; moved, not."""
    rng = np.random.default_rng(4)
    J1, v1 = rng.normal(size=(2, 5)), rng.normal(size=2)
    J2, v2 = rng.normal(size=(3, 5)), rng.normal(size=3)
    x1 = np.linalg.lstsq(J1, v1, rcond=None)[0]
    Z = np.linalg.svd(J1)[2][2:].T  # null space of J1, by hand
    y = np.linalg.lstsq(J2 @ Z, v2 - J2 @ x1, rcond=None)[0]
    x = x1 + Z @ y
    box = np.full(5, 100.0)
    problem = StackProblem((LevelProblem(J1, v1), LevelProblem(J2, v2)), -box, box)
    assert certify(problem, x).ok
    moved = certify(problem, x + Z @ np.array([1e-3, 0.0, 0.0]))
    assert not moved.ok and moved.level == 1


def test_a_backend_reports_failure_instead_of_an_uncertified_answer(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A backend whose solver returns a wrong q̇ says FAILED (q̇ = 0), not OPTIMAL."""
    backend = make_backend("daqp")
    rng = np.random.default_rng(5)
    J, v = rng.normal(size=(3, 6)), rng.normal(size=3)
    problem = StackProblem((LevelProblem(J, v),), np.full(6, -10.0), np.full(6, 10.0))
    assert backend.solve(problem).found
    solve = backend._solve

    def wrong(p: StackProblem, start: float) -> StackSolution:
        s = solve(p, start)
        return backend.optimal(p, s.dq + 1e-3, start)

    monkeypatch.setattr(backend, "_solve", wrong)
    s = backend.solve(problem)
    assert s.status is Status.FAILED and "not certified" in s.message
    assert not s.dq.any()


def test_an_infeasibility_claim_a_feasibility_lp_refutes_is_a_failure() -> None:
    """Harsh fuzz problem 130 (seed [0, 0]): osqp called it infeasible, daqp solved it: FAILED."""
    rng = np.random.default_rng([0, 0])
    for _ in range(131):
        problem = random_stack(rng, 50, harsh=True)
    assert OsqpBackend(certify=False).solve(problem).status is Status.INFEASIBLE  # the trigger
    daqp = DaqpBackend().solve(problem)
    assert daqp.status is Status.OPTIMAL
    assert np.all(problem.lower - 1e-9 <= daqp.dq) and np.all(daqp.dq <= problem.upper + 1e-9)
    checked = OsqpBackend().solve(problem)
    assert checked.status is Status.FAILED and "feasibility LP found a point" in checked.message


def test_hard_rows_feasible_against_known_points() -> None:
    """Rows around a chosen point are feasible; x₀ >= 0.6 and x₀ + x₁ <= -0.5 are not.

    In the box [-1, 1]² the two rows need x₁ <= -1.1, though each row alone is feasible.
    """
    rng = np.random.default_rng(7)
    for _ in range(20):
        n = int(rng.integers(1, 12))
        point = rng.normal(size=n)
        C = rng.normal(size=(int(rng.integers(0, 6)), n))
        c = C @ point
        problem = StackProblem((), point - 0.1, point + 0.1, C, c - 1e-3, c + 1e-3)
        assert hard_rows_feasible(problem)
    C = np.array([[1.0, 0.0], [1.0, 1.0]])
    lower, upper = np.array([0.6, -np.inf]), np.array([np.inf, -0.5])
    closed = StackProblem((), -np.ones(2), np.ones(2), C, lower, upper)
    assert not hard_rows_feasible(closed)
