"""A task stack change and holds (#17): a hold completes the change; motion resumes from rest.

During a hold (no goal, e-stop, stale state: q̇ = 0, Controller.reset_motion) the arm is at
rest, so there is nothing to blend: the ramp in progress ends and a queued stack becomes
current. When motion resumes, q̇ is the new stack's own from rest, within the acceleration
limit: never the old stack's blend, never a jump.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from taskctl.control.controller import Controller
from taskctl.control.goal import Goal
from taskctl.control.stack_spec import StackSpec, TaskEntry
from taskctl.control.task_stack import build_stack
from taskctl.model.robot_model import RobotModel, load_robot

ROBOTS = Path(__file__).resolve().parents[2] / "robots"
DT = 0.01
ACCELERATION = 20.0
"""|q̈| cap [rad/s²]: a resume from rest moves each joint by at most this times dt."""

OLD = (TaskEntry("distance", 0), TaskEntry("posture", 1))
NEW = (
    TaskEntry("joint_target", 0, joints=("a1",), target=(0.9,), gain=2.0),
    TaskEntry("distance", 1),
    TaskEntry("posture", 2),
)


@pytest.fixture(scope="module")
def iiwa() -> RobotModel:
    return load_robot(ROBOTS / "iiwa14.toml")[0]


def _controller(robot: RobotModel, tasks: tuple[TaskEntry, ...], ramp_s: float) -> Controller:
    rf = load_robot(ROBOTS / "iiwa14.toml")[1]
    c = Controller(robot, rf.tasks, dt=DT, global_ik=False, max_joint_acceleration=ACCELERATION)
    c.set_stack(build_stack(robot, StackSpec(tasks, ramp_s)))
    c.ramp.finish()  # the starting stack in force
    return c


def _goal(robot: RobotModel) -> Goal:
    c = _controller(robot, OLD, 0.0)
    c.configuration.update(robot.initial_q)
    return Goal(c.configuration.end_effector_transform.translation + np.array([0.1, -0.1, 0.0]))


@pytest.mark.parametrize("hold", ["no goal", "reset_motion"])
def test_a_hold_completes_the_ramp_in_progress(iiwa: RobotModel, hold: str) -> None:
    """Held mid-ramp (s = 0.2): after the hold, q̇ is the new stack's alone, from rest.

    "no goal": ticks without a goal; "reset_motion": what serve's e-stop and stale-state holds
    call. Compared with a controller that only ever had the new stack, held the same way.
    """
    goal = _goal(iiwa)
    c = _controller(iiwa, OLD, 0.0)
    q = iiwa.initial_q.copy()
    for _ in range(30):
        q = c.tick(q, goal).q_next
    c.set_stack(build_stack(iiwa, StackSpec(NEW, 0.5)))
    for _ in range(10):
        q = c.tick(q, goal).q_next
    assert c.ramp.outgoing is not None and c.ramp.status()["activation"] == pytest.approx(0.2)
    if hold == "no goal":
        for _ in range(3):
            r = c.tick(q, None)
            assert not r.qdot.any()
    else:
        c.reset_motion()
    status = c.ramp.status()
    assert c.ramp.outgoing is None and status["activation"] == 1.0 and status["outgoing"] is None
    assert [t["kind"] for t in status["tasks"]] == [e.kind for e in NEW]
    reference = _controller(iiwa, NEW, 0.0)
    reference.reset_motion()
    for _ in range(5):
        r, expected = c.tick(q, goal), reference.tick(q, goal)
        np.testing.assert_allclose(r.qdot, expected.qdot, atol=1e-7)
        q = r.q_next
    first = _controller(iiwa, NEW, 0.0)
    first.reset_motion()
    assert np.abs(first.tick(iiwa.initial_q, goal).qdot).max() <= ACCELERATION * DT + 1e-9


def test_a_stack_sent_during_a_hold_is_in_force_when_motion_resumes(iiwa: RobotModel) -> None:
    """Offered while held, and a second one queued behind it: the last is current at s = 1."""
    goal = _goal(iiwa)
    c = _controller(iiwa, OLD, 0.0)
    q = iiwa.initial_q.copy()
    for _ in range(20):
        q = c.tick(q, goal).q_next
    c.tick(q, None)
    c.set_stack(build_stack(iiwa, StackSpec(NEW, 0.5)))
    last = c.set_stack(build_stack(iiwa, StackSpec(OLD[:1], 0.5)))
    assert c.ramp.queued is last
    r = c.tick(q, None)
    assert not r.qdot.any()
    assert c.stack.version == last.version and c.ramp.outgoing is None and c.ramp.queued is None
    reference = _controller(iiwa, OLD[:1], 0.0)
    reference.reset_motion()
    np.testing.assert_allclose(c.tick(q, goal).qdot, reference.tick(q, goal).qdot, atol=1e-7)
