"""Section 2: where one taskctl step's time goes, the recording cost and a cProfile.

The parts are timed from outside: the real Controller.tick runs with its collaborators wrapped
by timers (Configuration.update, the limits' box, the tasks' errors, Jacobians and target
velocities, the global-IK stall check, the QP backend's `solve` (the controller's default
backend: the kernel's one C call, or daqp where it hands over), and the integration). What is
left of the tick is its bookkeeping, the inequality rows and the TickResult.
Each wrapper adds a fraction of a µs; the instrumented tick's total is shown beside the plain one.
"""

from __future__ import annotations

import gc
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

import taskctl.control.controller as controller_module
import taskctl.control.stack_levels as levels_module
from benchmarks.goals import PoseGoal, load_arm, random_goals
from benchmarks.stats import Summary, ns_to_us, summarize
from benchmarks.step import STEP_DT
from taskctl.control import _kernel
from taskctl.control.controller import Controller, TickResult
from taskctl.link.messages import Command, encode_command
from taskctl.model.robot_model import RobotModel
from taskctl.robot.sim import SimulatedRobot

FloatArray = NDArray[np.float64]


AnyFn = Callable[..., Any]


@dataclass(frozen=True)
class Part:
    """One part of the step: how often it ran and what it cost.

    ran: fraction of ticks in which it ran; when_run: its time in the ticks where it ran [µs];
    per_tick_mean: its mean cost over all ticks [µs] (0 where it did not run).
    """

    name: str
    ran: float
    calls_per_tick: float
    when_run: Summary
    per_tick_mean: float


@dataclass
class Breakdown:
    """Parts of the step on one robot, plus the plain and instrumented tick totals [µs]."""

    robot: str
    ticks: int
    parts: list[Part]
    plain_tick: Summary
    instrumented_tick: Summary
    """Fraction of ticks solved entirely by the closed form (no QP)."""


class _Timers:
    def __init__(self) -> None:
        self.ns: dict[str, int] = defaultdict(int)
        self.calls: dict[str, int] = defaultdict(int)

    def reset(self) -> None:
        self.ns.clear()
        self.calls.clear()

    def wrap(self, fn: AnyFn, label: str | Callable[..., str]) -> AnyFn:
        def timed(*args: Any, **kwargs: Any) -> Any:
            name = label(*args, **kwargs) if callable(label) else label
            t0 = time.perf_counter_ns()
            try:
                return fn(*args, **kwargs)
            finally:
                self.ns[name] += time.perf_counter_ns() - t0
                self.calls[name] += 1

        return timed


ASSEMBLY = "task assembly (errors, Jacobians, target velocities, damped LM steps)"


RECOVERY = "global-IK stall check (StallRecovery.target)"


BOX = "limits box and rows (LimitConstraints)"


INTEGRATION = "integration + active flags (C integrate)"


TOP_LEVEL = (
    "FK + Jacobians (Configuration.update)",
    BOX,
    ASSEMBLY,
    RECOVERY,
    "solver total",
    INTEGRATION,
)
"""The parts timed directly inside the tick (not nested); the rest of the tick is the remainder."""


@contextmanager
def _instrumented(controller: Controller, timers: _Timers) -> Iterator[None]:
    """Wrap the tick's collaborators with timers; undo on exit."""
    cfg = controller.configuration
    solver = controller.solver
    assemble = getattr(levels_module, "assemble_level")  # noqa: B009 - not re-exported
    bounds = getattr(controller, "_limit_constraints")  # noqa: B009 - private, timed here
    damp = getattr(controller_module, "damp_levels")  # noqa: B009 - not re-exported
    patches: list[tuple[object, str, AnyFn]] = [
        (cfg, "update", timers.wrap(cfg.update, "FK + Jacobians (Configuration.update)")),
        (solver, "solve", timers.wrap(solver.solve, "solver total")),
        (controller, "_limit_constraints", timers.wrap(bounds, BOX)),
        (levels_module, "assemble_level", timers.wrap(assemble, ASSEMBLY)),
        (controller_module, "damp_levels", timers.wrap(damp, ASSEMBLY)),
        (_kernel, "integrate", timers.wrap(_kernel.integrate, INTEGRATION)),
    ]
    for task in controller.tasks:
        patches.append((task, "compute_error", timers.wrap(task.compute_error, ASSEMBLY)))
    if controller.recovery is not None:
        recovery = controller.recovery
        patches.append((recovery, "target", timers.wrap(recovery.target, RECOVERY)))
    saved = [(obj, attr, vars(obj).get(attr), attr in vars(obj)) for obj, attr, _ in patches]
    for obj, attr, fn in patches:
        setattr(obj, attr, fn)
    try:
        yield
    finally:
        for obj, attr, old, had in reversed(saved):
            if had:
                setattr(obj, attr, old)
            else:
                delattr(obj, attr)


