"""Recorder: a taskctl session as a Rerun recording (.rrd), a live viewer, or both.

This is the only module that imports `rerun`. Every tick is buffered in preallocated numpy
arrays and sent with `send_columns` every `flush_every` ticks (one `rr.log` per value costs
~1 ms a tick; columns cost a few µs). Each Recorder owns its own `rr.RecordingStream`, so
several robots in one process each get their own file.

Time lines: `sim_time` (duration, the controller's time [s]) and `wall_time` (timestamp).

Entity paths (3-D entities use named coordinate frames; the URDF's link names are frames):

| path                              | what                                                    |
| --------------------------------- | ------------------------------------------------------- |
| world                             | CoordinateFrame = the URDF root link (static)           |
| world/<urdf name>/...             | the URDF's visual geometry (Rerun's URDF loader, static) |
| world/tf_static                   | the URDF's joint origins at q = 0 (static)              |
| world/joint_transforms            | Transform3D parent link → child link per moving joint   |
| world/skeleton                    | LineStrips3D through the joint origins (Pinocchio FK)   |
| world/ee                          | Transform3D root → `taskctl_ee`, with TransformAxes3D   |
| world/goal                        | Transform3D root → `taskctl_goal`, with axes + a point  |
| world/trail                       | LineStrips3D: recent end-effector positions             |
| joints/position[/lower, /upper]   | Scalars: q per joint [rad or m], limits                 |
| joints/velocity[/lower, /upper]   | Scalars: q̇ per joint, ±velocity limit                   |
| errors/position                   | Scalars: ‖p_goal − p_ee‖ [m]                            |
| errors/orientation                | Scalars: angle ee → goal [rad] (NaN without alignment)  |
| errors/task/<task name>           | Scalars: each task's error vector, per component        |
| solver/solve_time_us              | Scalars: solver wall time per tick [µs]                 |
| solver/active_limits              | Scalars: 1 where a joint's limit constraint is active   |
| solver/found                      | Scalars: 1 when the solver found a step, 0 on a hold    |
| events                            | TextLog: goal changes, limits reached, holds, messages  |
| info/robot, info/urdf             | TextDocument: robot name, joints, limits; the URDF text |

The blueprint (sent into the recording) is the seed's layout: the task-error plot beside the
3-D view, joint positions and velocities below.
"""

from __future__ import annotations

import atexit
import logging
import math
import queue
import tempfile
import threading
import time
import weakref
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray
from rerun.urdf import UrdfTree

from taskctl.closing import Closing
from taskctl.control.controller import TickResult
from taskctl.errors import ConfigError
from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel
from taskctl.model.rotations import rpy_to_quat_xyzw

FloatArray = NDArray[np.float64]

logger = logging.getLogger(__name__)

SIM_TIME = "sim_time"
WALL_TIME = "wall_time"

WORLD = "world"
URDF_PREFIX = "world"  # Rerun's loader takes one path part: the URDF lands in world/<urdf name>
TF_STATIC = "world/tf_static"
JOINT_TRANSFORMS = "world/joint_transforms"
SKELETON = "world/skeleton"
EE = "world/ee"
GOAL = "world/goal"
TRAIL = "world/trail"
JOINT_POSITION = "joints/position"
JOINT_VELOCITY = "joints/velocity"
POSITION_ERROR = "errors/position"
ORIENTATION_ERROR = "errors/orientation"
TASK_ERROR = "errors/task"
SOLVE_TIME = "solver/solve_time_us"
ACTIVE_LIMITS = "solver/active_limits"
FOUND = "solver/found"
EVENTS = "events"
INFO_ROBOT = "info/robot"
INFO_URDF = "info/urdf"

EE_FRAME = "taskctl_ee"
GOAL_FRAME = "taskctl_goal"

POSE_PERIOD_S = 0.01
"""3-D poses (URDF joints, skeleton) are logged at most once per this much sim time [s]."""
TRAIL_PERIOD_S = 0.02
"""The trail keeps one end-effector point per this much sim time [s]."""
TRAIL_POINTS = 300
"""The trail shows the last this many points."""
TRAIL_SEND_PERIOD_S = 0.25
"""The trail is re-sent at most once per this much sim time [s] (and on close)."""
LIMITS_PERIOD_S = 1.0
"""Limit lines get a point at the first tick, then at most once per this much sim time [s]."""

_PALETTE = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
]


def check_recording_target(
    path: Path | None, spawn: bool, connect: str | None, flush_every: int
) -> Path | None:
    """Validate a Recorder's destination (raise ConfigError); returns path as a Path."""
    if flush_every < 1:
        raise ConfigError(f"recorder: flush_every must be at least 1, got {flush_every}")
    if path is None and not spawn and connect is None:
        raise ConfigError("recorder: give a file path, spawn=True or a connect URL")
    if path is None:
        return None
    path = Path(path)
    if path.suffix != ".rrd":
        raise ConfigError(f"recording {path}: expected a file name ending in .rrd")
    if not path.parent.is_dir():
        raise ConfigError(f"recording {path}: folder {path.parent} does not exist")
    return path


