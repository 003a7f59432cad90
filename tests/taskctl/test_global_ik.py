"""Global IK (multi-start LM) and the Controller's stall recovery, against a hand-written DH."""

from __future__ import annotations

import math
import time

import numpy as np
import pinocchio as pin
import pytest
from _arms import IIWA_DH, UR5_DH, dh_forward, iiwa, ur5
from numpy.typing import NDArray

from taskctl.control.controller import Controller
from taskctl.control.global_ik import IkSettings, StallRecovery, solve_ik
from taskctl.link.messages import Goal
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel, joint_window
from taskctl.robot.sim import SimulatedRobot
from urdf_gen.robot_file import TaskSpec

FloatArray = NDArray[np.float64]
POSE = (TaskSpec("distance", 1.0), TaskSpec("alignment", 1.0))


def _angle(Ra: FloatArray, Rb: FloatArray) -> float:
    """Rotation angle between two rotation matrices, from the trace (not a matrix log)."""
    return math.acos(float(np.clip((np.trace(Ra.T @ Rb) - 1.0) / 2.0, -1.0, 1.0)))


def _goal(robot: RobotModel, q: FloatArray) -> Goal:
    M = Configuration(robot, q).end_effector_transform
    return Goal(
        position=np.array(M.translation), quat_xyzw=np.array(pin.Quaternion(M.rotation).coeffs())
    )


@pytest.mark.slow  # global IK searches: 10-13 s on a busy machine
def test_solutions_reach_the_pose_by_an_independent_dh_product() -> None:
    """Each found q is in the joint box and its DH-product pose is the goal (1e-6 m, 1e-5 rad)."""
    for robot, dh in ((ur5(), UR5_DH), (iiwa(), IIWA_DH)):
        rng = np.random.default_rng(11)
        lo, hi = joint_window(robot)
        for _ in range(10):
            T = dh_forward(dh, rng.uniform(robot.lower, robot.upper))
            sol = solve_ik(robot, T[:3, 3], T[:3, :3], robot.initial_q)
            assert sol is not None
            assert np.all(sol.q >= lo) and np.all(sol.q <= hi)
            F = dh_forward(dh, sol.q)
            assert np.linalg.norm(F[:3, 3] - T[:3, 3]) < 1e-6
            assert _angle(F[:3, :3], T[:3, :3]) < 1e-5


def test_position_only_and_unreachable_goals() -> None:
    """Without a rotation only the position is solved; a goal 5 m away has no solution."""
    robot = iiwa()
    target = dh_forward(IIWA_DH, robot.initial_q + 0.3)[:3, 3]
    sol = solve_ik(robot, target, None, robot.initial_q)
    assert sol is not None
    assert np.linalg.norm(dh_forward(IIWA_DH, sol.q)[:3, 3] - target) < 1e-6
    far = solve_ik(robot, np.array([5.0, 0.0, 0.0]), None, robot.initial_q, IkSettings(starts=4))
    assert far is None


def test_nearest_solution_to_the_seed_is_chosen() -> None:
    """Seeded at a solution, the search returns that solution (distance 0 beats the others)."""
    robot = ur5()
    q_star = np.array([0.3, -1.0, 1.2, -1.5, -1.2, 0.5])
    T = dh_forward(UR5_DH, q_star)
    sol = solve_ik(robot, T[:3, 3], T[:3, :3], q_star)
    assert sol is not None and sol.starts_tried == 1
    np.testing.assert_allclose(sol.q, q_star, atol=1e-6)


def _closed_loop(c: Controller, goal: Goal, seconds: float) -> tuple[bool, bool]:
    robot = c.robot
    sim = SimulatedRobot(robot, robot.initial_q)
    within = True
    for _ in range(int(seconds / 0.01)):
        r = c.tick(sim.q, goal, 0.01)
        within &= bool(np.all(r.q_next >= robot.lower) and np.all(r.q_next <= robot.upper))
        if r.converged:
            return True, within
        sim.step(r.qdot, 0.01)
    return False, within


def _stalling_goal(robot: RobotModel) -> Goal:
    rng = np.random.default_rng(7)
    goals = [_goal(robot, rng.uniform(robot.lower, robot.upper)) for _ in range(26)]
    return goals[25]


def test_recovery_converges_where_the_local_controller_stalls() -> None:
    """A goal that stalls the purely local stack (seed 7, goal 25) converges with recovery."""
    robot = iiwa()
    goal = _stalling_goal(robot)
    local = Controller(robot, POSE, dt=0.01, global_ik=False)
    stalled, within = _closed_loop(local, goal, 15.0)
    assert not stalled and within  # the precondition: a real local minimum
    full = Controller(robot, POSE, dt=0.01)
    converged, within = _closed_loop(full, goal, 15.0)
    assert converged and within
    assert full.recovery is not None and full.recovery.last_solution is not None


@pytest.mark.slow  # global IK searches: 10-13 s on a busy machine
def test_background_search_recovers_too() -> None:
    """With the search on a worker thread the ticks go on and the goal still converges."""
    robot = iiwa()
    c = Controller(robot, POSE, dt=0.01, ik_in_background=True)
    try:
        deadline = time.monotonic() + 60.0
        converged = False
        sim = SimulatedRobot(robot, robot.initial_q)
        goal = _stalling_goal(robot)
        for _ in range(3000):
            r = c.tick(sim.q, goal, 0.01)
            if r.converged:
                converged = True
                break
            sim.step(r.qdot, 0.01)
            if time.monotonic() > deadline:
                break
            time.sleep(0)  # let the worker thread run
        assert converged
    finally:
        c.close()


@pytest.mark.slow  # global IK searches: 10-13 s on a busy machine
def test_resending_the_same_goal_does_not_restart_the_stall_clock() -> None:
    """The stall timer runs across equal goals and restarts only for a different one."""
    robot = iiwa()
    rec = StallRecovery(robot, stall_time=0.05)
    p, R = np.array([5.0, 0.0, 0.0]), np.eye(3)
    q = robot.initial_q
    for _ in range(10):  # a constant error: no progress; 0.1 s > stall_time
        assert rec.target(q, p.copy(), R.copy(), 1.0, False, 0.01) is None
    assert rec.last_solution is None and rec._tried  # searched once, nothing found
    reachable = Configuration(robot, q + 0.2).end_effector_transform
    rec.target(q, reachable.translation, reachable.rotation, 1.0, False, 0.01)
    assert not rec._tried  # a new goal starts afresh
