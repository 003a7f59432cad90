"""Command-line Zenoh clients and the router: goal, estop, resume, status, router."""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from taskctl.errors import ConfigError, MessageError
from taskctl.exit_codes import EXIT_OK
from taskctl.link.messages import (
    Goal,
    decode_goal,
    decode_status,
    encode_goal,
)
from taskctl.link.robot_health import decode_health, encode_resume
from taskctl.link.session import Link, LinkSettings, robot_keys
from taskctl.model.rotations import rpy_to_quat_xyzw
from taskctl.runtime.realtime import (
    ZENOH_RUNTIME_THREADS,
    ZenohWorkers,
    check_realtime_priority,
    set_realtime,
)
from taskctl.runtime.signals import run_with_signals

EXIT_NOBODY = 1
"""`goal`: no subscriber matched; `status`: no status arrived before the timeout."""


def _settings(args: Any) -> LinkSettings:
    return LinkSettings(
        listen=tuple(getattr(args, "listen", None) or ()),
        connect=tuple(args.connect or ()),
        config_file=None if args.zenoh_config is None else Path(args.zenoh_config),
    )


def _finite_args(args: Any) -> None:
    """Every number of `taskctl goal` must be finite: one line naming the argument (exit 2)."""
    named = {"x y z": [args.x, args.y, args.z]}
    for flag in ("quat", "rpy", "velocity", "angular_velocity"):
        if getattr(args, flag, None) is not None:
            named["--" + flag.replace("_", "-")] = list(getattr(args, flag))
    for name, values in named.items():
        if not all(math.isfinite(v) for v in values):
            raise ConfigError(f"goal: {name} must be finite numbers, got {values}")


def goal_command(args: Any) -> int:
    """Publish one goal and report serve's answer: accepted (exit 0) or rejected, and why (1).

    serve's answer is read from its status (the goal counts change): within --timeout. With
    --wait S, block until the goal is reached (exit 0) or S pass (exit 1). Nobody serving the
    robot: published anyway, exit 1. Bad numbers: exit 2 before anything is sent.
    """
    _finite_args(args)
    keys = robot_keys(args.robot)
    position = np.array([args.x, args.y, args.z], dtype=float)
    quat = None
    if args.quat is not None:
        quat = np.array(args.quat, dtype=float)
    elif args.rpy is not None:
        quat = rpy_to_quat_xyzw(*args.rpy)
    linear = np.zeros(3) if args.velocity is None else np.array(args.velocity, dtype=float)
    angular = (
        np.zeros(3) if args.angular_velocity is None else np.array(args.angular_velocity, float)
    )
    goal = Goal(
        position=position,
        quat_xyzw=quat,
        linear_velocity=linear,
        angular_velocity=angular,
        source=getattr(args, "source", None),
    )
    payload = encode_goal(goal)
    # Validate as the controller will, so a bad goal fails here with the same message.
    try:
        decode_goal(payload, keys.goal)
    except MessageError as exc:
        raise ConfigError(f"bad goal: {exc}") from exc
    return run_with_signals(lambda stop: _goal_body(args, keys, payload, stop), "taskctl goal")


COUNTS = ("accepted_goals", "rejected_goals", "rate_limited_goals", "superseded_goals")


def _goal_body(args: Any, keys: Any, payload: bytes, stop: threading.Event) -> int:
    latest: deque[dict[str, Any]] = deque(maxlen=1)
    changed = threading.Event()

    def on_status(data: bytes) -> None:
        try:
            latest.append(decode_status(data, keys.status))
        except MessageError:
            return
        changed.set()

    def wait_for(cond: Any, timeout_s: float) -> dict[str, Any] | None:
        deadline = time.monotonic() + timeout_s
        while not stop.is_set() and time.monotonic() < deadline:
            status = latest[-1] if latest else None
            if status is not None and cond(status):
                return status
            changed.wait(0.05)
            changed.clear()
        return None

    with Link.open(_settings(args), "connect") as link:
        link.subscribe(keys.status, on_status)
        pub = link.publisher(keys.goal, reliable=True)
        first = wait_for(lambda s: True, args.timeout) if pub.wait_matched(args.timeout) else None
        pub.put(payload)
        print(f"{keys.goal} {payload.decode()}", flush=True)
        if first is None:
            print(
                f"taskctl goal: nobody serves {args.robot!r} (no status on {keys.status} within "
                f"{args.timeout:g} s); published anyway",
                file=sys.stderr,
            )
            return EXIT_NOBODY
        before = [int(first.get(n) or 0) for n in COUNTS]
        answer = wait_for(lambda s: [int(s.get(n) or 0) for n in COUNTS] != before, args.timeout)
        if answer is None:
            print(f"taskctl goal: no answer from serve within {args.timeout:g} s", file=sys.stderr)
            return EXIT_NOBODY
        grew = [int(answer.get(n) or 0) > b for n, b in zip(COUNTS, before, strict=True)]
        if not grew[0]:
            why = (
                answer.get("last_rejection")
                if grew[1]
                else "over the goal rate limit"
                if grew[2]
                else "superseded by a newer goal"
            )
            print(f"taskctl goal: rejected: {why}", file=sys.stderr)
            return EXIT_NOBODY
        print("taskctl goal: accepted", flush=True)
        if args.wait is None:
            return EXIT_OK
        reached = wait_for(
            lambda s: s.get("converged") is True and s.get("state") == "converged", args.wait
        )
        if reached is not None:
            print(f"taskctl goal: reached (position error {reached.get('position_error')} m)")
            return EXIT_OK
        status = latest[-1] if latest else {}
        print(
            f"taskctl goal: not reached within {args.wait:g} s (state {status.get('state')}, "
            f"position error {status.get('position_error')} m; out of reach?)",
            file=sys.stderr,
        )
        return EXIT_NOBODY


