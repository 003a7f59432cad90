"""The Rerun recorder: recordings written to tmp_path and read back with rerun.chunk.RrdReader."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from numpy.typing import NDArray
from rerun.chunk import RrdReader
from rerun.error_utils import RerunWarning

from taskctl.cli.main import main
from taskctl.control.controller import TickResult
from taskctl.errors import ConfigError
from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel
from taskctl.record.destination import recording_path_for
from taskctl.record.poses import quat_xyzw_from_matrices
from taskctl.record.reader import RecordingData
from taskctl.record.recording import Recorder
from taskctl.record.recording_process import RecorderProcess

FloatArray = NDArray[np.float64]

# A 4-joint arm whose joint origins have rotations and whose third joint is prismatic, so
# the recorder's URDF joint transforms are checked on more than z-axis revolute joints.
ARM_URDF = """<robot name="testarm">
  <link name="base_link"><visual><geometry><cylinder radius="0.05" length="0.1"/></geometry>
  </visual></link>
  <link name="link1"/><link name="link2"/><link name="link3"/><link name="link4"/>
  <link name="tool0"/>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.2" rpy="0 0 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.05 0 0.1" rpy="1.5708 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <joint name="j3" type="prismatic"><parent link="link2"/><child link="link3"/>
    <origin xyz="0.3 0 0" rpy="0 0.4 -0.2"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.2" effort="10" velocity="0.5"/></joint>
  <joint name="j4" type="revolute"><parent link="link3"/><child link="link4"/>
    <origin xyz="0.1 0.02 0" rpy="-0.5 0.2 0.1"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-2.5" upper="2.5" effort="10" velocity="3"/></joint>
  <joint name="tool" type="fixed"><parent link="link4"/><child link="tool0"/>
    <origin xyz="0 0 0.08" rpy="0.1 0 0"/></joint>
</robot>
"""


@pytest.fixture
def arm() -> RobotModel:
    return RobotModel.from_urdf(ARM_URDF, end_effector_frame="tool0", name="testarm")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


def _ee_pose(robot: RobotModel, q: FloatArray) -> FloatArray:
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    pin.updateFramePlacements(robot.model, data)
    return np.array(data.oMf[robot.end_effector_id].homogeneous)


def _tick(
    robot: RobotModel, rng: np.random.Generator, *, orientation: bool = True
) -> tuple[FloatArray, TickResult]:
    q = rng.uniform(robot.lower, robot.upper)
    n = robot.nq
    errors = {"distance": rng.normal(size=3), "posture": rng.normal(size=n)}
    if orientation:
        errors["alignment"] = rng.normal(size=3)
    result = TickResult(
        qdot=rng.normal(size=n),
        q_next=q,
        position_error=float(rng.random()),
        orientation_error=float(rng.random()) if orientation else None,
        converged=False,
        task_errors=errors,
        active_limits=rng.random(n) > 0.7,
        end_effector=_ee_pose(robot, q),
        solve_time_us=float(rng.uniform(10.0, 90.0)),
    )
    return q, result


def _columns(path: Path, entity: str, component: str) -> tuple[FloatArray, list[Any]]:
    """(sim_time [s], values) of one entity's temporal component, in time order."""
    times: list[float] = []
    values: list[Any] = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        times.extend(batch.column("sim_time").cast("int64").to_numpy() / 1e9)
        values.extend(batch.column(component).to_pylist())
    order = np.argsort(np.array(times), kind="stable")
    return np.array(times)[order], [values[i] for i in order]


def _scalars(path: Path, entity: str) -> tuple[FloatArray, FloatArray]:
    t, values = _columns(path, entity, "Scalars:scalars")
    rows = [[math.nan if v is None else v for v in row] for row in values]
    return t, np.array(rows, dtype=float)


def _entities(path: Path) -> set[str]:
    return {chunk.entity_path for chunk in RrdReader(path).stream()}


def _record(
    robot: RobotModel,
    rng: np.random.Generator,
    path: Path,
    ticks: int,
    cls: type[Recorder | RecorderProcess] = Recorder,
    **kw: object,
) -> tuple[FloatArray, list[tuple[FloatArray, TickResult]]]:
    """Log `ticks` random ticks at dt = 10 ms; return their times and (q, result) pairs."""
    times = np.arange(ticks, dtype=float) * 0.01
    given = [_tick(robot, rng, orientation=k % 5 != 4) for k in range(ticks)]
    with cls(robot, path=path, **kw) as recorder:  # type: ignore[arg-type]
        recorder.log_goal(0.0, Goal(position=np.array([0.3, 0.1, 0.4])))
        for t, (q, result) in zip(times, given, strict=True):
            recorder.log_tick(float(t), q, result)
    return times, given


