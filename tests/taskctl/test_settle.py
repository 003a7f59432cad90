"""At and beyond the workspace boundary every arm comes to rest: no chatter, inside its limits.

Goals are drawn per arm in robots/, in three random directions from the first joint: out of
reach (1.5 times the farthest sampled reach), on the boundary (the farthest sampled point in
that direction) and just beyond it (2 cm past the point p* where the out-of-reach run came to
rest, away from the base). The commanded q̇ must settle: over the last second no joint
changes sign more than once (a smooth zero crossing is motion, chatter flips every tick;
|q̇| < 1e-6 rad/s counts as no sign), and the largest |q̇| of the last second is at most a
tenth of the largest of the first.

Where the EE ends, for a goal out of reach: p*, the reachable point closest to the goal,
locally (the method is local: `global_ik` is off). Checked three ways: the distance's
joint-space gradient Jᵀ(goal − p*) vanishes (to 0.5% of ‖J‖·‖e‖) on every joint not at a
limit, the first-order condition of min ‖goal − x(q)‖ over the joint limits (at a limit it may
only push outward); the goal 2 cm beyond p* ends at p* (its distance 2 cm ± 1 mm); and, in
the first direction, p* is as near the goal as the nearest of 2000 sampled reachable points,
to 1 mm. In other directions a local minimum can be farther than some sampled point
(cobra600, direction 1: 0.81 m where a sample is 0.48 m away, behind a joint limit). The goal
is reported unreachable with that remaining distance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from numpy.typing import NDArray

from taskctl.control.controller import Controller, TickResult
from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel, load_robot
from taskctl.robot.sim import SimulatedRobot

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"
DT = 0.01
SECONDS = 10.0
STILL = 1e-6
"""[rad/s or m/s]: below this a sign change is round-off, not motion."""

BEYOND = 0.02
"""[m]: how far past p* the just-beyond goal is."""


def _arm_files() -> list[Path]:
    return sorted([*ROBOTS.glob("*.dh"), *ROBOTS.glob("*.toml")])


def _reach(robot: RobotModel, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """End-effector positions of 2000 random in-limit q, and the first joint's position."""
    data = robot.model.createData()
    points = np.empty((2000, 3))
    for i in range(points.shape[0]):
        pin.framesForwardKinematics(robot.model, data, rng.uniform(robot.lower, robot.upper))
        points[i] = data.oMf[robot.end_effector_id].translation
    pin.framesForwardKinematics(robot.model, data, robot.initial_q)
    return points, np.array(data.oMi[1].translation)


def _settle(
    controller: Controller, robot: RobotModel, goal: Goal, dt: float = DT, delay: int = 0
) -> tuple[FloatArray, TickResult]:
    """Ticks for SECONDS against the exact integrator, the state seen `delay` ticks late.

    Serve reads the robot's newest state, one or two ticks old at 500 Hz.
    """
    sim = SimulatedRobot(robot, robot.initial_q)
    seen = [sim.q.copy()] * (delay + 1)
    qdots = []
    r = controller.tick(sim.q, goal, dt)
    for _ in range(int(SECONDS / dt)):
        q = sim.q
        assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
        r = controller.tick(seen[0], goal, dt)
        assert r.found, r.message
        qdots.append(r.qdot)
        sim.step(r.qdot, dt)
        seen = [*seen[1:], sim.q.copy()]
    return np.array(qdots), r


def _assert_settled(qdots: FloatArray, name: str, dt: float = DT) -> None:
    window = int(1.0 / dt)
    last = qdots[-window:]
    moving = np.abs(last) > STILL
    flips = ((np.sign(last[1:]) != np.sign(last[:-1])) & moving[1:] & moving[:-1]).sum(axis=0)
    assert np.all(flips <= 1), f"{name}: joints {np.nonzero(flips > 1)[0]} alternate sign"
    first = float(np.max(np.abs(qdots[:window])))
    assert float(np.max(np.abs(last))) <= 0.1 * first + STILL, name


