"""Joint-space levels in the damped hierarchy (#17): no chatter under an out-of-reach goal.

A far wrist target below a distance task whose goal is out of reach made iiwa14's joints
alternate at up to ±v_max on every tick (the distance level was damped toward 0, then the
wrist level undid its step in an exact null space that is near-singular at the stretched
elbow). taskctl/control/solvers/joint_levels.py: joint-space levels give the damped level its
prior, and a level driving some joints only is granted its share of that step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from taskctl.control.controller import Controller
from taskctl.control.goal import Goal
from taskctl.control.solvers import make_solver
from taskctl.control.solvers.assemble import damp_levels
from taskctl.control.solvers.joint_levels import joint_prior, joint_rows
from taskctl.control.solvers.problem import LevelProblem, StackProblem
from taskctl.control.stack_spec import StackSpec, TaskEntry
from taskctl.control.task_stack import build_stack
from taskctl.model.robot_model import RobotModel, load_robot
from taskctl.robot.sim import SimulatedRobot

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"
DT = 0.01
SECONDS = 10.0
STILL = 1e-6
"""[rad/s]: below this a sign change is round-off, not motion (as in test_settle.py)."""

WRIST = ("a5", "a6", "a7")
CASES = [  # out-of-reach goal [m] (base frame), wrist target [rad]: each alternated before
    ((-0.352, -1.625, 0.265), (-2.678, 2.091, 0.931)),
    ((-1.068, 0.301, -0.377), (-2.458, 1.445, -0.807)),
    ((-0.874, -0.402, -0.599), (1.093, -0.152, -1.699)),
    ((1.574, -1.246, -0.629), (2.063, -0.414, 0.325)),
]


@pytest.fixture(scope="module")
def iiwa() -> RobotModel:
    return load_robot(ROBOTS / "iiwa14.toml")[0]


def _closed_loop(
    robot: RobotModel, tasks: tuple[TaskEntry, ...], goal: Goal, **kw: float
) -> tuple[FloatArray, Controller, FloatArray]:
    """q̇ of every tick of SECONDS through the simulated robot, the controller, the last q."""
    rf = load_robot(ROBOTS / "iiwa14.toml")[1]
    controller = Controller(robot, rf.tasks, dt=DT, global_ik=False, **kw)  # type: ignore[arg-type]
    controller.set_stack(build_stack(robot, StackSpec(tasks, 0.0)))
    sim = SimulatedRobot(robot, robot.initial_q)
    qdots = []
    for _ in range(round(SECONDS / DT)):
        r = controller.tick(sim.q, goal, DT)
        assert r.found, r.message
        qdots.append(r.qdot)
        sim.step(r.qdot, DT)
    return np.array(qdots), controller, sim.q


def _flips(qdots: FloatArray) -> NDArray[np.int_]:
    """Sign changes of q̇ per joint over the last second (both ticks moving)."""
    last = qdots[-round(1.0 / DT) :]
    moving = np.abs(last) > STILL
    flips: NDArray[np.int_] = (
        (np.sign(last[1:]) != np.sign(last[:-1])) & moving[1:] & moving[:-1]
    ).sum(axis=0)
    return flips


@pytest.mark.parametrize(("goal", "target"), CASES)
def test_a_far_wrist_target_under_an_out_of_reach_goal_settles(
    iiwa: RobotModel, goal: tuple[float, ...], target: tuple[float, ...]
) -> None:
    """q̇ decays without alternating; at rest the wrist error is one the arm cannot reduce.

    Rest: the distance is where the distance task alone comes to rest (to 5 mm; the joint
    level's prior leaks into it by O(λ)), and Nᵀ Sᵀ e_wrist ≈ 0 with N the null space of the
    distance Jacobian on the joints off their limits: no motion that keeps the end effector
    still would bring the wrist nearer its target (the exact hierarchy's rest condition).
    """
    tasks = (TaskEntry("distance", 0), TaskEntry("joint_target", 1, joints=WRIST, target=target))
    qdots, controller, q = _closed_loop(iiwa, tasks, Goal(np.array(goal)))
    flips = _flips(qdots)
    assert np.all(flips <= 1), f"joints {np.nonzero(flips > 1)[0]} alternate: {flips}"
    first, last = np.abs(qdots[:100]).max(), np.abs(qdots[-100:]).max()
    assert last <= 0.02 * first, (first, last)
    _, _, q_alone = _closed_loop(iiwa, (TaskEntry("distance", 0),), Goal(np.array(goal)))
    cfg = controller.configuration
    cfg.update(q_alone)
    rest_alone = float(np.linalg.norm(np.array(goal) - cfg.end_effector_transform.translation))
    cfg.update(q)
    rest = float(np.linalg.norm(np.array(goal) - cfg.end_effector_transform.translation))
    assert rest_alone - 1e-4 <= rest <= rest_alone + 5e-3, (rest, rest_alone)
    assert controller.distance is not None
    J = controller.distance.compute_jacobian(cfg)
    free = (q > iiwa.lower + 1e-3) & (q < iiwa.upper - 1e-3)
    _, s, Vt = np.linalg.svd(J[:, free])
    N = Vt[int(np.sum(s > 1e-9)) :].T  # null space of J on the free joints
    index = [iiwa.joint_names.index(j) for j in WRIST]
    e = np.zeros(iiwa.nq)
    e[index] = np.array(target) - q[index]
    pull = N.T @ e[free]
    assert float(np.linalg.norm(pull)) <= 0.02 * float(np.linalg.norm(e)) + 1e-3, pull


@pytest.mark.parametrize("acceleration", [None, 20.0])
def test_a_far_joint_target_alone_is_reached_without_alternation(
    iiwa: RobotModel, acceleration: float | None
) -> None:
    """Every joint to a far target near its limits, with and without the |q̈| cap: met."""
    target = tuple(float(x) for x in np.where(iiwa.initial_q > 0, iiwa.lower, iiwa.upper) * 0.95)
    tasks = (TaskEntry("joint_target", 0, joints=tuple(iiwa.joint_names), target=target),)
    kw = {} if acceleration is None else {"max_joint_acceleration": acceleration}
    qdots, _, q = _closed_loop(iiwa, tasks, Goal(np.array([0.5, 0.0, 0.5])), **kw)
    assert np.all(_flips(qdots) <= 1), _flips(qdots)
    np.testing.assert_allclose(q, target, atol=1e-3)


def test_joint_rows_and_prior_are_the_per_joint_least_squares() -> None:
    """joint_prior: joint j gets argmin Σ_r (s_r q̇_j − v_r)² of the first level driving it."""
    rng = np.random.default_rng(3)
    n = 6
    cartesian = LevelProblem(rng.normal(size=(3, n)), rng.normal(size=3))
    J1 = np.zeros((3, n))
    J1[0, 4], J1[1, 1], J1[2, 4] = 2.0, -0.5, 0.7  # joint 4 twice, joint 1 once
    first = LevelProblem(J1, rng.normal(size=3))
    posture = LevelProblem(1.5 * np.eye(n), rng.normal(size=n), identity=True)
    levels = [cartesian, first, posture]
    rows = [joint_rows(lv) for lv in levels]
    assert rows[0] is None and rows[1] is not None and rows[2] is not None
    prior = joint_prior(zip(levels, rows, strict=True), n)
    assert prior is not None
    expected = posture.v / 1.5
    for j in (1, 4):
        r = np.nonzero(J1[:, j])[0]
        expected[j] = np.linalg.lstsq(J1[r, j : j + 1], first.v[r], rcond=None)[0][0]
    np.testing.assert_allclose(prior, expected, rtol=1e-12)
    assert joint_prior([(cartesian, None)], n) is None


def test_a_granted_joint_subset_leaves_the_damped_step_unchanged() -> None:
    """β = 1: the hierarchy returns the damped step p + Jᵀ(J Jᵀ + λI)⁻¹(v − J p) itself.

    p: the subset's joint velocity (0 on the other joints). The step is written in closed
    form here (no bound active), the hierarchy is solved by daqp after damp_levels.
    """
    rng = np.random.default_rng(7)
    n, lam = 7, 0.01
    for _ in range(20):
        J = rng.normal(size=(3, n))
        v = rng.normal(size=3)
        S = np.eye(n)[[4, 5, 6]]
        w = rng.normal(size=3) * 0.1 * np.linalg.norm(v) / np.linalg.norm(J[:, 4:])
        problem = StackProblem(
            (LevelProblem(J, v), LevelProblem(S, w)), np.full(n, -50.0), np.full(n, 50.0)
        )
        p = S.T @ w
        assert np.linalg.norm(J @ p) <= np.linalg.norm(v)  # β = 1
        expected = p + J.T @ np.linalg.solve(J @ J.T + lam * np.eye(3), v - J @ p)
        damped, exact = damp_levels(problem, [lam, 0.0])
        assert exact == (True, True)
        solution = make_solver("hqp", qp="daqp", certify=False).solve(damped)
        assert solution.found, solution.message
        np.testing.assert_allclose(solution.dq, expected, atol=1e-7)
