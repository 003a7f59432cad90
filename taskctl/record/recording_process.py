"""RecorderProcess: a Recorder in a child process, so Rerun never holds the control loop's GIL.

In `taskctl serve` a Recorder on a thread of the control process costs the loop its tail: the
Rerun SDK holds the GIL while it converts and sends a batch, and the loop waits for it (tick
lateness p99 of about 0.5 ms at 1 kHz). RecorderProcess has the Recorder's interface; the
parent only fills preallocated tick buffers (`TickBuffer.add`, a few µs) and a sender thread
pickles each full buffer into a pipe. A child process (multiprocessing "spawn") rebuilds the
robot model from its URDF and runs a `Recorder` that writes the buffers.

Shutdown: `close()` sends what is buffered and waits for the child to close the file. When the
parent dies without closing (SIGKILL, a crash), the child sees the pipe close and closes the
file too: only the parent's unsent buffer (at most `flush_every` ticks) is lost. The child
ignores SIGINT and SIGTERM (a Ctrl-C or a systemd stop reaches the whole process group) and
stops when its parent does. It runs at niceness +10: on a busy machine the control path wins.
"""

from __future__ import annotations

import atexit
import itertools
import logging
import multiprocessing
import os
import queue
import signal
import sys
import threading
import time
import weakref
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from taskctl.closing import Closing
from taskctl.control.controller import TickResult
from taskctl.errors import ConfigError
from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel
from taskctl.record.destination import check_recording_target, close_at_exit
from taskctl.record.tick_buffer import TickBuffer, Tracking, wrapped_joints

FloatArray = NDArray[np.float64]

logger = logging.getLogger(__name__)

START_TIMEOUT_S = 60.0
"""How long the child may take to start (import Rerun and Pinocchio, open the sinks)."""

RECORDER_NICE = 10
"""The recording process's niceness increment: on a busy machine it yields the CPU to the
control loop's Zenoh threads (goal and state delivery) and to other processes' loops."""

REPLY_TIMEOUT_S = 60.0
"""How long flush() and close() wait for the child to write what it was sent."""


def _robot_spec(robot: RobotModel) -> dict[str, Any]:
    """What the child needs to rebuild `robot` (RobotModel.from_urdf arguments)."""
    return {
        "urdf": robot.urdf,
        "end_effector_frame": robot.end_effector_frame,
        "name": robot.name,
        "initial_q": np.array(robot.initial_q),
        "rest_q": np.array(robot.rest_q),
        "velocity_limit": np.array(robot.velocity_limit),
    }