def resume_command(args: Any) -> int:
    """Ask the robot to arm motion again after a stop; exit 0 once its health says armed.

    Exit 1 when the robot refuses (its e-stop is latched) or says nothing within --wait.
    """
    keys = robot_keys(args.robot)
    payload = encode_resume(args.source)
    answers: deque[dict[str, Any]] = deque(maxlen=1)
    heard = threading.Event()

    def on_health(data: bytes) -> None:
        try:
            answers.append(decode_health(data, keys.health))
        except MessageError:
            return
        heard.set()

    def body(stop: threading.Event) -> int:
        with Link.open(_settings(args), "connect") as link:
            link.subscribe(keys.health, on_health)
            pub = link.publisher(keys.resume, reliable=True)
            matched = pub.wait_matched(args.wait)
            sent = time.time()
            pub.put(payload)
            deadline = time.monotonic() + args.wait
            while not stop.is_set() and time.monotonic() < deadline:
                heard.wait(0.05)
                heard.clear()
                health = answers[-1] if answers else None
                if health is None or float(health.get("stamp") or 0.0) < sent:
                    continue
                if health.get("armed") is True:
                    print(f"taskctl resume: {args.robot}: motion armed")
                    return EXIT_OK
                if health.get("estop") is True:
                    print(
                        f"taskctl resume: {args.robot}: refused, the e-stop is latched "
                        f"({health.get('estop_reason')}); release it first",
                        file=sys.stderr,
                    )
                    return EXIT_NOBODY
        what = "no robot subscribes to" if not matched else "no armed health after"
        print(f"taskctl resume: {what} {keys.resume} within {args.wait:g} s", file=sys.stderr)
        return EXIT_NOBODY

    return run_with_signals(body, "taskctl resume")


NO_STATUS_S = 5.0
"""`taskctl status` gives up when no status has come for this long [s] (serve sends 20/s)."""


def status_command(args: Any) -> int:
    """Print status messages, one JSON object per line; stop after --count or --timeout."""
    keys = robot_keys(args.robot)
    if args.count is not None and args.count < 1:
        raise ConfigError(f"--count must be at least 1, got {args.count}")
    lines: deque[str] = deque(maxlen=1000)
    ready = threading.Condition()

    def on_status(payload: bytes) -> None:
        try:
            obj = decode_status(payload, keys.status)
        except MessageError as exc:
            obj = {"error": f"bad status: {exc}"}
        with ready:
            lines.append(json.dumps(obj, separators=(",", ":")))
            ready.notify()

    def body(stop: threading.Event) -> int:
        printed = 0
        deadline = math.inf if args.timeout is None else time.monotonic() + args.timeout
        with Link.open(_settings(args), "connect") as link:
            link.subscribe(keys.status, on_status)
            quiet_until = time.monotonic() + NO_STATUS_S
            while not stop.is_set() and time.monotonic() < deadline:
                if printed == 0 and time.monotonic() > quiet_until:
                    print(
                        f"taskctl status: nobody serves {args.robot!r}: no status on "
                        f"{keys.status} within {NO_STATUS_S:g} s",
                        file=sys.stderr,
                    )
                    return EXIT_NOBODY
                with ready:
                    ready.wait(timeout=min(0.1, max(0.0, deadline - time.monotonic())))
                    batch = list(lines)
                    lines.clear()
                for line in batch:
                    print(line, flush=True)
                    printed += 1
                    if args.count is not None and printed >= args.count:
                        return EXIT_OK
        if printed == 0:
            print(f"taskctl status: error: no status on {keys.status}", file=sys.stderr)
            return EXIT_NOBODY
        return EXIT_OK

    return run_with_signals(body, "taskctl status")


def router_command(args: Any) -> int:
    """Run a Zenoh router until SIGINT/SIGTERM; exit 0.

    --realtime-priority N: every Zenoh worker of the router under SCHED_FIFO at N (as
    `chrt -f N` would run the whole process); it has no loop of its own above them.
    """
    priority = check_realtime_priority(args.realtime_priority, "--realtime-priority")
    settings = LinkSettings(
        listen=tuple(args.listen or ()),
        connect=tuple(args.connect or ()),
        config_file=None if args.config is None else Path(args.config),
    )

    def body(stop: threading.Event) -> int:
        with Link.open(settings, "router") as link:
            where = ", ".join(link.listen) or "the config's endpoints"
            # this thread only waits; on it, set_realtime is the permission check and warning
            fifo = set_realtime(priority, "taskctl router", what="the router's Zenoh workers")
            policy = (
                f"SCHED_FIFO priority {fifo} (all Zenoh workers)" if fifo else "normal priority"
            )
            print(
                f"taskctl router: {link.mode} listening on {where}, {policy}",
                file=sys.stderr,
                flush=True,
            )
            # serve's mechanism for its receive workers, applied to all of the router's
            # workers: a forwarded message crosses rx-*, tx-* and the acc-* that polls the
            # socket (ZENOH_RUNTIME_THREADS); they start with the first connections
            workers = ZenohWorkers(fifo, ZENOH_RUNTIME_THREADS)
            workers.refresh(time.monotonic())
            while not stop.wait(0.5):
                workers.refresh(time.monotonic())
        return EXIT_OK

    return run_with_signals(body, "taskctl router")
