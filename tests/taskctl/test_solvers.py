"""The solver seam: strict priority, agreement, limits, rows, singularities, failure contract."""

from __future__ import annotations

import numpy as np
import pytest
from _arms import iiwa, ur5
from numpy.typing import NDArray

from taskctl.control.limits import JointPositionLimit, VelocityLimit, intersect_bounds
from taskctl.control.solvers import (
    QP_BACKENDS,
    LevelProblem,
    StackProblem,
    Status,
    make_backend,
    make_solver,
    residuals_of,
)
from taskctl.control.solvers.daqp_backend import equalize_rows
from taskctl.control.solvers.pinv import PinvSolver
from taskctl.control.solvers.problem import agree
from taskctl.control.solvers.weighted import WeightedSolver
from taskctl.errors import SolverError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel

FloatArray = NDArray[np.float64]
WIDE = 1e6


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


def _pose_levels(robot: RobotModel, q: FloatArray, rng: np.random.Generator) -> list[LevelProblem]:
    cfg = Configuration(robot, q)
    J = cfg.end_effector_jacobian
    return [
        LevelProblem(J=J[:3].copy(), v=rng.normal(size=3) * 0.2),
        LevelProblem(J=J[3:].copy(), v=rng.normal(size=3) * 0.2),
    ]


def _box(n: int, bound: float = WIDE) -> tuple[FloatArray, FloatArray]:
    return np.full(n, -bound), np.full(n, bound)


def _projected_optimum(
    J1: FloatArray, v1: FloatArray, J2: FloatArray, v2: FloatArray
) -> FloatArray:
    """Textbook strict two-level solution: pinv for level 1, level 2 in null(J1) by lstsq."""
    x1 = np.linalg.lstsq(J1, v1, rcond=None)[0]
    _, s, Vt = np.linalg.svd(J1)
    Z = Vt[int(np.sum(s > 1e-10)) :].T
    z = np.linalg.lstsq(J2 @ Z, v2 - J2 @ x1, rcond=None)[0]
    return np.asarray(x1 + Z @ z)


@pytest.mark.parametrize("qp", QP_BACKENDS)
def test_strict_priority_keeps_the_higher_level_velocity(
    qp: str, rng: np.random.Generator
) -> None:
    """With conflicting levels, level 1's velocity equals level 1 alone; level 2 gets the rest."""
    robot = ur5()
    q = np.array([0.3, -1.1, 1.3, -1.7, -1.4, 0.5])
    J = Configuration(robot, q).end_effector_jacobian
    lv1 = LevelProblem(J=J[:3].copy(), v=np.array([0.3, -0.1, 0.2]))
    lv2 = LevelProblem(J=np.eye(6), v=rng.normal(size=6), identity=True)  # conflicts with lv1
    lo, up = _box(6)
    backend = make_backend(qp)
    alone = backend.solve(StackProblem((lv1,), lo, up))
    full = backend.solve(StackProblem((lv1, lv2), lo, up))
    assert alone.found and full.found
    np.testing.assert_allclose(lv1.J @ full.dq, lv1.J @ alone.dq, atol=1e-6)
    np.testing.assert_allclose(lv1.J @ full.dq, lv1.v, atol=1e-6)
    ref = _projected_optimum(lv1.J, lv1.v, lv2.J, lv2.v)
    np.testing.assert_allclose(full.dq, ref, atol=1e-5)
    assert full.residuals[1] == pytest.approx(float(np.linalg.norm(ref - lv2.v)), abs=1e-5)
    assert full.residuals[1] > 1e-2  # the levels really conflict


@pytest.mark.parametrize("qp", QP_BACKENDS)
def test_lower_level_never_raises_a_higher_residual(qp: str, rng: np.random.Generator) -> None:
    """Adding lower levels leaves each higher level's residual as it was, limits active."""
    robot = iiwa()
    backend = make_backend(qp)
    for _ in range(10):
        q = rng.uniform(0.7 * robot.lower, 0.7 * robot.upper)
        levels = _pose_levels(robot, q, rng)
        levels[0] = LevelProblem(J=levels[0].J, v=levels[0].v * 20.0)  # saturates |q̇| <= 0.5
        posture = LevelProblem(J=np.eye(7), v=rng.normal(size=7), identity=True)
        lo, up = _box(7, 0.5)
        stacks = [levels[:1], levels, [*levels, posture]]
        res = [backend.solve(StackProblem(tuple(s), lo, up)).residuals for s in stacks]
        for k in range(1, len(res)):
            for j in range(len(res[k - 1])):
                assert res[k][j] <= res[k - 1][j] * (1 + 1e-6) + 1e-6


