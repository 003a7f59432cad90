"""Bounded soak: serve at its rate for minutes with restarts, checking it never degrades.

`taskctl router`, `taskctl serve --record` and `taskctl robot --sim` run as subprocesses on
loopback while a thread streams goals along a smooth reachable path. The robot process is
killed and restarted once (SIGKILL, a crash), the router restarted once, the robot stopped and
restarted once more (SIGINT). Checked: no process crashes; after each restart the robot tracks
the goals again (no stuck hold); serve's RSS and its recording process's grow less than a
bound each; the recording loads with rerun.chunk.RrdReader and covers the run; every tick is
accounted for (each status has tick == commands_sent + ticks_without_command, and the
commands a subscriber receives have no seq gap except while the router is down).

Duration: TASKCTL_SOAK_SECONDS (default 120 s of soak, about 2.5 minutes in all).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from _taskctl_net import ROBOTS, DhArm, PlainClient, Procs, Watch, free_endpoint, wait_until
from rerun.chunk import RrdReader

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each: CI's second step

SOAK_S = float(os.environ.get("TASKCTL_SOAK_SECONDS", "120"))
RATE_HZ = 500.0
TRACKING_M = 0.02
"""After a restart, the status's position error must come under this [m] (goals move slowly)."""
RECOVER_S = 20.0
RSS_BOUND_KIB = 24_000
"""Allowed RSS growth of serve after warm-up [KiB] (its recorder runs in a child process)."""
RECORDING_GROWTH_KIB_PER_S = 350
"""Known growth of the recording process: Rerun's file sink keeps ~0.4 KiB per recorded tick
in memory (measured 0.3-0.42 MB/s at 500 Hz; cf. rerun-io/rerun#12623). An allowance, not a
target: set it to 0 once the recorder is fixed."""
RECORDER_RSS_BOUND_KIB = 24_000 + RECORDING_GROWTH_KIB_PER_S * SOAK_S
"""Allowed RSS growth of serve's recording process after warm-up [KiB]."""

ARM = DhArm(ROBOTS / "zrobot.dh")


class Commands:
    """(arrival time, seq) of every command received; a subscriber callback."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.seqs: list[tuple[float, int]] = []

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Store the arrival time and seq of one command."""
        seq = int(json.loads(sample.payload.to_bytes())["seq"])
        with self.lock:
            self.seqs.append((time.monotonic(), seq))