def test_an_entity_without_rows_reads_back_empty(
    arm: RobotModel, rng: np.random.Generator, tmp_path: Path
) -> None:
    """scalars() of an entity never logged (or with no rows) is two empty arrays, no error."""
    path = tmp_path / "few.rrd"
    _record(arm, rng, path, 3, flush_every=1)
    t, values = RecordingData(path).scalars("/joints/never_logged")
    assert t.shape == (0,) and values.shape == (0, 0)
    assert RecordingData(path).scalars("/joints/position")[1].shape == (3, arm.nq)


@pytest.mark.parametrize("mode", ["background", "inline", "process"])
def test_joint_positions_and_errors_equal_what_was_logged(
    arm: RobotModel, rng: np.random.Generator, tmp_path: Path, mode: str
) -> None:
    """q, q̇, every error series and the solve time read back equal the input, tick for tick.

    Modes: the writer thread, inline writes, and the Recorder in a child process
    (RecorderProcess, as taskctl serve records).
    """
    path = tmp_path / "session.rrd"
    if mode == "process":
        times, given = _record(arm, rng, path, 53, RecorderProcess, flush_every=7)
    else:
        times, given = _record(arm, rng, path, 53, flush_every=7, background=mode == "background")

    t, q = _scalars(path, "/joints/position")
    np.testing.assert_allclose(t, times, atol=1e-9)
    np.testing.assert_array_equal(q, np.array([g[0] for g in given]))
    _, qdot = _scalars(path, "/joints/velocity")
    np.testing.assert_array_equal(qdot, np.array([g[1].qdot for g in given]))
    _, dist = _scalars(path, "/errors/position")
    np.testing.assert_array_equal(dist[:, 0], [g[1].position_error for g in given])
    _, ori = _scalars(path, "/errors/orientation")
    expected_ori = [
        math.nan if g[1].orientation_error is None else g[1].orientation_error for g in given
    ]
    np.testing.assert_array_equal(ori[:, 0], expected_ori)
    for name in ("distance", "posture", "alignment"):
        _, err = _scalars(path, f"/errors/task/{name}")
        expected = np.array(
            [g[1].task_errors.get(name, np.full(3, math.nan)) for g in given], dtype=float
        )
        np.testing.assert_array_equal(err, expected)
    _, solve = _scalars(path, "/solver/solve_time_us")
    np.testing.assert_array_equal(solve[:, 0], [g[1].solve_time_us for g in given])
    _, active = _scalars(path, "/solver/active_limits")
    np.testing.assert_array_equal(active, np.array([g[1].active_limits for g in given], float))


def test_ee_transform_equals_the_logged_pose(
    arm: RobotModel, rng: np.random.Generator, tmp_path: Path
) -> None:
    """world/ee holds result.end_effector: translation and quaternion, root → taskctl_ee."""
    path = tmp_path / "ee.rrd"
    _, given = _record(arm, rng, path, 20, flush_every=6)
    _, translations = _columns(path, "/world/ee", "Transform3D:translation")
    _, quats = _columns(path, "/world/ee", "Transform3D:quaternion")
    _, parents = _columns(path, "/world/ee", "Transform3D:parent_frame")
    assert len(translations) == 20
    for (_, result), tr, qu, parent in zip(given, translations, quats, parents, strict=True):
        np.testing.assert_allclose(tr[0], result.end_effector[:3, 3], atol=1e-6)
        R = pin.Quaternion(np.array(qu[0], dtype=float)).toRotationMatrix()
        np.testing.assert_allclose(R, result.end_effector[:3, :3], atol=1e-6)
        assert parent == ["base_link"]


def _transform(translation: object, quat_xyzw: object) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = pin.Quaternion(np.array(quat_xyzw, dtype=float)).toRotationMatrix()
    T[:3, 3] = np.array(translation, dtype=float)
    return T


