"""The fused C tick (taskctl/control/_tick.c) on every arm in robots/.

Against Pinocchio, finite differences and the general tick through the solver seam.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from numpy.typing import NDArray

from taskctl.control import _tick
from taskctl.control.collision import build_collision_limit, obstacles_from_list
from taskctl.control.controller import Controller
from taskctl.control.solvers.certificate import certify
from taskctl.control.solvers.problem import StackProblem, StackSolution
from taskctl.link.messages import Goal
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel, load_robot
from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"
ARMS = sorted([*ROBOTS.glob("*.dh"), *ROBOTS.glob("*.toml")])


def _controllers(path: Path, **kw: object) -> tuple[RobotModel, Controller, Controller]:
    robot, rf = load_robot(path)
    assert isinstance(rf, RobotFile)
    fused = Controller(robot, rf.tasks, **kw)  # type: ignore[arg-type]
    general = Controller(robot, rf.tasks, fused=False, **kw)  # type: ignore[arg-type]
    return robot, fused, general


def _plan(controller: Controller) -> FloatArray:
    fused = controller._fused_for(controller.ramp.current)
    assert fused is not None, "the robot file's stack should take the fused tick"
    return fused.plan


@pytest.mark.parametrize("path", ARMS, ids=lambda p: p.name)
def test_kinematics_match_pinocchio_and_finite_differences(path: Path) -> None:
    """The C chain's pose and Jacobian: Pinocchio's to 1e-12, and a central difference."""
    robot, controller, _ = _controllers(path)
    plan, n = _plan(controller), robot.nq
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(7)
    pose, J = np.empty(16), np.empty(6 * n)
    for _ in range(20):
        q = rng.uniform(np.maximum(robot.lower, -3.0), np.minimum(robot.upper, 3.0))
        _tick.kinematics(plan, q, pose, J)
        pin.framesForwardKinematics(model, data, q)
        expected = data.oMf[robot.end_effector_id].homogeneous
        np.testing.assert_allclose(pose.reshape(4, 4), expected, atol=1e-12)
        pin.computeJointJacobians(model, data, q)
        J_pin = pin.getFrameJacobian(
            model, data, robot.end_effector_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        np.testing.assert_allclose(J.reshape(6, n), J_pin, atol=1e-12)
        # the linear rows against a central difference of the C forward kinematics itself
        h, a, b = 1e-6, np.empty(16), np.empty(16)
        for j in range(n):
            e = np.zeros(n)
            e[j] = h
            _tick.kinematics(plan, q + e, a, np.empty(6 * n))
            _tick.kinematics(plan, q - e, b, np.empty(6 * n))
            column = (a.reshape(4, 4)[:3, 3] - b.reshape(4, 4)[:3, 3]) / (2 * h)
            np.testing.assert_allclose(column, J.reshape(6, n)[:3, j], atol=1e-7)


def test_log3_matches_pinocchio_near_zero_and_pi() -> None:
    rng = np.random.default_rng(3)
    out = np.empty(3)
    angles = [0.0, 1e-9, 1e-5, 1e-3, 0.5, 2.0, np.pi - 1e-2, np.pi - 1e-4, np.pi - 1e-7]
    for angle in angles:
        for _ in range(20):
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            R = pin.exp3(angle * axis)
            _tick.log3(np.ascontiguousarray(R).reshape(9), out)
            np.testing.assert_allclose(out, pin.log3(R), atol=1e-8 if angle > 3.0 else 1e-12)
            np.testing.assert_allclose(pin.exp3(out), R, atol=1e-12)


def _goals(robot: RobotModel, rng: np.random.Generator) -> list[Goal]:
    """Reachable full poses, a reachable point, and two out of reach (with and without R)."""
    data = robot.model.createData()
    goals = []
    for _ in range(3):
        q = rng.uniform(robot.lower, robot.upper)
        pin.framesForwardKinematics(robot.model, data, q)
        M = data.oMf[robot.end_effector_id]
        quat = pin.Quaternion(M.rotation).coeffs()
        goals.append(Goal(position=np.array(M.translation), quat_xyzw=np.array(quat)))
    goals.append(Goal(position=np.array(M.translation) * 0.8))
    goals.append(Goal(position=np.array([3.0, 0.5, 0.4])))
    goals.append(Goal(position=np.array([0.2, -3.0, 0.5]), quat_xyzw=np.array([0, 0, 0, 1.0])))
    return goals


@pytest.mark.parametrize("path", ARMS, ids=lambda p: p.name)
def test_fused_tick_is_the_general_tick(path: Path) -> None:
    """From the same q and goal: the same errors and pose, and the same q̇ or another optimum.

    Errors to 1e-9, and a q̇ that is either the general tick's or a certified optimum of the
    very problem the general tick solved: where a level leaves joints free (no posture below)
    or a level is singular, ρ's tie-break is ill-conditioned and 1e-16 differences of the
    kinematics (ours against Pinocchio's) pick another optimum. q_next and flags agree.
    """
    robot, fused, general = _controllers(path)
    problems: list[StackProblem] = []
    solve = general.ramp.solver.solve

    def spy(problem: StackProblem) -> StackSolution:
        problems.append(problem)
        return solve(problem)

    general.ramp.solver.solve = spy  # type: ignore[method-assign]
    q = np.array(robot.initial_q, dtype=float)
    ticks = differ = flags = 0
    for goal in _goals(robot, np.random.default_rng(11)):
        for _ in range(120):
            problems.clear()
            a, b = fused.tick(q, goal), general.tick(q, goal)
            ticks += 1
            assert a.task_errors.keys() == b.task_errors.keys()
            for name, error in b.task_errors.items():
                np.testing.assert_allclose(a.task_errors[name], error, atol=1e-9)
            np.testing.assert_allclose(a.end_effector, b.end_effector, atol=1e-12)
            assert a.position_error == pytest.approx(b.position_error, abs=1e-9)
            assert (a.orientation_error is None) == (b.orientation_error is None)
            assert a.found and b.found
            if not np.allclose(a.qdot, b.qdot, atol=1e-8, rtol=0.0):
                differ += 1
                assert len(problems) == 1
                assert certify(problems[0], a.qdot).ok, (a.qdot, b.qdot)
            q_next = np.clip(q + a.qdot * fused.dt, robot.lower, robot.upper)
            np.testing.assert_allclose(a.q_next, q_next, atol=1e-15)
            flags += (a.active_limits != b.active_limits).any() or a.converged != b.converged
            q = b.q_next
    assert fused.fused_ticks >= 0.95 * ticks  # the rest: ticks the general tick decided
    if fused.stack.levels[-1][0].identity_jacobian:  # a posture last: q̇ is unique
        assert differ <= 0.02 * ticks
    assert flags <= 0.05 * ticks


def test_other_setups_take_the_general_tick() -> None:
    """Options the fused tick does not cover never reach it.

    pinv, weighted, the kernel with the Python certificate; daqp, osqp and the acceleration
    and speed limits do (tests/taskctl/test_fused_levels.py).
    """
    path = ROBOTS / "iiwa14.toml"
    robot, rf = load_robot(path)
    goal = Goal(position=np.array([0.4, 0.1, 0.6]))
    others: tuple[dict[str, Any], ...] = (
        {"solver": "pinv"},
        {"solver": "weighted"},
        {"certify": True},
    )
    for kw in others:
        controller = Controller(robot, rf.tasks, **kw)
        q = np.array(robot.initial_q, dtype=float)
        for _ in range(5):
            q = controller.tick(q, goal).q_next
        assert controller.fused_ticks == 0, kw
    controller = Controller(robot, rf.tasks)
    controller.tick(np.array(robot.initial_q, dtype=float), goal)
    assert controller.fused_ticks == 1


def test_a_joint_beyond_its_range_goes_to_the_general_tick() -> None:
    """An empty box (a joint past its limit) is not the fused tick's to settle."""
    robot, fused, general = _controllers(ROBOTS / "iiwa14.toml")
    q = np.array(robot.initial_q, dtype=float)
    q[1] = robot.upper[1] + 0.05
    goal = Goal(position=np.array([0.4, 0.1, 0.6]))
    a, b = fused.tick(q, goal), general.tick(q, goal)
    assert fused.fused_ticks == 0
    np.testing.assert_array_equal(a.qdot, b.qdot)
    assert a.message == b.message


def test_the_configuration_follows_the_fused_ticks() -> None:
    """`Controller.configuration` is at the latest tick's q even when the C tick did the FK."""
    robot, fused, _ = _controllers(ROBOTS / "panda.toml")
    q = np.array(robot.initial_q, dtype=float)
    goal = Goal(position=np.array([0.3, 0.2, 0.5]))
    for _ in range(3):
        result = fused.tick(q, goal)
        np.testing.assert_array_equal(fused.configuration.q, q)
        np.testing.assert_allclose(
            fused.configuration.end_effector_transform.homogeneous,
            result.end_effector,
            atol=1e-12,
        )
        q = result.q_next
    assert fused.fused_ticks == 3


@pytest.mark.parametrize("arm", ["iiwa14.toml", "panda.toml"])
def test_with_collision_the_fused_tick_runs_only_while_no_pair_is_near(arm: str) -> None:
    """Collision on: ticks with rows (a near pair) are the general tick's, the rest fused.

    A goal behind a sphere on the straight path (test_collision's scenario): the arm meets
    the sphere, so both kinds of ticks occur; each tick agrees with the general tick's.
    """
    robot, rf = load_robot(ROBOTS / arm)
    assert isinstance(rf, RobotFile)
    cfg = Configuration(robot, robot.initial_q)
    start = cfg.end_effector_transform.translation.copy()
    sphere = {
        "name": "wall",
        "shape": "sphere",
        "position": (start + np.array([0.0, 0.0, -0.17])).tolist(),
        "radius": 0.07,
    }
    pair = [
        build_collision_limit(robot, rf, obstacles=obstacles_from_list([sphere])) for _ in range(2)
    ]
    fused = Controller(robot, rf.tasks, collision=pair[0], global_ik=False)
    general = Controller(robot, rf.tasks, collision=pair[1], global_ik=False, fused=False)
    goal = Goal(position=start + np.array([0.0, 0.0, -0.35]))
    q = np.array(robot.initial_q, dtype=float)
    with_rows = 0
    for tick in range(600):
        before = fused.fused_ticks
        a, b = fused.tick(q, goal), general.tick(q, goal)
        assert pair[0].rows_last == pair[1].rows_last
        if pair[1].rows_last:
            with_rows += 1
            assert fused.fused_ticks == before, tick  # rows: never the fused tick
            np.testing.assert_array_equal(a.qdot, b.qdot)
        else:
            np.testing.assert_allclose(a.qdot, b.qdot, atol=1e-8)
        q = b.q_next
    assert with_rows > 20 and fused.fused_ticks > 10, (with_rows, fused.fused_ticks)


@pytest.mark.parametrize("collision", [False, True], ids=["plain", "collision"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_q_is_held_by_the_general_tick(bad: float, collision: bool) -> None:
    """The fused tick, tried first, does not settle a nan or inf q: the tick holds.

    With collision on, the C tick's pair distance comes out nan, which does not settle either.
    """
    robot, rf = load_robot(ROBOTS / "iiwa14.toml")
    assert isinstance(rf, RobotFile)
    limit = build_collision_limit(robot, rf) if collision else None
    fused = Controller(robot, rf.tasks, collision=limit, global_ik=False)
    q = np.array(robot.initial_q, dtype=float)
    goal = Goal(position=np.array([0.4, 0.1, 0.6]))
    fused.tick(q, goal)
    q[2] = bad
    result = fused.tick(q, goal)
    assert not result.found and "non-finite" in result.message
    np.testing.assert_array_equal(result.qdot, np.zeros(robot.nq))
    assert fused.fused_ticks == 1


def test_the_c_entry_points_refuse_arrays_that_do_not_fit() -> None:
    """A short plan, a short q or output, a float32 q: one ValueError naming the argument."""
    robot, controller, _ = _controllers(ROBOTS / "ur5.dh")
    plan, n = _plan(controller), robot.nq
    q, out, active = np.zeros(n), np.empty(3 * n + 25), np.empty(n, dtype=bool)
    assert _tick.step(plan, q, 0.002, False, True, out, active) in (0, 1)
    with pytest.raises(ValueError, match="plan"):
        _tick.step(plan[:40], q, 0.002, False, True, out, active)
    with pytest.raises(ValueError, match="q"):
        _tick.step(plan, q[:-1], 0.002, False, True, out, active)
    with pytest.raises(ValueError, match="out"):
        _tick.step(plan, q, 0.002, False, True, out[:-1], active)
    with pytest.raises(ValueError, match="active"):
        _tick.step(plan, q, 0.002, False, True, out, np.empty(n))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="jacobian"):
        _tick.kinematics(plan, q, np.empty(16), np.empty(6 * n - 1))
    with pytest.raises(ValueError, match="float64"):
        _tick.kinematics(plan, q.astype(np.float32), np.empty(16), np.empty(6 * n))
    assert _tick.step(plan, q, -1.0, False, True, out, active) == 1  # not settled: no dt


def test_run_returns_step_s_numbers_as_views_of_one_new_array() -> None:
    """`_tick.run` (the Controller's entry) gives exactly `step`'s out and active, as views."""
    robot, controller, _ = _controllers(ROBOTS / "iiwa14.toml")
    plan, n = _plan(controller), robot.nq
    rng = np.random.default_rng(7)
    settled_ticks = 0
    for _ in range(20):
        q = rng.uniform(robot.lower, robot.upper)
        out, active = np.empty(3 * n + 25), np.empty(n, dtype=bool)
        code = _tick.step(plan, q, 0.002, False, True, out, active)
        settled = _tick.run(plan, q, 0.002, False, True)
        if code != 0:
            assert settled is None
            continue
        settled_ticks += 1
        assert settled is not None
        qdot, q_next, eta, rho, post, pose, run_active, e_p, e_o, approach = settled
        parts = (qdot, q_next, eta, rho, post, pose.reshape(16))
        np.testing.assert_array_equal(np.concatenate(parts), out[: 3 * n + 22])
        assert [e_p, e_o, approach] == out[3 * n + 22 :].tolist()
        np.testing.assert_array_equal(run_active, active)
        assert pose.shape == (4, 4) and all(p.dtype == np.float64 for p in parts)
        base = qdot.base
        assert base is not None and all(p.base is base for p in (q_next, eta, rho, post, pose))
        again = _tick.run(plan, q, 0.002, False, True)
        assert again is not None and again[0].base is not base  # a new array every call
    assert settled_ticks > 0
    assert _tick.run(plan, np.zeros(n), -1.0, False, True) is None  # not settled: no dt
    with pytest.raises(ValueError, match="q"):
        _tick.run(plan, np.zeros(n - 1), 0.002, False, True)
    with pytest.raises(TypeError, match="run"):
        _tick.run(plan, np.zeros(n), 0.002, False)  # type: ignore[call-arg]