class Statuses(Watch):
    """A status Watch that also checks the tick accounting of every status it receives."""

    def __init__(self) -> None:
        super().__init__(maxlen=100)
        self.unaccounted: list[dict[str, Any]] = []
        self.received = 0

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Store the status; note it if its ticks do not add up."""
        super().on_sample(sample)
        value = self.snapshot()
        if value is None:
            return
        self.received += 1
        if value["tick"] != value["commands_sent"] + value["ticks_without_command"]:
            self.unaccounted.append(value)


def goal_path(t: float) -> list[float]:
    """A smooth, reachable goal: FK of a slow joint-space Lissajous around q0."""
    dq = np.array(
        [0.6 * math.sin(0.5 * t), 0.4 * math.sin(0.31 * t + 1.0), 0.3 * math.sin(0.2 * t)]
    )
    return [float(v) for v in ARM.position(ARM.q0 + dq)]


def tracking(status: Watch) -> bool:
    error = status.get("position_error")
    return bool(
        status.get("state") in ("tracking", "converged")
        and error is not None
        and error < TRACKING_M
    )


def moving(state: Watch, timeout_s: float) -> bool:
    snap = state.snapshot()
    q0 = None if snap is None else np.array(snap["q"])

    def changed() -> bool:
        now = state.snapshot()
        return now is not None and (q0 is None or not np.allclose(now["q"], q0, atol=1e-4))

    return wait_until(changed, timeout_s)


@pytest.mark.timeout(SOAK_S + 240)
def test_soak_with_robot_and_router_restarts(procs: Procs, tmp_path: Path) -> None:
    """Minutes of streaming goals with 2 robot restarts and 1 router restart: nothing degrades."""
    endpoint = free_endpoint()
    record = tmp_path / "soak.rrd"
    robot_args = ("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    router = procs.start("router", "--listen", endpoint)
    serve = procs.start(
        "serve", str(ROBOTS / "zrobot.dh"), "--connect", endpoint, "--record", str(record),
        "--rate", str(RATE_HZ),
    )  # fmt: skip
    client = PlainClient(endpoint)
    stop_goals = threading.Event()
    sender: threading.Thread | None = None
    try:
        status = Statuses()
        commands = Commands()
        client._entities.append(
            client.session.declare_subscriber("taskctl/zrobot/status", status.on_sample)
        )
        client._entities.append(
            client.session.declare_subscriber("taskctl/zrobot/command", commands.on_sample)
        )
        state = client.watch("taskctl/zrobot/state")
        assert wait_until(lambda: status.count > 0, 20), serve.output()
        robot = procs.start(*robot_args)
        assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()

        start = time.monotonic()

        def send_goals() -> None:  # 20 Hz, continuously changing
            while not stop_goals.is_set():
                goal = {"position": goal_path(time.monotonic() - start), "source": "soak"}
                try:
                    client.put("taskctl/zrobot/goal", goal, block=False)
                except zenoh.ZError:
                    pass  # the router is down: the next one goes through
                time.sleep(0.05)

        sender = threading.Thread(target=send_goals, daemon=True)
        sender.start()
        assert wait_until(lambda: tracking(status), RECOVER_S), status.snapshot()
        assert wait_until(lambda: time.monotonic() > start + 5.0, 6.0)  # warm-up
        rss_start = serve.rss_kib()
        rss_peak = rss_start
        rec_start = serve.children_rss_kib()
        assert rec_start > 0  # the recording process runs
        rec_peak = rec_start
        router_down: tuple[float, float] | None = None
        restarts: list[str] = []

        def soak_until(fraction: float) -> None:
            nonlocal rss_peak, rec_peak
            deadline = start + fraction * SOAK_S
            while time.monotonic() < deadline:
                assert serve.popen.poll() is None, serve.output()
                rss_peak = max(rss_peak, serve.rss_kib())
                rec_peak = max(rec_peak, serve.children_rss_kib())
                time.sleep(min(1.0, max(0.0, deadline - time.monotonic())))

        def recovered(what: str) -> None:
            """After a restart: the robot moves and tracks the goals again."""
            assert moving(state, RECOVER_S), (what, status.snapshot())
            assert wait_until(lambda: tracking(status), RECOVER_S), (what, status.snapshot())
            restarts.append(what)

        soak_until(0.2)  # 1: the robot process crashes and is restarted
        robot.kill()
        assert wait_until(lambda: status.get("state") == "holding", 5), status.snapshot()
        robot = procs.start(*robot_args)
        recovered("robot killed")

        soak_until(0.45)  # 2: the router restarts on the same endpoint
        down_at = time.monotonic()
        assert router.stop() == 0, router.output()
        router = procs.start("router", "--listen", endpoint)
        assert wait_until(lambda: state.count > 0 and moving(state, 1.0), RECOVER_S)
        router_down = (down_at, time.monotonic())
        recovered("router restarted")

        soak_until(0.7)  # 3: the robot process is stopped cleanly and restarted
        assert robot.stop() == 0, robot.output()
        robot = procs.start(*robot_args)
        recovered("robot stopped")

        soak_until(1.0)
        stop_goals.set()
        sender.join(5)
        assert restarts == ["robot killed", "router restarted", "robot stopped"]
        final = status.snapshot()
        assert final is not None
        rss_end = serve.rss_kib()
        rec_end = serve.children_rss_kib()
        # closing a 2-minute recording takes more than 10 s on a busy machine
        assert serve.stop(60) == 0, serve.output()
    finally:
        stop_goals.set()
        if sender is not None:
            sender.join(5)
        client.close()

    # No crash: serve exited 0 above; the robot and the router still run (stopped at teardown).
    assert robot.popen.poll() is None and router.popen.poll() is None

    # Memory: bounded growth after warm-up.
    growth = max(rss_peak, rss_end) - rss_start
    assert growth < RSS_BOUND_KIB, (rss_start, rss_peak, rss_end)
    rec_growth = max(rec_peak, rec_end) - rec_start
    assert rec_growth < RECORDER_RSS_BOUND_KIB, (rec_start, rec_peak, rec_end)

    # Ticks: every status accounts for every tick; the rate held.
    assert status.received > 10 * SOAK_S
    assert not status.unaccounted, status.unaccounted[:3]
    # The loop kept ticking the whole time (a liveness bound, not a timing one: a loaded CI
    # machine runs the loop late, a stuck one would be far below).
    assert final["tick"] > 0.3 * RATE_HZ * SOAK_S, final
    assert final["ticks_without_command"] < RATE_HZ * 25, final  # only before the first state

    # Commands: contiguous seq except while the router was down (the subscriber was cut off).
    with commands.lock:
        seqs = list(commands.seqs)
    assert router_down is not None
    gaps = [(t, a, b) for (_, a), (t, b) in itertools.pairwise(seqs) if b != a + 1]
    outside = [g for g in gaps if not router_down[0] - 0.5 <= g[0] <= router_down[1] + 2.0]
    assert not outside, outside[:5]
    assert all(b > a for _, a, b in gaps), gaps[:5]  # never backwards: one controller run
    lost = sum(b - a - 1 for _, a, b in gaps)
    assert lost <= 1.5 * RATE_HZ * (router_down[1] - router_down[0] + 2.5), (lost, router_down)
    assert seqs[0][1] == final["ticks_without_command"] + 1  # the first command, seen
    print(
        f"soak {SOAK_S:g} s: {final['tick']} ticks, {final['overruns']} overruns, "
        f"RSS {rss_start} -> peak {rss_peak}, end {rss_end} KiB (recording process "
        f"{rec_start} -> peak {rec_peak}, end {rec_end} KiB), {len(gaps)} seq gaps "
        f"({lost} commands lost while the router was down "
        f"{router_down[1] - router_down[0]:.1f} s)"
    )

    # The recording: loads, covers the run, logged the holds and resumptions.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        reader = RrdReader(record)
        chunks = list(reader.stream())
    assert chunks
    last_time = 0.0
    events: list[str] = []
    for chunk in chunks:
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if "sim_time" in batch.schema.names:
            times = batch.column("sim_time").cast("int64").to_numpy()
            last_time = max(last_time, float(times.max()) / 1e9)
        for name in batch.schema.names:
            if name.endswith(":text"):
                events += [str(v) for v in batch.column(name).to_pylist()]
    assert last_time > 0.9 * SOAK_S, last_time
    assert sum("holding" in e for e in events) >= 3, events
