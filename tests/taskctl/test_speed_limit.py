"""End-effector speed caps: solver rows honoured at every level, priorities kept under them."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import qpsolvers
from _arms import iiwa
from numpy.typing import NDArray

from taskctl.control.controller import Controller
from taskctl.control.limits import EndEffectorSpeedLimit, inequality_rows
from taskctl.control.solvers import (
    QP_BACKENDS,
    LevelProblem,
    StackProblem,
    make_backend,
    residuals_of,
)
from taskctl.control.solvers.pinv import PinvSolver
from taskctl.control.solvers.problem import FEASIBILITY_TOL
from taskctl.control.solvers.weighted import WeightedSolver
from taskctl.errors import TaskDefinitionError
from taskctl.link.messages import Goal
from taskctl.model.configuration import Configuration
from taskctl.robot.sim import SimulatedRobot
from urdf_gen.robot_file import TaskSpec

FloatArray = NDArray[np.float64]
POSE_TASKS = (TaskSpec("distance", 1.0), TaskSpec("alignment", 1.0), TaskSpec("posture", 0.1))
LIN, ANG = 0.05, 0.2
DAMPING = 1e-9


def _far_goal(q: FloatArray) -> Goal:
    robot = iiwa()
    M = Configuration(robot, q).end_effector_transform
    quat = np.array(pin.Quaternion(M.rotation).coeffs())
    return Goal(position=np.array(M.translation), quat_xyzw=quat)


@pytest.mark.parametrize("solver", ["hqp", "weighted", "pinv"])
def test_end_effector_speed_stays_under_the_caps_on_a_far_goal(solver: str) -> None:
    """Chasing a far goal, every component of J_lin q̇ and J_ang q̇ stays within its cap."""
    robot = iiwa()
    c = Controller(
        robot,
        POSE_TASKS,
        solver=solver,
        dt=0.01,
        max_ee_linear_speed=LIN,
        max_ee_angular_speed=ANG,
        global_ik=False,
    )
    goal = _far_goal(np.array([1.2, -0.6, 0.8, 1.0, -0.9, -0.7, 1.1]))
    sim = SimulatedRobot(robot, robot.initial_q)
    peak = np.zeros(2)
    for _ in range(150):
        q = sim.q
        r = c.tick(q, goal)
        assert r.found
        twist = Configuration(robot, q).end_effector_jacobian @ r.qdot
        assert np.all(np.abs(twist[:3]) <= LIN + 1e-6), twist
        assert np.all(np.abs(twist[3:]) <= ANG + 1e-6), twist
        peak = np.maximum(peak, [np.max(np.abs(twist[:3])), np.max(np.abs(twist[3:]))])
        sim.step(r.qdot, 0.01)
    assert peak[0] > 0.99 * LIN  # the cap really binds (the uncapped task asks far more)


def _capped_problem(q: FloatArray, rng: np.random.Generator) -> StackProblem:
    robot = iiwa()
    cfg = Configuration(robot, q)
    J = cfg.end_effector_jacobian
    levels = (
        LevelProblem(J=J[:3].copy(), v=np.array([0.6, -0.4, 0.3])),  # far above the cap
        LevelProblem(J=J[3:].copy(), v=rng.normal(size=3)),
        LevelProblem(J=np.eye(7), v=rng.normal(size=7) * 0.3, identity=True),
    )
    rows = inequality_rows(
        [EndEffectorSpeedLimit(robot, max_linear=LIN, max_angular=ANG)], cfg, 0.01
    )
    assert rows is not None and rows.C.shape == (6, 7)
    vmax = np.full(7, 1.0)
    return StackProblem(levels, -vmax, vmax, rows.C, rows.lower, rows.upper)


def _reference_hierarchy(problem: StackProblem) -> FloatArray:
    """Strict priorities solved independently: one daqp QP per level through qpsolvers."""
    assert problem.C is not None and problem.c_lower is not None and problem.c_upper is not None
    G = np.vstack([problem.C, -problem.C])
    h = np.concatenate([problem.c_upper, -problem.c_lower])
    A: FloatArray | None = None
    b: FloatArray | None = None
    x = np.zeros(problem.nv)
    for lv in problem.levels:
        P = lv.J.T @ lv.J + DAMPING * np.eye(problem.nv)
        sol = qpsolvers.solve_qp(
            P, -(lv.J.T @ lv.v), G, h, A, b, problem.lower, problem.upper, solver="daqp"
        )
        assert sol is not None
        x = np.asarray(sol)
        A = lv.J if A is None else np.vstack([A, lv.J])
        b = A @ x
    return x


@pytest.mark.parametrize("qp", QP_BACKENDS)
def test_priorities_hold_under_the_caps(qp: str, rng: np.random.Generator) -> None:
    """Capped: level 1's J q̇ equals level 1 alone under the cap, and each level the reference."""
    robot = iiwa()
    backend = make_backend(qp)
    for _ in range(10):
        q = rng.uniform(0.6 * robot.lower, 0.6 * robot.upper)
        problem = _capped_problem(q, rng)
        assert problem.C is not None
        alone = backend.solve(problem._replace(levels=problem.levels[:1]))
        full = backend.solve(problem)
        assert alone.found and full.found
        J1 = problem.levels[0].J
        # the cap binds: level 1 alone cannot reach its target
        assert float(np.linalg.norm(J1 @ alone.dq - problem.levels[0].v)) > 0.1
        np.testing.assert_allclose(J1 @ full.dq, J1 @ alone.dq, atol=1e-6)
        ref = _reference_hierarchy(problem)
        np.testing.assert_allclose(J1 @ full.dq, J1 @ ref, atol=1e-5)
        np.testing.assert_allclose(
            full.residuals, residuals_of(problem, ref), rtol=1e-4, atol=1e-6
        )
        c = problem.C @ full.dq
        tol = FEASIBILITY_TOL  # the seam's feasibility tolerance (OSQP meets it, not 1e-9)
        assert np.all(c <= problem.c_upper + tol) and np.all(c >= problem.c_lower - tol)  # type: ignore[operator]


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(11)


