"""Controller: the tick contract, limits at every tick, and convergence on robots/."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from _arms import iiwa, zrobot
from numpy.typing import NDArray

from taskctl.control.controller import Controller
from taskctl.control.solvers import StackProblem, StackSolution
from taskctl.link.messages import Goal
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel, load_robot
from taskctl.robot.sim import SimulatedRobot
from urdf_gen.robot_file import TaskSpec

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"
POSE_TASKS = (TaskSpec("distance", 1.0), TaskSpec("alignment", 1.0), TaskSpec("posture", 0.1))


def _goal_at(robot: RobotModel, q: FloatArray, orientation: bool = True) -> Goal:
    M = Configuration(robot, q).end_effector_transform
    quat = np.array(pin.Quaternion(M.rotation).coeffs()) if orientation else None
    return Goal(position=np.array(M.translation), quat_xyzw=quat)


def _run(
    controller: Controller, goal: Goal, q0: FloatArray, dt: float, seconds: float
) -> tuple[bool, FloatArray, bool, float]:
    """Closed loop through SimulatedRobot; returns (converged, q, within limits, last error)."""
    robot = controller.robot
    sim = SimulatedRobot(robot, q0)
    within = True
    for _ in range(int(seconds / dt)):
        q = sim.q
        within &= bool(np.all(q >= robot.lower) and np.all(q <= robot.upper))
        r = controller.tick(q, goal, dt)
        within &= bool(np.all(r.q_next >= robot.lower) and np.all(r.q_next <= robot.upper))
        if r.converged:
            return True, q, within, r.position_error
        sim.step(r.qdot, dt)
    return False, sim.q, within, r.position_error


def test_tick_result_fields_and_task_names() -> None:
    """A tick reports errors by task name, q_next = q + q̇·dt, and a 4×4 end-effector pose."""
    robot = iiwa()
    c = Controller(robot, POSE_TASKS, dt=0.01)
    q = robot.initial_q
    goal = _goal_at(robot, q + 0.1)
    r = c.tick(q, goal)
    assert set(r.task_errors) == {"distance", "alignment", "posture"}
    np.testing.assert_allclose(r.q_next, q + r.qdot * 0.01)
    assert r.end_effector.shape == (4, 4)
    assert r.orientation_error == pytest.approx(float(np.linalg.norm(r.task_errors["alignment"])))
    assert r.position_error == pytest.approx(float(np.linalg.norm(r.task_errors["distance"])))
    assert r.found and not r.converged and c.has_alignment and c.solver_name == "hqp"


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_step_from_the_solver_is_never_commanded(
    bad: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A solver that returns nan/inf in q̇ (a fault injected here): the tick holds at q.

    The general tick's guard (the fused C tick never returns a non-finite q̇: _hqp.c's solve
    reports it as a breakdown and the general tick decides).
    """
    robot = iiwa()
    c = Controller(robot, POSE_TASKS, dt=0.01, fused=False)
    q = robot.initial_q
    goal = _goal_at(robot, q + 0.1)
    real = c.solver.solve

    def faulty(problem: StackProblem) -> StackSolution:
        solution = real(problem)
        solution.dq = solution.dq.copy()
        solution.dq[3] = bad
        return solution

    monkeypatch.setattr(c.solver, "solve", faulty)
    r = c.tick(q, goal)
    assert not r.found and "non-finite" in r.message
    np.testing.assert_array_equal(r.qdot, np.zeros(7))
    np.testing.assert_array_equal(r.q_next, q)


def test_no_goal_holds_and_goal_without_orientation_skips_alignment() -> None:
    """Goal None → q̇ = 0; a goal without quat_xyzw has no orientation error or alignment."""
    robot = iiwa()
    c = Controller(robot, POSE_TASKS)
    hold = c.tick(robot.initial_q, None)
    np.testing.assert_array_equal(hold.qdot, np.zeros(7))
    assert not hold.converged and hold.orientation_error is None
    r = c.tick(robot.initial_q, _goal_at(robot, robot.initial_q + 0.2, orientation=False))
    assert r.orientation_error is None and "alignment" not in r.task_errors
    assert np.any(r.qdot != 0.0)


def test_goal_at_the_current_pose_is_converged() -> None:
    """At the goal pose the first tick says converged and q̇ is ~0."""
    robot = iiwa()
    c = Controller(robot, POSE_TASKS[:2])
    r = c.tick(robot.initial_q, _goal_at(robot, robot.initial_q))
    assert r.converged
    assert float(np.max(np.abs(r.qdot))) < 1e-9