def recording_path_for(folder: Path, robot_name: str, start: datetime) -> Path:
    """Return `folder/<robot>_<YYYYmmdd-HHMMSS>.rrd`: one file per session.

    The robot name is reduced to letters, digits, '-' and '_' so it is safe in a file name.
    """
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in robot_name) or "robot"
    return Path(folder) / f"{safe}_{start.strftime('%Y%m%d-%H%M%S')}.rrd"


def quat_xyzw_from_matrices(R: FloatArray) -> FloatArray:
    """Unit quaternions (x, y, z, w) of rotation matrices R (..., 3, 3), vectorised (Shepperd)."""
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    cands = np.stack([trace, m00, m11, m22], axis=-1)
    pick = np.argmax(cands, axis=-1)
    out = np.empty((*R.shape[:-2], 4))
    # w largest
    s = np.sqrt(np.maximum(1.0 + trace, 1e-12)) * 2.0
    w_case = np.stack(
        [
            (R[..., 2, 1] - R[..., 1, 2]) / s,
            (R[..., 0, 2] - R[..., 2, 0]) / s,
            (R[..., 1, 0] - R[..., 0, 1]) / s,
            0.25 * s,
        ],
        axis=-1,
    )
    s = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-12)) * 2.0
    x_case = np.stack(
        [
            0.25 * s,
            (R[..., 0, 1] + R[..., 1, 0]) / s,
            (R[..., 0, 2] + R[..., 2, 0]) / s,
            (R[..., 2, 1] - R[..., 1, 2]) / s,
        ],
        axis=-1,
    )
    s = np.sqrt(np.maximum(1.0 + m11 - m00 - m22, 1e-12)) * 2.0
    y_case = np.stack(
        [
            (R[..., 0, 1] + R[..., 1, 0]) / s,
            0.25 * s,
            (R[..., 1, 2] + R[..., 2, 1]) / s,
            (R[..., 0, 2] - R[..., 2, 0]) / s,
        ],
        axis=-1,
    )
    s = np.sqrt(np.maximum(1.0 + m22 - m00 - m11, 1e-12)) * 2.0
    z_case = np.stack(
        [
            (R[..., 0, 2] + R[..., 2, 0]) / s,
            (R[..., 1, 2] + R[..., 2, 1]) / s,
            0.25 * s,
            (R[..., 1, 0] - R[..., 0, 1]) / s,
        ],
        axis=-1,
    )
    out[...] = w_case
    for k, case in ((1, x_case), (2, y_case), (3, z_case)):
        mask = pick == k
        out[mask] = case[mask]
    return np.asarray(out / np.linalg.norm(out, axis=-1, keepdims=True), dtype=float)


