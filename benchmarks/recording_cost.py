"""Section 2's recording cost: what log_tick (serve's recorder process) adds to a tick."""

from __future__ import annotations

import gc
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.goals import load_arm, random_goals
from benchmarks.stats import Summary, ns_to_us, summarize
from benchmarks.step import STEP_DT
from taskctl.control.controller import Controller
from taskctl.robot.sim import SimulatedRobot


@dataclass
class RecordingCost:
    """Recorder.log_tick cost, and the tick with and without recording [µs]."""

    log_tick: Summary | None
    tick_without: Summary | None
    tick_with: Summary | None
    step_without: Summary | None
    step_with: Summary | None
    note: str


def recording_cost(name: str, *, steps: int, switch_every: int = 500) -> RecordingCost:
    """Interleave blocks of ticks with and without log_tick (file sink in a tmp dir).

    The recorder is what `taskctl serve` uses: RecorderProcess (a Recorder in a child process)
    with serve's batch at 1 kHz.
    """
    try:
        from taskctl.record.recording_process import RecorderProcess
        from taskctl.serve.daemon import recorder_batch
    except ImportError as exc:
        return RecordingCost(None, None, None, None, None, f"not measured: {exc}")
    robot, rf = load_arm(name)
    goals = random_goals(robot, 8, salt=1)
    controllers = [Controller.from_robot_file(rf, robot, solver="hqp", dt=STEP_DT) for _ in "ab"]
    sims = [SimulatedRobot(robot) for _ in "ab"]
    qs = [s.q for s in sims]
    tick_ns = [np.empty(steps, dtype=np.int64), np.empty(steps, dtype=np.int64)]
    step_ns = [np.empty(steps, dtype=np.int64), np.empty(steps, dtype=np.int64)]
    log_ns = np.empty(steps, dtype=np.int64)
    with tempfile.TemporaryDirectory() as tmp:
        batch = recorder_batch(1000.0)
        recorder = RecorderProcess(robot, path=Path(tmp) / "bench.rrd", flush_every=batch)
        try:
            gc.collect()
            block = 250
            for start in range(0, steps, block):
                for which in (0, 1):  # 0 without, 1 with recording
                    ctrl, sim = controllers[which], sims[which]
                    for i in range(start, min(steps, start + block)):
                        goal = goals[(i // switch_every) % len(goals)].goal
                        t0 = time.perf_counter_ns()
                        result = ctrl.tick(qs[which], goal, STEP_DT)
                        t1 = time.perf_counter_ns()
                        if which:
                            recorder.log_tick(i * STEP_DT, qs[which], result)
                        t2 = time.perf_counter_ns()
                        tick_ns[which][i] = t1 - t0
                        step_ns[which][i] = t2 - t0
                        if which:
                            log_ns[i] = t2 - t1
                        qs[which] = sim.step(result.qdot, STEP_DT)
        finally:
            recorder.close()
    return RecordingCost(
        log_tick=summarize(ns_to_us(log_ns)),
        tick_without=summarize(ns_to_us(tick_ns[0])),
        tick_with=summarize(ns_to_us(tick_ns[1])),
        step_without=summarize(ns_to_us(step_ns[0])),
        step_with=summarize(ns_to_us(step_ns[1])),
        note=(
            "RecorderProcess(robot, path=tmp.rrd, flush_every=recorder_batch(1000 Hz) = "
            f"{batch}), as `taskctl serve --record` records: log_tick fills a preallocated "
            "buffer; each full batch is queued for a sender thread that pickles it into the "
            "recording process's pipe (that thread's GIL time is part of the ticks 'with "
            "recording'); Rerun runs in the child process."
        ),
    )
