"""Run-time task stacks: the manipulability gradient, stack checks, the ramp, the inbox."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from taskctl.control.controller import Controller
from taskctl.control.goal import Goal
from taskctl.control.stack_spec import KINDS, StackSpec, TaskEntry
from taskctl.control.stack_spec import KINDS as TASK_KINDS
from taskctl.control.task_stack import BuiltStack, build_stack
from taskctl.control.tasks.manipulability_task import (
    ManipulabilityTask,
    jacobian_derivatives,
    manipulability_gradient,
)
from taskctl.errors import MessageError
from taskctl.link.task_messages import decode_tasks, encode_tasks
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel, load_robot
from taskctl.runtime.problems import ProblemLog
from taskctl.serve.task_inbox import TaskInbox

ROBOTS = Path(__file__).resolve().parents[2] / "robots"


@pytest.fixture(scope="module")
def iiwa() -> RobotModel:
    return load_robot(ROBOTS / "iiwa14.toml")[0]


def _yoshikawa(J: np.ndarray) -> float:
    """sqrt(det(J Jᵀ)) (or of Jᵀ J for fewer columns than rows), by numpy's det."""
    M = J @ J.T if J.shape[1] >= J.shape[0] else J.T @ J
    return float(np.sqrt(max(np.linalg.det(M), 0.0)))


@pytest.mark.parametrize("name", ["iiwa14.toml", "ur5.dh", "stanford.dh", "cobra600.dh"])
def test_manipulability_gradient_matches_finite_differences(name: str) -> None:
    """∇w and ∂J/∂q equal central differences of det-based w and of J, at 5 random q.

    stanford has a prismatic joint, cobra600 fewer than 6 joints (w = sqrt(det(Jᵀ J))).
    """
    robot = load_robot(ROBOTS / name)[0]
    cfg = Configuration(robot)
    fid = robot.end_effector_id
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(5):
        q = rng.uniform(robot.lower, robot.upper)
        cfg.update(q)
        J = cfg.jacobian(fid).copy()
        dJ = jacobian_derivatives(cfg, fid)
        w, gradient = manipulability_gradient(J, dJ)
        assert w == pytest.approx(_yoshikawa(J), rel=1e-9, abs=1e-12)
        fd_w, fd_J = [], []
        for e in np.eye(robot.nq):
            cfg.update(q + h * e)
            Jp = cfg.jacobian(fid).copy()
            cfg.update(q - h * e)
            Jm = cfg.jacobian(fid).copy()
            fd_w.append((_yoshikawa(Jp) - _yoshikawa(Jm)) / (2 * h))
            fd_J.append((Jp - Jm) / (2 * h))
        np.testing.assert_allclose(dJ, np.array(fd_J), atol=1e-7)
        np.testing.assert_allclose(gradient, fd_w, atol=1e-7)


def test_manipulability_task_raises_the_measure(iiwa: RobotModel) -> None:
    """A small step q̇ = gain·∇w (the task's level alone) increases w, from 10 random q."""
    task = ManipulabilityTask(iiwa.end_effector_frame, iiwa.nq, gain=1.0)
    cfg = Configuration(iiwa)
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = rng.uniform(iiwa.lower, iiwa.upper) * 0.8
        cfg.update(q)
        e = task.compute_error(cfg)
        w0 = task.value
        assert np.array_equal(task.compute_jacobian(cfg), np.eye(iiwa.nq))
        cfg.update(q + 1e-3 * task.target_velocity_from_error(e))
        task.compute_error(cfg)
        assert task.value > w0


def _spec(*tasks: TaskEntry, ramp_s: float = 0.5) -> StackSpec:
    return StackSpec(tuple(tasks), ramp_s)


