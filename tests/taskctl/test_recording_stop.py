"""The recorder's bounded stop: backlogs joined, ticks past the deadline dropped and counted.

taskctl.record.tick_buffer.merge_batches is checked against one buffer filled tick by tick;
the recording process's loop (_child_main) and RecorderProcess.close() are run for real, with
recordings written to tmp_path and read back (taskctl.record.reader).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _arms import ur5
from _taskctl_net import wait_until
from rerun.chunk import RrdReader

from taskctl.control.controller import TickResult
from taskctl.model.robot_model import RobotModel
from taskctl.record import recording_process
from taskctl.record.reader import RecordingData
from taskctl.record.recording_process import (
    MAX_QUEUED,
    STOP_BOUND_S,
    RecorderProcess,
    _child_main,
)
from taskctl.record.tick_buffer import TickBuffer, merge_batches


@pytest.fixture
def arm() -> RobotModel:
    return ur5()


def _result(robot: RobotModel, k: int, tasks: dict[str, int], message: str = "") -> TickResult:
    """A tick whose every field is a function of k (task name -> width)."""
    n = robot.nq
    return TickResult(
        qdot=np.full(n, 0.1 * k),
        q_next=np.full(n, 0.001 * k),
        position_error=1.0 / (k + 1),
        orientation_error=None if k % 3 == 0 else 0.5 / (k + 1),
        converged=False,
        task_errors={name: np.full(width, float(k)) for name, width in tasks.items()},
        active_limits=np.arange(n) == k % n,
        end_effector=np.diag([1.0, 1.0, 1.0, 1.0 + k]),
        solve_time_us=float(k),
        found=k % 7 != 0,
        message=message,
    )


def _fill(robot: RobotModel, buffers: list[TickBuffer], plan: list[dict[str, int]]) -> None:
    """Add tick k (tasks plan[k]) to buffers[k // capacity]; message at every 4th tick."""
    for k, tasks in enumerate(plan):
        buf = buffers[k // buffers[0].capacity]
        q = np.full(robot.nq, 0.001 * k)
        tracking = (q + 1, q + 2, q + 3, q + 4)
        buf.add(0.002 * k, 1e9 + k, q, _result(robot, k, tasks, f"m{k}" if k % 4 == 0 else ""),
                tracking)  # fmt: skip


_FIELDS = (
    "t", "wall", "q", "qdot", "pos_err", "ori_err", "solve_us", "active", "found", "ee",
    "q_cmd", "qdot_meas", "track_q", "track_qdot",
)  # fmt: skip


def test_merged_batches_equal_one_buffer_filled_tick_by_tick(arm: RobotModel) -> None:
    """Three partly filled buffers (a task appears in the second) join into the big buffer."""
    plan = [{"distance": 3}] * 7 + [{"distance": 3, "posture": 6}] * 8 + [{"distance": 3}] * 3
    small = [TickBuffer(8, arm.nq) for _ in range(3)]
    _fill(arm, small, plan)
    small.insert(1, TickBuffer(8, arm.nq))  # an empty one is left out
    small[0].n = 7  # the first handed over part-full (as flush() does): tick 7 went to [1]
    big = TickBuffer(len(plan), arm.nq)
    _fill(arm, [big], plan)
    keep = [k for k in range(len(plan)) if k != 7]
    (merged,) = merge_batches(small)
    assert merged.n == len(keep)
    for name in _FIELDS:
        np.testing.assert_array_equal(getattr(merged, name)[: merged.n], getattr(big, name)[keep])
    assert set(merged.tasks) == {"distance", "posture"}
    for name, column in merged.tasks.items():
        np.testing.assert_array_equal(column, big.tasks[name][keep])
    assert merged.messages == [(keep.index(i), text) for i, text in big.messages if i != 7]


def test_a_resized_task_starts_a_new_merged_buffer(arm: RobotModel) -> None:
    """Buffers join while their shared task columns have one width; a resize splits them."""
    plan = [{"distance": 3}] * 4 + [{"distance": 2}] * 4 + [{"distance": 2}] * 4
    buffers = [TickBuffer(4, arm.nq) for _ in range(3)]
    _fill(arm, buffers, plan)
    first, second = merge_batches(buffers)
    assert first is buffers[0]
    assert second.n == 8
    np.testing.assert_array_equal(second.t, 0.002 * np.arange(4, 12))
    assert second.tasks["distance"].shape == (8, 2)


def _batch(robot: RobotModel, start: int, n: int) -> TickBuffer:
    buf = TickBuffer(n, robot.nq)
    for k in range(start, start + n):
        buf.add(0.002 * k, time.time(), np.full(robot.nq, 0.001 * k), _result(robot, k, {}))
    return buf


def _spec(robot: RobotModel) -> dict[str, Any]:
    return recording_process._robot_spec(robot)


def test_ticks_after_the_stop_deadline_are_dropped_counted_and_logged(
    arm: RobotModel, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The recording loop writes until the deadline; later buffers are counted, not written.

    The file is complete (a footer) with the first 30 ticks and a WARN event naming the 25
    dropped ones; `written` says 30.
    """
    monkeypatch.setattr(os, "nice", lambda _inc: 0)  # the loop renices its own process
    monkeypatch.setattr(signal, "signal", lambda *_args: None)  # and ignores SIGINT there
    path = tmp_path / "stop.rrd"
    context = multiprocessing.get_context("spawn")
    inbox_reader, inbox = context.Pipe(duplex=False)
    replies, replies_writer = context.Pipe(duplex=False)
    stop_by = context.Value("d", float("inf"), lock=False)
    written = context.Value("q", 0, lock=False)

    def feed() -> None:
        assert replies.recv() == ("ready",)
        inbox.send(("ticks", [_batch(arm, 0, 10), _batch(arm, 10, 20)]))
        inbox.send(("flush", 1))
        assert replies.recv() == ("flushed", 1)
        stop_by.value = 0.0  # the deadline has passed: what follows is dropped
        inbox.send(("ticks", [_batch(arm, 30, 10)]))
        inbox.send(("ticks", [_batch(arm, 40, 15)]))
        inbox.send(("close",))

    feeder = threading.Thread(target=feed)
    feeder.start()
    options = {"path": path, "recording_name": "stop", "flush_every": 10}
    _child_main(inbox_reader, replies_writer, _spec(arm), options, stop_by, written)
    feeder.join(30.0)
    assert replies.recv() == ("closed", 30)
    assert written.value == 30
    RrdReader(path).store()  # a complete file: no "no footer" warning (warnings are errors)
    data = RecordingData(path)
    t, q = data.scalars("joints/position")
    np.testing.assert_allclose(t, 0.002 * np.arange(30), atol=1e-9)
    np.testing.assert_allclose(q[:, 0], 0.001 * np.arange(30))
    _, rows = data.column("events", "TextLog:text")
    dropped = [text for row in rows for text in row if "not written" in text]
    assert dropped == [
        "recording: 25 ticks at sim time 0.060-0.108 s not written: the recorder was behind "
        "when the session stopped (2 s)"
    ]


@pytest.mark.slow  # a recording process stopped on purpose: STOP_BOUND_S of waiting
def test_close_returns_within_the_bound_when_the_recording_process_is_stuck(
    arm: RobotModel, tmp_path: Path
) -> None:
    """A stopped (SIGSTOP) recording process: close() kills it at the bound and counts the loss.

    begin_close() gives it this process's niceness back where permitted. The ticks flushed
    before the stop read back from the file (no footer: it was killed); the ticks logged after
    it are `dropped_ticks`. Before the bound existed close() waited 60 s for the sender and 60 s
    more for the process.
    """
    path = tmp_path / "stuck.rrd"
    recorder = RecorderProcess(arm, path=path, flush_every=10)
    try:
        for k in range(40):
            recorder.log_tick(0.002 * k, np.full(arm.nq, 0.001 * k), _result(arm, k, {}))
        recorder.flush()
        pid = recorder._process.pid
        assert pid is not None
        os.kill(pid, signal.SIGSTOP)
        for k in range(40, 95):
            recorder.log_tick(0.002 * k, np.full(arm.nq, 0.001 * k), _result(arm, k, {}))
        start = time.monotonic()
        recorder.begin_close()
        niceness = os.getpriority(os.PRIO_PROCESS, pid)
        recorder.close()
        took = time.monotonic() - start
    finally:
        if recorder._process.is_alive():
            recorder._process.kill()
    assert took < STOP_BOUND_S + 20.0  # the bound plus a kill, with room for a busy machine
    assert not recorder.complete
    assert recorder.dropped_ticks == 55
    own = os.getpriority(os.PRIO_PROCESS, 0)
    may_lower = os.geteuid() == 0  # CAP_SYS_NICE: begin_close() gives the child our niceness
    assert niceness == (own if may_lower else own + recording_process.RECORDER_NICE)
    t, q = RecordingData(path).scalars("joints/position")
    np.testing.assert_allclose(t, 0.002 * np.arange(40), atol=1e-9)
    np.testing.assert_allclose(q[:, 0], 0.001 * np.arange(40))


@pytest.mark.slow  # a recording process stopped on purpose, then let go: seconds
def test_a_starved_recorder_costs_bounded_memory_and_marks_the_gap(
    arm: RobotModel, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """With the child stopped, at most MAX_QUEUED buffers wait; later ones are dropped, counted.

    One warning line says so; once the queue is short again, a WARN event marks the gap in
    the recording, and close() counts exactly the dropped ticks. The sender thread may still
    move batches from the queue into the pipe after the stop (on a busy machine, late), so
    one stop can leave more than one gap: each is marked by its own event.
    """
    path = tmp_path / "starved.rrd"
    recorder = RecorderProcess(arm, path=path, flush_every=10)
    k = 0

    def log(ticks: int) -> None:
        nonlocal k
        for _ in range(ticks):
            recorder.log_tick(0.002 * k, np.full(arm.nq, 0.001 * k), _result(arm, k, {}))
            k += 1

    pid = recorder._process.pid
    assert pid is not None
    try:
        log(40)
        recorder.flush()
        os.kill(pid, signal.SIGSTOP)
        with caplog.at_level(logging.WARNING, logger="taskctl.record.recording_process"):
            log(10 * (MAX_QUEUED + 100))  # the pipe holds a few, the queue MAX_QUEUED
            assert recorder._outbox.qsize() <= MAX_QUEUED
        os.kill(pid, signal.SIGCONT)
        assert wait_until(lambda: recorder._outbox.qsize() == 0, 30)
        log(20)  # the queue is short again: the gap is marked, these are written
        recorder.close()
    finally:
        if recorder._process.is_alive():
            os.kill(pid, signal.SIGCONT)
            recorder._process.kill()
    warnings = [r.getMessage() for r in caplog.records if "batches behind" in r.getMessage()]
    assert len(warnings) == 1, warnings
    assert recorder.complete
    data = RecordingData(path)
    t, _ = data.scalars("joints/position")
    assert recorder.dropped_ticks > 0
    assert len(t) + recorder.dropped_ticks == k  # every tick written or counted
    np.testing.assert_allclose(t[-20:], 0.002 * np.arange(k - 20, k), atol=1e-9)
    _, rows = data.column("events", "TextLog:text")
    gaps = [text for row in rows for text in row if "batches behind" in text]
    runs = _gaps(t, k)
    assert runs and sum(count for count, _, _ in runs) == recorder.dropped_ticks
    assert gaps == [
        f"recording: {count} ticks at sim time {t_first:.3f}-{t_last:.3f} s "
        f"not written: the recorder was {MAX_QUEUED} batches behind"
        for count, t_first, t_last in runs
    ]


def _gaps(t: np.ndarray[Any, Any], k: int) -> list[tuple[int, float, float]]:
    """Each run of the ticks 0..k-1 (0.002 s apart) missing from t: count, first, last [s]."""
    missing = sorted(set(range(k)) - {round(x / 0.002) for x in t})
    runs: list[list[int]] = []
    for tick in missing:
        if runs and tick == runs[-1][-1] + 1:
            runs[-1].append(tick)
        else:
            runs.append([tick])
    return [(len(run), 0.002 * run[0], 0.002 * run[-1]) for run in runs]
