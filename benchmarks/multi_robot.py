"""Section 5b: one `taskctl serve` process driving 1, 2, 4 and 8 simulated robots at 1 kHz.

For each count N: N copies of one arm's robot file (named `<arm>-r0` … so that each has its
own keys and lease), one `taskctl serve --rate 1000 --fixed-rate` for all of them (no
recording: this measures the loop), N `taskctl robot --sim --rate 1000` processes, and this
client, all on tcp/127.0.0.1:<free port> with multicast scouting off. The client sends each
robot a new random reachable goal every `goal_period` s for `duration` s.

- Tick lateness: serve's own measurement (one loop ticks every robot in turn; its status
  reports lateness p50/p99/max since start and the overrun count), read from the last status.
- CPU per robot: serve's CPU time (user + system, /proc/<pid>/stat) over the measured window,
  divided by the window and N, in percent of one core. The robot processes' CPU is reported
  beside it (mean per robot process), since on this 2-core machine they compete with serve.
- Ticks per robot: how many controller ticks each robot got in the window (status `tick`),
  as a rate: 1000 Hz means no tick was lost.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.goals import ARMS, load_arm, random_goals
from benchmarks.serve import RATE_HZ, _stop, _taskctl, serve_available
from benchmarks.wire_cost import free_port, zenoh_config
from taskctl.link.messages import decode_status, encode_goal

COUNTS = (1, 2, 4, 8)
"""Robot counts of the sweep."""


@dataclass
class CountResult:
    """What one robot count measured (or why it did not)."""

    robots: int
    measured: bool
    reason: str = ""
    window_s: float = 0.0
    lateness_us: dict[str, float | None] = field(default_factory=dict)
    overruns: int = 0
    ticks: int = 0
    tick_rate_hz: float = math.nan
    serve_cpu_per_robot_pct: float = math.nan
    robot_cpu_pct: float = math.nan
    converged_or_tracking: int = 0


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] of process `pid` so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _copies(arm: str, n: int, where: Path) -> list[tuple[str, Path]]:
    """N copies of `arm`'s robot file under `where`, named `<arm>-r<k>`: (name, path)."""
    source = ARMS[arm]
    text = source.read_text()
    out = []
    for k in range(n):
        name = f"{arm}-r{k}"
        renamed, count = re.subn(r'(?m)^name\s*=\s*"[^"]*"', f'name = "{name}"', text, count=1)
        if count != 1:
            raise ValueError(f"{source}: no [robot] name line to rename")
        path = where / f"{name}{source.suffix}"
        path.write_text(renamed)
        out.append((name, path))
    return out