@pytest.mark.parametrize(
    ("entry", "field", "reason"),
    [
        (TaskEntry("bogus", 0), "tasks[0].kind", "unknown task kind 'bogus'"),
        (TaskEntry("distance", 8), "tasks[0].level", "expected 0 to 7, got 8"),
        (TaskEntry("distance", -1), "tasks[0].level", "expected 0 to 7"),
        (TaskEntry("posture_target", 0, target=(0.0,) * 6), "tasks[0].target", "7 numbers, got 6"),
        (
            TaskEntry("posture_target", 0, target=(float("nan"),) * 7),
            "tasks[0].target",
            "finite",
        ),
        (TaskEntry("posture_target", 0, target=(9.0,) * 7), "tasks[0].target", "outside"),
        (
            TaskEntry("relative", 0, frame="flange", reference="nowhere", target=(0, 0, 0.1)),
            "tasks[0].reference",
            "frame 'nowhere' is not in the model",
        ),
        (TaskEntry("relative", 0, frame="flange", target=(0, 0, 0.1)), "tasks[0].reference", ""),
        (
            TaskEntry("joint_target", 0, joints=("a1", "zz"), target=(0.0, 0.0)),
            "tasks[0].joints",
            "joint 'zz' is not in the robot",
        ),
        (TaskEntry("joint_target", 0, joints=("a2",), target=(3.0,)), "tasks[0].target", "limits"),
        (TaskEntry("distance", 0, frame="flange"), "tasks[0].frame", "not a parameter"),
        (TaskEntry("centring", 0, gain=float("nan")), "tasks[0].gain", "finite number > 0"),
        (TaskEntry("manipulability", 0, frame="no"), "tasks[0].frame", "not in the model"),
    ],
)
def test_bad_stacks_are_refused_naming_the_field(
    iiwa: RobotModel, entry: TaskEntry, field: str, reason: str
) -> None:
    """Every check of build_stack refuses with one line naming the task's field."""
    with pytest.raises(MessageError) as info:
        build_stack(iiwa, _spec(TaskEntry("posture", 0, name="p0"), entry))
    assert info.value.field == field.replace("[0]", "[1]")
    assert reason in info.value.detail and "\n" not in str(info.value)


def test_stack_level_rules(iiwa: RobotModel) -> None:
    """No empty level above a used one, names unique, one distance task, a valid ramp."""
    with pytest.raises(MessageError, match=r"tasks\[0\].level.*level 1 is used but level 0"):
        build_stack(iiwa, _spec(TaskEntry("distance", 1)))
    with pytest.raises(MessageError, match=r"tasks\[1\].name.*given twice"):
        build_stack(iiwa, _spec(TaskEntry("posture", 0), TaskEntry("posture", 1)))
    with pytest.raises(MessageError, match=r"tasks\[1\].kind.*second 'distance'"):
        build_stack(iiwa, _spec(TaskEntry("distance", 0), TaskEntry("distance", 1, name="d2")))
    with pytest.raises(MessageError, match="ramp_s"):
        build_stack(iiwa, _spec(TaskEntry("distance", 0), ramp_s=-1.0))
    with pytest.raises(MessageError, match="got none"):
        build_stack(iiwa, _spec())


def test_every_kind_builds_and_levels_group_tasks(iiwa: RobotModel) -> None:
    """One stack with every kind: grouped by level, in order; the wire kinds are the same."""
    assert TASK_KINDS == KINDS
    from urdf_gen.robot_file import KNOWN_TASKS

    assert KINDS == KNOWN_TASKS  # urdf_gen may not import taskctl: its copy is checked here
    stack = build_stack(
        iiwa,
        _spec(
            TaskEntry("distance", 0),
            TaskEntry("joint_target", 0, joints=("a1",), target=(0.4,)),
            TaskEntry("alignment", 1),
            TaskEntry("relative", 2, frame="flange", reference="link3", target=(0, 0, 0.3)),
            TaskEntry("posture_target", 3, target=tuple(iiwa.rest_q)),
            TaskEntry("posture", 3),
            TaskEntry("centring", 4),
            TaskEntry("manipulability", 4, gain=0.5),
        ),
    )
    assert [[t.name for t in level] for level in stack.levels] == [
        ["distance", "joint_target"],
        ["alignment"],
        ["relative"],
        ["posture_target", "posture"],
        ["centring", "manipulability"],
    ]
    assert stack.distance is stack.levels[0][0] and stack.alignment is stack.levels[1][0]
    c = Controller(iiwa, load_robot(ROBOTS / "iiwa14.toml")[1].tasks, dt=0.01, global_ik=False)
    c.set_stack(dataclass_replace_ramp(stack, 0.0))
    r = c.tick(iiwa.initial_q, Goal(np.array([0.4, 0.1, 0.6])))
    assert r.found and set(r.task_errors) == {t.name for t in stack.tasks} - {"alignment"}
    assert r.qdot[0] > 0.0  # a1 moves toward its target 0.4 (from 0.2)