def test_backends_agree_with_and_without_limits(rng: np.random.Generator) -> None:
    """Every QP backend gives the same per-level residuals, box wide or active."""
    robot = iiwa()
    backends = [make_backend(qp) for qp in QP_BACKENDS]
    for k in range(20):
        q = rng.uniform(0.7 * robot.lower, 0.7 * robot.upper)
        levels = _pose_levels(robot, q, rng)
        levels.append(LevelProblem(J=np.eye(7), v=rng.normal(size=7) * 0.1, identity=True))
        problem = StackProblem(tuple(levels), *_box(7, WIDE if k % 2 == 0 else 0.15))
        solutions = [b.solve(problem) for b in backends]
        assert all(s.found for s in solutions)
        for s in solutions[1:]:
            assert agree(problem, s.dq, solutions[0].dq), (s.residuals, solutions[0].residuals)


def test_three_solvers_agree_without_limits(rng: np.random.Generator) -> None:
    """Hqp (every backend), weighted (osqp and daqp) and pinv agree on a square, regular stack."""
    robot = ur5()
    solvers = [make_backend(qp) for qp in QP_BACKENDS] + [
        WeightedSolver(damping=0.0, qp_solver="osqp"),
        WeightedSolver(damping=0.0, qp_solver="daqp"),
        PinvSolver(svo_threshold=0.0, svo_damping=0.0),
    ]
    for _ in range(5):
        q = np.array([0.3, -1.1, 1.3, -1.7, -1.4, 0.5]) + rng.uniform(-0.2, 0.2, size=6)
        problem = StackProblem(tuple(_pose_levels(robot, q, rng)), *_box(6))
        ref = np.linalg.solve(
            np.vstack([lv.J for lv in problem.levels]),
            np.concatenate([lv.v for lv in problem.levels]),
        )
        for solver in solvers:
            sol = solver.solve(problem)
            assert sol.found, solver
            np.testing.assert_allclose(sol.dq, ref, atol=1e-5, err_msg=repr(solver))


@pytest.mark.parametrize(
    "q",
    [
        np.zeros(6),  # stretched arm (shoulder/elbow singular)
        np.array([0.3, -1.1, 1.3, -1.7, 0.0, 0.5]),  # wrist axes 4 and 6 aligned
    ],
    ids=["stretched", "wrist"],
)
@pytest.mark.parametrize("name", ["hqp", "weighted", "pinv"])
def test_singular_configurations_give_finite_bounded_steps(
    name: str, q: FloatArray, rng: np.random.Generator
) -> None:
    """At singular configurations every solver returns finite q̇ inside the velocity limits."""
    robot = ur5()
    cfg = Configuration(robot, q)
    s = np.linalg.svd(cfg.end_effector_jacobian, compute_uv=False)
    assert s[-1] < 1e-9  # really singular
    solver = make_solver(name)
    limits = [JointPositionLimit(robot), VelocityLimit(robot)]
    lower, upper = intersect_bounds(limits, cfg, 0.01)
    for _ in range(5):
        levels = _pose_levels(robot, q, rng)
        sol = solver.solve(StackProblem(tuple(levels), lower, upper))
        assert sol.found
        assert np.all(np.isfinite(sol.dq))
        assert np.all(np.abs(sol.dq) <= robot.velocity_limit + 1e-6)
    # unconstrained, pinv's SVO regularisation alone bounds the step
    wide = StackProblem(tuple(_pose_levels(robot, q, rng)), *_box(6))
    dq = PinvSolver().solve(wide).dq
    assert np.all(np.isfinite(dq)) and float(np.linalg.norm(dq)) < 100.0


@pytest.mark.parametrize("qp", QP_BACKENDS)
def test_joint_outside_its_limits_gets_a_box_pointing_back(qp: str) -> None:
    """A joint beyond its upper limit gets a non-empty box of negative velocities."""
    robot = ur5()
    q = np.array(robot.initial_q)
    q[2] = robot.upper[2] + 0.5
    cfg = Configuration(robot, q)
    lower, upper = intersect_bounds([JointPositionLimit(robot), VelocityLimit(robot)], cfg, 0.01)
    assert np.all(lower <= upper)
    assert upper[2] < 0.0
    assert lower[2] >= -robot.velocity_limit[2]
    sol = make_backend(qp).solve(
        StackProblem(tuple(_pose_levels(robot, q, np.random.default_rng(0))), lower, upper)
    )
    assert sol.found and sol.dq[2] < 0.0