def bench_count(
    arm: str, n: int, *, duration: float, goal_period: float = 0.1, warmup_s: float = 2.0
) -> CountResult:
    """Run serve with `n` robots of `arm` for `duration` s of goals and measure."""
    import zenoh

    robot, _ = load_arm(arm)
    goals = random_goals(robot, 12, salt=7)
    tmp = Path(tempfile.mkdtemp(prefix="taskctl-bench-multi-"))
    files = _copies(arm, n, tmp)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = (tmp / "serve.log").open("wb")
    procs: dict[str, subprocess.Popen[bytes]] = {}
    latest: dict[str, dict[str, Any]] = {}
    lock = threading.Lock()
    result = CountResult(robots=n, measured=False)
    try:
        procs["serve"] = subprocess.Popen(
            [
                *_taskctl(),
                "serve",
                *[str(p) for _, p in files],
                "--listen",
                endpoint,
                "--rate",
                f"{RATE_HZ:g}",
                "--fixed-rate",
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
        )

        def on_status(sample: Any) -> None:
            try:
                status = decode_status(bytes(sample.payload.to_bytes()))
            except Exception:  # a status we cannot read is not what we measure
                return
            with lock:
                latest[str(status["robot"])] = status

        session = _connect(zenoh, endpoint, procs["serve"])
        with session:
            sub = session.declare_subscriber("taskctl/*/status", on_status)
            pubs = {name: session.declare_publisher(f"taskctl/{name}/goal") for name, _ in files}
            for name, path in files:
                procs[name] = subprocess.Popen(
                    [
                        *_taskctl(),
                        "robot",
                        str(path),
                        "--sim",
                        "--connect",
                        endpoint,
                        "--rate",
                        f"{RATE_HZ:g}",
                    ],
                    stdout=log,
                    stderr=subprocess.STDOUT,
                )
            _wait_all_commanding(pubs, goals, latest, lock, procs)
            time.sleep(warmup_s)
            with lock:
                first = {k: dict(v) for k, v in latest.items()}
            cpu0 = _cpu_seconds(procs["serve"].pid)
            rcpu0 = [_cpu_seconds(procs[name].pid) for name, _ in files]
            start = time.perf_counter()
            k = 0
            while time.perf_counter() - start < duration:
                k += 1
                for i, pub in enumerate(pubs.values()):
                    pub.put(encode_goal(goals[(k + i) % len(goals)].goal))
                time.sleep(max(0.0, start + k * goal_period - time.perf_counter()))
            window = time.perf_counter() - start
            cpu1 = _cpu_seconds(procs["serve"].pid)
            rcpu1 = [_cpu_seconds(procs[name].pid) for name, _ in files]
            time.sleep(0.3)  # one more status
            with lock:
                last = {k: dict(v) for k, v in latest.items()}
            del sub, pubs
        result.measured = True
        result.window_s = window
        result.serve_cpu_per_robot_pct = 100.0 * (cpu1 - cpu0) / window / n
        result.robot_cpu_pct = (
            100.0 * sum(b - a for a, b in zip(rcpu0, rcpu1, strict=True)) / window / n
        )
        names = [name for name, _ in files]
        ticks = [int(last[m]["tick"]) - int(first[m]["tick"]) for m in names]
        result.ticks = min(ticks)
        result.tick_rate_hz = min(ticks) / window
        ref = last[names[0]]
        result.lateness_us = {q: ref.get(f"lateness_{q}_us") for q in ("p50", "p99", "max")}
        result.overruns = int(ref["overruns"]) - int(first[names[0]]["overruns"])
        result.converged_or_tracking = sum(
            last[m]["state"] in ("tracking", "converged", "unreachable") for m in names
        )
    except Exception as exc:
        tail = (tmp / "serve.log").read_text(errors="replace")[-400:]
        result.reason = f"{exc}; log: {tail!r}"
    finally:
        for p in procs.values():
            _stop(p)
        log.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return result


def _connect(zenoh: Any, endpoint: str, serve: subprocess.Popen[bytes]) -> Any:
    deadline = time.monotonic() + 30.0
    while True:
        try:
            return zenoh.open(zenoh_config(connect=endpoint))
        except Exception as exc:
            if time.monotonic() > deadline or serve.poll() is not None:
                raise RuntimeError(f"cannot connect to taskctl serve: {exc}") from exc
            time.sleep(0.2)


def _wait_all_commanding(
    pubs: dict[str, Any],
    goals: list[Any],
    latest: dict[str, dict[str, Any]],
    lock: threading.Lock,
    procs: dict[str, subprocess.Popen[bytes]],
    timeout_s: float = 60.0,
) -> None:
    """Send each robot its first goal until every one is commanded (bounded by `timeout_s`)."""
    deadline = time.monotonic() + timeout_s
    while True:
        for pub in pubs.values():
            pub.put(encode_goal(goals[0].goal))
        with lock:
            ready = [
                name
                for name in pubs
                if name in latest and int(latest[name].get("commands_sent", 0)) > 100
            ]
        if len(ready) == len(pubs):
            return
        dead = [name for name, p in procs.items() if p.poll() is not None]
        if dead or time.monotonic() > deadline:
            missing = sorted(set(pubs) - set(ready))
            raise RuntimeError(
                f"not every robot commanded within {timeout_s:g} s (missing {missing}, "
                f"exited {dead})"
            )
        time.sleep(0.1)


def bench_multi_robot(
    arm: str = "iiwa14", *, duration: float = 20.0, counts: tuple[int, ...] = COUNTS
) -> list[CountResult]:
    """The sweep over robot counts; an unmeasurable setup gives one unmeasured row."""
    reason = serve_available()
    if reason:
        return [CountResult(robots=counts[0], measured=False, reason=reason)]
    return [bench_count(arm, n, duration=duration) for n in counts]


def main() -> None:
    """`python -m benchmarks.multi_robot [--quick]`: print the sweep."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 s per count instead of 20 s")
    parser.add_argument("--arm", default="iiwa14")
    args = parser.parse_args()
    for r in bench_multi_robot(args.arm, duration=3.0 if args.quick else 20.0):
        print(r)


if __name__ == "__main__":
    main()
