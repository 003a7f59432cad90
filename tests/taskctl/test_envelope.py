"""Safety envelope: goal workspace and step, rate limits, e-stop latch, acceleration caps."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from _arms import iiwa, zrobot
from numpy.typing import NDArray

from taskctl.control.controller import Controller
from taskctl.control.limits import (
    AccelerationLimit,
    JointPositionLimit,
    VelocityLimit,
    intersect_bounds,
)
from taskctl.errors import ConfigError, TaskDefinitionError
from taskctl.link.inboxes import EStopLatch
from taskctl.link.messages import Goal
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel
from taskctl.robot.sim import SimulatedRobot
from taskctl.runtime.problems import ProblemLog
from taskctl.serve.config import load_serve_config
from taskctl.serve.envelope import MAX_SOURCES, Box, Envelope, GoalRateLimiter, Sphere, TokenBucket
from taskctl.serve.goal_inbox import GoalInbox
from urdf_gen.robot_file import TaskSpec

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"
KEY = "taskctl/r/goal"


def goal(*p: float, source: str | None = None) -> Goal:
    return Goal(position=np.array(p, dtype=float), source=source)


# --- goals: workspace and step --------------------------------------------------------------


def test_box_accepts_inside_and_on_the_boundary_and_rejects_outside() -> None:
    """A goal in the box (faces included) passes; one just outside names the box."""
    env = Envelope(box=Box((-1.0, -1.0, 0.0), (1.0, 1.0, 1.0)))
    assert env.check_goal(goal(0.2, -0.3, 0.5), None) is None
    assert env.check_goal(goal(1.0, -1.0, 0.0), None) is None
    reason = env.check_goal(goal(0.2, 0.0, -0.001), None)
    assert reason is not None and "outside the workspace box" in reason


def test_sphere_rejects_beyond_its_radius_with_the_distance() -> None:
    """‖p − c‖ <= r passes; farther is rejected and the reason gives the distance."""
    env = Envelope(sphere=Sphere((0.0, 0.0, 1.0), 0.5))
    assert env.check_goal(goal(0.3, 0.0, 1.4), None) is None  # 0.5 exactly
    reason = env.check_goal(goal(0.0, 0.6, 1.0), None)
    assert reason is not None and "0.6 m from the workspace sphere" in reason


def test_box_and_sphere_together_accept_only_their_intersection() -> None:
    """With both shapes a goal must lie in each."""
    env = Envelope(box=Box((0.0, -1.0, -1.0), (1.0, 1.0, 1.0)), sphere=Sphere((0, 0, 0), 0.5))
    assert env.check_goal(goal(0.4, 0.0, 0.0), None) is None
    assert env.check_goal(goal(-0.4, 0.0, 0.0), None) is not None  # in sphere, not in box
    assert env.check_goal(goal(0.9, 0.0, 0.0), None) is not None  # in box, not in sphere


def test_goal_step_is_measured_from_the_previous_goal_and_skipped_for_the_first() -> None:
    """A jump of more than max_goal_step from the goal in force is rejected; the first passes."""
    env = Envelope(max_goal_step=0.1)
    assert env.check_goal(goal(5.0, 5.0, 5.0), None) is None
    assert env.check_goal(goal(0.1, 0.0, 0.0), goal(0.0, 0.0, 0.0)) is None
    reason = env.check_goal(goal(0.0, 0.1001, 0.0), goal(0.0, 0.0, 0.0))
    assert reason is not None and "max_goal_step_m 0.1" in reason


@pytest.mark.parametrize(
    "make",
    [
        lambda: Box((0.0, 0.0, 0.0), (1.0, 0.0, 1.0)),
        lambda: Box((0.0, 0.0, math.nan), (1.0, 1.0, 1.0)),
        lambda: Sphere((0.0, 0.0, 0.0), 0.0),
        lambda: Sphere((0.0, math.inf, 0.0), 1.0),
        lambda: Envelope(max_goal_step=-1.0),
        lambda: Envelope(max_joint_acceleration=0.0),
        lambda: Envelope(max_joint_acceleration=(1.0, math.nan)),
        lambda: Envelope(max_joint_acceleration=()),
    ],
    ids=[
        "flat-box",
        "nan-box",
        "zero-radius",
        "inf-center",
        "step",
        "acc",
        "acc-nan",
        "acc-empty",
    ],
)
def test_invalid_envelope_settings_raise_config_error(make: object) -> None:
    """Degenerate or non-finite shapes and caps are refused when the envelope is built."""
    with pytest.raises(ConfigError):
        make()  # type: ignore[operator]


# --- the inbox: envelope and rate limit on the wire path -----------------------------------------


def test_inbox_rejects_an_envelope_violation_and_keeps_the_goal_in_force() -> None:
    """A goal outside the box is counted (rejected, envelope) with its reason; the old stays."""
    env = Envelope(box=Box((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)), max_goal_step=0.5)
    inbox = GoalInbox(KEY, ProblemLog(), env)
    inbox.on_payload(b'{"position": [0.1, 0.2, 0.3]}')
    inbox.on_payload(b'{"position": [3, 0, 0]}')
    inbox.on_payload(b'{"position": [0.9, 0.2, 0.3]}')  # a step of 0.8 from the goal in force
    in_force = inbox.latest()
    assert in_force is not None and in_force.position.tolist() == [0.1, 0.2, 0.3]
    assert (inbox.accepted, inbox.rejected, inbox.envelope_rejected) == (1, 2, 2)
    assert inbox.last_rejection is not None
    assert "outside the safety envelope" in inbox.last_rejection
    assert "max_goal_step_m" in inbox.last_rejection and KEY in inbox.last_rejection


def test_step_reference_survives_clearing_the_goal() -> None:
    """After clear() (e-stop release) the step is still measured from the last accepted goal."""
    inbox = GoalInbox(KEY, ProblemLog(), Envelope(max_goal_step=0.1))
    inbox.on_payload(b'{"position": [0, 0, 0]}')
    inbox.clear()
    assert inbox.latest() is None
    inbox.on_payload(b'{"position": [1, 0, 0]}')
    assert inbox.latest() is None and inbox.envelope_rejected == 1


def test_token_bucket_allows_the_burst_then_the_rate() -> None:
    """A full bucket of 5 passes 5 at once, then one per 1/rate seconds."""
    bucket = TokenBucket(rate=10.0, burst=5.0, now=0.0)
    assert [bucket.take(0.0) for _ in range(6)] == [True] * 5 + [False]
    assert not bucket.take(0.05)
    assert bucket.take(0.1)
    assert [bucket.take(100.0) for _ in range(6)] == [True] * 5 + [False]  # capped at the burst


def test_rate_limiter_is_per_source_and_capped_in_total() -> None:
    """One source's flood does not use another's tokens; all sources share a total cap."""
    limiter = GoalRateLimiter(rate_hz=10.0, burst=3.0, total_rate_hz=20.0, now=0.0)
    assert sum(limiter.allow("a", 0.0) for _ in range(100)) == 3
    assert sum(limiter.allow("b", 0.0) for _ in range(100)) == 3
    assert sum(limiter.allow(None, 0.0) for _ in range(100)) == 0  # total burst 6 spent
    fresh = GoalRateLimiter(rate_hz=10.0, burst=3.0, total_rate_hz=10.0, now=0.0)
    assert sum(fresh.allow(f"s{i}", 0.0) for i in range(1000)) == 3  # invented sources


def test_rate_limiter_memory_is_bounded_whatever_sources_are_invented() -> None:
    """At most MAX_SOURCES + 1 buckets exist after 10,000 distinct sources."""
    limiter = GoalRateLimiter(rate_hz=10.0, burst=3.0, total_rate_hz=1e9, now=0.0)
    for i in range(10_000):
        limiter.allow(f"source-{i}", float(i))
    assert len(limiter.sources) <= MAX_SOURCES + 1


def test_inbox_drops_goals_over_the_rate_and_counts_them() -> None:
    """A burst of 20 goals from one source with burst 5: 5 accepted, 15 rate-limited."""
    limiter = GoalRateLimiter(rate_hz=1.0, burst=5.0, total_rate_hz=100.0, now=0.0)
    inbox = GoalInbox(KEY, ProblemLog(), None, limiter)
    for i in range(20):
        inbox.on_payload(json.dumps({"position": [i, 0, 0], "source": "app"}).encode())
    assert (inbox.accepted, inbox.rate_limited, inbox.rejected) == (5, 15, 0)
    in_force = inbox.latest()
    assert in_force is not None and in_force.source == "app" and in_force.position[0] == 4
    inbox.on_payload(json.dumps({"position": [0, 0, 0], "source": "other"}).encode())
    assert inbox.accepted == 6


# --- e-stop latch ------------------------------------------------------------------------------


def test_estop_latches_until_an_explicit_release() -> None:
    """Engage latches; more engages keep the first reason; only {"release": true} releases."""
    latch = EStopLatch("taskctl/r/estop", ProblemLog())
    assert latch.latest() == (False, None, 0)
    latch.on_payload(b'{"engage": true, "source": "pendant", "reason": "door open"}')
    latch.on_payload(b'{"engage": true}')
    engaged, reason, _ = latch.latest()
    assert engaged and reason is not None and "pendant" in reason and "door open" in reason
    latch.on_payload(b'{"release": false}')
    assert latch.latest()[0]
    latch.on_payload(b'{"release": true}')
    assert latch.latest() == (False, None, 1)


@pytest.mark.parametrize(
    "payload",
    [b"stop!", b"{}", b'{"engage": false}', b'{"engage": true, "release": true}', b"\xff"],
)
def test_malformed_estop_message_engages_it(payload: bytes) -> None:
    """Fail-safe: anything but a valid release engages the e-stop."""
    latch = EStopLatch("taskctl/r/estop", ProblemLog())
    latch.on_payload(payload)
    engaged, reason, _ = latch.latest()
    assert engaged and reason is not None and "malformed" in reason


# --- acceleration limit ------------------------------------------------------------------------


def test_acceleration_limit_box_is_centred_on_the_previous_velocity() -> None:
    """Bounds are q̇_prev ± a·dt, per joint; reset() centres them on zero."""
    robot = zrobot()
    limit = AccelerationLimit(robot, [1.0, 2.0, 4.0])
    cfg = Configuration(robot)
    limit.remember(np.array([0.5, -0.5, 0.0]))
    lower, upper = limit.compute_bounds(cfg, 0.1)
    np.testing.assert_allclose(lower, [0.4, -0.7, -0.4])
    np.testing.assert_allclose(upper, [0.6, -0.3, 0.4])
    limit.reset()
    np.testing.assert_allclose(limit.compute_bounds(cfg, 0.1).upper, [0.1, 0.2, 0.4])
    with pytest.raises(TaskDefinitionError, match="acceleration limit"):
        AccelerationLimit(robot, [1.0, 2.0])


def _chase(
    controller: Controller, goal: Goal, q0: FloatArray, dt: float, ticks: int
) -> FloatArray:
    """Closed loop through SimulatedRobot; return the commanded q̇ of every tick."""
    sim = SimulatedRobot(controller.robot, q0)
    qdots = []
    for _ in range(ticks):
        result = controller.tick(sim.q, goal, dt)
        assert result.found
        qdots.append(result.qdot)
        sim.step(result.qdot, dt)
    return np.array(qdots)


def _far_goal(robot: RobotModel, dq: float) -> Goal:
    q = robot.initial_q + dq
    return Goal(position=np.array(Configuration(robot, q).end_effector_transform.translation))


def test_acceleration_cap_bounds_every_change_of_qdot_between_ticks() -> None:
    """With a_max = 2 rad/s², |q̇_k − q̇_{k−1}| <= a_max·dt at every tick, from rest."""
    robot = iiwa()
    dt, amax = 0.01, 2.0
    tasks = (TaskSpec("distance", 5.0), TaskSpec("posture", 0.1))
    free = _chase(Controller(robot, tasks, dt=dt), _far_goal(robot, 0.5), robot.initial_q, dt, 50)
    assert np.max(np.abs(np.diff(free, axis=0, prepend=0.0))) > 5 * amax * dt  # a real test
    capped = Controller(robot, tasks, dt=dt, max_joint_acceleration=amax)
    qdots = _chase(capped, _far_goal(robot, 0.5), robot.initial_q, dt, 300)
    steps = np.abs(np.diff(qdots, axis=0, prepend=0.0))
    assert np.max(steps) <= amax * dt + 1e-6
    assert np.max(np.abs(qdots)) > 0.1  # and it does move


def test_hold_resets_the_acceleration_memory() -> None:
    """After reset_motion() or a goal-less tick, the next q̇ is within a_max·dt of zero."""
    robot = iiwa()
    dt, amax = 0.01, 2.0
    c = Controller(robot, (TaskSpec("distance", 5.0),), dt=dt, max_joint_acceleration=amax)
    _chase(c, _far_goal(robot, 0.5), robot.initial_q, dt, 100)
    c.reset_motion()
    r = c.tick(robot.initial_q, _far_goal(robot, 0.5), dt)
    assert np.max(np.abs(r.qdot)) <= amax * dt + 1e-9
    c.tick(robot.initial_q, None, dt)
    r = c.tick(robot.initial_q, _far_goal(robot, 0.5), dt)
    assert np.max(np.abs(r.qdot)) <= amax * dt + 1e-9


def test_position_limit_wins_over_the_acceleration_cap_and_bounds_stay_feasible() -> None:
    """Racing at a limit too fast to stop under a_max: the box is non-empty, q stays inside."""
    robot = iiwa()
    dt = 0.01
    accel = AccelerationLimit(robot, 0.1)
    limits = [accel, JointPositionLimit(robot), VelocityLimit(robot)]
    q = robot.initial_q.copy()
    q[1] = robot.upper[1] - 0.005
    accel.remember(np.where(np.arange(robot.nq) == 1, robot.velocity_limit[1], 0.0))
    lower, upper = intersect_bounds(limits, Configuration(robot, q), dt)
    assert np.all(lower <= upper)
    assert q[1] + upper[1] * dt <= robot.upper[1] + 1e-12


def test_joint_outside_its_limits_is_driven_back_despite_the_acceleration_cap() -> None:
    """Starting 0.3 rad beyond an upper limit with a tiny a_max, the joint returns inside."""
    robot = iiwa()
    dt = 0.01
    c = Controller(
        robot, (TaskSpec("distance", 1.0), TaskSpec("posture", 0.1)), dt=dt,
        max_joint_acceleration=0.01,
    )  # fmt: skip
    q = robot.initial_q.copy()
    q[1] = robot.upper[1] + 0.3
    target = _far_goal(robot, 0.0)
    for _ in range(200):
        r = c.tick(q, target, dt)
        assert r.found
        q = q + r.qdot * dt  # no saturation: the controller alone must bring it back
    assert robot.lower[1] <= q[1] <= robot.upper[1]


# --- configuration -----------------------------------------------------------------------------


def test_serve_config_reads_envelopes_per_robot_with_a_default(tmp_path: Path) -> None:
    """[envelope.<robot>] replaces [envelope."*"] for that robot; the rest get "*"."""
    path = tmp_path / "serve.toml"
    path.write_text(
        f'robots = ["{ROBOTS / "ur5.dh"}"]\n'
        "goal_rate_hz = 50\ngoal_burst = 5\ngoal_total_rate_hz = 100\n"
        '[envelope."*"]\nmax_goal_step_m = 0.5\n'
        "[envelope.ur5]\n"
        "workspace_box = { lower = [-1, -1, 0], upper = [1, 1, 1.2] }\n"
        "workspace_sphere = { center = [0, 0, 0.1], radius = 0.9 }\n"
        "max_joint_acceleration = [1, 2, 3, 4, 5, 6]\n"
    )
    config = load_serve_config(path)
    ur5 = config.envelope_for("ur5")
    assert ur5.box == Box((-1.0, -1.0, 0.0), (1.0, 1.0, 1.2))
    assert ur5.sphere == Sphere((0.0, 0.0, 0.1), 0.9)
    assert ur5.max_goal_step is None and ur5.max_joint_acceleration == (1, 2, 3, 4, 5, 6)
    assert config.envelope_for("zrobot").max_goal_step == 0.5
    assert (config.goal_rate_hz, config.goal_burst, config.goal_total_rate_hz) == (50, 5, 100)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[envelope.ur5]\nmax_goal_step = 1\n", r"envelope\.ur5: unknown key 'max_goal_step'"),
        ("[envelope.ur5]\nworkspace_box = [0, 1]\n", r"envelope\.ur5: workspace_box must be"),
        (
            "[envelope.ur5]\nworkspace_sphere = { center = [0, 0], radius = 1 }\n",
            r"workspace_sphere\.center must be 3 numbers",
        ),
        ("[envelope.ur5]\nmax_joint_acceleration = 'fast'\n", "must be a number"),
        ("[envelope.ur5]\nmax_goal_step_m = 0\n", "envelope.ur5: max_goal_step_m must be"),
        ("envelope = 3\n", "envelope must be a table"),
        ("goal_rate_hz = -1\n", "goal_rate_hz must be a number >= 0"),
        ("goal_rate_hz = 10\ngoal_total_rate_hz = 5\n", "goal_total_rate_hz must be"),
    ],
)
def test_bad_envelope_config_names_the_file_table_and_key(
    tmp_path: Path, text: str, match: str
) -> None:
    """Each bad setting is a ConfigError that says where and what was expected."""
    path = tmp_path / "serve.toml"
    path.write_text(f'robots = ["{ROBOTS / "ur5.dh"}"]\n{text}')
    with pytest.raises(ConfigError, match=match) as info:
        load_serve_config(path)
    assert str(path) in str(info.value)


def test_check_config_flags_an_envelope_naming_no_served_robot(tmp_path: Path) -> None:
    """`taskctl check-config` reports [envelope.ur6] when only ur5 is served, as serve would."""
    from taskctl.serve.check_config import check_serve_config

    path = tmp_path / "serve.toml"
    path.write_text(f'robots = ["{ROBOTS / "ur5.dh"}"]\n[envelope.ur6]\nmax_goal_step_m = 1\n')
    findings = check_serve_config(path)
    assert [(f.severity, f.message) for f in findings] == [
        ("error", "envelope.ur6 names no robot served; robots: ur5")
    ]
    path.write_text(f'robots = ["{ROBOTS / "ur5.dh"}"]\n[envelope.ur5]\nmax_goal_step_m = 1\n')
    assert check_serve_config(path) == []