def test_weighted_and_pinv_respect_the_rows(rng: np.random.Generator) -> None:
    """Weighted keeps the rows as constraints; pinv scales q̇ uniformly to meet them."""
    robot = iiwa()
    q = rng.uniform(0.6 * robot.lower, 0.6 * robot.upper)
    problem = _capped_problem(q, rng)
    assert problem.C is not None
    for solver in (WeightedSolver(qp_solver="daqp"), WeightedSolver(qp_solver="osqp")):
        dq = solver.solve(problem).dq
        c = problem.C @ dq
        assert np.all(np.abs(c[:3]) <= LIN + 1e-6) and np.all(np.abs(c[3:]) <= ANG + 1e-6)
    uncapped = PinvSolver().solve(problem._replace(C=None, c_lower=None, c_upper=None))
    capped = PinvSolver().solve(problem)
    c = problem.C @ capped.dq
    assert np.all(np.abs(c[:3]) <= LIN + 1e-9) and np.all(np.abs(c[3:]) <= ANG + 1e-9)
    scale = float(capped.dq @ uncapped.dq) / float(uncapped.dq @ uncapped.dq)
    assert 0.0 < scale < 1.0
    np.testing.assert_allclose(capped.dq, scale * uncapped.dq, atol=1e-12)


@pytest.mark.parametrize(
    ("linear", "angular", "match"),
    [
        (None, None, "give max_linear"),
        (0.0, None, r"max_linear \[m/s\] must be a positive number or None, got 0.0"),
        (None, float("nan"), r"max_angular \[rad/s\] must be a positive number"),
    ],
)
def test_bad_caps_are_rejected(linear: float | None, angular: float | None, match: str) -> None:
    """Caps must be positive and finite, and at least one given."""
    with pytest.raises(TaskDefinitionError, match=match):
        EndEffectorSpeedLimit(iiwa(), max_linear=linear, max_angular=angular)


def test_linear_cap_alone_gives_three_rows() -> None:
    """Only the linear cap: 3 rows, the Jacobian's linear rows, bounds ±cap."""
    robot = iiwa()
    cfg = Configuration(robot, robot.initial_q)
    rows = EndEffectorSpeedLimit(robot, max_linear=0.2).compute_rows(cfg, 0.01)
    np.testing.assert_array_equal(rows.C, cfg.end_effector_jacobian[:3])
    np.testing.assert_array_equal(rows.upper, np.full(3, 0.2))
    np.testing.assert_array_equal(rows.lower, np.full(3, -0.2))
