"""Faults and attacks against a running robot and controller (#14), measured: `make attack`.

Real `taskctl router`, `serve` and `robot` processes on loopback; a plain Zenoh session plays
the attacker or the operator. Each scenario prints rows of the table in docs/security.md.
Timing figures depend on the machine's load: measurements, not assertions (the tests in
tests/integration/test_robot_guard.py check the behaviour). `--rows forged,flood,...`.
"""

from __future__ import annotations

import argparse
import itertools
import signal
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.attack_cell import KEY, ROBOT_FILE, Cell, Row, taskctl_command, wait_until
from benchmarks.attack_flood import goal_flood

V_MAX = 2.0
A_MAX = 20.0


def _command(q: list[float], qdot: list[float], seq: int, **extra: Any) -> dict[str, Any]:
    return {"q": q, "qdot": qdot, "stamp": time.time(), "seq": seq, **extra}


def forged_commands(tmp: Path) -> list[Row]:
    """Commands without the lease, with a stolen id and an old stamp, and 50 rad/s."""
    cell = Cell(tmp, serve=False)
    rows: list[Row] = []
    try:
        q0 = cell.q()
        for i in range(100):  # 100 ms of 1 kHz, 50 rad/s, no lease
            cell.put("command", _command(q0.tolist(), [50.0] * 6, i + 1))
            time.sleep(0.001)
        moved = cell.motion_during(0.5, q0)
        dropped = cell.health.latest().get("dropped")
        rows.append(
            (
                "`command` at 50 rad/s from a sender without the lease (the issue's first case)",
                "dropped: sender is not the lease holder",
                f"motion {moved:.3g} rad; {dropped} dropped",
            )
        )
        token = cell.session.liveliness().declare_token(f"{KEY}/lease/attacker")
        assert wait_until(lambda: cell.health.latest().get("holder") == "attacker", 10)
        lease = {"controller": "attacker", "epoch": 1, "epoch_stamp": time.time()}
        old = _command(q0.tolist(), [1.0] * 6, 1000, **lease)
        old["stamp"] -= 3600
        cell.put("command", old)
        moved = cell.motion_during(0.5, q0)
        rows.append(
            (
                "a holder's command stamped an hour ago",
                "dropped: stale (max age 0.25 s)",
                f"motion {moved:.3g} rad; `{cell.health.latest().get('last_reason')}`",
            )
        )
        for i in range(100):
            cell.put("command", _command(q0.tolist(), [50.0] * 6, 2000 + i, **lease))
            time.sleep(0.001)
        moved = cell.motion_during(0.5, q0)
        rows.append(
            (
                "the lease holder commands 50 rad/s (limit 2)",
                "dropped: more than 2x the velocity limit",
                f"motion {moved:.3g} rad",
            )
        )
        start = time.monotonic()
        t0 = time.time()
        for i in range(500):  # 0.5 s of 3 rad/s at 1 kHz
            cell.put("command", _command(cell.q().tolist(), [3.0] * 6, 3000 + i, **lease))
            time.sleep(0.001)
        states = [v for _, v in cell.state.since(start)]
        q = np.array([s["q"] for s in states])
        qd = np.array([s.get("qdot") or [0.0] * 6 for s in states])
        dt = np.diff([s["stamp"] for s in states])
        acc = np.abs(np.diff(qd, axis=0)) / np.maximum(dt, 1e-4)[:, None]
        elapsed = time.time() - t0
        rows.append(
            (
                "the lease holder commands 3 rad/s from rest",
                "clamped to 2 rad/s (vector scaled), ramped at a_max = 20 rad/s²",
                f"max measured q̇ {np.max(np.abs(qd)):.4g} rad/s; Δq̇/Δstamp between "
                f"received states: median {np.median(np.max(acc, axis=1)):.3g}, p99 "
                f"{np.percentile(np.max(acc, axis=1), 99):.3g} rad/s² (stamps jitter); net speed "
                f"{float(np.max(np.abs(q[-1] - q[0]))) / elapsed:.3g} rad/s",
            )
        )
        token.undeclare()  # type: ignore[no-untyped-call]
    finally:
        cell.close()
    return rows