def dataclass_replace_ramp(stack: BuiltStack, ramp_s: float) -> BuiltStack:
    """The stack with another ramp time."""
    import dataclasses

    return dataclasses.replace(stack, spec=dataclasses.replace(stack.spec, ramp_s=ramp_s))


def _controller(iiwa: RobotModel) -> Controller:
    return Controller(iiwa, load_robot(ROBOTS / "iiwa14.toml")[1].tasks, dt=0.01, global_ik=False)


GOAL_STACK = (TaskEntry("distance", 0), TaskEntry("alignment", 1), TaskEntry("posture", 2))
JOINT_STACK = (
    TaskEntry("joint_target", 0, joints=("a1",), target=(0.6,)),
    TaskEntry("distance", 1),
    TaskEntry("posture", 2),
)


@pytest.mark.parametrize("change", ["add", "remove"])
def test_ramp_bounds_the_step_of_qdot(iiwa: RobotModel, change: str) -> None:
    """A stack ramping in over T: q̇ has no step bigger than the ramp allows.

    q̇ = s·q̇_new + (1 − s)·q̇_old (each solved apart at the same q), and every tick's step is at
    most max(‖Δq̇_old‖, ‖Δq̇_new‖) + (dt/T)‖q̇_new − q̇_old‖; switched at once (T = 0), the step
    is ‖q̇_new − q̇_old‖, several times larger.
    """
    dt, T = 0.01, 0.3
    before, after = (GOAL_STACK, JOINT_STACK) if change == "add" else (JOINT_STACK, GOAL_STACK)
    start = Configuration(iiwa).end_effector_transform.translation
    goal = Goal(start + np.array([0.05, -0.05, 0.05]))  # near: both stacks move smoothly
    ramped, old_only, new_only = (_controller(iiwa) for _ in range(3))
    ramped.set_stack(build_stack(iiwa, _spec(*before, ramp_s=0.0)))
    old_only.set_stack(build_stack(iiwa, _spec(*before, ramp_s=0.0)))
    new_only.set_stack(build_stack(iiwa, _spec(*after, ramp_s=0.0)))
    q = iiwa.initial_q.copy()
    for _ in range(20):  # under way on the old stack
        r = ramped.tick(q, goal)
        q = r.q_next
    previous = r.qdot
    ramped.set_stack(build_stack(iiwa, _spec(*after, ramp_s=T)))
    a_prev = b_prev = None
    steps, bounds = [], []
    for k in range(round(T / dt) + 5):
        b = old_only.tick(q, goal).qdot
        a = new_only.tick(q, goal).qdot
        r = ramped.tick(q, goal)
        s = min(1.0, (k + 1) * dt / T)
        np.testing.assert_allclose(r.qdot, s * a + (1 - s) * b, atol=1e-7)
        if k == 0:
            jump = float(np.linalg.norm(a - previous))
            bound = float(np.linalg.norm(b - previous)) + dt / T * float(np.linalg.norm(a - b))
        else:
            assert a_prev is not None and b_prev is not None
            natural = max(np.linalg.norm(a - a_prev), np.linalg.norm(b - b_prev))
            bound = float(natural + dt / T * np.linalg.norm(a_prev - b_prev))
        steps.append(float(np.linalg.norm(r.qdot - previous)))
        bounds.append(bound)
        previous, a_prev, b_prev = r.qdot, a, b
        q = r.q_next
    assert all(step <= bound + 1e-7 for step, bound in zip(steps, bounds, strict=True))
    assert max(steps) * 4 < jump
    assert ramped.ramp.outgoing is None and ramped.stack.spec.tasks == after


def test_a_stack_sent_during_a_ramp_waits_for_it(iiwa: RobotModel) -> None:
    """Ramps never overlap: the newest stack sent during a ramp starts when it ends."""
    c = _controller(iiwa)
    goal = Goal(np.array([0.45, 0.2, 0.55]))
    first = c.set_stack(build_stack(iiwa, _spec(*JOINT_STACK, ramp_s=0.05)))
    c.set_stack(build_stack(iiwa, _spec(*GOAL_STACK, ramp_s=0.05)))
    third = c.set_stack(build_stack(iiwa, _spec(TaskEntry("distance", 0), ramp_s=0.05)))
    assert c.stack is not None and c.stack.version == first.version and c.ramp.queued is third
    q = iiwa.initial_q.copy()
    for _ in range(5):
        q = c.tick(q, goal).q_next
    assert c.stack.version == third.version and c.ramp.outgoing is not None
    status = c.ramp.status()
    assert status["version"] == 3 and status["outgoing"]["version"] == 1
    for _ in range(5):
        q = c.tick(q, goal).q_next
    assert c.ramp.outgoing is None and c.ramp.status()["activation"] == 1.0


