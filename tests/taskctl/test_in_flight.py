"""serve's commands in flight (taskctl/serve/in_flight.py): q predicted over what a state lags."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from numpy.typing import NDArray

from taskctl.control.controller import Controller
from taskctl.control.goal import Goal
from taskctl.model.robot_model import load_robot
from taskctl.robot.sim import SimulatedRobot
from taskctl.serve.in_flight import InFlight

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"
DT = 0.002
WIDE = np.full(3, 1e9)


def test_prediction_adds_exactly_the_commands_the_state_does_not_reflect() -> None:
    """The q + dt·Σ q̇ over the seqs above the echo, summed by hand, for each echo in range."""
    rng = np.random.default_rng(3)
    flight = InFlight(-WIDE, WIDE, DT, max_age_s=50 * DT)
    sent = {seq: rng.normal(size=3) for seq in range(1, 31)}
    for seq, qdot in sent.items():
        flight.sent(seq, qdot)
    q = rng.normal(size=3)
    for echo in range(0, 31):
        expected = q.copy()
        for seq in range(echo + 1, 31):  # independent of the ring: the dict of what was sent
            expected += DT * sent[seq]
        np.testing.assert_allclose(flight.predict(q, echo, 31), expected, atol=1e-15)
        assert flight.predicted == 30 - echo
        assert flight.delay_s == pytest.approx((31 - echo) * DT)


def test_no_echo_a_future_echo_or_one_older_than_the_window_predicts_nothing() -> None:
    """The measured q comes back unchanged; the delay is None only without an echo."""
    flight = InFlight(-WIDE, WIDE, DT, max_age_s=10 * DT)
    for seq in range(1, 101):
        flight.sent(seq, np.ones(3))
    q = np.array([0.1, 0.2, 0.3])
    assert flight.predict(q, None, 101) is q and flight.delay_s is None
    assert flight.predict(q, 101, 101) is q and flight.delay_s is None  # another controller's
    assert flight.predict(q, 50, 101) is q and flight.predicted == 0  # 50 in flight > 10
    assert flight.delay_s == pytest.approx(51 * DT)
    np.testing.assert_allclose(flight.predict(q, 95, 101), q + 5 * DT)  # within it


def test_prediction_stays_inside_the_joint_limits() -> None:
    """Commands that would carry q past a limit predict the limit."""
    lower, upper = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    flight = InFlight(lower, upper, DT, max_age_s=1.0)
    for seq in range(1, 11):
        flight.sent(seq, np.array([100.0, -100.0]))
    np.testing.assert_array_equal(flight.predict(np.array([0.9, -0.9]), 0, 11), [1.0, -1.0])


def _boundary_goal() -> Goal:
    """ur5 at 97% of serve's reach along x, the tool toward the base (the late-loop goal)."""
    position = np.array([0.97 * 1.193, 0.0, 0.0])
    z = -position / np.linalg.norm(position)
    x = np.array([0.0, 0.0, 1.0])
    R = np.column_stack([x, np.cross(z, x), z])
    return Goal(position=position, quat_xyzw=pin.Quaternion(R).coeffs().copy())


def _commands(late: tuple[int, ...], ticks: int, predict: bool) -> FloatArray:
    """The q̇ a 2 ms loop commands when each tick sees the state `late[k % len]` commands old."""
    robot, rf = load_robot(ROBOTS / "ur5.dh")
    controller = Controller.from_robot_file(rf, robot, dt=DT, global_ik=False)
    flight = InFlight(robot.lower, robot.upper, DT, max_age_s=0.2)
    sim = SimulatedRobot(robot, robot.initial_q)
    states = [sim.q.copy()]  # states[c]: q after commands 1..c
    seen, qdots = 0, []
    goal = _boundary_goal()
    for seq in range(1, ticks + 1):
        seen = max(seen, len(states) - 1 - late[seq % len(late)])  # newest arrival wins
        q = flight.predict(states[seen], seen, seq) if predict else states[seen]
        result = controller.tick(q, goal, DT)
        flight.sent(seq, result.qdot)
        qdots.append(result.qdot)
        sim.step(result.qdot, DT)
        states.append(sim.q.copy())
    return np.array(qdots)


def test_a_late_jittering_state_with_prediction_commands_what_a_prompt_one_does() -> None:
    """A state 20-24 commands late, predicted over: the commands of the prompt loop, to 1e-8.

    The state a tick sees jumps irregularly; without the prediction the same loop alternates
    on this goal (checked below), with it the kinematic robot's loop is undelayed exactly.
    """
    ticks = 4000
    prompt = _commands((0,), ticks, predict=False)
    late = _commands((20, 24, 21, 23, 22, 24, 20), ticks, predict=True)
    np.testing.assert_allclose(late, prompt, atol=1e-8)  # the prediction rounds as a sum
    unpredicted = _commands((20, 24, 21, 23, 22, 24, 20), ticks, predict=False)
    last = unpredicted[-500:]
    moving = np.abs(last) > 1e-6
    flips = ((np.sign(last[1:]) != np.sign(last[:-1])) & moving[1:] & moving[:-1]).sum(axis=0)
    # the defect the prediction removes, still there without it: the elbow at ±v_max
    assert flips.max() > 10 and float(np.abs(last).max()) > 1.0, (flips, np.abs(last).max(0))