def _assert_stationary(
    controller: Controller, robot: RobotModel, q: FloatArray, goal: FloatArray, name: str
) -> None:
    """Jᵀ(goal − p(q)) is 0 on the joints off their limits, and points outward on the others."""
    cfg = controller.configuration
    cfg.update(q)
    assert controller.distance is not None
    J = controller.distance.compute_jacobian(cfg)
    e = goal - cfg.end_effector_transform.translation
    g = J.T @ e  # d‖e‖²/dq = −2g: moving joint i by +δ brings the EE nearer when g_i > 0
    scale = float(np.linalg.norm(J, 2) * np.linalg.norm(e))
    at_upper = q >= robot.upper - 1e-3
    at_lower = q <= robot.lower + 1e-3
    free = ~(at_upper | at_lower)
    assert np.all(np.abs(g[free]) <= 5e-3 * scale), f"{name}: Jᵀe = {g.tolist()}"
    assert np.all(g[at_upper] >= -5e-3 * scale) and np.all(g[at_lower] <= 5e-3 * scale), name


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("trial", range(3))
@pytest.mark.parametrize("path", _arm_files(), ids=lambda p: p.name)
def test_out_of_reach_and_boundary_goals_settle(path: Path, trial: int) -> None:
    """Out of reach and just beyond: at rest at p*, reported unreachable; boundary: at rest."""
    robot, rf = load_robot(path)
    rng = np.random.default_rng(13)
    points, base = _reach(robot, rng)
    radius = float(np.max(np.linalg.norm(points - base, axis=1)))
    for _ in range(trial + 1):
        direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    far = base + 1.5 * radius * direction
    controller = Controller.from_robot_file(rf, robot, dt=DT, global_ik=False)
    qdots, r = _settle(controller, robot, Goal(position=far))
    _assert_settled(qdots, f"{path.name} far goal")
    best = float(np.min(np.linalg.norm(points - far, axis=1)))
    assert r.unreachable, f"{path.name}: still tracking at {r.position_error:.3f} m"
    if trial == 0:
        assert r.position_error <= best + 1e-3
    _assert_stationary(controller, robot, r.q_next, far, f"{path.name} far goal")
    p_star = r.end_effector[:3, 3].copy()
    beyond = p_star + BEYOND * (far - p_star) / np.linalg.norm(far - p_star)
    controller = Controller.from_robot_file(rf, robot, dt=DT, global_ik=False)
    qdots, r = _settle(controller, robot, Goal(position=beyond))
    _assert_settled(qdots, f"{path.name} goal {BEYOND} m beyond p*")
    assert r.unreachable, f"{path.name}: still tracking at {r.position_error:.3f} m"
    assert abs(r.position_error - BEYOND) <= 1e-3, r.position_error
    np.testing.assert_allclose(r.end_effector[:3, 3], p_star, atol=2e-3)
    boundary = points[int(np.argmax((points - base) @ direction))]
    controller = Controller.from_robot_file(rf, robot, dt=DT, global_ik=False)
    qdots, r = _settle(controller, robot, Goal(position=boundary))
    _assert_settled(qdots, f"{path.name} boundary goal")


def _far_pose_goal(robot: RobotModel, seed: int, trial: int) -> Goal:
    """A goal 1.5 reaches away from the first joint in a random direction, random orientation."""
    rng = np.random.default_rng(seed)
    points, base = _reach(robot, rng)
    radius = float(np.max(np.linalg.norm(points - base, axis=1)))
    for _ in range(trial + 1):
        direction = rng.normal(size=3)
        quat = rng.normal(size=4)
    direction /= np.linalg.norm(direction)
    return Goal(position=base + 1.5 * radius * direction, quat_xyzw=quat / np.linalg.norm(quat))


@pytest.mark.parametrize("path", _arm_files(), ids=lambda p: p.name)
def test_out_of_reach_pose_goals_settle(path: Path) -> None:
    """A far goal WITH an orientation: the arm comes to rest, no joint alternating.

    Before the soft hold of damp_levels every 6- and 7-DOF arm here alternated at up to v_max
    on such goals (assemble.py, `damp_levels`).
    """
    robot, rf = load_robot(path)
    controller = Controller.from_robot_file(rf, robot, dt=DT, global_ik=False)
    qdots, _ = _settle(controller, robot, _far_pose_goal(robot, 5, 0))
    _assert_settled(qdots, f"{path.name} far pose goal")