def test_joint_transforms_compose_to_the_pinocchio_pose(
    arm: RobotModel, rng: np.random.Generator, tmp_path: Path
) -> None:
    """The URDF's static transforms and the logged joint transforms chain to FK(q) of tool0."""
    path = tmp_path / "joints.rrd"
    _, given = _record(arm, rng, path, 12, flush_every=5)
    static: dict[str, tuple[str, FloatArray]] = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/world/tf_static":
            b = chunk.to_record_batch().to_pylist()
            for row in b:
                static[row["Transform3D:child_frame"][0]] = (
                    row["Transform3D:parent_frame"][0],
                    _transform(
                        row["Transform3D:translation"][0], row["Transform3D:quaternion"][0]
                    ),
                )
    t, trans = _columns(path, "/world/joint_transforms", "Transform3D:translation")
    _, quats = _columns(path, "/world/joint_transforms", "Transform3D:quaternion")
    _, parents = _columns(path, "/world/joint_transforms", "Transform3D:parent_frame")
    _, children = _columns(path, "/world/joint_transforms", "Transform3D:child_frame")
    assert len(t) == 12 * arm.nq  # one row per moving joint per pose (10 ms ticks: all)
    for k in (0, 5, 11):
        frames = dict(static)
        for r in np.nonzero(np.isclose(t, k * 0.01))[0]:
            child = children[r][0]
            frames[child] = (parents[r][0], _transform(trans[r][0], quats[r][0]))
        T = np.eye(4)
        frame = "tool0"
        while frame != "base_link":
            parent, T_pc = frames[frame]
            T = T_pc @ T
            frame = parent
        np.testing.assert_allclose(T, _ee_pose(arm, given[k][0]), atol=2e-5)


def test_recording_holds_the_entities(
    arm: RobotModel, rng: np.random.Generator, tmp_path: Path
) -> None:
    """3-D robot (URDF, joints, skeleton), ee and goal frames, trail, series, text log, info."""
    path = tmp_path / "entities.rrd"
    _record(arm, rng, path, 30, flush_every=10)
    expected = {
        "/world",
        "/world/testarm",  # Rerun's URDF loader: world/<robot name>/visual_geometries/...
        "/world/testarm/visual_geometries/base_link/visual_0",
        "/world/tf_static",
        "/world/joint_transforms",
        "/world/skeleton",
        "/world/ee",
        "/world/goal",
        "/world/trail",
        "/joints/position",
        "/joints/position/lower",
        "/joints/position/upper",
        "/joints/velocity",
        "/joints/velocity/lower",
        "/joints/velocity/upper",
        "/joints/position/commanded",
        "/joints/velocity/measured",
        "/errors/tracking/position",
        "/errors/tracking/velocity",
        "/errors/position",
        "/errors/orientation",
        "/errors/task/distance",
        "/errors/task/alignment",
        "/errors/task/posture",
        "/solver/solve_time_us",
        "/solver/active_limits",
        "/solver/found",
        "/events",
        "/info/robot",
        "/info/urdf",
    }
    assert expected <= _entities(path)
    _, lower = _scalars(path, "/joints/position/lower")
    np.testing.assert_array_equal(lower[-1], arm.lower)
    _, vmax = _scalars(path, "/joints/velocity/upper")
    np.testing.assert_array_equal(vmax[-1], arm.velocity_limit)
    _, strips = _columns(path, "/world/skeleton", "LineStrips3D:strips")
    assert len(strips) == 30
    assert len(strips[0][0]) == arm.model.njoints + 1
    urdf = [
        c.to_record_batch().column("TextDocument:text").to_pylist()
        for c in RrdReader(path).stream()
        if c.entity_path == "/info/urdf"
    ]
    assert urdf == [[[ARM_URDF]]]  # one chunk, one row, one text


def test_blueprint_is_the_seed_layout(
    arm: RobotModel, rng: np.random.Generator, tmp_path: Path
) -> None:
    """The file holds a blueprint: errors beside the 3-D view on top, joints below."""
    path = tmp_path / "bp.rrd"
    _record(arm, rng, path, 5)
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    views: dict[str, tuple[str, str]] = {}
    containers: dict[str, tuple[int, list[str]]] = {}
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        batch = batch.select([n for n in batch.schema.names if "Blueprint:" in n])
        for row in batch.to_pylist():
            key = chunk.entity_path.lstrip("/")
            if row.get("ViewBlueprint:class_identifier"):
                views[key] = (
                    row["ViewBlueprint:class_identifier"][0],
                    row["ViewBlueprint:space_origin"][0],
                )
            if row.get("ContainerBlueprint:container_kind"):
                containers[key] = (
                    row["ContainerBlueprint:container_kind"][0],
                    row["ContainerBlueprint:contents"],
                )
    HORIZONTAL, VERTICAL = 2, 3  # rerun.blueprint.components.ContainerKind
    (root,) = [c for c in containers.values() if c[0] == VERTICAL]
    top, bottom = (containers[k] for k in root[1])
    assert top[0] == HORIZONTAL
    assert [views[k] for k in top[1]] == [("TimeSeries", "errors"), ("3D", "world")]
    assert bottom[0] == HORIZONTAL
    assert [views[k] for k in bottom[1][:2]] == [
        ("TimeSeries", "joints/position"),
        ("TimeSeries", "joints/velocity"),
    ]


