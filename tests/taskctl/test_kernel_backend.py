"""The kernel backend: its C fast path against independent answers, its certificate, its fallback.

References: a null-space solve by SVD in numpy (box inactive), scipy's bounded least squares
(one level, box active) and the daqp backend (certified) on random badly scaled and dependent
stacks. The fast path must answer the well-posed problems itself (fallbacks 0); whatever it
cannot certify goes to daqp, so that it never returns a wrong answer of its own.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.optimize import lsq_linear

from taskctl.control.solvers import LevelProblem, StackProblem, Status, make_backend
from taskctl.control.solvers import kernel_backend as kb
from taskctl.control.solvers._hqp import certify as c_certify
from taskctl.control.solvers.certificate import ACTIVE_RTOL, KKT_RTOL, certify
from taskctl.control.solvers.fuzz import compare, random_stack
from taskctl.control.solvers.kernel_backend import KernelBackend
from taskctl.control.solvers.problem import RESIDUAL_RTOL, agree, rows_violation
from taskctl.errors import SolverError

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def _arm_problem(rng: np.random.Generator, box: float = 10.0) -> StackProblem:
    """An arm-like stack on 7 joints: 3 + 3 task rows, then a posture level s·I."""
    J1, J2 = rng.normal(size=(3, 7)), rng.normal(size=(3, 7))
    posture = LevelProblem(0.3 * np.eye(7), 0.3 * rng.normal(size=7), identity=True)
    levels = (LevelProblem(J1, rng.normal(size=3)), LevelProblem(J2, rng.normal(size=3)), posture)
    return StackProblem(levels, np.full(7, -box), np.full(7, box))


def _reference(problem: StackProblem, rho: float | None = None) -> FloatArray:
    """The hierarchy without the box, level by level in the null space above (numpy SVD).

    rho: the regularization (None: the problem's).
    """
    rho = problem.regularization if rho is None else rho
    n = problem.nv
    x, Z = np.zeros(n), np.eye(n)
    for lv in problem.levels:
        r2 = float(np.sum(lv.J * lv.J)) / lv.J.shape[0]
        A = lv.J @ Z
        H = A.T @ A / r2 + rho * np.eye(Z.shape[1])
        y = np.linalg.solve(H, A.T @ (lv.v - lv.J @ x) / r2 - rho * Z.T @ x)
        x = x + Z @ y
        _u, s, vt = np.linalg.svd(A)
        rank = int(np.sum(s > 1e-10 * s[0])) if s.size else 0
        Z = Z @ vt[rank:].T
    return x


def _c_certify(problem: StackProblem, x: FloatArray) -> int:
    info = np.zeros(2 + 2 * len(problem.levels))
    args = (RESIDUAL_RTOL, KKT_RTOL, ACTIVE_RTOL)
    return c_certify(problem.levels, problem.lower, problem.upper, x, info, *args)


def test_the_fast_path_solves_arm_stacks_exactly() -> None:
    """Box inactive: the kernel's q̇ is the null-space reference's (to ρ's effect); no fallback."""
    backend = KernelBackend(certify=False)
    rng = np.random.default_rng(1)
    for _ in range(20):
        problem = _arm_problem(rng)
        s = backend.solve(problem)
        assert s.found and s.backend == "kernel" and s.message == ""
        ref = _reference(problem)
        assert np.allclose(s.dq, ref, atol=1e-6)
        assert agree(problem, s.dq, ref, rtol=1e-6)
        own = [np.linalg.norm(lv.J @ s.dq - lv.v) for lv in problem.levels]
        assert np.allclose(s.residuals, own)
    assert backend.fallbacks == 0 and backend.solves == 20


def test_an_active_box_is_solved_as_bounded_least_squares() -> None:
    """One level, J of full column rank, a box that cuts the optimum: scipy's lsq_linear's x."""
    backend = KernelBackend(certify=False)
    rng = np.random.default_rng(2)
    certified = 0
    for _ in range(20):
        J, v = rng.normal(size=(9, 6)), 3.0 * rng.normal(size=9)
        lower, upper = -rng.uniform(0.05, 0.5, 6), rng.uniform(0.05, 0.5, 6)
        problem = StackProblem((LevelProblem(J, v),), lower, upper)
        s = backend.solve(problem)
        ref = lsq_linear(J, v, bounds=(lower, upper), tol=1e-14, method="bvls").x
        assert ((np.abs(ref - lower) < 1e-9) | (np.abs(ref - upper) < 1e-9)).any()
        assert s.found and rows_violation(problem, s.dq) == 0.0
        if s.backend == "kernel":
            certified += 1
            assert np.allclose(s.dq, ref, atol=1e-7)
    assert certified == 20 and backend.fallbacks == 0


def test_an_active_box_on_an_arm_stack_is_certified_or_falls_back() -> None:
    """Tight boxes on arm stacks: every answer agrees with daqp's; most come from the kernel."""
    backend, daqp = KernelBackend(certify=False), make_backend("daqp")
    rng = np.random.default_rng(3)
    for _ in range(30):
        problem = _arm_problem(rng, box=0.3)
        s, d = backend.solve(problem), daqp.solve(problem)
        assert s.found and ((s.dq == problem.lower) | (s.dq == problem.upper)).any()
        assert s.backend in ("kernel", "daqp")
        if d.found:
            assert agree(problem, s.dq, d.dq), (s.residuals, d.residuals)
    assert backend.fallbacks <= 3


@pytest.mark.parametrize("harsh", [False, True])
def test_badly_scaled_and_dependent_stacks_agree_with_daqp_or_fall_back(harsh: bool) -> None:
    """Rows 10^±3 and dependent to 1e-7, tight and empty boxes: kernel agrees with daqp or not.

    The C certificate alone (no Python check) never lets through an answer that disagrees
    with certified daqp's.
    """
    backend, daqp = KernelBackend(certify=False), make_backend("daqp")
    rng = np.random.default_rng(20261223 + harsh)
    answered = 0
    for _ in range(60):
        problem = random_stack(rng, max_joints=10, max_levels=4, harsh=harsh)
        s = backend.solve(problem)
        own = [s] if s.backend == "kernel" else []  # a fallback is daqp's answer
        verdict = compare(problem, [daqp.solve(problem), *own])
        assert not verdict.disagree, verdict.why
        answered += bool(own) and s.found
    assert answered >= 15 and backend.fallbacks >= 1


def test_the_c_certificate_accepts_the_optimum_and_rejects_moved_answers() -> None:
    """_hqp.certify: the reference optimum passes; moved along a level's free directions, not.

    The reference with ρ = 1e-14: the certificate measures the unregularised levels, and with
    ρ = 1e-9 the ρ-term moves q̇ by up to sqrt(ρ) of the box along what a level hardly sees.
    """
    rng = np.random.default_rng(4)
    for _ in range(10):
        problem = _arm_problem(rng)
        ref = _reference(problem, rho=1e-14)
        assert _c_certify(problem, ref) == kb.CERTIFIED
        assert certify(problem, ref).ok
        # level 2 moved within level 1's null space: level 1 holds, level 2 is off
        null1 = np.linalg.svd(problem.levels[0].J)[2][3:].T
        moved = ref + 1e-3 * null1 @ rng.normal(size=4)
        assert _c_certify(problem, moved) == kb.UNCERTIFIED
        assert not certify(problem, moved).ok
    box = _arm_problem(rng)
    outside = np.full(7, 11.0)
    assert _c_certify(box, outside) == kb.UNCERTIFIED


def test_what_the_fast_path_cannot_take_goes_to_daqp() -> None:
    """Hard rows C and inequality rows G are daqp's: same answer, counted, named."""
    backend = KernelBackend(certify=False)
    rng = np.random.default_rng(5)
    problem = _arm_problem(rng)
    one, two = np.ones(1), np.ones(2)
    with_rows = problem._replace(C=rng.normal(size=(2, 7)), c_lower=-two, c_upper=two)
    s = backend.solve(with_rows)
    assert s.found and s.backend == "daqp" and backend.fallbacks == 1
    lv = problem.levels[0]._replace(G=rng.normal(size=(1, 7)), g_lower=-one, g_upper=one)
    s = backend.solve(problem._replace(levels=(lv, *problem.levels[1:])))
    assert s.found and s.backend == "daqp" and backend.fallbacks == 2
    assert backend.reasons == {kb.REASONS[kb.DECLINED]: 2}


def test_an_uncertified_answer_goes_to_daqp(monkeypatch: pytest.MonkeyPatch) -> None:
    """A fast-path answer without a certificate is never returned: daqp answers instead."""
    backend = KernelBackend(certify=False)
    problem = _arm_problem(np.random.default_rng(6))
    monkeypatch.setattr(kb, "hqp_solve", lambda *args: kb.UNCERTIFIED)
    s = backend.solve(problem)
    assert s.found and s.backend == "daqp"
    assert backend.fallbacks == 1 and backend.reasons == {"not certified": 1}
    assert np.allclose(s.dq, _reference(problem), atol=1e-6)


def test_certify_true_also_checks_in_python(monkeypatch: pytest.MonkeyPatch) -> None:
    """certify=True: certificate.py rejecting the kernel's answer sends it to daqp."""
    backend = KernelBackend(certify=True)
    problem = _arm_problem(np.random.default_rng(7))
    assert backend.solve(problem).backend == "kernel"

    class No:
        ok = False

    monkeypatch.setattr(kb, "certify", lambda p, x: No())
    monkeypatch.setattr(backend.fallback, "certify", False)
    s = backend.solve(problem)
    assert s.backend == "daqp" and backend.reasons == {"python certificate": 1}


def test_the_failure_contract_holds() -> None:
    """Empty box: INFEASIBLE; nan: NON_FINITE (q̇ = 0, a message); bad shapes raise."""
    backend = KernelBackend(certify=False)
    problem = _arm_problem(np.random.default_rng(8))
    lower = problem.lower.copy()
    lower[2] = 20.0
    s = backend.solve(problem._replace(lower=lower))
    assert s.status is Status.INFEASIBLE and "joint 3" in s.message and not s.dq.any()
    J = problem.levels[1].J.copy()
    J[0, 0] = np.nan
    bad = problem._replace(levels=(problem.levels[0], problem.levels[1]._replace(J=J)))
    s = backend.solve(bad)
    assert s.status is Status.NON_FINITE and s.message and not s.dq.any()
    short = problem._replace(levels=(LevelProblem(np.eye(3), np.zeros(3)),))
    with pytest.raises(SolverError):
        backend.solve(short)
    assert backend.fallbacks == 0


def test_a_controller_on_the_kernel_steps_as_on_daqp() -> None:
    """iiwa14 toward a pose goal: `qp="kernel"` answers the ticks itself, with daqp's q̇."""
    from taskctl.control.controller import Controller
    from taskctl.link.messages import Goal
    from taskctl.model.robot_model import load_robot

    robot, rf = load_robot(ROBOTS / "iiwa14.toml")
    ours = Controller.from_robot_file(rf, robot, qp="kernel")
    ref = Controller.from_robot_file(rf, robot, qp="daqp")
    assert isinstance(ours.solver, KernelBackend) and ours.qp_name == "kernel"
    q = np.array(robot.initial_q, dtype=float)
    goal = Goal(position=np.array([0.45, 0.25, 0.6]), quat_xyzw=np.array([0.0, 1.0, 0.0, 0.0]))
    for _ in range(150):
        a, b = ours.tick(q, goal), ref.tick(q, goal)
        assert a.found and b.found
        assert np.allclose(a.qdot, b.qdot, atol=1e-5 * (1.0 + np.abs(b.qdot).max()))
        q = a.q_next
    assert ours.solver.solves == 150 and ours.solver.fallbacks <= 5


def test_a_level_that_hinges_on_the_regularization_is_not_a_silent_disagreement() -> None:
    """A fuzz find: the kernel agrees with daqp or hands it the problem.

    17 of 20 joints at a bound, a level-1 row 300x the other: the regularised and unregularised
    level 1 differ within its tolerance, which moves level 3 by 8x its own.
    """
    rng = np.random.default_rng(1)
    for i in range(2494):
        problem = random_stack(rng, max_joints=20, harsh=i % 2 == 1)
    assert problem.nv == 20 and [lv.J.shape[0] for lv in problem.levels] == [2, 1, 6]
    s = KernelBackend(certify=False).solve(problem)
    d = make_backend("daqp").solve(problem)
    assert d.found and s.found
    assert s.backend == "daqp" or agree(problem, s.dq, d.dq)
