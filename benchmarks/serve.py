"""Section 5: `taskctl serve` at 1 kHz with `taskctl robot --sim`, measured from a Zenoh client.

Three processes on this machine: the controller (`taskctl serve --rate 1000 --record
--realtime-priority 50`, its recorder in a child process of its own), the simulated robot
(`taskctl robot --sim --rate 1000 --realtime-priority 50`) and this client, all on
tcp/127.0.0.1:<free port> with multicast scouting off, and all with taskctl's latency settings
(taskctl.link.session: Zenoh's low-latency transport, one receive worker, callbacks on the
receiving thread; docs/protocol.md "Sessions" recommends them to clients).
`--realtime-priority` runs each control loop thread (only it) under SCHED_FIFO; where that is
not permitted the processes say so and run at normal priority (REALTIME_PRIORITY = 0 turns it
off). The client publishes a new goal every `goal_period` s (cycling through random
reachable poses) and records every command it receives; its own garbage collector is off
while it measures (as `timeit` does), so that its collections do not delay the arrival times
it records.

- Tick lateness and overruns, as the service measures them: its status reports
  `lateness_p50_us`, `lateness_p99_us`, `lateness_max_us` (periodic tick start − deadline on its
  own monotonic clock, since start) and `overruns`; `serve_lateness` is the last status
  received, `serve_overruns` / `serve_ticks` the increase over the measured window. (Command
  stamps cannot rebuild the schedule: a new goal starts a tick at once and the schedule
  restarts from it, see docs/protocol.md.)
- Inter-arrival: gaps between commands at the client (includes the transport).
- Goal latency: from the client's put of a goal to the arrival of the first command computed
  with it: the first whose goal epoch (the number of goals serve has accepted, which every
  command carries, read with the goal the tick computed with; docs/protocol.md) counts this
  goal. Each new epoch's goal is the last one put before serve accepted it (the command's
  `epoch_stamp`, same wall clock); a goal is unmatched only if serve never computed with it (a
  newer one superseded it first). That accept time splits the latency into put → accepted
  (Zenoh, serve's goal worker) and accepted → command published (the tick). As a cross-check, the
  first command of each goal is replayed with a local Controller (q = q_next − q̇·dt): it
  "reflects" the goal when its q̇ is nearer the local q̇ for the new goal than for the old one.
"""

from __future__ import annotations

import bisect
import gc
import json
import math
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from benchmarks.goals import ARMS, load_arm, random_goals
from benchmarks.stats import Summary, summarize
from benchmarks.wire_cost import free_port, zenoh_config
from taskctl.control.controller import Controller
from taskctl.link.messages import decode_command, decode_status, encode_goal
from taskctl.runtime.realtime import ZenohWorkers

FloatArray = NDArray[np.float64]

RATE_HZ = 1000.0
REALTIME_PRIORITY = 50
"""`--realtime-priority` of both processes (SCHED_FIFO; 0: normal priority)."""


@dataclass
class ServeResult:
    """What the serve section measured (or why it did not)."""

    measured: bool
    reason: str = ""
    robot: str = ""
    duration_s: float = 0.0
    commands: int = 0
    achieved_rate_hz: float = math.nan
    ticks: int = 0
    seq_gaps: int = 0
    inter_arrival: Summary | None = None
    goal_latency: Summary | None = None
    goal_to_publish: Summary | None = None
    goal_to_accept: Summary | None = None
    goals_sent: int = 0
    goals_matched: int = 0
    goals_refused: int = 0
    replay_agrees: int = 0
    status_rate_hz: list[float] = field(default_factory=list)
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    inter_arrival_samples_us: FloatArray | None = None
    latency_samples_us: FloatArray | None = None
    recording: str = ""
    realtime_priority: int = 0
    serve_lateness: dict[str, float | None] = field(default_factory=dict)
    serve_overruns: int = 0
    serve_ticks: int = 0


