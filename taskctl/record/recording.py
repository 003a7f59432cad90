"""Recorder: a taskctl session as a Rerun recording (.rrd), a live viewer, or both.

Every tick is buffered in preallocated numpy arrays (record.tick_buffer) and sent with
`send_columns` every `flush_every` ticks (one `rr.log` per value costs ~1 ms a tick; columns
cost a few µs). Each Recorder owns its own `rr.RecordingStream`, so several robots in one
process each get their own file. What goes where: record.entities; the layout sent into the
recording: record.blueprint; reading a recording back: record.reader.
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
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import rerun as rr
from numpy.typing import NDArray
from rerun.urdf import UrdfTree

from taskctl.closing import Closing
from taskctl.control.controller import TickResult
from taskctl.errors import ConfigError
from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel
from taskctl.record.blueprint import blueprint
from taskctl.record.collision_drawing import draw_scene
from taskctl.record.destination import check_recording_target, close_at_exit
from taskctl.record.entities import (
    ACTIVE_LIMITS,
    EE,
    EE_FRAME,
    EVENTS,
    FOUND,
    GOAL,
    GOAL_FRAME,
    JOINT_POSITION,
    JOINT_POSITION_COMMANDED,
    JOINT_TRANSFORMS,
    JOINT_VELOCITY,
    JOINT_VELOCITY_MEASURED,
    LIMITS_PERIOD_S,
    ORIENTATION_ERROR,
    POSITION_ERROR,
    SIM_TIME,
    SKELETON,
    SOLVE_TIME,
    TASK_ERROR,
    TF_STATIC,
    TRACKING_POSITION,
    TRACKING_VELOCITY,
    TRAIL,
    URDF_PREFIX,
    WALL_TIME,
)
from taskctl.record.events import EventDeriver
from taskctl.record.poses import (
    PoseBins,
    UrdfJoint,
    joint_transforms,
    quat_xyzw_from_matrices,
    skeleton_points,
    urdf_joints,
)
from taskctl.record.static import log_static
from taskctl.record.tick_buffer import TickBuffer, Tracking, wrapped_joints
from taskctl.record.trail import Trail

FloatArray = NDArray[np.float64]

logger = logging.getLogger(__name__)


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
        log_static(self._rec, robot, self._root)
        self._rec.send_blueprint(blueprint(robot, self._root), make_active=True, make_default=True)

        # 3-D pose decimation, limits rows, events and trail state (touched only by the writer).
        self._pose_bins = PoseBins()
        self._limits_t = -math.inf
        self._limits_pending: tuple[float, float] | None = None
        self._events = EventDeriver(robot)
        self._trail = Trail()

        self._closest_pair: tuple[str, ...] | None = None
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
        self._tracking = Tracking(
            robot.nq, wrapped_joints(robot.lower, robot.upper, robot.revolute)
        )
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

    def log_tick(
        self,
        time_s: float,
        q: FloatArray,
        result: TickResult,
        qdot_measured: FloatArray | None = None,
    ) -> None:
        """Buffer one tick at sim time `time_s` [s]: q, result.qdot, errors, solver time, pose.

        q and qdot_measured are the robot's measured state; with the previous tick's command
        they give the tracking error (record.tick_buffer.Tracking).
        """
        tracking = self._tracking.update(q, qdot_measured, result)
        if self._buf.add(time_s, time.time(), q, result, tracking):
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

    def log_collision(
        self, time_s: float, scene: dict[str, Any], wall_s: float | None = None
    ) -> None:
        """Draw collision geometry at `time_s` (taskctl.record.collision_drawing.draw_scene)."""
        self._check_open()
        wall = time.time() if wall_s is None else wall_s
        with self._lock:
            self._closest_pair = draw_scene(
                self._rec, self._root, scene, time_s, wall, self._closest_pair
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

    def _log_robot(self) -> list[UrdfJoint]:
        """Log the URDF through Rerun's loader (static); return the moving joints to animate."""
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
                return []
        return urdf_joints(tree, self.robot)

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
        self._send(JOINT_POSITION_COMMANDED, idx, rr.Scalars.columns(scalars=b.q_cmd[:n]))
        self._send(JOINT_VELOCITY_MEASURED, idx, rr.Scalars.columns(scalars=b.qdot_meas[:n]))
        self._send(TRACKING_POSITION, idx, rr.Scalars.columns(scalars=b.track_q[:n]))
        self._send(TRACKING_VELOCITY, idx, rr.Scalars.columns(scalars=b.track_qdot[:n]))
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
        self._trail.add(t, ee[:, :3, 3])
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

    def _write_poses(self, b: TickBuffer) -> None:
        """URDF joint transforms and the FK skeleton at the pose rows (record.poses)."""
        rows = self._pose_bins.rows(b.t[: b.n])
        if len(rows) == 0:
            return
        q = b.q[rows]
        m = len(rows)
        idx = self._index(b.t[rows], b.wall[rows])
        if self._joints:
            k = len(self._joints)
            translations, quats = joint_transforms(self._joints, q)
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
        points = skeleton_points(self.robot, self._data, q)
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

    def _send_trail(self, *, force: bool) -> None:
        trail = self._trail
        if not trail.due(force=force):
            return
        self._send(
            TRAIL,
            self._index([trail.t], [trail.wall]),
            rr.LineStrips3D.columns(
                strips=trail.points[None, : trail.length],
                radii=[0.003],
                colors=[0xE6A01EFF],
            ).partition([1]),
        )

    def _write_events(self, b: TickBuffer) -> None:
        """Limits reached, holds and tick messages of the buffer (record.events)."""
        texts = self._events.derive(b)
        if not texts:
            return
        rows = [e[0] for e in texts]
        self._send(
            EVENTS,
            self._index(b.t[rows], b.wall[rows]),
            rr.TextLog.columns(text=[e[2] for e in texts], level=[e[1] for e in texts]),
        )