def trajectory_ticks(
    controller: Controller,
    robot: RobotModel,
    goals: list[PoseGoal],
    steps: int,
    switch_every: int,
    on_tick: Callable[[int, FloatArray, TickResult, int], None],
) -> None:
    sim = SimulatedRobot(robot)
    q = sim.q
    goal = goals[0].goal
    for i in range(steps):
        if i % switch_every == 0:
            goal = goals[(i // switch_every) % len(goals)].goal
        t0 = time.perf_counter_ns()
        result = controller.tick(q, goal, STEP_DT)
        dt_ns = time.perf_counter_ns() - t0
        on_tick(i, q, result, dt_ns)
        q = sim.step(result.qdot, STEP_DT)


def breakdown(name: str, *, steps: int, switch_every: int = 500) -> Breakdown:
    """Time the parts of taskctl hqp's tick along the step section's trajectory on arm `name`."""
    robot, rf = load_arm(name)
    goals = random_goals(robot, 8, salt=1)
    # the general tick (fused=False): the fused C tick is one call, timed in section 1
    plain = Controller.from_robot_file(rf, robot, solver="hqp", dt=STEP_DT, fused=False)
    plain_ns = np.empty(steps, dtype=np.int64)

    def keep_plain(i: int, q: FloatArray, result: TickResult, dt_ns: int) -> None:
        plain_ns[i] = dt_ns

    gc.collect()
    trajectory_ticks(plain, robot, goals, steps, switch_every, keep_plain)

    controller = Controller.from_robot_file(rf, robot, solver="hqp", dt=STEP_DT, fused=False)
    timers = _Timers()
    per_part: dict[str, NDArray[np.int64]] = {}
    calls: dict[str, int] = defaultdict(int)
    total_ns = np.empty(steps, dtype=np.int64)

    def collect(i: int, q: FloatArray, result: TickResult, dt_ns: int) -> None:
        total_ns[i] = dt_ns
        for part, ns in timers.ns.items():
            arr = per_part.get(part)
            if arr is None:
                arr = per_part[part] = np.zeros(steps, dtype=np.int64)
            arr[i] = ns
            calls[part] += timers.calls[part]
        timers.reset()

    gc.collect()
    with _instrumented(controller, timers):
        trajectory_ticks(controller, robot, goals, steps, switch_every, collect)

    parts: list[Part] = []
    for part, arr in per_part.items():
        ran = arr > 0
        parts.append(
            Part(
                name=part,
                ran=float(np.mean(ran)),
                calls_per_tick=calls[part] / steps,
                when_run=summarize(ns_to_us(arr[ran])),
                per_tick_mean=float(np.mean(arr)) / 1e3,
            )
        )
    timed = np.zeros(steps, dtype=np.int64)
    for top in TOP_LEVEL:
        timed += per_part.get(top, np.zeros(steps, dtype=np.int64))
    rest = ns_to_us(total_ns - timed)
    parts.append(
        Part(
            name="bookkeeping + inequality rows + TickResult (remainder of tick)",
            ran=1.0,
            calls_per_tick=1.0,
            when_run=summarize(rest),
            per_tick_mean=float(np.mean(rest)),
        )
    )
    parts.append(_integration_part(robot))
    parts.append(_encode_part(robot))
    return Breakdown(
        robot=name,
        ticks=steps,
        parts=parts,
        plain_tick=summarize(ns_to_us(plain_ns)),
        instrumented_tick=summarize(ns_to_us(total_ns)),
    )


def _integration_part(robot: RobotModel, n: int = 5000) -> Part:
    """The tick's integration expression alone: clip(q + q̇·dt, lower, upper)."""
    q = robot.initial_q.copy()
    dq = np.full(robot.nq, 0.1)
    out = np.empty(n, dtype=np.int64)
    for i in range(n):
        t0 = time.perf_counter_ns()
        np.clip(q + dq * STEP_DT, robot.lower, robot.upper)
        out[i] = time.perf_counter_ns() - t0
    s = summarize(ns_to_us(out))
    return Part("  of which: integration clip(q + q̇·dt) (alone)", 1.0, 1.0, s, s.mean)


def _encode_part(robot: RobotModel, n: int = 5000) -> Part:
    """encode_command (JSON) of one tick's command (the publish minus the Zenoh put)."""
    cmd = Command(q=robot.initial_q.copy(), qdot=np.full(robot.nq, 0.1), stamp=1.0, seq=1)
    out = np.empty(n, dtype=np.int64)
    for i in range(n):
        t0 = time.perf_counter_ns()
        encode_command(cmd)
        out[i] = time.perf_counter_ns() - t0
    s = summarize(ns_to_us(out))
    return Part("publish: encode_command (JSON, outside the tick)", 1.0, 1.0, s, s.mean)