@pytest.mark.slow  # closed-loop runs: 6-50 s on a busy machine
@pytest.mark.parametrize("solver", ["hqp", "weighted", "pinv"])
def test_position_only_goals_converge_on_the_3dof_seed_robot(solver: str) -> None:
    """Reachable position goals (FK of random in-limit q) converge for the 3-DOF seed robot."""
    robot, rf = load_robot(ROBOTS / "zrobot.dh")
    c = Controller.from_robot_file(rf, robot, solver=solver, dt=0.01)
    assert not c.has_alignment
    rng = np.random.default_rng(3)
    results = []
    for _ in range(10):
        goal = _goal_at(robot, rng.uniform(robot.lower, robot.upper), orientation=False)
        ok, _, within, _ = _run(c, goal, robot.initial_q, 0.01, 30.0)
        assert within
        results.append(ok)
    assert sum(results) >= 9


@pytest.mark.slow  # closed-loop runs: 6-50 s on a busy machine
@pytest.mark.parametrize("solver", ["hqp", "weighted", "pinv"])
def test_unreachable_goal_ends_bounded_inside_limits(solver: str) -> None:
    """A goal 5 m away ends finite, inside the limits at every tick, and not converged."""
    robot = iiwa()
    c = Controller(robot, POSE_TASKS, solver=solver, dt=0.01)
    goal = Goal(position=np.array([5.0, 0.0, 0.5]), quat_xyzw=np.array([0.0, 0.0, 0.0, 1.0]))
    ok, q, within, err = _run(c, goal, robot.initial_q, 0.01, 5.0)
    assert not ok and within
    assert np.all(np.isfinite(q)) and np.isfinite(err) and err > 3.0


@pytest.mark.slow  # closed-loop runs: 6-50 s on a busy machine
@pytest.mark.parametrize("solver", ["hqp", "weighted", "pinv"])
def test_goal_through_a_joint_limit_never_leaves_the_limits(solver: str) -> None:
    """A goal whose straight path pulls joints through their limits keeps q in range."""
    robot = zrobot()
    c = Controller(robot, (TaskSpec("distance", 5.0),), solver=solver, dt=0.01)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q0 = rng.uniform(0.9 * robot.lower, 0.9 * robot.upper)
        goal = _goal_at(robot, -q0, orientation=False)  # mirror configuration: crosses limits
        _, _, within, _ = _run(c, goal, q0, 0.01, 3.0)
        assert within


def test_joint_starting_outside_its_limits_is_driven_back() -> None:
    """A q beyond an upper limit yields q̇ pointing inside and q_next within the limits."""
    robot = iiwa()
    c = Controller(robot, POSE_TASKS, dt=0.01)
    q = robot.initial_q.copy()
    q[1] = robot.upper[1] + 0.3
    r = c.tick(q, _goal_at(robot, robot.initial_q))
    assert r.found and r.qdot[1] < 0.0 and r.active_limits[1]
    assert np.all(r.q_next <= robot.upper) and np.all(r.q_next >= robot.lower)


def _arm_files() -> list[Path]:
    files = sorted([*ROBOTS.glob("*.dh"), *ROBOTS.glob("*.toml")])
    return [f for f in files if load_robot(f)[0].nq in (6, 7)]


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("path", _arm_files(), ids=lambda p: p.name)
def test_random_reachable_pose_goals_converge(path: Path) -> None:
    """>= 99% of 200 reachable full-pose goals converge from the initial q within 30 s.

    The issue's bar is 90% (the performance issue's 99%); with the stall recovery (global IK)
    all 200 converged on every arm when measured.
    """
    robot, rf = load_robot(path)
    c = Controller.from_robot_file(rf, robot, dt=0.01)
    assert c.has_alignment
    rng = np.random.default_rng(2026)
    goals = [_goal_at(robot, rng.uniform(robot.lower, robot.upper)) for _ in range(200)]
    converged = 0
    for goal in goals:
        ok, _, within, _ = _run(c, goal, robot.initial_q, 0.01, 30.0)
        assert within
        converged += ok
    assert converged >= 198, f"{path.name}: {converged}/200 converged"


def test_q_of_any_layout_or_type_gives_the_same_tick() -> None:
    """A strided view, a list, float32 or read-only q: the tick of the contiguous float64 q."""
    robot = iiwa()
    q = np.array(robot.initial_q, dtype=float) + 0.05
    goal = _goal_at(robot, q + 0.1)
    wide = np.zeros(2 * robot.nq)
    wide[::2] = q
    frozen = q.copy()
    frozen.setflags(write=False)
    reference = Controller(robot, POSE_TASKS, dt=0.01).tick(q.copy(), goal)
    for given in (wide[::2], q.tolist(), frozen, q[::-1][::-1]):
        r = Controller(robot, POSE_TASKS, dt=0.01).tick(given, goal)
        assert r.found
        np.testing.assert_array_equal(r.qdot, reference.qdot)
        np.testing.assert_array_equal(r.q_next, reference.q_next)
    r = Controller(robot, POSE_TASKS, dt=0.01).tick(q.astype(np.float32), goal)
    np.testing.assert_allclose(r.qdot, reference.qdot, atol=1e-5)
