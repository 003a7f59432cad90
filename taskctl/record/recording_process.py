"""RecorderProcess: a Recorder in a child process, so Rerun never holds the control loop's GIL.

In `taskctl serve` a Recorder on a thread of the control process costs the loop its tail: the
Rerun SDK holds the GIL while it converts and sends a batch, and the loop waits for it (tick
lateness p99 of about 0.5 ms at 1 kHz). RecorderProcess has the Recorder's interface; the
parent only fills preallocated tick buffers (`TickBuffer.add`, a few µs) and a sender thread
pickles each full buffer into a pipe. A child process (multiprocessing "spawn") rebuilds the
robot model from its URDF and runs a `Recorder` that writes the buffers.

A child that falls behind (a busy machine: it runs at niceness +10, so the control path wins
the CPU) catches up: the sender hands it the whole backlog at once, up to MAX_MERGED_BATCHES
buffers in one message, and the child writes them as one buffer (tick_buffer.merge_batches),
which costs Rerun a fraction per tick of writing them one by one. A child that cannot catch up
costs bounded memory: past MAX_QUEUED waiting messages buffers are dropped and counted (one
warning line; a WARN event in the recording marks the gap).

Shutdown is bounded: `close()` hands over what is buffered and gives the child STOP_WRITE_S to
write its backlog, then STOP_CLOSE_S to close the file (STOP_BOUND_S in all). Ticks the child
has not written by then are dropped, not waited for: it logs a WARN event saying how many into
the recording, closes the file (a valid .rrd with its footer), and close() logs one warning
line with the count (`dropped_ticks`). Where permitted (CAP_SYS_NICE) close() first gives the
child the parent's niceness back, so that on a busy machine it gets the CPU to finish. A child
that does not close the file within the bound (stopped, stuck in the sink) is killed; the file
then has no footer and reads back up to its last batch (record.reader). When the parent dies
without closing (SIGKILL, a crash), the child sees the pipe close and closes the file too: only
the parent's unsent buffer (at most `flush_every` ticks) is lost. The child ignores SIGINT and
SIGTERM (a Ctrl-C or a systemd stop reaches the whole process group) and stops when its parent
does.
"""

from __future__ import annotations

import atexit
import itertools
import logging
import math
import multiprocessing
import os
import queue
import signal
import sys
import threading
import time
import weakref
from multiprocessing.connection import Connection
from multiprocessing.sharedctypes import Synchronized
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
from taskctl.record.tick_buffer import (
    DroppedTicks,
    TickBuffer,
    Tracking,
    merge_batches,
    wrapped_joints,
)

FloatArray = NDArray[np.float64]

logger = logging.getLogger(__name__)

START_TIMEOUT_S = 60.0
"""How long the child may take to start (import Rerun and Pinocchio, open the sinks)."""

RECORDER_NICE = 10
"""The recording process's niceness increment: on a busy machine it yields the CPU to the
control loop's Zenoh threads (goal and state delivery) and to other processes' loops."""

REPLY_TIMEOUT_S = 60.0
"""How long flush() waits for the child to write what it was sent."""

STOP_WRITE_S = 2.0
"""close(): how long the child may go on writing its backlog [s]; ticks left are dropped."""

STOP_CLOSE_S = 3.0
"""close(): then how long the child has to close the file [s] before it is killed."""

STOP_BOUND_S = STOP_WRITE_S + STOP_CLOSE_S
"""close() returns within this [s] (plus a kill and reap), whatever the child's backlog."""

MAX_MERGED_BATCHES = 10
"""The sender joins up to this many queued buffers into one message (a backlog catching up)."""

MAX_QUEUED = 50
"""Messages queued for the sender at most (5 s of ticks in serve's 0.1 s batches): a buffer
that finds the queue this long is dropped and counted instead, so that a starved child costs
the parent bounded memory (and a bounded backlog to write at the stop)."""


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