def _events(path: Path) -> list[tuple[float, str, str]]:
    t, texts = _columns(path, "/events", "TextLog:text")
    _, levels = _columns(path, "/events", "TextLog:level")
    return [(float(tt), x[0], lv[0]) for tt, x, lv in zip(t, texts, levels, strict=True)]


def test_events_log_goals_limits_holds_and_messages(arm: RobotModel, tmp_path: Path) -> None:
    """Goal changes, limits reached (position or velocity wording), holds, events: text entries."""
    path = tmp_path / "events.rrd"
    n = arm.nq

    def result(
        active: list[bool], found: bool = True, message: str = "", qdot: FloatArray | None = None
    ) -> TickResult:
        return TickResult(
            qdot=np.zeros(n) if qdot is None else qdot,
            q_next=np.zeros(n),
            position_error=0.1,
            orientation_error=None,
            converged=False,
            task_errors={},
            active_limits=np.array(active),
            end_effector=np.eye(4),
            solve_time_us=1.0,
            found=found,
            message=message,
        )

    q = np.zeros(n)
    at_upper = np.array([0.0, 2.0, 0.0, 0.0])  # j2 at its upper limit (2 rad)
    fast = np.array([-2.0, 0.0, 0.0, 0.0])  # j1 at its velocity limit (2 rad/s)
    with Recorder(arm, path=path, flush_every=3) as recorder:
        recorder.log_goal(0.0, Goal(position=np.array([0.1, 0.2, 0.3]), quat_xyzw=np.eye(4)[3]))
        recorder.log_tick(0.0, q, result([False] * n))
        recorder.log_tick(0.01, at_upper, result([False, True, False, False]))
        recorder.log_tick(0.02, at_upper, result([True, True, False, False], qdot=fast))
        recorder.log_tick(0.03, q, result([False] * n, found=False, message="level 1: infeasible"))
        recorder.log_tick(
            0.035, q, result([False] * n, found=False, message="level 1: infeasible")
        )
        recorder.log_tick(0.04, q, result([False] * n))
        recorder.log_event(0.045, "warn", "rejected goal: field 'position': expected 3 numbers")
    events = _events(path)
    assert events[0][0] == 0.0
    assert events[0][1].startswith("goal changed: position [0.1000, 0.2000, 0.3000]")
    assert events[0][2] == "INFO"
    position = "joint 'j2': position limit reached (q = 2.0000 rad, limits [-2, 2] rad)"
    assert (0.01, position, "WARN") in events
    velocity = "joint 'j1': velocity limit reached (q̇ = -2.0000 rad/s, limit ±2 rad/s)"
    assert (0.02, velocity, "WARN") in events
    assert (0.03, "hold: level 1: infeasible", "WARN") in events
    assert (0.04, "resumed: solver found a step", "INFO") in events
    assert events[-1] == (0.045, "rejected goal: field 'position': expected 3 numbers", "WARN")
    assert len(events) == 6