CLIENT_WORKERS = ("rx-", "app-", "net-")
"""Zenoh's threads in a client session that read and dispatch its samples (by name prefix)."""


def _taskctl() -> list[str]:
    exe = Path(sys.executable).with_name("taskctl")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("taskctl")
    if found:
        return [found]
    return [sys.executable, "-m", "taskctl.cli.main"]


def serve_available() -> str:
    """'' when `taskctl serve --help` works, else the reason it does not."""
    try:
        proc = subprocess.run(
            [*_taskctl(), "serve", "--help"], capture_output=True, text=True, timeout=60
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"`taskctl serve --help` failed: {exc}"
    if proc.returncode != 0:
        return f"`taskctl serve --help` exited {proc.returncode}: {proc.stderr.strip()[:200]}"
    return ""


def _stop(proc: subprocess.Popen[bytes], timeout: float = 15.0) -> int | None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5.0)
    return proc.returncode


@contextmanager
def _gc_off() -> Iterator[None]:
    """Python's cyclic garbage collector off inside the block, as `timeit` does.

    The client keeps every command it receives (a list that grows by 1000 tuples a second), so
    with the collector on it runs young-generation collections of up to about 1 ms in its own
    Zenoh callback, delaying the arrival times it records. Serve and the robot run no
    collection at all once started (checked with gc.callbacks).
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def bench_serve(
    arm: str = "iiwa14",
    *,
    duration: float = 30.0,
    goal_period: float = 0.1,
    realtime_priority: int = REALTIME_PRIORITY,
) -> ServeResult:
    """Run the three processes for `duration` s of goals and measure."""
    reason = serve_available()
    if reason:
        return ServeResult(measured=False, reason=reason)
    try:
        import zenoh
    except ImportError as exc:
        return ServeResult(measured=False, reason=f"zenoh not importable: {exc}")
    robot, rf = load_arm(arm)
    goals = random_goals(robot, 12, salt=5)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    tmp = Path(tempfile.mkdtemp(prefix="taskctl-bench-"))
    rrd = tmp / "serve.rrd"
    robot_file = str(ARMS[arm])
    logs = {name: (tmp / f"{name}.log").open("wb") for name in ("serve", "robot")}
    serve = subprocess.Popen(
        [
            *_taskctl(),
            "serve",
            robot_file,
            "--listen",
            endpoint,
            "--rate",
            f"{RATE_HZ:g}",
            "--record",
            str(rrd),
            "--realtime-priority",
            str(realtime_priority),
        ],
        stdout=logs["serve"],
        stderr=subprocess.STDOUT,
    )
    procs: dict[str, subprocess.Popen[bytes]] = {"serve": serve}
    commands: list[tuple[float, bytes]] = []
    statuses: list[dict[str, Any]] = []
    lock = threading.Lock()
    result = ServeResult(measured=False, robot=arm, realtime_priority=realtime_priority)
    try:

        def on_command(sample: Any) -> None:
            t = time.perf_counter()
            with lock:
                commands.append((t, bytes(sample.payload.to_bytes())))

        def on_status(sample: Any) -> None:
            try:
                status = decode_status(bytes(sample.payload.to_bytes()))
            except Exception:  # a status we cannot read is not what we measure
                return
            with lock:
                statuses.append(status)

        deadline = time.monotonic() + 30.0
        session = None
        while session is None:
            try:
                session = zenoh.open(zenoh_config(connect=endpoint))
            except Exception as exc:
                if time.monotonic() > deadline or serve.poll() is not None:
                    raise RuntimeError(f"cannot connect to taskctl serve: {exc}") from exc
                time.sleep(0.2)
        with session:
            keys = f"taskctl/{robot.name}"
            # the command callback runs on Zenoh's receiving thread (as taskctl.link.session's do)
            direct = zenoh.handlers.Callback(on_command, indirect=False)
            sub_cmd = session.declare_subscriber(f"{keys}/command", direct)
            sub_status = session.declare_subscriber(f"{keys}/status", on_status)
            goal_pub = session.declare_publisher(f"{keys}/goal")
            procs["robot"] = subprocess.Popen(
                [
                    *_taskctl(),
                    "robot",
                    robot_file,
                    "--sim",
                    "--connect",
                    endpoint,
                    "--rate",
                    f"{RATE_HZ:g}",
                    "--realtime-priority",
                    str(realtime_priority),
                ],
                stdout=logs["robot"],
                stderr=subprocess.STDOUT,
            )
            # this client's Zenoh workers (reading serve's commands) above normal processes, as
            # serve's and the robot's are: else, at normal priority on 2 cores beside three
            # SCHED_FIFO loops and the recorder, they fell seconds behind the command stream
            # (put → command received 7.8 s median while serve published it 5.4 ms after the put)
            workers = ZenohWorkers(max(realtime_priority - 5, 0), CLIENT_WORKERS)
            goal_pub.put(encode_goal(goals[0].goal))
            deadline = time.monotonic() + 30.0
            while True:
                workers.refresh(time.monotonic())
                with lock:
                    n = len(commands)
                if n > 200:
                    break
                if time.monotonic() > deadline or any(
                    p.poll() is not None for p in procs.values()
                ):
                    raise RuntimeError("no commands from taskctl serve within 30 s")
                goal_pub.put(encode_goal(goals[0].goal))
                time.sleep(0.05)
            time.sleep(0.5)
            with lock:
                commands.clear()
                statuses.clear()
            sent: list[tuple[float, float, int]] = []  # (perf_counter, wall time, goal index)
            start = time.perf_counter()
            k = 0
            with _gc_off():  # this client's own collections must not delay what it measures
                while time.perf_counter() - start < duration:
                    workers.refresh(time.monotonic())
                    k += 1
                    gi = k % len(goals)
                    payload = encode_goal(goals[gi].goal)
                    sent.append((time.perf_counter(), time.time(), gi))
                    goal_pub.put(payload)
                    next_t = start + k * goal_period
                    time.sleep(max(0.0, next_t - time.perf_counter()))
                time.sleep(0.2)
            del sub_cmd, sub_status, goal_pub  # undeclared when the session closes
            elapsed = time.perf_counter() - start
    except Exception as exc:
        for p in procs.values():
            _stop(p)
        for f in logs.values():
            f.close()
        tail = (tmp / "serve.log").read_text(errors="replace")[-400:]
        return ServeResult(measured=False, robot=arm, reason=f"{exc}; serve log: {tail!r}")
    result.exit_codes = {name: _stop(p) for name, p in procs.items()}
    for f in logs.values():
        f.close()
    result.recording = f"{rrd} ({rrd.stat().st_size / 1e6:.1f} MB)" if rrd.exists() else "none"
    _analyse(result, robot, rf, goals, commands, sent, statuses, elapsed)
    shutil.rmtree(tmp, ignore_errors=True)
    return result


def _analyse(
    result: ServeResult,
    robot: Any,
    rf: Any,
    goals: list[Any],
    commands: list[tuple[float, bytes]],
    sent: list[tuple[float, float, int]],
    statuses: list[dict[str, Any]],
    elapsed: float,
) -> None:
    period = 1.0 / RATE_HZ
    decoded = [(t, decode_command(p, nq=robot.nq)) for t, p in commands]
    arrival = np.array([t for t, _ in decoded])
    seq = np.array([c.seq for _, c in decoded], dtype=np.int64)
    stamp = np.array([c.stamp for _, c in decoded])
    result.measured = True
    result.duration_s = elapsed
    result.commands = len(decoded)
    result.goals_sent = len(sent)
    if len(decoded) < 10:
        result.reason = "too few commands received"
        return
    result.ticks = int(seq[-1] - seq[0] + 1)
    result.seq_gaps = int(np.sum(np.diff(seq) - 1))
    result.achieved_rate_hz = (len(decoded) - 1) / float(stamp[-1] - stamp[0])
    gaps = np.diff(arrival) * 1e6
    result.inter_arrival = summarize(gaps)
    result.inter_arrival_samples_us = gaps
    result.status_rate_hz = [float(s["rate_hz"]) for s in statuses if s.get("rate_hz")]
    if statuses and "lateness_p99_us" in statuses[-1]:  # serve's own measurement
        first, last = statuses[0], statuses[-1]
        result.serve_lateness = {k: last[f"lateness_{k}_us"] for k in ("p50", "p99", "max")}
        result.serve_overruns = int(last["overruns"]) - int(first["overruns"])
        result.serve_ticks = int(last["tick"]) - int(first["tick"])
        result.goals_refused = sum(  # each would shift the epochs of the goals after it
            int(last.get(k) or 0) - int(first.get(k) or 0)
            for k in ("rejected_goals", "rate_limited_goals")
        )

    _goal_latency(result, rf, robot, goals, decoded, sent, period)


def _goal_latency(
    result: ServeResult,
    rf: Any,
    robot: Any,
    goals: list[Any],
    decoded: list[tuple[float, Any]],
    sent: list[tuple[float, float, int]],
    period: float,
) -> None:
    """Goal put → the first command computed with it, by goal epoch (see the module)."""
    local = Controller.from_robot_file(rf, robot, solver="hqp", dt=period)
    latencies: list[float] = []
    to_publish: list[float] = []
    to_accept: list[float] = []
    agrees = 0
    puts = [wall for _, wall, _ in sent]
    seen = {int(decoded[0][1].epoch)}  # goals accepted before the window (the warm-up)
    first_of: dict[int, int] = {}  # goal (index in sent) → its first command (in decoded)
    for index, (_, cmd) in enumerate(decoded):
        if cmd.epoch in seen:
            continue
        seen.add(cmd.epoch)
        # the goal serve accepted: the last one put before (a newer one may have superseded an
        # older one in the same drain, so epochs do not count goals one for one)
        s_i = bisect.bisect_right(puts, cmd.epoch_stamp) - 1
        if s_i >= 0 and s_i not in first_of:
            first_of[s_i] = index
    for s_i, index in sorted(first_of.items()):
        t_put, wall_put, gi = sent[s_i]
        t_arr, cmd = decoded[index]
        latencies.append((t_arr - t_put) * 1e6)
        to_publish.append((cmd.stamp - wall_put) * 1e6)
        to_accept.append((cmd.epoch_stamp - wall_put) * 1e6)
        q = np.asarray(cmd.q) - np.asarray(cmd.qdot) * period
        d_new = float(np.linalg.norm(local.tick(q, goals[gi].goal, period).qdot - cmd.qdot))
        if s_i == 0:
            agrees += d_new < 1e-3 * (1.0 + float(np.linalg.norm(cmd.qdot)))
            continue
        old = goals[sent[s_i - 1][2]].goal
        d_old = float(np.linalg.norm(local.tick(q, old, period).qdot - cmd.qdot))
        agrees += d_new < d_old
    result.goals_matched = len(latencies)
    result.replay_agrees = agrees
    result.goal_latency = summarize(latencies)
    result.latency_samples_us = np.array(latencies)
    result.goal_to_publish = summarize(to_publish)
    result.goal_to_accept = summarize(to_accept)


def result_json(result: ServeResult) -> dict[str, Any]:
    """JSON-able summary."""
    out: dict[str, Any] = {
        k: v
        for k, v in vars(result).items()
        if not isinstance(v, np.ndarray | Summary) and v is not None
    }
    for k in ("inter_arrival", "goal_latency", "goal_to_publish", "goal_to_accept"):
        s = getattr(result, k)
        if s is not None:
            out[k] = s.as_dict()
    cleaned: dict[str, Any] = json.loads(json.dumps(out, default=str))
    return cleaned