def _quat_multiply(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product a ⊗ b of (..., 4) quaternions in (x, y, z, w) order."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def _rotate(quat: FloatArray, v: FloatArray) -> FloatArray:
    """Rotate vector v (3,) by unit quaternion quat (x, y, z, w)."""
    u, w = quat[:3], quat[3]
    return np.asarray(v + 2.0 * np.cross(u, np.cross(u, v) + w * v), dtype=float)


@dataclass(frozen=True)
class _UrdfJoint:
    """What the recorder needs of one moving URDF joint to pose its child link."""

    index: int  # position in q
    parent: str
    child: str
    origin_xyz: FloatArray
    origin_quat: FloatArray
    axis: FloatArray
    revolute: bool


@dataclass
class TickBuffer:
    """Preallocated columns for up to `capacity` ticks."""

    capacity: int
    nq: int
    n: int = 0
    t: FloatArray = field(init=False)
    wall: FloatArray = field(init=False)
    q: FloatArray = field(init=False)
    qdot: FloatArray = field(init=False)
    pos_err: FloatArray = field(init=False)
    ori_err: FloatArray = field(init=False)
    solve_us: FloatArray = field(init=False)
    active: NDArray[np.bool_] = field(init=False)
    found: NDArray[np.bool_] = field(init=False)
    ee: FloatArray = field(init=False)
    tasks: dict[str, FloatArray] = field(default_factory=dict)
    messages: list[tuple[int, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        c, nq = self.capacity, self.nq
        self.t = np.zeros(c)
        self.wall = np.zeros(c)
        self.q = np.zeros((c, nq))
        self.qdot = np.zeros((c, nq))
        self.pos_err = np.zeros(c)
        self.ori_err = np.zeros(c)
        self.solve_us = np.zeros(c)
        self.active = np.zeros((c, nq), dtype=bool)
        self.found = np.ones(c, dtype=bool)
        self.ee = np.zeros((c, 4, 4))

    def task_array(self, name: str, dim: int) -> FloatArray:
        """The (capacity, dim) column of task `name`, NaN where a tick did not report it."""
        arr = np.full((self.capacity, dim), np.nan)
        self.tasks[name] = arr
        return arr

    def add(self, time_s: float, wall_s: float, q: FloatArray, result: TickResult) -> bool:
        """Append one tick (sim time [s], wall clock [s since the epoch]); True when full."""
        i = self.n
        self.t[i] = time_s
        self.wall[i] = wall_s
        self.q[i] = q
        self.qdot[i] = result.qdot
        self.pos_err[i] = result.position_error
        oe = result.orientation_error
        self.ori_err[i] = math.nan if oe is None else oe
        self.solve_us[i] = result.solve_time_us
        self.active[i] = result.active_limits
        self.found[i] = result.found
        self.ee[i] = result.end_effector
        for name, err in result.task_errors.items():
            arr = self.tasks.get(name)
            if arr is None:
                arr = self.task_array(name, len(err))
            arr[i] = err
        if result.message:
            self.messages.append((i, result.message))
        self.n = i + 1
        return self.n == self.capacity

    def reset(self) -> None:
        """Empty the buffer for reuse (task columns back to NaN)."""
        self.n = 0
        for arr in self.tasks.values():
            arr.fill(np.nan)
        self.messages.clear()


class Recorder(Closing):
    """Write a session of one robot to a Rerun recording (file, spawned viewer, or both).

    log_tick() only copies into preallocated arrays; every `flush_every` ticks the columns are
    handed to a background thread that computes the 3-D poses (Pinocchio) and sends them with
    `send_columns`, then flushes the sink, so a crash loses at most the unflushed ticks.
    close() flushes everything and closes the file (it is also run at interpreter exit).

    Args:
        robot: the robot model whose URDF is drawn and whose q is logged.
        path: write the recording to this .rrd file.
        spawn: also start a local viewer (the `rerun` that ships with rerun-sdk) and stream to it.
        connect: also stream to a viewer at this gRPC URL (e.g. rerun+http://127.0.0.1:9876/proxy).
        application_id: Rerun application id (recordings of one id share a blueprint).
        recording_name: shown in the viewer; defaults to the robot's name.
        flush_every: ticks per batch (>= 1).
        background: send batches on a background thread (True) or inline in log_tick (False).
    """

    def __init__(
        self,
        robot: RobotModel,
        *,
        path: Path | None = None,
        spawn: bool = False,
        connect: str | None = None,
        application_id: str = "taskctl",
        recording_name: str | None = None,
        flush_every: int = 50,
        background: bool = True,
    ) -> None:
        path = check_recording_target(path, spawn, connect, flush_every)
        self.robot = robot
        self.path = path
        self.flush_every = int(flush_every)
        self._closed = False
        self._data = robot.model.createData()
        self._root = self._root_frame(robot)
        self._rec = rr.RecordingStream(application_id, make_default=False)
        sinks: list[rr.FileSink | rr.GrpcSink] = []
        if path is not None:
            sinks.append(rr.FileSink(str(path)))
        if spawn:
            rr.spawn(connect=False, recording=self._rec, hide_welcome_screen=True)
            sinks.append(rr.GrpcSink("rerun+http://127.0.0.1:9876/proxy"))
        if connect is not None:
            sinks.append(rr.GrpcSink(connect))
        self._rec.set_sinks(*sinks)
        self._rec.send_recording_name(recording_name or robot.name)
        self._joints = self._log_robot()
        self._log_static()
        self._rec.send_blueprint(blueprint(robot, self._root), make_active=True, make_default=True)

        # 3-D pose decimation, limits rows and trail state (touched only by the writer).
        self._last_pose_bin = -math.inf
        self._limits_t = -math.inf
        self._limits_pending: tuple[float, float] | None = None
        self._prev_active = np.zeros(robot.nq, dtype=bool)
        self._prev_found = True
        self._last_message = ""
        self._last_message_row = -2
        self._trail = np.zeros((TRAIL_POINTS, 3), dtype=np.float32)
        self._trail_len = 0
        self._trail_last_t = -math.inf
        self._trail_sent_t = -math.inf
        self._trail_dirty = False
        self._trail_t = 0.0
        self._trail_wall = 0.0

        self._lock = threading.Lock()  # serialises rerun calls from the writer and callers
        self._free: queue.SimpleQueue[TickBuffer] = queue.SimpleQueue()
        self._pending: queue.Queue[TickBuffer | None] | None = None
        self._writer: threading.Thread | None = None
        self._error: BaseException | None = None
        if background:
            self._pending = queue.Queue()
            self._writer = threading.Thread(
                target=self._write_loop,
                args=(self._pending,),
                name=f"taskctl-recorder-{robot.name}",
                daemon=True,
            )
            self._writer.start()
            self._free.put(TickBuffer(self.flush_every, robot.nq))
        self._buf = TickBuffer(self.flush_every, robot.nq)
        atexit.register(close_at_exit, weakref.ref(self))

    # --- public API ------------------------------------------------------------------------

    def log_goal(self, time_s: float, goal: Goal, wall_s: float | None = None) -> None:
        """Log the goal frame (axes; a point if orientation is free) and "goal changed".

        wall_s: its wall-clock time [s since the epoch] (None: now).
        """
        self._check_open()
        position = np.asarray(goal.position, dtype=float)
        has_orientation = goal.quat_xyzw is not None
        quat = (
            np.asarray(goal.quat_xyzw, dtype=float)
            if has_orientation
            else np.array([0, 0, 0, 1.0])
        )
        idx = self._index([time_s], [time.time() if wall_s is None else wall_s])
        pos_txt = ", ".join(f"{v:.4f}" for v in position)
        text = f"goal changed: position [{pos_txt}] m"
        if goal.quat_xyzw is not None:
            text += ", quat_xyzw [" + ", ".join(f"{v:.4f}" for v in quat) + "]"
        else:
            text += ", orientation free"
        with self._lock:
            self._rec.send_columns(
                GOAL,
                indexes=idx,
                columns=[
                    *rr.Transform3D.columns(
                        translation=position[None, :],
                        quaternion=quat[None, :],
                        parent_frame=[self._root],
                        child_frame=[GOAL_FRAME],
                    ),
                    *rr.TransformAxes3D.columns(axis_length=[0.15 if has_orientation else 0.0]),
                ],
            )
            self._rec.send_columns(
                EVENTS, indexes=idx, columns=rr.TextLog.columns(text=[text], level=["INFO"])
            )

    def log_tick(self, time_s: float, q: FloatArray, result: TickResult) -> None:
        """Buffer one tick at sim time `time_s` [s]: q, result.qdot, errors, solver time, pose."""
        if self._buf.add(time_s, time.time(), q, result):
            self._dispatch()

    def log_batch(self, batch: TickBuffer) -> None:
        """Write a buffer of ticks filled elsewhere (record.recording_process), then flush."""
        self._check_open()
        with self._lock:
            self._write(batch)
            self._rec.flush()

    def log_event(self, time_s: float, level: str, text: str, wall_s: float | None = None) -> None:
        """Log a text entry (level e.g. "INFO", "WARN", "ERROR") on the events log at `time_s`.

        wall_s: its wall-clock time [s since the epoch] (None: now).
        """
        self._check_open()
        idx = self._index([time_s], [time.time() if wall_s is None else wall_s])
        with self._lock:
            self._rec.send_columns(
                EVENTS, indexes=idx, columns=rr.TextLog.columns(text=[text], level=[level.upper()])
            )

    def flush(self) -> None:
        """Send every buffered tick and wait until the sink has written it."""
        if self._closed:
            return
        if self._buf.n:
            self._dispatch()
        if self._pending is not None:
            self._pending.join()
        self._raise_writer_error()
        with self._lock:
            self._send_trail(force=True)
            self._write_limits(np.empty(0), np.empty(0), force=True)
            self._rec.flush()

    def close(self) -> None:
        """Flush buffered ticks, then close the sink (the file gets its footer). Idempotent."""
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._closed = True
            if self._pending is not None and self._writer is not None:
                self._pending.put(None)
                self._writer.join(timeout=10.0)
            self._rec.flush()
            self._rec.disconnect()

    # --- setup -----------------------------------------------------------------------------

    @staticmethod
    def _root_frame(robot: RobotModel) -> str:
        """Name of the URDF root link: the frame everything else is expressed in."""
        for frame in robot.model.frames:
            if frame.name != "universe" and frame.type == pin.FrameType.BODY:
                return str(frame.name)
        return "base_link"

    def _log_robot(self) -> list[_UrdfJoint]:
        """Log the URDF through Rerun's loader (static); return the moving joints to animate."""
        joints: list[_UrdfJoint] = []
        with tempfile.TemporaryDirectory(prefix="taskctl-urdf-") as tmp:
            urdf_path = Path(tmp) / f"{self.robot.name or 'robot'}.urdf"
            urdf_path.write_text(self.robot.urdf, encoding="utf-8")
            try:
                tree = UrdfTree.from_file_path(
                    urdf_path, URDF_PREFIX, static_transform_entity_path=TF_STATIC
                )
                tree.log_urdf_to_recording(self._rec)
                self._root = tree.root_link().name
            except Exception as exc:  # the loader raises bare exceptions; the skeleton remains
                logger.warning("rerun cannot load the URDF of %s: %s", self.robot.name, exc)
                return joints
        for index, name in enumerate(self.robot.joint_names):
            joint = tree.get_joint_by_name(name)
            if joint is None or joint.joint_type not in ("revolute", "continuous", "prismatic"):
                logger.warning("URDF joint %r is not drawn: not a moving joint in the URDF", name)
                continue
            axis = np.asarray(joint.axis, dtype=float)
            norm = float(np.linalg.norm(axis))
            joints.append(
                _UrdfJoint(
                    index=index,
                    parent=joint.parent_link,
                    child=joint.child_link,
                    origin_xyz=np.asarray(joint.origin_xyz, dtype=float),
                    origin_quat=rpy_to_quat_xyzw(*(float(v) for v in joint.origin_rpy)),
                    axis=axis / norm if norm > 0 else np.array([0.0, 0.0, 1.0]),
                    revolute=joint.joint_type != "prismatic",
                )
            )
        return joints

    def _log_static(self) -> None:
        """Static entities: frames, axes, series styles, the robot's description and URDF."""
        robot, rec = self.robot, self._rec
        names = list(robot.joint_names)
        colors = [_PALETTE[i % len(_PALETTE)] for i in range(robot.nq)]
        rec.log(WORLD, rr.CoordinateFrame(self._root), static=True)
        rec.log(SKELETON, rr.CoordinateFrame(self._root), static=True)
        rec.log(TRAIL, rr.CoordinateFrame(self._root), static=True)
        rec.log(EE, rr.CoordinateFrame(EE_FRAME), rr.TransformAxes3D(0.1), static=True)
        rec.log(
            GOAL,
            rr.CoordinateFrame(GOAL_FRAME),
            rr.Points3D([[0.0, 0.0, 0.0]], radii=0.012, colors=[(230, 60, 60)], labels=["goal"]),
            static=True,
        )
        rec.log(JOINT_POSITION, rr.SeriesLines(names=names, colors=colors), static=True)
        rec.log(JOINT_VELOCITY, rr.SeriesLines(names=names, colors=colors), static=True)
        for base in (JOINT_POSITION, JOINT_VELOCITY):
            for side in ("lower", "upper"):
                rec.log(
                    f"{base}/{side}",
                    rr.SeriesLines(
                        names=[f"{n} {side}" for n in names],
                        colors=colors,
                        widths=[0.5] * len(names),
                    ),
                    static=True,
                )
        rec.log(
            POSITION_ERROR,
            rr.SeriesLines(names=["distance [m]"], colors=[(214, 39, 40)]),
            static=True,
        )
        rec.log(
            ORIENTATION_ERROR,
            rr.SeriesLines(names=["alignment [rad]"], colors=[(31, 119, 180)]),
            static=True,
        )
        rec.log(SOLVE_TIME, rr.SeriesLines(names=["solve time [µs]"]), static=True)
        rec.log(ACTIVE_LIMITS, rr.SeriesLines(names=names, colors=colors), static=True)
        rec.log(FOUND, rr.SeriesLines(names=["found"]), static=True)
        rows = "\n".join(
            f"| {n} | {'revolute' if r else 'prismatic'} | {lo:.4g} | {up:.4g} | {v:.4g} |"
            for n, r, lo, up, v in zip(
                names, robot.revolute, robot.lower, robot.upper, robot.velocity_limit, strict=True
            )
        )
        doc = (
            f"# {robot.name}\n\nend effector: `{robot.end_effector_frame}`, root frame: "
            f"`{self._root}`\n\n| joint | type | lower | upper | max speed |\n"
            f"| --- | --- | --- | --- | --- |\n{rows}\n"
        )
        rec.log(INFO_ROBOT, rr.TextDocument(doc, media_type=rr.MediaType.MARKDOWN), static=True)
        rec.log(INFO_URDF, rr.TextDocument(robot.urdf, media_type=rr.MediaType.TEXT), static=True)

    # --- writing ---------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise ConfigError("recorder: already closed")

    @staticmethod
    def _index(
        t: Sequence[float] | FloatArray, wall: Sequence[float] | FloatArray
    ) -> list[rr.TimeColumn]:
        return [
            rr.TimeColumn(SIM_TIME, duration=np.asarray(t, dtype=float)),
            rr.TimeColumn(WALL_TIME, timestamp=np.asarray(wall, dtype=float)),
        ]

    def _dispatch(self) -> None:
        """Hand the full (or partial, on flush) buffer to the writer; continue in a fresh one."""
        self._check_open()
        full = self._buf
        if self._pending is None:
            with self._lock:
                self._write(full)
            full.reset()
            return
        self._raise_writer_error()
        try:
            self._buf = self._free.get_nowait()
        except queue.Empty:  # writer behind: never block the control loop, allocate
            self._buf = TickBuffer(self.flush_every, self.robot.nq)
        self._pending.put(full)

    def _write_loop(self, pending: queue.Queue[TickBuffer | None]) -> None:
        while True:
            b = pending.get()
            try:
                if b is None:
                    return
                with self._lock:
                    self._write(b)
                    self._rec.flush()
                b.reset()
                self._free.put(b)
            except BaseException as exc:  # reported to the caller on its next flush/dispatch
                self._error = exc
            finally:
                pending.task_done()

    def _raise_writer_error(self) -> None:
        if self._error is not None:
            exc, self._error = self._error, None
            raise ConfigError(f"recording {self.path}: writing failed: {exc}") from exc

    def _send(
        self,
        path: str,
        indexes: Sequence[rr.TimeColumn],
        columns: Iterable[rr.ComponentColumn],
    ) -> None:
        """send_columns; on the writer thread, then yield the GIL to the control loop."""
        self._rec.send_columns(path, indexes, columns)
        if threading.current_thread() is self._writer:
            time.sleep(0)

    def _write(self, b: TickBuffer) -> None:
        """Send one buffer's columns. Called with the lock held."""
        n = b.n
        if n == 0:
            return
        t, wall = b.t[:n], b.wall[:n]
        idx = self._index(t, wall)
        self._send(JOINT_POSITION, idx, rr.Scalars.columns(scalars=b.q[:n]))
        self._send(JOINT_VELOCITY, idx, rr.Scalars.columns(scalars=b.qdot[:n]))
        self._send(POSITION_ERROR, idx, rr.Scalars.columns(scalars=b.pos_err[:n]))
        self._send(ORIENTATION_ERROR, idx, rr.Scalars.columns(scalars=b.ori_err[:n]))
        for name, arr in b.tasks.items():
            self._send(f"{TASK_ERROR}/{name}", idx, rr.Scalars.columns(scalars=arr[:n]))
        self._send(SOLVE_TIME, idx, rr.Scalars.columns(scalars=b.solve_us[:n]))
        self._send(ACTIVE_LIMITS, idx, rr.Scalars.columns(scalars=b.active[:n].astype(np.float64)))
        self._send(FOUND, idx, rr.Scalars.columns(scalars=b.found[:n].astype(np.float64)))
        self._write_limits(t, wall)
        ee = b.ee[:n]
        self._send(
            EE,
            idx,
            rr.Transform3D.columns(
                translation=ee[:, :3, 3],
                quaternion=quat_xyzw_from_matrices(ee[:, :3, :3]),
                parent_frame=[self._root] * n,
                child_frame=[EE_FRAME] * n,
            ),
        )
        self._write_poses(b)
        self._update_trail(t, ee[:, :3, 3])
        self._send_trail(force=False)
        self._write_events(b)

    def _write_limits(self, t: FloatArray, wall: FloatArray, *, force: bool = False) -> None:
        """Limits as series: points at the first tick, then every LIMITS_PERIOD_S (flat lines).

        The last tick not yet covered is kept in `_limits_pending` and sent on flush().
        """
        if len(t):
            first = not math.isfinite(self._limits_t)
            if first or t[-1] - self._limits_t >= LIMITS_PERIOD_S:
                times = [float(t[0]), float(t[-1])] if first else [float(t[-1])]
                walls = [float(wall[0]), float(wall[-1])] if first else [float(wall[-1])]
                self._limits_t = float(t[-1])
                self._limits_pending = None
            else:
                self._limits_pending = (float(t[-1]), float(wall[-1]))
                return
        elif force and self._limits_pending is not None:
            times, walls = [self._limits_pending[0]], [self._limits_pending[1]]
            self._limits_t = times[0]
            self._limits_pending = None
        else:
            return
        idx = self._index(times, walls)
        k = len(times)
        robot = self.robot
        for path, values in (
            (f"{JOINT_POSITION}/lower", robot.lower),
            (f"{JOINT_POSITION}/upper", robot.upper),
            (f"{JOINT_VELOCITY}/lower", -robot.velocity_limit),
            (f"{JOINT_VELOCITY}/upper", robot.velocity_limit),
        ):
            self._send(path, idx, rr.Scalars.columns(scalars=np.tile(values, (k, 1))))

    def _pose_rows(self, t: FloatArray) -> NDArray[np.intp]:
        """Rows whose sim time starts a new POSE_PERIOD_S bin (at most one pose per bin)."""
        bins = (
            np.floor(t / POSE_PERIOD_S + 1e-6)
            if POSE_PERIOD_S > 0
            else np.arange(len(t), dtype=float)
        )
        prev = np.concatenate([[self._last_pose_bin], bins[:-1]])
        rows = np.nonzero(bins != prev)[0]
        self._last_pose_bin = float(bins[-1])
        return rows

    def _write_poses(self, b: TickBuffer) -> None:
        """URDF joint transforms (vectorised) and the FK skeleton at the pose rows."""
        rows = self._pose_rows(b.t[: b.n])
        if len(rows) == 0:
            return
        q = b.q[rows]
        m = len(rows)
        idx = self._index(b.t[rows], b.wall[rows])
        if self._joints:
            k = len(self._joints)
            translations = np.empty((m, k, 3))
            quats = np.empty((m, k, 4))
            for j, joint in enumerate(self._joints):
                value = q[:, joint.index]
                if joint.revolute:
                    half = 0.5 * value
                    axis_quat = np.empty((m, 4))
                    axis_quat[:, :3] = np.sin(half)[:, None] * joint.axis
                    axis_quat[:, 3] = np.cos(half)
                    quats[:, j] = _quat_multiply(joint.origin_quat, axis_quat)
                    translations[:, j] = joint.origin_xyz
                else:
                    quats[:, j] = joint.origin_quat
                    translations[:, j] = joint.origin_xyz + value[:, None] * _rotate(
                        joint.origin_quat, joint.axis
                    )
            rep = [
                rr.TimeColumn(SIM_TIME, duration=np.repeat(b.t[rows], k)),
                rr.TimeColumn(WALL_TIME, timestamp=np.repeat(b.wall[rows], k)),
            ]
            self._send(
                JOINT_TRANSFORMS,
                rep,
                rr.Transform3D.columns(
                    translation=translations.reshape(-1, 3),
                    quaternion=quats.reshape(-1, 4),
                    parent_frame=[jt.parent for jt in self._joints] * m,
                    child_frame=[jt.child for jt in self._joints] * m,
                ),
            )
        model, data = self.robot.model, self._data
        njoints = model.njoints
        points = np.empty((m, njoints + 1, 3), dtype=np.float32)
        ee_id = self.robot.end_effector_id
        for r in range(m):
            pin.forwardKinematics(model, data, q[r])
            pin.updateFramePlacement(model, data, ee_id)
            for j in range(njoints):
                points[r, j] = data.oMi[j].translation
            points[r, njoints] = data.oMf[ee_id].translation
        self._send(
            SKELETON,
            idx,
            [
                *rr.LineStrips3D.columns(
                    strips=points,
                    radii=np.full(m, 0.006, dtype=np.float32),
                    colors=np.full(m, 0x5A6E82FF, dtype=np.uint32),
                ).partition(np.ones(m, dtype=np.int32)),
            ],
        )

    def _update_trail(self, t: FloatArray, positions: FloatArray) -> None:
        for r in range(len(t)):
            if t[r] - self._trail_last_t < TRAIL_PERIOD_S and t[r] >= self._trail_last_t:
                continue
            self._trail_last_t = float(t[r])
            if self._trail_len == TRAIL_POINTS:
                self._trail[:-1] = self._trail[1:]
                self._trail_len -= 1
            self._trail[self._trail_len] = positions[r]
            self._trail_len += 1
            self._trail_dirty = True
        self._trail_t = float(t[-1])
        self._trail_wall = time.time()

    def _send_trail(self, *, force: bool) -> None:
        if not self._trail_dirty or self._trail_len < 2:
            return
        t = self._trail_t
        if not force and t - self._trail_sent_t < TRAIL_SEND_PERIOD_S:
            return
        self._trail_sent_t = t
        self._trail_dirty = False
        self._send(
            TRAIL,
            self._index([t], [self._trail_wall]),
            rr.LineStrips3D.columns(
                strips=self._trail[None, : self._trail_len],
                radii=[0.003],
                colors=[0xE6A01EFF],
            ).partition([1]),
        )

    def _write_events(self, b: TickBuffer) -> None:
        """Derive events: a joint reaching a limit, holds (solver failed), tick messages."""
        n = b.n
        texts: list[tuple[int, str, str]] = []
        active = b.active[:n]
        prev = np.vstack([self._prev_active[None, :], active[:-1]])
        for r, j in zip(*np.nonzero(active & ~prev), strict=True):
            name = self.robot.joint_names[int(j)]
            texts.append((int(r), "WARN", f"joint {name!r}: limit reached (q = {b.q[r, j]:.4f})"))
        found = b.found[:n]
        prev_found = np.concatenate([[self._prev_found], found[:-1]])
        hold_starts = {int(r) for r in np.nonzero(~found & prev_found)[0]}
        messages = dict(b.messages)
        for r in sorted(hold_starts - messages.keys()):
            texts.append((r, "WARN", "hold: no step found"))
        for r in np.nonzero(found & ~prev_found)[0]:
            texts.append((int(r), "INFO", "resumed: solver found a step"))
        for r, msg in sorted(messages.items()):  # a message repeated tick after tick: once
            if r in hold_starts:
                texts.append((r, "WARN", f"hold: {msg}"))
            elif msg != self._last_message or r - 1 != self._last_message_row:
                texts.append((r, "INFO", msg))
            self._last_message, self._last_message_row = msg, r
        self._last_message_row -= n  # row numbers restart in the next buffer
        self._prev_active = active[-1].copy()
        self._prev_found = bool(found[-1])
        if not texts:
            return
        texts.sort(key=lambda e: e[0])
        rows = [e[0] for e in texts]
        self._send(
            EVENTS,
            self._index(b.t[rows], b.wall[rows]),
            rr.TextLog.columns(text=[e[2] for e in texts], level=[e[1] for e in texts]),
        )


class RecordingData:
    """A recording read back with Rerun's reader (rerun.chunk.RrdReader), indexed by entity.

    For scripts and tests that need the logged numbers (e.g. the docs figure); a file without
    a footer (the process was killed) is read by scanning, up to its last complete chunk.
    """

    def __init__(self, path: Path) -> None:
        import warnings

        from rerun.chunk import RrdReader

        self.path = Path(path)
        self._temporal: dict[str, list[Any]] = {}
        self._static: dict[str, list[Any]] = {}
        with warnings.catch_warnings():  # "no footer": expected after a crash, still readable
            warnings.simplefilter("ignore", category=rr.error_utils.RerunWarning)
            reader = RrdReader(self.path)
            for chunk in reader.stream():
                target = self._static if chunk.is_static else self._temporal
                target.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())

    @property
    def entities(self) -> set[str]:
        """Every entity path in the recording (with a leading '/')."""
        return set(self._temporal) | set(self._static)

    def column(self, entity: str, component: str) -> tuple[FloatArray, list[Any]]:
        """(sim_time [s], values) of a temporal component, in time order."""
        times: list[FloatArray] = []
        values: list[Any] = []
        for batch in self._temporal.get(_abs(entity), []):
            if component in batch.schema.names and SIM_TIME in batch.schema.names:
                times.append(batch.column(SIM_TIME).cast("int64").to_numpy() / 1e9)
                values.extend(batch.column(component).to_pylist())
        if not times:
            return np.empty(0), []
        t = np.concatenate(times)
        order = np.argsort(t, kind="stable")
        return t[order], [values[i] for i in order]

    def scalars(self, entity: str) -> tuple[FloatArray, FloatArray]:
        """(sim_time [s], values (rows, k)) of a Scalars entity; NaN where a value is null."""
        t, rows = self.column(entity, "Scalars:scalars")
        clean = [[math.nan if v is None else v for v in row] for row in rows]
        return t, np.array(clean, dtype=float).reshape(len(t), -1)

    def static(self, entity: str, component: str) -> list[Any]:
        """Values of a static component (last logged first row), [] if absent."""
        for batch in reversed(self._static.get(_abs(entity), [])):
            if component in batch.schema.names:
                return list(batch.column(component).to_pylist()[-1] or [])
        return []


def _abs(entity: str) -> str:
    return entity if entity.startswith("/") else "/" + entity


def close_at_exit(ref: weakref.ref[Any]) -> None:
    """Atexit hook of a recorder (Recorder, RecorderProcess): close it if still open."""
    recorder = ref()
    if recorder is not None and not recorder.closed:
        try:
            recorder.close()
        except Exception:  # interpreter shutdown: report, never raise
            logger.exception("closing the recording at exit failed")


def blueprint(robot: RobotModel, root_frame: str) -> rrb.Blueprint:
    """The seed's layout: task errors beside the 3-D robot; joint positions and velocities below.

    The 3-D view is drawn in `root_frame`, the URDF's root link.
    """
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.TimeSeriesView(
                    origin="errors",
                    contents=[f"+ /{POSITION_ERROR}", f"+ /{ORIENTATION_ERROR}"],
                    name="Task error",
                ),
                rrb.Spatial3DView(
                    origin=WORLD,
                    name=f"{robot.name} in 3-D",
                    spatial_information=rrb.SpatialInformation(target_frame=root_frame),
                ),
                column_shares=[1.0, 1.0],
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin=JOINT_POSITION, name="Joint positions (limits thin)"),
                rrb.TimeSeriesView(origin=JOINT_VELOCITY, name="Joint velocities (limits thin)"),
                rrb.Tabs(
                    rrb.TimeSeriesView(origin=TASK_ERROR, name="Task error components"),
                    rrb.TimeSeriesView(origin="solver", name="Solver"),
                    rrb.TextLogView(origin=EVENTS, name="Events"),
                    rrb.TextDocumentView(origin="info", name="Robot"),
                ),
            ),
            row_shares=[3.0, 2.0],
        ),
        collapse_panels=False,
    )
