"""Feed-forward velocities never carry the end effector out of the workspace; the default envelope.

taskctl.serve.workspace_bound and taskctl.serve.default_envelope. The closed loop runs the real
Controller on robots/ur5.dh, integrates its q_next, and measures the end effector with the
hand-written DH product (tests/_taskctl_net.DhArm), not with Pinocchio.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _taskctl_net import DhArm

from taskctl.control.controller import Controller
from taskctl.link.messages import Goal
from taskctl.model.robot_model import load_robot
from taskctl.serve.default_envelope import default_envelope, reach_bound
from taskctl.serve.envelope import Box, Envelope, Sphere
from taskctl.serve.workspace_bound import FeedForwardBound, bound_velocity, inside

ROBOTS = Path(__file__).resolve().parents[2] / "robots"
BOX = Box((-0.5, -0.5, 0.0), (0.5, 0.5, 0.8))
H = 0.004  # horizon [s]: 2 ticks at 500 Hz


def test_far_from_the_walls_the_velocity_is_unchanged() -> None:
    """In the middle of the box, v·horizon reaches no face: v is returned as is."""
    v = np.array([0.3, -0.2, 0.1])
    assert np.array_equal(bound_velocity(Envelope(box=BOX), np.array([0.0, 0.0, 0.4]), v, H), v)


def test_on_a_face_the_outward_component_is_cut_and_the_tangential_kept() -> None:
    """On x = upper: v_x > 0 becomes 0, v_y and v_z stay (the end effector slides)."""
    v = bound_velocity(Envelope(box=BOX), np.array([0.5, 0.0, 0.4]), np.array([1, 0.2, -0.1]), H)
    assert v == pytest.approx([0.0, 0.2, -0.1])
    inward = bound_velocity(Envelope(box=BOX), np.array([0.5, 0.0, 0.4]), np.array([-1, 0, 0]), H)
    assert inward == pytest.approx([-1.0, 0.0, 0.0])  # moving inward is not touched


def test_near_a_face_the_approach_reaches_it_in_the_horizon() -> None:
    """1 cm from the face, v_x is cut to 0.01 m / horizon (not to zero before the wall)."""
    v = bound_velocity(Envelope(box=BOX), np.array([0.49, 0.0, 0.4]), np.array([10, 0, 0]), H)
    assert v == pytest.approx([0.01 / H, 0.0, 0.0])


def test_beyond_the_sphere_the_radial_outward_part_is_removed() -> None:
    """Outside the sphere (r = 1.2 of 1): the radial component of v is cut to 0."""
    sphere = Envelope(sphere=Sphere((0.0, 0.0, 0.0), 1.0))
    p = np.array([1.2, 0.0, 0.0])
    assert bound_velocity(sphere, p, np.array([0.5, 0.3, 0.0]), H) == pytest.approx([0, 0.3, 0])


def test_random_velocities_never_leave_the_box_and_sphere_within_the_horizon() -> None:
    """500 random p inside both shapes, v up to 50 m/s: p + v'·horizon is inside both."""
    envelope = Envelope(box=BOX, sphere=Sphere((0.0, 0.0, 0.3), 0.6))
    rng = np.random.default_rng(7)
    tried = 0
    while tried < 500:
        p = rng.uniform([-0.5, -0.5, 0.0], [0.5, 0.5, 0.8])
        if not inside(envelope, p):
            continue
        tried += 1
        v = rng.normal(size=3) * rng.uniform(0.0, 50.0)
        bounded = bound_velocity(envelope, p, v, H)
        assert inside(envelope, p + bounded * H), (p, v, bounded)
        assert float(bounded @ bounded) <= float(v @ v) + 1e-12  # never faster than asked


def _end_effector_track(bound: bool, seconds: float = 0.8) -> tuple[list[float], float, int]:
    """The UR5 end effector's x (DH product), the box face and the cut count.

    The goal lies 5 cm inside the face x <= x0 + 0.1, its feed-forward velocity 0.5 m/s in +x.
    """
    robot, rf = load_robot(ROBOTS / "ur5.dh")
    arm = DhArm(ROBOTS / "ur5.dh")
    dt = 0.002
    controller = Controller.from_robot_file(rf, robot, dt=dt)
    q = robot.initial_q.copy()
    start = arm.position(q)
    face = float(start[0]) + 0.1
    envelope = Envelope(box=Box((-1.0, -1.0, -0.2), (face, 1.0, 1.0)))
    feed_forward = FeedForwardBound(robot, envelope, dt)
    ahead = np.array([0.05, 0.0, 0.0])
    goal = Goal(position=start + ahead, linear_velocity=np.array([0.5, 0.0, 0.0]))
    xs = []
    try:
        for _ in range(round(seconds / dt)):
            result = controller.tick(q, feed_forward.apply(goal, q) if bound else goal, dt)
            q = result.q_next
            xs.append(float(arm.position(q)[0]))
    finally:
        controller.close()
    return xs, face, feed_forward.bounded


def test_a_goal_twist_pointing_out_of_the_box_keeps_the_end_effector_inside() -> None:
    """Bounded, the UR5's end effector stays within 1 mm of the face for 0.8 s.

    Without the bound the same goal carries it more than 2 cm beyond (0.32 m in 1.5 s: the
    issue's 0.31 m case).
    """
    bounded, face, cuts = _end_effector_track(bound=True)
    assert cuts > 0
    assert max(bounded) > face - 0.06  # it did go toward the wall, not stuck far inside
    assert max(bounded) <= face + 1e-3, max(bounded) - face
    unbounded, _, _ = _end_effector_track(bound=False)
    assert max(unbounded) > face + 0.02, max(unbounded) - face


@pytest.mark.parametrize("name", ["ur5.dh", "zrobot.dh", "puma560.dh", "stanford.dh"])
def test_reach_bound_covers_every_sampled_configuration(name: str) -> None:
    """‖FK(q)‖ (DH product) <= reach_bound at 2000 random q within the limits.

    And the default envelope's sphere (centred on the base) contains them.
    """
    robot, _ = load_robot(ROBOTS / name)
    try:
        arm = DhArm(ROBOTS / name)
    except AssertionError:
        pytest.skip(f"{name}: not plain standard DH")
    rng = np.random.default_rng(3)
    qs = rng.uniform(robot.lower, robot.upper, size=(2000, robot.nq))
    reach = max(float(np.linalg.norm(arm.position(q))) for q in qs)
    bound = reach_bound(robot)
    assert reach <= bound + 1e-9
    assert bound < 2.0 * reach  # an upper bound, not a useless one
    envelope = default_envelope(robot)
    assert envelope.sphere is not None and envelope.sphere.radius >= bound
    assert all(inside(envelope, arm.position(q)) for q in qs[:200])
