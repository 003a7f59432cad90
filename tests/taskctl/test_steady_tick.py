"""Controller's steady path: a tick toward the last tick's goal in one C call.

`Controller._tick_steady` skips the goal, stack and q checks of the full path while nothing
they depend on changed. The reference is the same controller with the steady path turned off
before every tick (`_steady` unset): every field of every TickResult must be the same bit
for bit, through goal changes by object and by value, a new rest_q, reset_motion, a new task
stack ramping in, the stall recovery's joint-space approach, and q arrays `_tick.result`
cannot read in place.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from _arms import iiwa
from numpy.typing import NDArray
from test_global_ik import POSE, _stalling_goal
from test_tick_result import SERVE, _same

from taskctl.control import _tick
from taskctl.control.controller import Controller
from taskctl.control.controller_setup import _UNSET
from taskctl.control.task_stack import robot_file_stack
from taskctl.control.tick_result import TickResult
from taskctl.errors import TaskDefinitionError
from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel, load_robot
from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def _pair(
    arm: str, qp: str, **options: float
) -> tuple[RobotModel, RobotFile, Controller, Controller]:
    robot, rf = load_robot(ROBOTS / arm)
    assert isinstance(rf, RobotFile)
    steady, full = (Controller(robot, rf.tasks, qp=qp, **options) for _ in range(2))  # type: ignore[arg-type]
    return robot, rf, steady, full


def _reachable(robot: RobotModel, rng: np.random.Generator) -> Goal:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, rng.uniform(robot.lower, robot.upper))
    M = data.oMf[robot.end_effector_id]
    return Goal(position=M.translation.copy(), quat_xyzw=pin.Quaternion(M.rotation).coeffs())


class _Lockstep:
    """Tick both controllers at the same q and goal; the steady one's q_next is the next q."""

    def __init__(self, steady: Controller, full: Controller, q: FloatArray) -> None:
        self.steady, self.full, self.q = steady, full, q
        self.ticks = self.steady_ticks = 0

    def run(self, goal: Goal, ticks: int) -> TickResult:
        """`ticks` ticks in lockstep (at least one); the steady controller's last result."""
        for _ in range(ticks):
            self.steady_ticks += goal is self.steady._steady
            self.full._steady = _UNSET  # the full path every tick
            a, b = self.steady.tick(self.q, goal), self.full.tick(self.q, goal)
            _same(a, b)
            self.q = a.q_next
            self.ticks += 1
        assert self.steady.fused_ticks == self.full.fused_ticks
        return a


SETUPS = [
    ("iiwa14.toml", "kernel", {}),
    ("panda.toml", "daqp", {}),
    ("iiwa14.toml", "kernel", SERVE),
    ("ur5.dh", "daqp", SERVE),
]  # fmt: skip


@pytest.mark.parametrize(("arm", "qp", "limits"), SETUPS)
def test_steady_ticks_are_the_full_ticks(arm: str, qp: str, limits: dict[str, float]) -> None:
    """Bit for bit through every change the steady path must notice (module doc)."""
    robot, rf, steady, full = _pair(arm, qp, **limits)
    rng = np.random.default_rng(3)
    run = _Lockstep(steady, full, np.array(robot.initial_q, dtype=float))
    goal = _reachable(robot, rng)
    run.run(goal, 150)
    assert run.steady_ticks >= 140  # the path under test is taken
    run.run(Goal(position=goal.position, quat_xyzw=goal.quat_xyzw), 20)  # same value, new object
    run.run(goal, 20)
    for controller in (steady, full):  # a new rest_q (PostureTask.set_target), if a posture
        fused = controller._fused
        assert fused is not None
        if fused.posture is not None:
            fused.posture.set_target(np.asarray(robot.initial_q) + 0.1)
    run.run(goal, 20)
    for controller in (steady, full):
        controller.reset_motion()
    run.run(goal, 20)
    for controller in (steady, full):  # a new stack ramps in (the general tick meanwhile)
        controller.set_stack(robot_file_stack(robot, rf.tasks))
    run.run(goal, 200)
    run.run(_reachable(robot, rng), 100)
    assert run.steady_ticks >= 0.75 * run.ticks
    assert steady.fused_ticks >= 0.75 * run.ticks


def test_the_stall_recovery_still_takes_over() -> None:
    """A local minimum (test_global_ik's): the recovery's approach as the full path's.

    Tick for tick, until the goal converges.
    """
    robot = iiwa()
    steady, full = (Controller(robot, POSE, dt=0.01) for _ in range(2))
    run = _Lockstep(steady, full, np.array(robot.initial_q, dtype=float))
    goal = _stalling_goal(robot)
    messages: set[str] = set()
    for _ in range(150):
        last = run.run(goal, 10)
        messages.add(last.message)
        if last.converged:
            break
    assert last.converged and "recovering: joint-space approach" in " ".join(messages)
    assert run.steady_ticks > 50


def test_a_q_the_c_call_cannot_read_goes_the_full_path() -> None:
    """Lists, float32, strided views are copied and ticked; a wrong shape or dt is refused."""
    robot, _, steady, full = _pair("iiwa14.toml", "kernel")
    rng = np.random.default_rng(4)
    goal = _reachable(robot, rng)
    run = _Lockstep(steady, full, np.array(robot.initial_q, dtype=float))
    run.run(goal, 30)
    assert steady._steady is goal
    wide = np.zeros((robot.nq, 2))
    wide[:, 0] = run.q
    for q in (list(run.q), run.q.astype(np.float32), wide[:, 0]):
        full._steady = _UNSET
        _same(steady.tick(q, goal), full.tick(q, goal))  # type: ignore[arg-type]
    for bad in (np.zeros(robot.nq + 1), np.zeros((1, robot.nq))):
        run.run(goal, 2)  # steady again
        with pytest.raises(TaskDefinitionError, match="shape"):
            steady.tick(bad, goal)
    for dt in (-0.002, 0.0, float("nan"), float("inf")):  # C declines: the full path's error
        run.run(goal, 2)
        assert steady._steady is goal
        with pytest.raises(TaskDefinitionError, match="dt must be"):
            steady.tick(run.q, goal, dt)


def test_result_declines_a_q_it_cannot_read_in_place() -> None:
    """`_tick.result` returns None for such a q and updates nothing (watch, seen q)."""
    robot, _, controller, _ = _pair("iiwa14.toml", "kernel", global_ik=False)
    q = np.array(robot.initial_q, dtype=float)
    controller.tick(q, Goal(position=np.array([0.4, 0.1, 0.5])))
    fused, watch = controller._fused, controller._unreachable
    assert fused is not None
    state, seen = watch.state.copy(), fused.seen_q.copy()
    wide = np.zeros((robot.nq, 2))
    wide[:, 0] = q + 0.01
    swapped = (q + 0.01).astype(">f8")
    for bad in (wide[:, 0], (q + 0.01).astype(np.float32), swapped, np.append(q, 0.0), q[None]):
        args = (fused.plan, bad, 0.002, False, False, fused.kinds, watch.state, 1e-4, 1e-3)
        assert _tick.result(*args) is None
        np.testing.assert_array_equal(watch.state, state)
        np.testing.assert_array_equal(fused.seen_q, seen)
    args = (fused.plan, q + 0.01, 0.002, False, False, fused.kinds, watch.state, 1e-4, 1e-3)
    assert _tick.result(*args) is not None
    np.testing.assert_array_equal(fused.seen_q, q + 0.01)