def test_task_inbox_builds_on_arrival_and_applies_between_ticks(iiwa: RobotModel) -> None:
    """A good message is pending until apply(); bad ones are counted with one reason each."""
    c = _controller(iiwa)
    inbox = TaskInbox(None, "taskctl/iiwa14/tasks", ProblemLog(), c)
    good = {"tasks": [{"kind": "distance", "level": 0}, {"kind": "manipulability", "level": 1}]}
    inbox.on_payload(json.dumps(good).encode())
    assert [t.name for t in c.tasks] == ["distance", "alignment", "posture"]  # not yet
    assert inbox.apply() and not inbox.apply()
    assert [t.name for t in c.tasks] == ["distance", "manipulability"]
    status = inbox.status()
    assert status["version"] == 1 and status["accepted_stacks"] == 1
    assert [t["kind"] for t in status["tasks"]] == ["distance", "manipulability"]
    bad = [
        (b'{"tasks": [{"kind": "warp", "level": 0}]}', "'tasks': at tasks[0].kind"),
        (b'{"tasks": [{"kind": "posture", "level": 12}]}', "tasks[0].level"),
        (b'{"tasks": [{"kind": "posture_target", "level": 0, "target": [0, 1]}]}', "7 numbers"),
        (b'{"tasks": [{"kind": "posture", "level": 0, "gain": NaN}]}', "NaN"),
        (
            b'{"tasks": [{"kind": "relative", "level": 0, "frame": "x", "reference": "flange",'
            b' "target": [0, 0, 0]}]}',
            "field 'tasks[0].frame': frame 'x' is not in the model",
        ),
    ]
    for n, (payload, reason) in enumerate(bad, start=1):
        inbox.on_payload(payload)
        last = inbox.status()["last_rejection"]
        assert inbox.status()["rejected_stacks"] == n
        assert last.startswith("task stack rejected: on 'taskctl/iiwa14/tasks': field ")
        assert reason in last and "\n" not in last
    assert not inbox.apply() and c.stack.version == 1  # the stack in force stays


def test_wire_round_trip(iiwa: RobotModel) -> None:
    """encode_tasks → decode_tasks gives the same stack (names filled in)."""
    spec = _spec(*JOINT_STACK, ramp_s=0.25)
    back = decode_tasks(encode_tasks(spec))
    assert back.ramp_s == 0.25 and [e.kind for e in back.tasks] == [e.kind for e in spec.tasks]
    assert back.tasks[0].joints == ("a1",) and back.tasks[0].target == (0.6,)
    assert [e.task_name for e in back.tasks] == ["joint_target", "distance", "posture"]
    build_stack(iiwa, back)


def test_tick_buffer_takes_a_task_whose_size_changed(iiwa: RobotModel) -> None:
    """A task name that comes back with another size (a new stack) starts a new column."""
    from taskctl.record.tick_buffer import TickBuffer

    c = _controller(iiwa)
    r = c.tick(iiwa.initial_q, Goal(np.array([0.5, 0.1, 0.6])))
    buffer = TickBuffer(4, iiwa.nq)
    buffer.add(0.0, 0.0, iiwa.initial_q, r._replace(task_errors={"joints": np.array([0.1])}))
    buffer.add(0.1, 0.1, iiwa.initial_q, r._replace(task_errors={"joints": np.ones(2)}))
    assert buffer.tasks["joints"].shape == (4, 2)
    np.testing.assert_array_equal(buffer.tasks["joints"][1], [1.0, 1.0])


def _robot_file(tmp_path: Path, tasks: str) -> Path:
    """iiwa14.toml with its [[tasks]] replaced by `tasks`."""
    text = (ROBOTS / "iiwa14.toml").read_text()
    path = tmp_path / "arm.toml"
    path.write_text(text[: text.index("[[tasks]]")] + tasks)
    return path


NEW_KINDS_TOML = """[[tasks]]
name = "distance"
level = 0
gain = 1.0

[[tasks]]
name = "joint_target"
level = 0
joints = ["a1"]
target = [0.4]

[[tasks]]
name = "manipulability"
level = 1
gain = 0.5

[[tasks]]
name = "centring"
level = 1
weight = 0.1
"""