def test_residuals_are_per_level_norms(rng: np.random.Generator) -> None:
    """StackSolution.residuals[k] is ‖J_k q̇ − ẋ*_k‖, written out by hand."""
    robot = iiwa()
    problem = StackProblem(tuple(_pose_levels(robot, robot.initial_q, rng)), *_box(7, 0.2))
    sol = make_backend("daqp").solve(problem)
    by_hand = [float(np.sqrt(np.sum((lv.J @ sol.dq - lv.v) ** 2))) for lv in problem.levels]
    # the C residual sums in its own order: equal to round-off (ulp·‖J‖‖q̇‖)
    np.testing.assert_allclose(sol.residuals, by_hand, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(residuals_of(problem, sol.dq), by_hand, rtol=1e-12, atol=1e-14)
    assert sol.solve_time > 0.0 and sol.backend == "daqp"


def test_unknown_names_list_the_options() -> None:
    """Unknown solver, QP backend or qpsolvers names raise SolverError listing what exists."""
    with pytest.raises(SolverError, match=r"unknown solver 'nope'; solvers: \['hqp'"):
        make_solver("nope")
    listed = r"unknown QP backend 'nope'; backends: kernel, daqp, osqp$"
    with pytest.raises(SolverError, match=listed):
        make_backend("nope")
    with pytest.raises(SolverError, match=r"unknown QP solver 'nope'; installed: \[.*'osqp'"):
        WeightedSolver(qp_solver="nope")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.parametrize("name", [*QP_BACKENDS, "weighted", "pinv"])
def test_every_solver_holds_on_a_non_finite_level(bad: float, name: str) -> None:
    """A nan/inf target or Jacobian entry: NON_FINITE, q̇ = 0, whichever solver runs."""
    lower, upper = _box(3)
    good = LevelProblem(np.array([[1.0, 0.0, 0.0]]), np.array([0.1]))
    bad_levels = [
        LevelProblem(good.J, np.array([bad])),
        LevelProblem(np.array([[1.0, bad, 0.0]]), good.v),
    ]
    solver = make_backend(name) if name in QP_BACKENDS else make_solver(name)
    for level in bad_levels:
        solution = solver.solve(StackProblem((good, level), lower, upper))
        assert solution.status is Status.NON_FINITE and not solution.found
        assert "not finite" in solution.message
        np.testing.assert_array_equal(solution.dq, np.zeros(3))


@pytest.mark.parametrize("name", [*QP_BACKENDS, "weighted", "pinv"])
def test_an_empty_box_or_infeasible_rows_are_infeasible(name: str) -> None:
    """Lower > upper, or rows the box cannot meet: INFEASIBLE and q̇ = 0 from every solver."""
    solver = make_backend(name) if name in QP_BACKENDS else make_solver(name)
    level = LevelProblem(np.eye(2), np.array([0.3, 0.1]), identity=True)
    empty = StackProblem((level,), np.array([0.0, 1.0]), np.array([1.0, 0.5]))
    assert solver.solve(empty).status is Status.INFEASIBLE
    C = np.array([[1.0, 1.0]])
    rows = StackProblem(
        (level,), -np.ones(2), np.ones(2), C, np.array([3.0]), np.array([4.0])
    )  # x1 + x2 >= 3 inside |x| <= 1
    solution = solver.solve(rows)
    assert solution.status is Status.INFEASIBLE, solution
    np.testing.assert_array_equal(solution.dq, np.zeros(2))


@pytest.mark.parametrize("qp", QP_BACKENDS)
def test_hard_rows_bind_every_level(qp: str) -> None:
    """A hard row c_lower <= C q̇ <= c_upper holds, and the level meets what is left."""
    level = LevelProblem(np.eye(2), np.array([1.0, 1.0]), identity=True)
    C = np.array([[1.0, 1.0]])
    problem = StackProblem(
        (level,), -np.full(2, 5.0), np.full(2, 5.0), C, np.array([-np.inf]), np.array([1.0])
    )
    sol = make_backend(qp).solve(problem)
    assert sol.found
    np.testing.assert_allclose(sol.dq, [0.5, 0.5], atol=1e-6)  # the projection onto x1+x2 <= 1


@pytest.mark.parametrize("qp", ["daqp", "osqp"])
def test_level_rows_are_soft_at_their_level_and_hard_below(qp: str) -> None:
    """Rows of level 1 are met as far as they can be, then held against level 2's wish.

    Level 1: x1 >= 2 inside |x| <= 1 (violation minimised: x1 = 1). Level 2 wants x = (-1, 0.3):
    it may not lower x1 (level 1's achieved side), so x = (1, 0.3).
    """
    level1 = LevelProblem(
        np.zeros((0, 2)), np.zeros(0), G=np.array([[1.0, 0.0]]),
        g_lower=np.array([2.0]), g_upper=np.array([np.inf]),
    )  # fmt: skip
    level2 = LevelProblem(np.eye(2), np.array([-1.0, 0.3]), identity=True)
    sol = make_backend(qp).solve(StackProblem((level1, level2), -np.ones(2), np.ones(2)))
    assert sol.found, sol
    np.testing.assert_allclose(sol.dq, [1.0, 0.3], atol=1e-6)


def test_equalize_rows_keeps_the_least_squares_and_equalizes_the_norms(
    rng: np.random.Generator,
) -> None:
    """T J has rows of one norm and ‖T(J x − v)‖ = ‖J x − v‖ at random x (T orthogonal)."""
    for m, n in [(2, 3), (3, 7), (6, 7), (12, 20)]:
        J = rng.normal(size=(m, n)) * np.logspace(-3, 3, m)[:, None]
        v = rng.normal(size=m)
        A, b = equalize_rows(J, v)
        norms = np.sum(A * A, axis=1)
        np.testing.assert_allclose(norms, np.full(m, norms.mean()), rtol=1e-9)
        for _ in range(3):
            x = rng.normal(size=n)
            assert np.linalg.norm(A @ x - b) == pytest.approx(np.linalg.norm(J @ x - v), rel=1e-9)