def _child_main(
    inbox: Connection, replies: Connection, spec: dict[str, Any], options: dict[str, Any]
) -> None:
    """The child: a Recorder fed from `inbox` until "close" or until the parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:  # recording is best effort: below the control loops and Zenoh's threads for the CPU
        os.nice(RECORDER_NICE)
    except OSError:
        pass
    from taskctl.record.recording import Recorder

    try:
        robot = RobotModel.from_urdf(**spec)
        recorder = Recorder(robot, background=False, **options)
    except Exception as exc:
        replies.send(("error", str(exc)))
        return
    replies.send(("ready",))
    try:
        while True:
            try:
                message = inbox.recv()
            except (EOFError, OSError):  # the parent is gone: close the file
                break
            kind = message[0]
            if kind == "ticks":
                recorder.log_batch(message[1])
            elif kind == "goal":
                recorder.log_goal(message[1], message[3], wall_s=message[2])
            elif kind == "event":
                recorder.log_event(message[1], message[3], message[4], wall_s=message[2])
            elif kind == "collision":
                recorder.log_collision(message[1], message[3], wall_s=message[2])
            elif kind == "flush":
                recorder.flush()
                replies.send(("flushed", message[1]))
            elif kind == "close":
                break
    except Exception as exc:
        print(
            f"taskctl serve: error: recording {options.get('path')}: {exc}",
            file=sys.stderr,
            flush=True,
        )
        try:
            replies.send(("error", str(exc)))
        except OSError:
            pass
    finally:
        recorder.close()
        try:
            replies.send(("closed",))
        except OSError:
            pass


class RecorderProcess(Closing):
    """A `taskctl.record.recording.Recorder` run in a child process (see the module doc).

    Same arguments and methods as Recorder (log_goal, log_tick, log_event, log_collision, flush,
    close). A
    failure of the child (it died, it could not write) is raised as ConfigError from the next
    call that hands it data; a failure to start is raised here.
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
    ) -> None:
        self.path = check_recording_target(path, spawn, connect, flush_every)
        self.robot = robot
        self.flush_every = int(flush_every)
        self._closed = False
        self._error: BaseException | None = None
        context = multiprocessing.get_context("spawn")
        inbox_reader, self._inbox = context.Pipe(duplex=False)
        self._replies, replies_writer = context.Pipe(duplex=False)
        options = {
            "path": self.path,
            "spawn": spawn,
            "connect": connect,
            "application_id": application_id,
            "recording_name": recording_name,
            "flush_every": self.flush_every,
        }
        self._process = context.Process(
            target=_child_main,
            args=(inbox_reader, replies_writer, _robot_spec(robot), options),
            name=f"taskctl-recorder-{robot.name}",
        )
        self._process.start()
        inbox_reader.close()
        replies_writer.close()
        reply = self._reply(START_TIMEOUT_S)
        if reply is None or reply[0] != "ready":
            self._process.join(5.0)
            if self._process.is_alive():
                self._process.kill()
            why = "did not start" if reply is None else str(reply[-1])
            raise ConfigError(f"recording {self.path or recording_name}: {why}")
        self._tokens = itertools.count(1)
        self._free: queue.SimpleQueue[TickBuffer] = queue.SimpleQueue()
        self._free.put(TickBuffer(self.flush_every, robot.nq))
        self._buf = TickBuffer(self.flush_every, robot.nq)
        self._tracking = Tracking(
            robot.nq, wrapped_joints(robot.lower, robot.upper, robot.revolute)
        )
        self._outbox: queue.SimpleQueue[tuple[Any, ...] | None] = queue.SimpleQueue()
        self._sender = threading.Thread(
            target=self._send_loop, name=f"taskctl-recorder-send-{robot.name}", daemon=True
        )
        self._sender.start()
        atexit.register(close_at_exit, weakref.ref(self))

    # --- the Recorder interface ------------------------------------------------------------

    def log_goal(self, time_s: float, goal: Goal) -> None:
        """Record the goal frame and "goal changed" at sim time `time_s` [s]."""
        self._post(("goal", time_s, time.time(), goal))

    def log_tick(
        self,
        time_s: float,
        q: FloatArray,
        result: TickResult,
        qdot_measured: FloatArray | None = None,
    ) -> None:
        """Buffer one tick; every `flush_every` ticks the buffer goes to the child."""
        tracking = self._tracking.update(q, qdot_measured, result)
        if self._buf.add(time_s, time.time(), q, result, tracking):
            self._dispatch()

    def log_event(self, time_s: float, level: str, text: str) -> None:
        """Record a text entry on the events log at `time_s`."""
        self._post(("event", time_s, time.time(), level, text))

    def log_collision(self, time_s: float, scene: dict[str, Any]) -> None:
        """Draw collision geometry at `time_s` (Recorder.log_collision)."""
        self._post(("collision", time_s, time.time(), scene))

    def flush(self) -> None:
        """Send every buffered tick and wait until the child has written it."""
        if self._closed:
            return
        if self._buf.n:
            self._dispatch()
        token = next(self._tokens)
        self._post(("flush", token))
        deadline = time.monotonic() + REPLY_TIMEOUT_S
        while True:
            reply = self._reply(deadline - time.monotonic())
            if reply is None:
                self._fail(ConfigError("the recording process did not answer"))
            elif reply[0] == "flushed" and reply[1] == token:
                return
            elif reply[0] == "error":
                self._fail(ConfigError(str(reply[1])))

    def close(self) -> None:
        """Send what is buffered, let the child close the file, wait for it. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._buf.n and self._error is None:
            self._outbox.put(("ticks", self._buf))
        self._outbox.put(("close",))
        self._outbox.put(None)
        self._sender.join(REPLY_TIMEOUT_S)
        self._process.join(REPLY_TIMEOUT_S)
        if self._process.is_alive():  # pragma: no cover - a child stuck in the sink
            logger.error("recording %s: the recording process did not exit; killed", self.path)
            self._process.kill()
            self._process.join(5.0)
        self._inbox.close()
        self._replies.close()

    # --- plumbing --------------------------------------------------------------------------

    def _post(self, message: tuple[Any, ...]) -> None:
        if self._closed:
            raise ConfigError("recorder: already closed")
        self._check()
        self._outbox.put(message)

    def _dispatch(self) -> None:
        """Queue the full buffer for the sender; continue in a free (or new) one."""
        full = self._buf
        try:
            self._buf = self._free.get_nowait()
        except queue.Empty:  # the sender is behind: never block the control loop, allocate
            self._buf = TickBuffer(self.flush_every, self.robot.nq)
        self._post(("ticks", full))

    def _send_loop(self) -> None:
        while (message := self._outbox.get()) is not None:
            if self._error is None:
                try:
                    self._inbox.send(message)
                except (OSError, ValueError) as exc:  # the child is gone
                    self._error = exc
            if message[0] == "ticks":
                message[1].reset()
                self._free.put(message[1])

    def _reply(self, timeout_s: float) -> tuple[Any, ...] | None:
        """The child's next reply, or None after `timeout_s` or when it is gone."""
        try:
            if not self._replies.poll(max(timeout_s, 0.0)):
                return None
            reply: tuple[Any, ...] = self._replies.recv()
        except (EOFError, OSError):
            return None
        return reply

    def _check(self) -> None:
        """Raise ConfigError when the child failed or died."""
        if self._error is None:
            try:
                if self._replies.poll(0.0):
                    reply = self._replies.recv()
                    if reply[0] == "error":
                        self._error = ConfigError(str(reply[1]))
            except (EOFError, OSError) as exc:
                self._error = exc
        if self._error is None and not self._process.is_alive():
            self._error = ConfigError(f"exit code {self._process.exitcode}")
        if self._error is not None:
            self._fail(self._error)

    def _fail(self, exc: BaseException) -> None:
        self._error = exc
        raise ConfigError(f"recording {self.path}: the recording process failed: {exc}") from exc