def _child_entry(*args: Any) -> None:
    """The child process: _child_main, then exit at once (the file is closed by then).

    os._exit skips the interpreter's teardown (Rerun's and Pinocchio's), which took seconds at
    niceness +10 on a busy machine while serve waited for it.
    """
    _child_main(*args)
    os._exit(0)


def _child_main(
    inbox: Connection,
    replies: Connection,
    spec: dict[str, Any],
    options: dict[str, Any],
    stop_by: Synchronized[float],
    written: Synchronized[int],
) -> None:
    """A Recorder fed from `inbox` until "close" or until the parent is gone.

    stop_by: a time.monotonic() [s] after which tick buffers are dropped, not written (the
    parent sets it when it closes); written: ticks written so far, for the parent to read.
    """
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
    dropped = DroppedTicks()
    try:
        while True:
            try:
                message = inbox.recv()
            except (EOFError, OSError):  # the parent is gone: close the file
                break
            kind = message[0]
            if kind == "ticks":
                for batch in merge_batches(message[1]):
                    if time.monotonic() > stop_by.value:
                        dropped.add(batch)
                        continue
                    recorder.log_batch(batch)
                    written.value += batch.n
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
        if dropped.n:
            why = f"the recorder was behind when the session stopped ({STOP_WRITE_S:g} s)"
            recorder.log_event(
                dropped.t_first, "WARN", dropped.text(why), wall_s=dropped.wall_first
            )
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
            replies.send(("closed", written.value))
        except OSError:
            pass