def two_controllers(tmp: Path) -> list[Row]:
    """A second serve for the same robot."""
    cell = Cell(tmp)
    try:
        t0 = time.monotonic()
        out = subprocess.run(
            [*taskctl_command(), "serve", ROBOT_FILE, "--connect", cell.endpoint],
            capture_output=True,
            text=True,
            env=cell.env,
            timeout=120,
        )
        took = time.monotonic() - t0
        line = out.stderr.strip().splitlines()[-1] if out.stderr.strip() else ""
        return [
            (
                "a second `taskctl serve` for the same robot",
                f"exits {out.returncode} with one line naming the holder",
                f"{took:.2g} s to exit; `{line[:90]}…`",
            )
        ]
    finally:
        cell.close()


def restarts_and_pauses(tmp: Path) -> list[Row]:
    """Robot restart under a goal, serve SIGSTOP/SIGCONT, then resume."""
    cell = Cell(tmp)
    rows: list[Row] = []
    try:
        cell.put("goal", {"position": [0.3, -0.4, 0.3]})
        assert wait_until(lambda: cell.status.latest().get("state") == "tracking", 60)
        time.sleep(0.3)
        serve = cell.procs["serve"]
        serve.send_signal(signal.SIGSTOP)
        t_stop = time.monotonic()
        time.sleep(1.0)
        states = cell.state.since(t_stop)
        moving = [t for (t, a), (_, b) in itertools.pairwise(states) if a["q"] != b["q"]]
        stopped_after = (max(moving) - t_stop) if moving else 0.0
        q_paused = cell.q()
        serve.send_signal(signal.SIGCONT)
        moved = cell.motion_during(2.0, q_paused)
        rows.append(
            (
                "serve paused (SIGSTOP) 1 s mid-motion, then continued (SIGCONT)",
                "robot decelerates after the 0.1 s watchdog; after SIGCONT it waits for a new "
                "goal or `taskctl resume`",
                f"last motion {stopped_after * 1e3:.0f} ms after SIGSTOP; motion in the 2 s "
                f"after SIGCONT {moved:.3g} rad",
            )
        )
        out = subprocess.run(
            [*taskctl_command(), "resume", "ur5", "--connect", cell.endpoint],
            capture_output=True,
            env=cell.env,
            timeout=60,
        )
        moved = cell.motion_during(1.0)
        rows.append(
            (
                "`taskctl resume ur5` after that",
                "motion resumes from rest on the ramp",
                f"exit {out.returncode}; motion {moved:.3g} rad in 1 s",
            )
        )
        cell.stop("robot")
        cell.start("robot", "robot", ROBOT_FILE, "--connect", cell.endpoint)
        seq = cell.health.latest().get("seq")
        assert wait_until(lambda: cell.health.latest().get("seq") != seq, 60)
        time.sleep(0.2)
        moved = cell.motion_during(2.0)
        rows.append(
            (
                "robot restarted while serve tracks a goal",
                "the goal predates the robot: it waits for a new goal or a resume",
                f"motion {moved:.3g} rad in 2 s; serve status "
                f"`{cell.status.latest().get('state')}`",
            )
        )
    finally:
        cell.close()
    return rows