def test_close_is_idempotent_and_the_file_verifies(
    arm: RobotModel, rng: np.random.Generator, tmp_path: Path
) -> None:
    """close() twice is fine; the closed file has its footer (LazyStore opens) and verifies."""
    path = tmp_path / "closed.rrd"
    recorder = Recorder(arm, path=path, flush_every=4)
    for k in range(10):
        recorder.log_tick(k * 0.01, *_tick(arm, rng))
    recorder.close()
    recorder.close()
    assert recorder.closed
    with pytest.raises(ConfigError, match="already closed"):
        recorder.log_event(1.0, "INFO", "too late")
    RrdReader(path).store()  # needs the footer that close() writes
    rerun = Path(sys.executable).with_name("rerun")
    done = subprocess.run(
        [str(rerun), "rrd", "verify", str(path)], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    _, q = _scalars(path, "/joints/position")
    assert q.shape == (10, arm.nq)


def test_bad_arguments_are_one_line_errors(arm: RobotModel, tmp_path: Path) -> None:
    """No sink, a wrong suffix, a missing folder or flush_every < 1 raise ConfigError."""
    with pytest.raises(ConfigError, match="give a file path"):
        Recorder(arm)
    with pytest.raises(ConfigError, match=r"ending in \.rrd"):
        Recorder(arm, path=tmp_path / "x.txt")
    with pytest.raises(ConfigError, match="does not exist"):
        Recorder(arm, path=tmp_path / "nope" / "x.rrd")
    with pytest.raises(ConfigError, match="flush_every"):
        Recorder(arm, path=tmp_path / "x.rrd", flush_every=0)


def test_recording_path_names_robot_and_start(tmp_path: Path) -> None:
    """One file per session: <folder>/<robot>_<YYYYmmdd-HHMMSS>.rrd, robot name made safe."""
    start = datetime(2026, 12, 13, 6, 5, 9)
    assert recording_path_for(tmp_path, "ur5", start) == tmp_path / "ur5_20261213-060509.rrd"
    assert (
        recording_path_for(tmp_path, "my robot/2", start).name == "my_robot_2_20261213-060509.rrd"
    )


def _matrix_of_quat(x: float, y: float, z: float, w: float) -> FloatArray:
    """Rotation matrix of a unit quaternion, written out (independent of Pinocchio)."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_quaternions_rotate_like_their_matrices(rng: np.random.Generator) -> None:
    """quat_xyzw_from_matrices gives unit (x, y, z, w) quaternions of R, near π too, any shape."""
    mats = [pin.exp3(rng.normal(size=3) * s) for s in (0.1, 1.0, 3.0) for _ in range(20)]
    mats += [pin.exp3(np.array(a) * (math.pi - 1e-7)) for a in np.eye(3)]
    mats.append(np.eye(3))
    ours = quat_xyzw_from_matrices(np.array(mats))
    assert ours.shape == (len(mats), 4)
    for R, quat in zip(mats, ours, strict=True):
        assert abs(float(np.linalg.norm(quat)) - 1.0) < 1e-12
        np.testing.assert_allclose(_matrix_of_quat(*quat), R, atol=1e-9)
    grid = quat_xyzw_from_matrices(np.array(mats[:6]).reshape(2, 3, 3, 3))
    np.testing.assert_allclose(grid.reshape(6, 4), ours[:6])


# --- crashes and signals: a recording written by a subprocess ----------------------------

_CHILD = """
import signal, sys, time
import numpy as np
from pathlib import Path
from taskctl.control.controller import TickResult
from taskctl.model.robot_model import RobotModel
from taskctl.record.recording import Recorder
from taskctl.record.recording_process import RecorderProcess

if __name__ == "__main__":
  robot = RobotModel.from_urdf({urdf!r}, end_effector_frame="tool0", name="testarm")
  n = robot.nq
  stop = []
  signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
  rec = {cls}(robot, path=Path({path!r}), flush_every=10)
  if {cls} is RecorderProcess:
    print("recorder", rec._process.pid, flush=True)
  k = 0
  while not stop:
    q = np.full(n, 0.001 * k)
    r = TickResult(qdot=np.full(n, float(k)), q_next=q, position_error=1.0 / (k + 1),
                   orientation_error=None, converged=False, task_errors={{}},
                   active_limits=np.zeros(n, bool), end_effector=np.eye(4), solve_time_us=1.0)
    rec.log_tick(0.01 * k, q, r)
    k += 1
    if k % 10 == 0:
        rec.flush()
        print("flushed", k, flush=True)
    time.sleep(0.001)
  rec.close()
  print("closed", k, flush=True)
"""


def _start_child(tmp_path: Path, path: Path, cls: str = "Recorder") -> subprocess.Popen[str]:
    script = tmp_path / "child.py"
    script.write_text(_CHILD.format(urdf=ARM_URDF, path=str(path), cls=cls), encoding="utf-8")
    return subprocess.Popen(
        [sys.executable, str(script)], stdout=subprocess.PIPE, text=True, cwd=tmp_path
    )


def _wait_for_flushes(child: subprocess.Popen[str], count: int) -> int | None:
    """Read the child's lines until `count` ticks are flushed; the recorder process's pid."""
    assert child.stdout is not None
    recorder_pid: int | None = None
    for line in child.stdout:
        words = line.split()
        if words[:1] == ["recorder"]:
            recorder_pid = int(words[1])
        if words == ["flushed", str(count)]:
            return recorder_pid
    raise AssertionError(f"child exited ({child.wait()}) before {count} ticks were flushed")


def _wait_gone(pid: int, timeout_s: float) -> None:
    """Wait until process `pid` has exited (gone, or a zombie nobody reaped)."""
    deadline = time.monotonic() + timeout_s
    status = Path(f"/proc/{pid}/status")
    while time.monotonic() < deadline:
        try:
            state = next(ln for ln in status.read_text().splitlines() if ln.startswith("State:"))
        except (FileNotFoundError, ProcessLookupError, StopIteration):
            return
        if "zombie" in state or "(Z)" in state:
            return
        time.sleep(0.05)
    os.kill(pid, signal.SIGKILL)
    raise AssertionError(f"recorder process {pid} still running {timeout_s} s after its parent")


@pytest.mark.slow  # subprocesses: seconds each
def test_process_recorder_closes_the_file_when_its_parent_is_killed(tmp_path: Path) -> None:
    """Parent killed with -9: the recording process sees the pipe close and writes the footer.

    Every tick flushed before the kill is in the file.
    """
    path = tmp_path / "orphan.rrd"
    child = _start_child(tmp_path, path, "RecorderProcess")
    try:
        recorder_pid = _wait_for_flushes(child, 60)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait(timeout=30)
        assert child.stdout is not None
        child.stdout.close()
    assert recorder_pid is not None
    _wait_gone(recorder_pid, 30.0)
    RrdReader(path).store()  # a complete file: no "no footer" warning (warnings are errors)
    t, q = _scalars(path, "/joints/position")
    assert len(t) >= 60
    np.testing.assert_array_equal(q[:, 0], 0.001 * np.arange(len(t)))


def test_process_recorder_reports_a_dead_child(arm: RobotModel, tmp_path: Path) -> None:
    """When the recording process dies, the next call raises one clear ConfigError."""
    recorder = RecorderProcess(arm, path=tmp_path / "dead.rrd", flush_every=5)
    try:
        recorder._process.kill()
        recorder._process.join(10.0)
        with pytest.raises(ConfigError, match="recording process failed"):
            recorder.log_event(0.0, "INFO", "hello")
    finally:
        recorder.close()


def test_process_recorder_rejects_a_bad_path_before_starting(
    arm: RobotModel, tmp_path: Path
) -> None:
    """The destination is checked in the caller: same errors as Recorder, no child started."""
    with pytest.raises(ConfigError, match=r"ending in \.rrd"):
        RecorderProcess(arm, path=tmp_path / "x.txt")
    with pytest.raises(ConfigError, match="does not exist"):
        RecorderProcess(arm, path=tmp_path / "missing" / "x.rrd")


@pytest.mark.slow  # subprocesses: seconds each
def test_sigkill_keeps_everything_flushed(tmp_path: Path) -> None:
    """After kill -9, the file reads back with every tick up to the last flush() intact."""
    path = tmp_path / "crash.rrd"
    child = _start_child(tmp_path, path)
    try:
        _wait_for_flushes(child, 60)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait(timeout=30)
        assert child.stdout is not None
        child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    with pytest.warns(RerunWarning, match="no footer"):  # killed: close() never ran
        t, q = _scalars(path, "/joints/position")
        _, dist = _scalars(path, "/errors/position")
    assert len(t) >= 60
    k = np.arange(len(t))
    np.testing.assert_allclose(t, 0.01 * k, atol=1e-9)
    np.testing.assert_array_equal(q[:, 0], 0.001 * k)
    np.testing.assert_array_equal(dist[:60, 0], 1.0 / (k[:60] + 1))


@pytest.mark.slow  # subprocesses: seconds each
def test_sigterm_then_close_leaves_a_complete_file(tmp_path: Path) -> None:
    """A process that closes its recorder on SIGTERM leaves a verified file with every tick."""
    path = tmp_path / "term.rrd"
    child = _start_child(tmp_path, path)
    try:
        _wait_for_flushes(child, 30)
        child.send_signal(signal.SIGTERM)
        out, _ = child.communicate(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == 0
    total = int(out.split()[-1])
    RrdReader(path).store()
    t, q = _scalars(path, "/joints/position")
    assert len(t) == total
    np.testing.assert_array_equal(q[:, 0], 0.001 * np.arange(total))


# --- taskctl view ------------------------------------------------------------------------


@pytest.fixture
def headless(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    yield


@pytest.fixture
def small_rrd(arm: RobotModel, rng: np.random.Generator, tmp_path: Path) -> Path:
    path = tmp_path / "small.rrd"
    _record(arm, rng, path, 3)
    return path


@pytest.mark.usefixtures("headless")
def test_view_without_display_says_how_and_exits_3(
    small_rrd: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """No DISPLAY/WAYLAND_DISPLAY: exit 3 and name `rerun FILE` and the 127.0.0.1 web viewer."""
    assert main(["view", str(small_rrd)]) == 3
    err = capsys.readouterr().err
    assert err.startswith("taskctl view: error: cannot open the viewer: no display")
    assert f"rerun {small_rrd}" in err
    assert f"rerun --web-viewer --bind 127.0.0.1 {small_rrd}" in err


@pytest.mark.parametrize("name", ["missing.rrd", "notes.txt", "fake.rrd"])
def test_view_bad_file_is_one_line_and_exit_2(
    tmp_path: Path, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """A missing file, a non-.rrd file or a file without the RRF header: exit 2, one line."""
    path = tmp_path / name
    if name != "missing.rrd":
        path.write_text("not a recording\n", encoding="utf-8")
    assert main(["view", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"taskctl view: error: {path}: ")


@pytest.mark.slow  # subprocesses: seconds each
def test_view_web_serves_on_loopback(
    small_rrd: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """--web runs the shipped `rerun --web-viewer --bind 127.0.0.1` on the file."""
    seen: list[list[str]] = []

    class FakePopen:
        def __init__(self, cmd: list[str]) -> None:
            seen.append(cmd)

        def wait(self, timeout: float | None = None) -> int:
            return 0

    monkeypatch.setattr(subprocess, "Popen", FakePopen)
    assert main(["view", "--web", str(small_rrd)]) == 0
    (cmd,) = seen
    assert Path(cmd[0]).name == "rerun"
    assert cmd[1:4] == ["--web-viewer", "--bind", "127.0.0.1"]
    assert cmd[-1] == str(small_rrd)
    assert "http://127.0.0.1:9090" in capsys.readouterr().err


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except FileNotFoundError:  # gone already
        return []


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.slow  # subprocesses: seconds each
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_stopping_view_stops_the_viewer(small_rrd: Path, sig: signal.Signals) -> None:
    """`taskctl view --web` runs the viewer binary itself; a signal to taskctl ends both."""
    web, grpc = _free_port(), _free_port()
    cli = [sys.executable, "-m", "taskctl", "view", "--web", "--web-port", str(web)]
    proc = subprocess.Popen(
        [*cli, "--grpc-port", str(grpc), str(small_rrd)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    viewers: list[int] = []
    try:
        deadline = time.monotonic() + 60.0
        while True:  # until the web viewer answers on its port
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            try:
                socket.create_connection(("127.0.0.1", web), timeout=0.5).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "the web viewer never listened"
                time.sleep(0.1)
        viewers = _children(proc.pid)
        assert len(viewers) == 1
        assert Path(f"/proc/{viewers[0]}/exe").resolve().name == "rerun"
        assert _children(viewers[0]) == []  # the binary itself, not the wrapper script
        proc.send_signal(sig)
        assert proc.wait(timeout=15.0) == 0
        deadline = time.monotonic() + 5.0
        while _alive(viewers[0]) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(viewers[0])
    finally:
        family = [proc.pid, *viewers]
        for pid in family:  # their children too, should a wrapper be back in between
            family += [c for c in _children(pid) if c not in family]
        for pid in family:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        proc.wait(timeout=5.0)
        if proc.stderr is not None:
            proc.stderr.close()


# --- a real session: controller + simulated robot --------------------------------------


@pytest.mark.slow  # subprocesses: seconds each
def test_real_session_round_trips_tick_for_tick(tmp_path: Path) -> None:
    """run_loop with the Recorder as on_tick: q and errors read back equal the controller's."""
    from taskctl.cli.run import run_loop
    from taskctl.control.controller import Controller
    from taskctl.model.robot_model import load_robot
    from taskctl.robot.sim import SimulatedRobot

    robot, robot_file = load_robot(Path(__file__).parents[2] / "robots" / "ur5.dh")
    controller = Controller.from_robot_file(robot_file, robot, dt=0.01)
    start = _ee_pose(robot, robot.initial_q)
    goal = Goal(position=start[:3, 3] + np.array([0.05, -0.05, 0.05]))
    seen: list[tuple[float, FloatArray, TickResult]] = []
    path = tmp_path / "run.rrd"
    with Recorder(robot, path=path, flush_every=16) as recorder:
        recorder.log_goal(0.0, goal)

        def on_tick(t: float, q: FloatArray, result: TickResult) -> None:
            seen.append((t, np.array(q), result))
            recorder.log_tick(t, q, result)

        run_loop(controller, SimulatedRobot(robot), goal, 0.01, 3.0, on_tick=on_tick)
    t, q = _scalars(path, "/joints/position")
    assert len(t) == len(seen) > 50
    np.testing.assert_allclose(t, [s[0] for s in seen], atol=1e-9)
    np.testing.assert_array_equal(q, np.array([s[1] for s in seen]))
    _, dist = _scalars(path, "/errors/position")
    np.testing.assert_array_equal(dist[:, 0], [s[2].position_error for s in seen])
    _, eta = _scalars(path, "/errors/task/distance")
    np.testing.assert_array_equal(eta, np.array([s[2].task_errors["distance"] for s in seen]))


def test_figure_renders_a_recording(
    arm: RobotModel, rng: np.random.Generator, tmp_path: Path
) -> None:
    """The figure script (--from FILE.rrd) draws a PNG from the recording's own data."""
    from taskctl.cli.figure import main as figure_main

    path = tmp_path / "fig.rrd"
    _record(arm, rng, path, 20)
    out = tmp_path / "session.png"
    assert figure_main(["--from", str(path), "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("cls", [Recorder, RecorderProcess])
def test_commanded_and_measured_side_by_side_with_the_tracking_error(
    arm: RobotModel, rng: np.random.Generator, tmp_path: Path, cls: type[Recorder]
) -> None:
    """Tick k holds the previous tick's q target and q̇ beside the measured ones.

    Their differences are the tracking error (NaN at the first tick), across buffer boundaries.
    """
    path = tmp_path / "tracking.rrd"
    ticks = [_tick(arm, rng) for _ in range(23)]
    measured = [rng.normal(size=arm.nq) for _ in ticks]
    with cls(arm, path=path, flush_every=5) as recorder:
        for k, ((q, result), qdot) in enumerate(zip(ticks, measured, strict=True)):
            recorder.log_tick(0.01 * k, q, result, qdot)
    nan_row = np.full((1, arm.nq), math.nan)
    q_next = np.array([r.q_next for _, r in ticks])
    q_meas = np.array([q for q, _ in ticks])
    qdot_cmd = np.array([r.qdot for _, r in ticks])
    qdot_meas = np.array(measured)
    _, commanded = _scalars(path, "/joints/position/commanded")
    np.testing.assert_array_equal(commanded, np.vstack([nan_row, q_next[:-1]]))
    _, measured_back = _scalars(path, "/joints/velocity/measured")
    np.testing.assert_array_equal(measured_back, qdot_meas)
    _, e_q = _scalars(path, "/errors/tracking/position")
    np.testing.assert_allclose(e_q, np.vstack([nan_row, q_next[:-1] - q_meas[1:]]), atol=1e-15)
    _, e_qdot = _scalars(path, "/errors/tracking/velocity")
    np.testing.assert_allclose(
        e_qdot, np.vstack([nan_row, qdot_cmd[:-1] - qdot_meas[1:]]), atol=1e-15
    )


def test_figure_leaves_docs_alone_by_default(
    arm: RobotModel, rng: np.random.Generator, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Without -o the picture goes to out/session.png, never over the tracked docs/session.png."""
    from taskctl.cli.figure import main as figure_main

    path = tmp_path / "fig.rrd"
    _record(arm, rng, path, 5)
    monkeypatch.chdir(tmp_path)
    assert figure_main(["--from", str(path)]) == 0
    assert (tmp_path / "out" / "session.png").read_bytes()[:4] == b"\x89PNG"
    assert not (tmp_path / "docs").exists()


@pytest.mark.parametrize("name", ["missing.rrd", "garbage.rrd"])
def test_figure_of_a_bad_recording_is_one_line_and_exit_2(
    tmp_path: Path, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """--from a missing or unreadable file: one error line naming it, exit 2, no traceback."""
    from taskctl.cli.figure import main as figure_main

    path = tmp_path / name
    if name == "garbage.rrd":
        path.write_bytes(b"not a recording")
    assert figure_main(["--from", str(path), "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("python -m taskctl.cli.figure: error: ")
    assert str(path) in err