class RecorderProcess(Closing):
    """A `taskctl.record.recording.Recorder` run in a child process (see the module doc).

    Same arguments and methods as Recorder (log_goal, log_tick, log_event, log_collision, flush,
    close), plus begin_close(). A failure of the child (it died, it could not write) is raised
    as ConfigError from the next call that hands it data; a failure to start is raised here.
    After close(): `dropped_ticks`, the ticks handed over but not written (0 normally), and
    `complete`, whether the child closed the file (False: it was killed, no footer).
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
        self._closing = False
        self._error: BaseException | None = None
        self.dropped_ticks = 0
        self.complete = False
        self._handed = 0  # ticks queued for the child (the final partial buffer included)
        self._close_by = math.inf
        self._shed = DroppedTicks()  # the current run of buffers dropped (MAX_QUEUED)
        self._shed_warned = False
        context = multiprocessing.get_context("spawn")
        self._stop_by: Synchronized[float] = context.Value("d", math.inf, lock=False)
        self._written: Synchronized[int] = context.Value("q", 0, lock=False)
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
            target=_child_entry,
            args=(
                inbox_reader,
                replies_writer,
                _robot_spec(robot),
                options,
                self._stop_by,
                self._written,
            ),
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
        if self._closing:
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

    def begin_close(self) -> None:
        """Hand over what is buffered and start the stop clock (STOP_BOUND_S); do not wait.

        For closing several recorders at once: begin_close() each, then close() each.
        """
        if self._closing:
            return
        self._closing = True
        now = time.monotonic()
        self._stop_by.value = now + STOP_WRITE_S
        self._close_by = now + STOP_BOUND_S
        if self._buf.n and self._error is None:
            self._handed += self._buf.n
            self._outbox.put(("ticks", self._buf))
        self._outbox.put(("close",))
        self._outbox.put(None)
        self._raise_child_priority()

    def _raise_child_priority(self) -> None:
        """Give the child our niceness back (needs CAP_SYS_NICE; else it stays +10).

        At +10 on a busy machine it gets a few percent of a core: too little for the bound.
        """
        pid = self._process.pid
        if pid is None or not self._process.is_alive():
            return
        try:
            os.setpriority(os.PRIO_PROCESS, pid, os.getpriority(os.PRIO_PROCESS, 0))
        except OSError as exc:  # not permitted (or the child just exited)
            logger.debug(
                "recording %s: the recording process keeps niceness +10: %s", self.path, exc
            )

    def close(self) -> None:
        """begin_close(), then wait for the child to close the file, at most STOP_BOUND_S.

        Ticks not written by then are counted in `dropped_ticks` and reported in one warning
        line; a child still running at the bound is killed. Idempotent.
        """
        self.begin_close()
        if self._closed:
            return
        self._closed = True
        while not self.complete:
            reply = self._reply(self._close_by - time.monotonic())
            if reply is None:
                break
            self.complete = reply[0] == "closed"
        self._process.join(1.0 if self.complete else 0.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(5.0)
        self._sender.join(1.0)  # unblocked: the pipe's reader is gone
        self._inbox.close()
        self._replies.close()
        self.dropped_ticks = max(0, self._handed - self._written.value)
        if not self.complete:
            logger.warning(
                "recording %s: the recording process did not close the file within %g s "
                "(killed if still running); up to %d of %d ticks not written (a batch may be "
                "in part); the file has no footer and reads back up to its last batch",
                self.path, STOP_BOUND_S, self.dropped_ticks, self._handed,
            )  # fmt: skip
        elif self.dropped_ticks:
            logger.warning(
                "recording %s: %d of %d ticks not written (the newest): the recording process "
                "was behind when stopping and had %g s to catch up; the file is complete up to "
                "them",
                self.path, self.dropped_ticks, self._handed, STOP_WRITE_S,
            )  # fmt: skip

    # --- plumbing --------------------------------------------------------------------------

    def _post(self, message: tuple[Any, ...]) -> None:
        if self._closing:
            raise ConfigError("recorder: already closed")
        self._check()
        self._outbox.put(message)

    def _dispatch(self) -> None:
        """Queue the full buffer for the sender; continue in a free (or new) one.

        With MAX_QUEUED messages already waiting the buffer is dropped and counted (one warning
        line, the first time); once the queue is shorter, a WARN event marks the gap.
        """
        full = self._buf
        n = full.n
        if self._outbox.qsize() >= MAX_QUEUED:
            self._shed_buffer(full)
            self._handed += n
            return
        if self._shed.n:
            shed, self._shed = self._shed, DroppedTicks()
            text = shed.text(f"the recorder was {MAX_QUEUED} batches behind")
            self._post(("event", shed.t_first, shed.wall_first, "WARN", text))
        try:
            self._buf = self._free.get_nowait()
        except queue.Empty:  # the sender is behind: never block the control loop, allocate
            self._buf = TickBuffer(self.flush_every, self.robot.nq)
        self._post(("ticks", full))
        self._handed += n  # counted from n: the sender may have reset `full` already

    def _shed_buffer(self, full: TickBuffer) -> None:
        """Drop `full` (the child is MAX_QUEUED messages behind): count it, reuse the buffer."""
        self._shed.add(full)
        if not self._shed_warned:
            self._shed_warned = True
            logger.warning(
                "recording %s: the recording process is %d batches behind; dropping ticks "
                "until it catches up (counted when the recording closes)",
                self.path, MAX_QUEUED,
            )  # fmt: skip
        full.reset()

    def _send_loop(self) -> None:
        """Pipe each message to the child; consecutive tick buffers go together (a backlog)."""
        held: tuple[Any, ...] | None = None
        while True:
            message = held if held is not None else self._outbox.get()
            held = None
            if message is None:
                return
            if message[0] == "ticks":
                batches = [message[1]]
                while len(batches) < MAX_MERGED_BATCHES:
                    try:
                        following = self._outbox.get_nowait()
                    except queue.Empty:
                        break
                    if following is None or following[0] != "ticks":
                        held = following
                        if following is None:  # the end: send these, then stop
                            held = ("end",)
                        break
                    batches.append(following[1])
                message = ("ticks", batches)
            if message[0] == "end":
                return
            if self._error is None:
                try:
                    self._inbox.send(message)
                except (OSError, ValueError) as exc:  # the child is gone
                    self._error = exc
            if message[0] == "ticks":
                for batch in message[1]:
                    batch.reset()
                    self._free.put(batch)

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