@pytest.mark.parametrize("path", _arm_files(), ids=lambda p: p.name)
def test_out_of_reach_pose_goals_settle_with_a_late_state(path: Path) -> None:
    """The same far pose goal at serve's 2 ms tick, the state 2 ticks late: at rest.

    Before `Damping.time` (λ ∝ dt: per-tick gains up to 1 at any rate, which a delayed loop
    does not tolerate) panda, puma560, ur5 and ur5_urdf alternated at up to v_max here.
    """
    robot, rf = load_robot(path)
    dt = 0.002
    controller = Controller.from_robot_file(rf, robot, dt=dt, global_ik=False)
    qdots, _ = _settle(controller, robot, _far_pose_goal(robot, 5, 0), dt, delay=2)
    _assert_settled(qdots, f"{path.name} far pose goal, 2 ms, state 2 ticks late", dt)


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("trial", range(1, 5))
@pytest.mark.parametrize("path", _arm_files(), ids=lambda p: p.name)
def test_more_out_of_reach_pose_goals_settle(path: Path, trial: int) -> None:
    """Four more far pose goals per arm (the probe that found the defect used six)."""
    robot, rf = load_robot(path)
    controller = Controller.from_robot_file(rf, robot, dt=DT, global_ik=False)
    qdots, _ = _settle(controller, robot, _far_pose_goal(robot, 5, trial))
    _assert_settled(qdots, f"{path.name} far pose goal, trial {trial}")


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("path", _arm_files(), ids=lambda p: p.name)
def test_out_of_reach_pose_goals_settle_at_serve_settings(path: Path) -> None:
    """With serve's tick (2 ms) and acceleration cap (20 rad/s²): at rest, no alternation.

    With the cap an alternating law shows as a ~28 Hz triangle wave instead of a period-2
    flip (iiwa14 3 of 4 goals before the soft hold); the flip count catches both.
    """
    robot, rf = load_robot(path)
    dt = 0.002
    controller = Controller.from_robot_file(
        rf, robot, dt=dt, global_ik=False, max_joint_acceleration=20.0
    )
    qdots, _ = _settle(controller, robot, _far_pose_goal(robot, 7, 0), dt)
    _assert_settled(qdots, f"{path.name} far pose goal at 2 ms", dt)


def _anti_aligned_ur5_goal() -> Goal:
    """ur5, 97% of serve's default reach (1.193 m) along x, the tool's z toward the base."""
    position = np.array([0.97 * 1.193, 0.0, 0.0])
    z = -position / np.linalg.norm(position)
    x = np.array([0.0, 0.0, 1.0])
    R = np.column_stack([x, np.cross(z, x), z])
    return Goal(position=position, quat_xyzw=pin.Quaternion(R).coeffs().copy())


@pytest.mark.parametrize(
    ("dt", "delay"), [(DT, 0), (DT, 1), (0.002, 2), (0.001, 4)], ids=lambda v: str(v)
)
def test_anti_aligned_pose_goal_at_the_boundary_settles(dt: float, delay: int) -> None:
    """A boundary goal whose orientation points the tool back at the base: at rest.

    The alignment level pushes against the distance level's half-held weak direction, which
    turns as the elbow passes straight; before `Damping.nested` the elbow flipped through
    straight at v_max every tick (joints 2-4), and before `Damping.time` a state 2 ticks late
    at 2 ms (serve) did the same (assemble.py, "the hold's turn" and "the loop's delay").
    """
    robot, rf = load_robot(ROBOTS / "ur5.dh")
    controller = Controller.from_robot_file(rf, robot, dt=dt, global_ik=False)
    qdots, _ = _settle(controller, robot, _anti_aligned_ur5_goal(), dt, delay)
    _assert_settled(qdots, f"ur5 anti-aligned pose goal, dt {dt}, state {delay} ticks late", dt)


def test_anti_aligned_pose_goal_settles_with_an_acceleration_limit() -> None:
    """The same goal with serve's tick and a 20 rad/s² limit: at rest in process.

    Not through serve and the robot process (tests/integration/test_serve_settle.py): this is
    the controller and the exact integrator alone, with no state delay.
    """
    robot, rf = load_robot(ROBOTS / "ur5.dh")
    dt = 0.002
    controller = Controller.from_robot_file(
        rf, robot, dt=dt, global_ik=False, max_joint_acceleration=20.0
    )
    qdots, _ = _settle(controller, robot, _anti_aligned_ur5_goal(), dt)
    _assert_settled(qdots, "ur5 anti-aligned pose goal, 20 rad/s²", dt)