def test_a_toml_robot_file_names_new_kinds_levels_and_parameters(tmp_path: Path) -> None:
    """TOML [[tasks]] with level, joints and target: the controller's stack has those levels."""
    from urdf_gen.robot_file import KNOWN_TASKS

    assert KNOWN_TASKS == KINDS
    robot, rf = load_robot(_robot_file(tmp_path, NEW_KINDS_TOML))
    assert rf.tasks[1].level == 0 and dict(rf.tasks[1].params) == {
        "joints": ("a1",),
        "target": (0.4,),
    }
    c = Controller.from_robot_file(rf, robot, dt=0.01, global_ik=False)
    assert [[t.name for t in level] for level in c.stack.levels] == [
        ["distance", "joint_target"],
        ["manipulability", "centring"],
    ]
    r = c.tick(robot.initial_q, Goal(np.array([0.5, 0.1, 0.6])))
    assert r.found and set(r.task_errors) == {
        "distance",
        "joint_target",
        "manipulability",
        "centring",
    }


@pytest.mark.parametrize(
    ("tasks", "error"),
    [
        ('[[tasks]]\nname = "distance"\nlevel = 9\n', r"arm\.toml:\d+: task 'distance': level"),
        ('[[tasks]]\nname = "joint_target"\njoints = "a1"\n', r"arm\.toml:\d+: .*joints must be"),
        ('[[tasks]]\nname = "relative"\ntarget = [0, "x", 1]\n', r"arm\.toml:\d+: .*finite"),
        ('[[tasks]]\nname = "dance"\n', r"arm\.toml:\d+: unknown task 'dance'"),
    ],
)
def test_bad_task_keys_in_a_robot_file_name_file_and_line(
    tmp_path: Path, tasks: str, error: str
) -> None:
    """Types and ranges of the new keys are checked by the parser, with file:line."""
    from urdf_gen.errors import RobotFileError

    with pytest.raises(RobotFileError, match=error):
        load_robot(_robot_file(tmp_path, tasks))


def test_a_robot_file_task_the_robot_cannot_have_names_its_line(tmp_path: Path) -> None:
    """An unknown joint (checked against the robot) is reported at the task's line."""
    from taskctl.errors import TaskDefinitionError

    text = '[[tasks]]\nname = "distance"\n\n[[tasks]]\nname = "joint_target"\njoints = ["zz"]\n'
    text += "target = [0.0]\n"
    robot, rf = load_robot(_robot_file(tmp_path, text))
    line = rf.tasks[1].line
    with pytest.raises(TaskDefinitionError, match=rf"line {line}: task 'joint_target': joints:"):
        Controller.from_robot_file(rf, robot)


SERVE_STACK = """robots = ["{robot}"]
[stack.iiwa14]
tasks = [
  {{ kind = "distance", level = 0 }},
  {{ kind = "joint_target", level = 1, joints = ["a1"], target = [{a1}] }},
]
"""


def test_serve_toml_gives_a_stack_checked_at_start(tmp_path: Path, iiwa: RobotModel) -> None:
    """[stack.<robot>] is parsed at load and built against the robot at start (file, field)."""
    from taskctl.errors import ConfigError
    from taskctl.serve.config import load_serve_config
    from taskctl.serve.stack_config import initial_stack

    path = tmp_path / "serve.toml"
    path.write_text(SERVE_STACK.format(robot=ROBOTS / "iiwa14.toml", a1=0.4))
    config = load_serve_config(path)
    spec = config.stacks["iiwa14"]
    c = _controller(iiwa)
    stack = c.set_stack(initial_stack(iiwa, spec, str(path)))
    assert stack.version == 1 and c.ramp.outgoing is None  # in force at once
    assert [t.name for t in c.tasks] == ["distance", "joint_target"]
    path.write_text(SERVE_STACK.format(robot=ROBOTS / "iiwa14.toml", a1=9.0))
    with pytest.raises(
        ConfigError, match=r"serve\.toml: stack\.iiwa14: field 'tasks\[1\]\.target'"
    ):
        initial_stack(iiwa, load_serve_config(path).stacks["iiwa14"], str(path))
    path.write_text(SERVE_STACK.format(robot=ROBOTS / "iiwa14.toml", a1='"x"'))
    with pytest.raises(ConfigError, match=r"serve\.toml: stack\.iiwa14: field 'tasks'"):
        load_serve_config(path)
