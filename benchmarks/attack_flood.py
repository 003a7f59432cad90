"""The goal-flood rows of benchmarks.attack: e-stop effect and loop timing under 4 x 10 kHz."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.attack_cell import KEY, Cell, Row, wait_until

FLOODER = """
import json, sys, time, zenoh
endpoint, key, k, rate, seconds = json.loads(sys.argv[1])
c = zenoh.Config()
c.insert_json5("mode", '"client"')
c.insert_json5("connect/endpoints", json.dumps([endpoint]))
c.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(c)
pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
payload = json.dumps({"position": [0.3, 0.2, 0.4 + 0.001 * k], "source": f"f{k}"}).encode()
period, n, t0 = 1.0 / rate, 0, time.perf_counter()
nxt = t0
while time.perf_counter() - t0 < seconds:
    pub.put(payload)
    n += 1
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


def _first(
    items: list[tuple[float, dict[str, Any]]], cond: Callable[[dict[str, Any]], bool]
) -> float:
    """Arrival time of the first item satisfying cond (nan if none)."""
    return next((t for t, v in items if cond(v)), float("nan"))


def _still(v: dict[str, Any]) -> bool:
    return all(x == 0.0 for x in v.get("qdot") or [1.0])


def goal_flood(
    tmp: Path,
    senders: int = 4,
    rate_hz: float = 10_000.0,
    seconds: float = 8.0,
    nice: int = 0,
    serve_args: tuple[str, ...] = (),
) -> list[Row]:
    """4 x 10 kHz goals from 4 processes: e-stop effect x 10, ticks on time, loop rate.

    The e-stop's effect: serve's first zero-velocity command and the robot's first still state.
    `nice`: the flooders' niceness (they stand for other hosts).
    """
    cell = Cell(tmp, serve_args=serve_args)
    rows: list[Row] = []
    period = 1.0 / 500.0
    try:
        before = dict(cell.status.latest())
        load_before = _loadavg()
        flooders = [
            subprocess.Popen(
                [sys.executable, "-c", FLOODER,
                 json.dumps([cell.endpoint, f"{KEY}/goal", k, rate_hz, seconds])],
                stdout=subprocess.PIPE,
                text=True,
                preexec_fn=(lambda: os.nice(nice)) if nice else None,
            )
            for k in range(senders)
        ]  # fmt: skip
        time.sleep(1.0)
        t_start = time.monotonic()
        serve_lat, robot_lat = [], []
        for _ in range(10):
            wait_until(lambda: not _still(cell.state.latest()), 3)  # the arm moves again
            moving = not _still(cell.state.latest())
            t_estop = time.monotonic()
            cell.put("estop", {"engage": True, "reason": "flood"})
            wait_until(
                lambda t0=t_estop: (  # type: ignore[misc]
                    any(_still(c) for _, c in cell.command.since(t0))
                    and any(_still(s) for _, s in cell.state.since(t0))
                ),
                5,
            )
            serve_lat.append(_first(cell.command.since(t_estop), _still) - t_estop)
            hit = _first(cell.state.since(t_estop), _still) - t_estop
            robot_lat.append(hit if moving else float("nan"))
            cell.put("estop", {"release": True})
            time.sleep(0.3)
        t_end = time.monotonic()
        load_after = _loadavg()
        sent = sum(int(f.communicate(timeout=120)[0].strip() or 0) for f in flooders)
        status = cell.status.latest()
        commands = cell.command.since(t_start)
        rate = len(commands) / (t_end - t_start)
        stamps = np.array([c["stamp"] for _, c in commands if c.get("seq")])
        gaps = np.diff(np.sort(stamps))
        on_time = float(np.mean(gaps <= 1.5 * period)) if gaps.size else float("nan")
        serve_ms, robot_ms = np.array(serve_lat) * 1e3, np.array(robot_lat) * 1e3
        niced = f", flooders at nice {nice}" if nice else ""
        served = f", serve {' '.join(serve_args)}" if serve_args else ""
        rows.append(
            (
                f"goal flood: {senders} processes x {rate_hz / 1e3:g} kHz for {seconds:g} s "
                f"({sent / seconds / 1e3:.1f} kHz sent{niced}{served}), 10 e-stops during it",
                "goals through a Zenoh ring, the latest per source read once a ms; e-stop and "
                "state on their own callbacks; at most one goal-woken tick per 10 periods",
                f"e-stop put to serve's first zero-velocity command: median "
                f"{np.nanmedian(serve_ms):.0f} ms, p99 {np.nanpercentile(serve_ms, 99):.0f} ms; "
                f"to the robot's first still state: median {np.nanmedian(robot_ms):.0f} ms, "
                f"max {np.nanmax(robot_ms):.0f} ms ({int(np.sum(np.isfinite(robot_ms)))} moving); "
                f"ticks on time (gap <= 1.5 periods) {100 * on_time:.1f}%; commands {rate:.0f}/s; "
                f"loop {status.get('rate_hz') or 0:.0f} Hz, lateness p99 "
                f"{status.get('lateness_p99_us') or 0:.0f} µs, overruns "
                f"{(status.get('overruns') or 0) - (before.get('overruns') or 0)}; load "
                f"{load_before} → {load_after}",
            )
        )
    finally:
        cell.close()
    return rows