def estops(tmp: Path) -> list[Row]:
    """`taskctl estop` latency, the latch across restarts."""
    cell = Cell(tmp)
    rows: list[Row] = []
    try:
        got: deque[float] = deque()
        sub = cell.session.declare_subscriber(
            f"{KEY}/estop", lambda s: got.append(time.monotonic())
        )
        latencies = []
        for i in range(10):
            release = i % 2 == 1
            t0 = time.monotonic()
            args = [
                "estop",
                "ur5",
                "--connect",
                cell.endpoint,
                *(["--release"] if release else []),
            ]
            subprocess.run(
                [*taskctl_command(), *args], capture_output=True, env=cell.env, timeout=60
            )
            if wait_until(lambda n=i: len(got) > n, 5):  # type: ignore[misc]
                latencies.append(got[i] - t0)
        sub.undeclare()  # type: ignore[no-untyped-call]
        lat = np.array(latencies) * 1e3
        rows.append(
            (
                "`taskctl estop ur5` from invocation to the message on the wire (10 runs)",
                "a client importing only the Zenoh link",
                f"median {np.median(lat):.0f} ms, max {np.max(lat):.0f} ms",
            )
        )
        cell.put("estop", {"engage": True, "reason": "attack script"})
        assert wait_until(lambda: cell.health.latest().get("estop") is True, 5)
        cell.stop("serve")
        cell.stop("robot")
        cell.start("robot", "robot", ROBOT_FILE, "--connect", cell.endpoint)
        cell.start("serve", "serve", ROBOT_FILE, "--connect", cell.endpoint)
        assert wait_until(lambda: cell.status.latest().get("state") == "estop", 90)
        rows.append(
            (
                "e-stop engaged, then robot and serve both restarted",
                "still engaged: the robot's latch file",
                f"health estop {cell.health.latest().get('estop')}, serve status "
                f"`{cell.status.latest().get('state')}`",
            )
        )
        cell.put("estop", {"release": True})
    finally:
        cell.close()
    return rows


REALTIME = ("--realtime-priority", "50")

SCENARIOS: dict[str, Callable[[Path], list[Row]]] = {
    "forged": forged_commands,
    "controllers": two_controllers,
    "restarts": restarts_and_pauses,
    "estop": estops,
    "flood": goal_flood,
    # the flooders at the lowest CPU priority: on this 2-core machine they stand for other hosts
    "flood-nice": lambda tmp: goal_flood(tmp, nice=19),
    # and the control loop under SCHED_FIFO (needs CAP_SYS_NICE: root or a capability)
    "flood-rt": lambda tmp: goal_flood(tmp, nice=19, serve_args=REALTIME),
    # and the robot's loop too: the e-stop's other half (the robot stops the arm)
    "flood-rt-robot": lambda tmp: goal_flood(
        tmp, nice=19, serve_args=REALTIME, robot_args=REALTIME
    ),
    # both real-time, the flooders at normal priority: on a loaded host niced flooders send a
    # fraction of their 4 x 10 kHz; these send most of it
    "flood-rt-loud": lambda tmp: goal_flood(tmp, serve_args=REALTIME, robot_args=REALTIME),
    # and the router (every e-stop passes through it) under SCHED_FIFO 45, flooders niced
    "flood-rt-all": lambda tmp: goal_flood(
        tmp, nice=19, serve_args=REALTIME, robot_args=REALTIME, router_priority=45
    ),
    "flood-rt-all-loud": lambda tmp: goal_flood(
        tmp, serve_args=REALTIME, robot_args=REALTIME, router_priority=45
    ),
    # the same floods from flooders that put 10 goals per wake-up (the same 4 x 10 kHz): on
    # this machine the attackers then take less of the 2 cores the defenders run on
    "flood-burst": lambda tmp: goal_flood(tmp, burst=10),
    "flood-rt-all-burst": lambda tmp: goal_flood(
        tmp, serve_args=REALTIME, robot_args=REALTIME, router_priority=45, burst=10
    ),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--rows",
        default="forged,controllers,restarts,estop,flood",
        help="scenarios, comma-separated",
    )
    args = parser.parse_args()
    print("| Attack or fault | What happens | Measured |")
    print("|---|---|---|")
    for name in args.rows.split(","):
        with tempfile.TemporaryDirectory(prefix=f"taskctl-attack-{name}-") as tmp:
            try:
                rows = SCENARIOS[name](Path(tmp))
            except Exception as exc:  # a scenario that cannot run says so in its row
                rows = [(name, "scenario failed", f"{type(exc).__name__}: {exc}")]
            for row in rows:
                print("| " + " | ".join(row) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
