"""Wire codecs: the time to decode and encode one message of each kind, in µs per call.

Run `python -m benchmarks.messages` (optionally `--json`). Each message is a typical one of a
7-joint arm (a goal with a quaternion and a source, a joint state, a command, an e-stop and a
full status with three tasks); the codec is called `--number` times per repeat, with the
garbage collector off (as timeit does), and the best and median of `--repeat` repeats are
printed per call. These are the hot paths of `taskctl serve` (goal, state in; command out, every
tick) and of `taskctl robot` (command in; state out).
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import statistics
import time
from collections.abc import Callable

import numpy as np

from taskctl.link.messages import (
    Command,
    EStop,
    Goal,
    JointState,
    Status,
    decode_command,
    decode_estop,
    decode_goal,
    decode_joint_state,
    decode_status,
    encode_command,
    encode_estop,
    encode_goal,
    encode_joint_state,
    encode_status,
)

NQ = 7
"""Joints of the benchmark arm (iiwa14, panda)."""

KEY = "taskctl/panda/goal"


def sample_messages() -> dict[str, object]:
    """One typical message of each kind (7 joints, non-round numbers as on the wire)."""
    rng = np.random.default_rng(12)
    quat = rng.normal(size=4)
    return {
        "goal": Goal(
            position=rng.uniform(-0.8, 0.8, 3),
            quat_xyzw=quat / np.linalg.norm(quat),
            source="planner-1",
        ),
        "state": JointState(q=rng.uniform(-2.0, 2.0, NQ), stamp=1_765_000_000.123456),
        "command": Command(
            q=rng.uniform(-2.0, 2.0, NQ),
            qdot=rng.uniform(-0.5, 0.5, NQ),
            stamp=1_765_000_000.125,
            seq=123_456,
        ),
        "estop": EStop(engage=True, reason="door open", source="pendant"),
        "status": Status(
            robot="panda",
            state="tracking",
            seq=42,
            tick=9000,
            stamp=1_765_000_000.2,
            position_error=0.0123,
            orientation_error=0.0456,
            tasks={
                "distance": rng.normal(size=3).tolist(),
                "alignment": rng.normal(size=3).tolist(),
                "posture": rng.normal(size=NQ).tolist(),
            },
            solve_time_us=31.5,
            accepted_goals=3,
            goal={"position": [0.4, -0.1, 0.5], "quat_xyzw": [0.0, 1.0, 0.0, 0.0]},
            rate_hz=499.8,
            state_age_s=0.0012,
            robot_alive=True,
            commands_sent=9000,
            lateness_p50_us=12.0,
            lateness_p99_us=80.0,
            lateness_max_us=400.0,
        ),
    }


def codecs() -> dict[str, tuple[Callable[[], object], Callable[[], object]]]:
    """(decode, encode) of each kind, bound to its sample message and payload."""
    m = sample_messages()
    goal, state, command = m["goal"], m["state"], m["command"]
    estop, status = m["estop"], m["status"]
    assert isinstance(goal, Goal) and isinstance(state, JointState)
    assert isinstance(command, Command) and isinstance(estop, EStop)
    assert isinstance(status, Status)
    goal_b, state_b, command_b = (
        encode_goal(goal),
        encode_joint_state(state),
        encode_command(command),
    )
    estop_b, status_b = encode_estop(estop), encode_status(status)
    return {
        "goal": (lambda: decode_goal(goal_b, KEY), lambda: encode_goal(goal)),
        "state": (lambda: decode_joint_state(state_b, KEY, NQ), lambda: encode_joint_state(state)),
        "command": (lambda: decode_command(command_b, KEY, NQ), lambda: encode_command(command)),
        "estop": (lambda: decode_estop(estop_b, KEY), lambda: encode_estop(estop)),
        "status": (lambda: decode_status(status_b, KEY), lambda: encode_status(status)),
    }


def per_call_us(fn: Callable[[], object], number: int, repeat: int) -> tuple[float, float]:
    """(best, median) time of one call of `fn` [µs] over `repeat` runs of `number` calls."""
    runs = []
    enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeat):
            t0 = time.perf_counter_ns()
            for _ in range(number):
                fn()
            runs.append((time.perf_counter_ns() - t0) / number / 1e3)
    finally:
        if enabled:
            gc.enable()
    return min(runs), statistics.median(runs)


def main(argv: list[str] | None = None) -> None:
    """Print the per-call decode and encode times of every message kind."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--number", type=int, default=20_000, help="calls per repeat")
    parser.add_argument("--repeat", type=int, default=7, help="repeats (best and median shown)")
    parser.add_argument("--json", action="store_true", help="print the numbers as JSON")
    args = parser.parse_args(argv)
    results: dict[str, dict[str, float]] = {}
    for kind, (decode, encode) in codecs().items():
        d_best, d_med = per_call_us(decode, args.number, args.repeat)
        e_best, e_med = per_call_us(encode, args.number, args.repeat)
        results[kind] = {
            "decode_best_us": d_best,
            "decode_median_us": d_med,
            "encode_best_us": e_best,
            "encode_median_us": e_med,
        }
    if args.json:
        print(json.dumps(results, indent=1))
        return
    print(
        f"{'message':8} {'decode best':>12} {'median':>8} {'encode best':>12} {'median':>8}  [µs]"
    )
    for kind, r in results.items():
        assert all(math.isfinite(v) for v in r.values())
        print(
            f"{kind:8} {r['decode_best_us']:12.2f} {r['decode_median_us']:8.2f}"
            f" {r['encode_best_us']:12.2f} {r['encode_median_us']:8.2f}"
        )


if __name__ == "__main__":
    main()
