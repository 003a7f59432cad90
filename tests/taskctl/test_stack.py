"""Stack solvers: strict priority, agreement, limits and singularities."""

from __future__ import annotations

import numpy as np
import pytest
from _arms import iiwa, ur5
from numpy.typing import NDArray

from taskctl.control.limits import JointPositionLimit, VelocityLimit, intersect_bounds
from taskctl.control.stack import (
    HqpSolver,
    LevelProblem,
    PinvSolver,
    StackProblem,
    WeightedSolver,
    make_solver,
    residuals_of,
)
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


@pytest.mark.parametrize("fast_path", [True, False])
def test_strict_priority_keeps_the_higher_level_velocity(
    fast_path: bool, rng: np.random.Generator
) -> None:
    """With conflicting levels, level 1's velocity equals level 1 alone; level 2 gets the rest."""
    robot = ur5()
    q = np.array([0.3, -1.1, 1.3, -1.7, -1.4, 0.5])
    J = Configuration(robot, q).end_effector_jacobian
    lv1 = LevelProblem(J=J[:3].copy(), v=np.array([0.3, -0.1, 0.2]))
    lv2 = LevelProblem(J=np.eye(6), v=rng.normal(size=6), identity=True)  # conflicts with lv1
    lo, up = _box(6)
    solver = HqpSolver(damping=0.0, fast_path=fast_path)
    alone = solver.solve_problem(StackProblem((lv1,), lo, up))
    full = solver.solve_problem(StackProblem((lv1, lv2), lo, up))
    assert alone.found and full.found
    np.testing.assert_allclose(lv1.J @ full.dq, lv1.J @ alone.dq, atol=1e-6)
    np.testing.assert_allclose(lv1.J @ full.dq, lv1.v, atol=1e-6)
    ref = _projected_optimum(lv1.J, lv1.v, lv2.J, lv2.v)
    np.testing.assert_allclose(full.dq, ref, atol=1e-5)
    assert full.residuals[1] == pytest.approx(float(np.linalg.norm(ref - lv2.v)), abs=1e-5)
    assert full.residuals[1] > 1e-2  # the levels really conflict


@pytest.mark.parametrize("fast_path", [True, False])
def test_lower_level_never_raises_a_higher_residual(
    fast_path: bool, rng: np.random.Generator
) -> None:
    """Adding lower levels leaves each higher level's residual as it was, limits active."""
    robot = iiwa()
    solver = HqpSolver(fast_path=fast_path)
    for _ in range(10):
        q = rng.uniform(0.7 * robot.lower, 0.7 * robot.upper)
        levels = _pose_levels(robot, q, rng)
        levels[0] = LevelProblem(J=levels[0].J, v=levels[0].v * 20.0)  # saturates |q̇| <= 0.5
        posture = LevelProblem(J=np.eye(7), v=rng.normal(size=7), identity=True)
        lo, up = _box(7, 0.5)
        stacks = [levels[:1], levels, [*levels, posture]]
        res = [solver.solve_problem(StackProblem(tuple(s), lo, up)).residuals for s in stacks]
        for k in range(1, len(res)):
            for j in range(len(res[k - 1])):
                assert res[k][j] <= res[k - 1][j] + 1e-5


def test_fast_path_active_set_and_osqp_agree(rng: np.random.Generator) -> None:
    """The closed form/active-set path and pure OSQP give the same q̇, with and without limits."""
    robot = iiwa()
    fast, qp = HqpSolver(), HqpSolver(fast_path=False)
    for k in range(20):
        q = rng.uniform(0.7 * robot.lower, 0.7 * robot.upper)
        levels = _pose_levels(robot, q, rng)
        levels.append(LevelProblem(J=np.eye(7), v=rng.normal(size=7) * 0.1, identity=True))
        bound = WIDE if k % 2 == 0 else 0.15
        lo, up = _box(7, bound)
        problem = StackProblem(tuple(levels), lo, up)
        a, b = fast.solve_problem(problem), qp.solve_problem(problem)
        assert a.found and b.found
        if b.message:  # OSQP gave up on a level: the exact path must be lexicographically better
            for ra, rb in zip(a.residuals, b.residuals, strict=True):
                assert ra <= rb + 1e-6
                if ra < rb - 1e-6:
                    break
        else:
            np.testing.assert_allclose(a.dq, b.dq, atol=1e-5)
        assert b.qp_levels == 3 and a.qp_levels <= 3
        if bound == WIDE:  # nothing active: no OSQP; a fresh solver takes the closed form
            assert a.qp_levels == 0
            assert HqpSolver().solve_problem(problem).fast_path == 3


