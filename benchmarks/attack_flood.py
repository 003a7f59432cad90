"""The goal-flood rows of benchmarks.attack: e-stop effect and loop timing under 4 x 10 kHz."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.attack_cell import KEY, Cell, Row, wait_until
from benchmarks.attack_threads import describe, sample_threads
from taskctl.runtime.realtime import set_realtime_threads

FLOODER = """
import json, sys, time, zenoh
endpoint, key, k, rate, seconds, burst = json.loads(sys.argv[1])
c = zenoh.Config()
c.insert_json5("mode", '"client"')
c.insert_json5("connect/endpoints", json.dumps([endpoint]))
c.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(c)
pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
payload = json.dumps({"position": [0.3, 0.2, 0.4 + 0.001 * k], "source": f"f{k}"}).encode()
period, n, t0 = burst / rate, 0, time.perf_counter()
nxt = t0
while time.perf_counter() - t0 < seconds:
    for _ in range(burst):
        pub.put(payload)
    n += burst
    nxt += period
    d = nxt - time.perf_counter()
    if d > 0:
        time.sleep(d)
    elif d < -0.01:
        nxt = time.perf_counter()
print(n)
s.close()
"""


def _loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def _still(v: dict[str, Any]) -> bool:
    return all(x == 0.0 for x in v.get("qdot") or [1.0])


def _stamped_first(items: list[tuple[float, dict[str, Any]]], wall: float) -> tuple[float, float]:
    """(arrival, stamp) of the first still message stamped at or after `wall` (nan if none)."""
    return next(
        ((t, float(v["stamp"])) for t, v in items if _still(v) and v.get("stamp", 0.0) >= wall),
        (float("nan"), float("nan")),
    )


def _on_time(commands: list[dict[str, Any]], period: float) -> tuple[float, float, int, int]:
    """Ticks on time, from serve's command stamps.

    (share of gaps <= 1.5 periods between commands as received, stamp order: a lost command
    counts as a late one; the same between consecutive seqs only: serve's own timing;
    commands lost (seqs missing at the observer); commands received).
    """
    by_seq = sorted((int(c["seq"]), float(c["stamp"])) for c in commands if c.get("seq"))
    if len(by_seq) < 2:
        return float("nan"), float("nan"), 0, len(by_seq)
    seqs = np.array([s for s, _ in by_seq])
    stamps = np.array([t for _, t in by_seq])
    gaps = np.diff(np.sort(stamps))
    consecutive = np.diff(seqs) == 1
    serve_gaps = np.diff(stamps)[consecutive]
    lost = int(seqs[-1] - seqs[0] + 1 - len(np.unique(seqs)))
    return (
        float(np.mean(gaps <= 1.5 * period)),
        float(np.mean(serve_gaps <= 1.5 * period)) if serve_gaps.size else float("nan"),
        lost,
        len(by_seq),
    )


def _ms(values: list[float]) -> str:
    a = np.array(values) * 1e3
    if not np.any(np.isfinite(a)):
        return "none"
    return f"median {np.nanmedian(a):.0f} ms, p99 {np.nanpercentile(a, 99):.0f} ms"


OBSERVER_PRIORITY = 5
"""SCHED_FIFO priority of the observer's main thread (which puts the e-stops) and Zenoh receive
workers (which time what arrives), below serve's and the robot's."""


def observer_first() -> bool:
    """Put the observer before the host's normal processes; False if not permitted.

    The observer (this process) stands for the operator's station, elsewhere in a deployment:
    its own wait for a CPU should not be measured as the e-stop's. Threads and processes started
    later keep the normal policy (the flooders are already running).
    """
    try:
        policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
        os.sched_setscheduler(0, policy, os.sched_param(OBSERVER_PRIORITY))
    except OSError:
        return False
    set_realtime_threads(OBSERVER_PRIORITY)
    return True


def goal_flood(
    tmp: Path,
    senders: int = 4,
    rate_hz: float = 10_000.0,
    seconds: float = 14.0,
    nice: int = 0,
    serve_args: tuple[str, ...] = (),
    robot_args: tuple[str, ...] = (),
    estops: int = 20,
    router_priority: int = 0,
    burst: int = 1,
) -> list[Row]:
    """4 x 10 kHz goals from 4 processes: e-stop effect x `estops`, ticks on time, loop rate.

    The e-stop's effect, from the put (wall clock, the same machine): serve's first
    zero-velocity command and the robot's first still state, each by its own stamp (when the
    part acted) and by its arrival at the observer (what a watcher sees, the observer's own
    delays included). `nice`: the flooders' niceness (they stand for other hosts). `burst`:
    goals per put loop wake-up (the same rate in bursts: `burst` goals every burst/rate s, a
    flooder that wakes 10x less often and so takes less of the shared cores). Each thread's
    CPU time and run-queue wait during the e-stops go to stderr.
    """
    cell = Cell(tmp, serve_args=serve_args, robot_args=robot_args, router_priority=router_priority)
    rows: list[Row] = []
    period = 1.0 / 500.0
    try:
        before = dict(cell.status.latest())
        load_before = _loadavg()
        flooders = [
            subprocess.Popen(
                [sys.executable, "-c", FLOODER,
                 json.dumps([cell.endpoint, f"{KEY}/goal", k, rate_hz, seconds, burst])],
                stdout=subprocess.PIPE,
                text=True,
                preexec_fn=(lambda: os.nice(nice)) if nice else None,
            )
            for k in range(senders)
        ]  # fmt: skip
        time.sleep(1.0)
        observer = observer_first()
        t_start = time.monotonic()
        pids = {name: cell.procs[name].pid for name in ("serve", "robot", "router")}
        pids.update({f"flooder{k}": f.pid for k, f in enumerate(flooders)})
        threads_before = {name: sample_threads(pid) for name, pid in pids.items()}
        serve_at, serve_seen, robot_at, robot_seen = [], [], [], []
        for _ in range(estops):
            wait_until(lambda: not _still(cell.state.latest()), 3)  # the arm moves again
            moving = not _still(cell.state.latest())
            t_estop, wall = time.monotonic(), time.time()
            cell.put("estop", {"engage": True, "reason": "flood"})
            wait_until(
                lambda t0=t_estop, w=wall: (  # type: ignore[misc]
                    math.isfinite(_stamped_first(cell.command.since(t0), w)[0])
                    and math.isfinite(_stamped_first(cell.state.since(t0), w)[0])
                ),
                5,
            )
            seen, stamp = _stamped_first(cell.command.since(t_estop), wall)
            serve_at.append(stamp - wall)
            serve_seen.append(seen - t_estop)
            seen, stamp = _stamped_first(cell.state.since(t_estop), wall)
            robot_at.append(stamp - wall if moving else float("nan"))
            robot_seen.append(seen - t_estop if moving else float("nan"))
            cell.put("estop", {"release": True})
            time.sleep(0.3)
        t_end = time.monotonic()
        if observer:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        threads_after = {name: sample_threads(pid) for name, pid in pids.items()}
        load_after = _loadavg()
        sent = sum(int(f.communicate(timeout=120)[0].strip() or 0) for f in flooders)
        status = cell.status.latest()
        commands = [c for t, c in cell.command.since(t_start) if t <= t_end]
        rate = len(commands) / (t_end - t_start)
        received_on_time, serve_on_time, lost, received = _on_time(commands, period)
        niced = f", flooders at nice {nice}" if nice else ""
        niced += f", in bursts of {burst}" if burst > 1 else ""
        served = f", serve {' '.join(serve_args)}" if serve_args else ""
        robot = f", robot {' '.join(robot_args)}" if robot_args else ""
        robot += f", router at SCHED_FIFO {router_priority}" if router_priority else ""
        robot += "" if observer else "; the observer at normal priority"
        for name in pids:
            window = t_end - t_start
            line = describe(threads_before[name], threads_after[name], window)
            print(f"# {name}: {line}", file=sys.stderr, flush=True)
        rows.append(
            (
                f"goal flood: {senders} processes x {rate_hz / 1e3:g} kHz for {seconds:g} s "
                f"({sent / seconds / 1e3:.1f} kHz sent{niced}{served}{robot}), {estops} "
                "e-stops during it",
                "goals through a Zenoh ring, the latest per source read once a ms; e-stop and "
                "state on serve's control session; at most one goal-woken tick per 10 periods",
                f"e-stop put to serve's first zero-velocity command, by its stamp: "
                f"{_ms(serve_at)} (as seen by the observer: {_ms(serve_seen)}); to the "
                f"robot's first still state, by its stamp: {_ms(robot_at)} (seen: "
                f"{_ms(robot_seen)}; {int(np.sum(np.isfinite(robot_at)))} moving); ticks on "
                f"time (command gap <= 1.5 periods, serve's stamps) {100 * serve_on_time:.1f}%"
                f" between consecutive seqs, {100 * received_on_time:.1f}% as received "
                f"({lost} of {lost + received} commands lost on the way); commands "
                f"{rate:.0f}/s; loop {status.get('rate_hz') or 0:.0f} Hz, lateness p99 "
                f"{status.get('lateness_p99_us') or 0:.0f} µs, overruns "
                f"{(status.get('overruns') or 0) - (before.get('overruns') or 0)}; load "
                f"{load_before} → {load_after}",
            )
        )
    finally:
        cell.close()
    return rows