@pytest.mark.parametrize("split", [(3, 3), (6,), (2, 2, 2), (3,)], ids=str)
@pytest.mark.parametrize("posture", [True, False], ids=["posture", "tasks-only"])
def test_kernel_matches_the_closed_form_inside_the_box(
    split: tuple[int, ...], posture: bool, rng: np.random.Generator
) -> None:
    """The C kernel (an active-set QP per level) equals the closed form when nothing is active."""
    solver = HqpSolver()
    for _ in range(10):
        J = rng.normal(size=(6, 7))
        v = rng.normal(size=6)
        levels: list[LevelProblem] = []
        a = 0
        for rows in split:
            levels.append(LevelProblem(J=J[a : a + rows], v=v[a : a + rows]))
            a += rows
        if posture:
            s = float(np.sqrt(0.1))
            levels.append(LevelProblem(J=s * np.eye(7), v=rng.normal(size=7), identity=True))
        problem = StackProblem(tuple(levels), *_box(7))
        ref = solver._closed_form_cholesky(problem)
        assert ref is not None
        solution = solver.solve_problem(problem)
        assert solution.fast_path == len(levels)  # every level: nothing active
        np.testing.assert_allclose(solution.dq, ref[:, -1], atol=1e-9, rtol=1e-9)


def test_three_solvers_agree_without_limits_or_regularization(rng: np.random.Generator) -> None:
    """hqp, weighted (osqp and daqp) and pinv give the same step on a non-singular 6-DOF arm."""
    robot = ur5()
    solvers = [
        HqpSolver(damping=0.0),
        HqpSolver(damping=0.0, fast_path=False),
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
            sol = solver.solve_problem(problem)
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
        sol = solver.solve_problem(StackProblem(tuple(levels), lower, upper))
        assert sol.found
        assert np.all(np.isfinite(sol.dq))
        assert np.all(np.abs(sol.dq) <= robot.velocity_limit + 1e-6)
    # unconstrained, pinv's SVO regularisation alone bounds the step
    wide = StackProblem(tuple(_pose_levels(robot, q, rng)), *_box(6))
    dq = PinvSolver().solve_problem(wide).dq
    assert np.all(np.isfinite(dq)) and float(np.linalg.norm(dq)) < 100.0


def test_joint_outside_its_limits_gets_a_box_pointing_back() -> None:
    """A joint beyond its upper limit gets a non-empty box of negative velocities."""
    robot = ur5()
    q = np.array(robot.initial_q)
    q[2] = robot.upper[2] + 0.5
    cfg = Configuration(robot, q)
    lower, upper = intersect_bounds([JointPositionLimit(robot), VelocityLimit(robot)], cfg, 0.01)
    assert np.all(lower <= upper)
    assert upper[2] < 0.0
    assert lower[2] >= -robot.velocity_limit[2]
    sol = HqpSolver().solve_problem(
        StackProblem(tuple(_pose_levels(robot, q, np.random.default_rng(0))), lower, upper)
    )
    assert sol.found and sol.dq[2] < 0.0


def test_residuals_are_per_level_norms(rng: np.random.Generator) -> None:
    """StackSolution.residuals[k] is ‖J_k q̇ − ẋ*_k‖."""
    robot = iiwa()
    problem = StackProblem(tuple(_pose_levels(robot, robot.initial_q, rng)), *_box(7, 0.2))
    sol = HqpSolver().solve_problem(problem)
    np.testing.assert_allclose(sol.residuals, residuals_of(problem, sol.dq))
    assert sol.solve_time > 0.0


def test_unknown_solver_names_list_the_options() -> None:
    """Unknown solver or QP backend names raise SolverError listing what exists."""
    with pytest.raises(SolverError, match=r"unknown solver 'nope'; solvers: \['hqp'"):
        make_solver("nope")
    with pytest.raises(SolverError, match=r"unknown QP solver 'nope'; installed: \[.*'osqp'"):
        WeightedSolver(qp_solver="nope")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.parametrize("kernel", [True, False])
def test_hqp_holds_on_a_non_finite_level(bad: float, kernel: bool) -> None:
    """A nan/inf target or Jacobian entry: found False, q̇ = 0, whichever hqp path runs."""
    lower, upper = _box(3)
    good = LevelProblem(np.array([[1.0, 0.0, 0.0]]), np.array([0.1]))
    bad_levels = [
        LevelProblem(good.J, np.array([bad])),
        LevelProblem(np.array([[1.0, bad, 0.0]]), good.v),
    ]
    for level in bad_levels:
        solution = HqpSolver(kernel=kernel).solve_problem(
            StackProblem((good, level), lower, upper)
        )
        assert not solution.found
        assert "not finite" in solution.message
        np.testing.assert_array_equal(solution.dq, np.zeros(3))
