"""Section 2: where one taskctl step's time goes, the recording cost and a cProfile.

The parts are timed from outside: the real Controller.tick runs with its collaborators wrapped
by timers (Configuration.update, the limits' box, the tasks' errors, Jacobians and target
velocities, the global-IK stall check, the solver and inside it the C kernel that solves every
level's QP in one call (each level timed inside the kernel: `level_ns`), the Python fallbacks
(closed form, each level on daqp, KKT, OSQP) when the kernel declines, the residuals, and the
integration). What is left of the tick is its bookkeeping, the inequality rows and the
TickResult.
Each wrapper adds a fraction of a µs; the instrumented tick's total is shown beside the plain one.
"""

from __future__ import annotations

import cProfile
import gc
import json
import os
import pstats
import socket
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

import taskctl.control.controller as controller_module
import taskctl.control.stack as stack_module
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
    fast_path_all: float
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


def _level_names(controller: Controller, q: FloatArray, goal: PoseGoal) -> dict[int, str]:
    """Map 'rows of the levels above' to 'level k (task)' from one tick's task errors."""
    result = controller.tick(q, goal.goal, STEP_DT)
    names: dict[int, str] = {}
    rows = 0
    for k, (task, err) in enumerate(result.task_errors.items(), start=1):
        names[rows] = f"level {k} ({task})"
        rows += len(err)
    return names


ASSEMBLY = "task assembly (errors, Jacobians, target velocities)"
RECOVERY = "global-IK stall check (StallRecovery.target)"
BOX = "limits box (C velocity_box; intersect_bounds)"
INTEGRATION = "integration + active flags (C integrate)"
KERNEL = "every QP level in C (solve_stack, inside solver total)"
TOP_LEVEL = (
    "FK + Jacobians (Configuration.update)",
    BOX,
    ASSEMBLY,
    RECOVERY,
    "solver total",
    INTEGRATION,
)
"""The parts timed directly inside the tick (not nested); the rest of the tick is the remainder."""


def _per_level(timers: _Timers, levels: dict[int, str]) -> AnyFn:
    """_kernel.solve_stack that also books each level's own time (its level_ns output)."""
    names = list(levels.values())
    solve = _kernel.solve_stack

    def solve_stack(stack: Any, *args: Any, **kwargs: Any) -> int:
        ns = np.zeros(len(stack))
        kwargs["level_ns"] = ns
        result = solve(stack, *args, **kwargs)
        for k, value in enumerate(ns):
            name = names[k] if k < len(names) and len(stack) == len(names) else f"level {k + 1}"
            label = f"{name}: QP (C kernel)"
            timers.ns[label] += int(value)
            timers.calls[label] += 1
        return result

    return solve_stack


@contextmanager
def _instrumented(
    controller: Controller, timers: _Timers, levels: dict[int, str]
) -> Iterator[None]:
    """Wrap the tick's collaborators with timers; undo on exit."""

    def level_of(m_higher: int) -> str:
        return levels.get(m_higher, f"level (m_higher={m_higher})")

    def as_label(J: FloatArray, v: FloatArray, C: FloatArray | None, *rest: Any) -> str:
        return f"{level_of(0 if C is None else C.shape[0])}: SVD active set (fallback)"

    def daqp_label(H: FloatArray, g: FloatArray, E: FloatArray | None, *rest: Any) -> str:
        return f"{level_of(0 if E is None else E.shape[0])}: QP (daqp)"

    def kkt_label(H: FloatArray, g: FloatArray, E: FloatArray | None, *rest: Any) -> str:
        return f"{level_of(0 if E is None else E.shape[0])}: KKT active set (fallback)"

    def osqp_label(qp: Any, *rest: Any) -> str:
        return f"{level_of(qp.m_higher)}: OSQP (fallback)"

    cfg = controller.configuration
    solver = controller.solver
    patches: list[tuple[object, str, AnyFn]] = [
        (cfg, "update", timers.wrap(cfg.update, "FK + Jacobians (Configuration.update)")),
        (solver, "solve_problem", timers.wrap(solver.solve_problem, "solver total")),
    ]
    closed_form = getattr(solver, "_closed_form", None)
    if closed_form is not None:
        label = "closed form (damped pinv + null space, all levels)"
        patches.append((solver, "_closed_form", timers.wrap(closed_form, label)))
    bounds = getattr(controller_module, "intersect_bounds")  # noqa: B009 - not re-exported
    patches += [
        (controller_module, "intersect_bounds", timers.wrap(bounds, BOX)),
        (_kernel, "velocity_box", timers.wrap(_kernel.velocity_box, BOX)),
        (_kernel, "integrate", timers.wrap(_kernel.integrate, INTEGRATION)),
        (_kernel, "solve_stack", timers.wrap(_per_level(timers, levels), KERNEL)),
        (stack_module, "_level_active_set", timers.wrap(stack_module._level_active_set, as_label)),
        (stack_module, "_daqp_level", timers.wrap(stack_module._daqp_level, daqp_label)),
        (stack_module, "_kkt_level", timers.wrap(stack_module._kkt_level, kkt_label)),
        (stack_module._LevelQP, "solve", timers.wrap(stack_module._LevelQP.solve, osqp_label)),
        (stack_module, "residuals_of", timers.wrap(stack_module.residuals_of, "residuals")),
    ]
    for task in controller.tasks:
        for method in ("compute_error", "compute_jacobian", "target_velocity_from_error"):
            patches.append((task, method, timers.wrap(getattr(task, method), ASSEMBLY)))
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


def _trajectory_ticks(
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
    plain = Controller.from_robot_file(rf, robot, solver="hqp", dt=STEP_DT)
    plain_ns = np.empty(steps, dtype=np.int64)

    def keep_plain(i: int, q: FloatArray, result: TickResult, dt_ns: int) -> None:
        plain_ns[i] = dt_ns

    gc.collect()
    _trajectory_ticks(plain, robot, goals, steps, switch_every, keep_plain)

    controller = Controller.from_robot_file(rf, robot, solver="hqp", dt=STEP_DT)
    levels = _level_names(controller, robot.initial_q, goals[0])
    timers = _Timers()
    per_part: dict[str, NDArray[np.int64]] = {}
    calls: dict[str, int] = defaultdict(int)
    total_ns = np.empty(steps, dtype=np.int64)
    fast_all = 0
    original_solve = controller.solver.solve_problem

    def count_fast(problem: stack_module.StackProblem) -> stack_module.StackSolution:
        nonlocal fast_all
        sol = original_solve(problem)
        fast_all += int(sol.qp_levels == 0 and sol.fast_path == len(problem.levels))
        return sol

    setattr(controller.solver, "solve_problem", count_fast)  # noqa: B010 - instance patch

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
    with _instrumented(controller, timers, levels):
        _trajectory_ticks(controller, robot, goals, steps, switch_every, collect)
    delattr(controller.solver, "solve_problem")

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
        fast_path_all=fast_all / steps,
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


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def zenoh_config(*, listen: str | None = None, connect: str | None = None) -> Any:
    """A zenoh.Config for loopback with multicast scouting off (peer when listening).

    With taskctl's latency settings (taskctl.link.session): the low-latency transport, one Zenoh
    receive worker for this process (when ZENOH_RUNTIME is not set).
    """
    import zenoh

    from taskctl.link.session import LOW_LATENCY_TRANSPORT, ZENOH_RUNTIME

    os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
    cfg = zenoh.Config()
    cfg.insert_json5("scouting/multicast/enabled", "false")
    for key, value in LOW_LATENCY_TRANSPORT.items():
        cfg.insert_json5(key, json.dumps(value))
    if listen is not None:
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("listen/endpoints", json.dumps([listen]))
    if connect is not None:
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/endpoints", json.dumps([connect]))
    return cfg


def publish_cost(robot: RobotModel, n: int = 3000) -> Summary | str:
    """Zenoh put of one encoded command to a subscribed client session in this process [µs]."""
    try:
        import zenoh
    except ImportError as exc:  # pragma: no cover - zenoh is a runtime dependency
        return f"zenoh not importable: {exc}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    payload = encode_command(
        Command(q=robot.initial_q.copy(), qdot=np.full(robot.nq, 0.1), stamp=1.0, seq=1)
    )
    received = [0]

    def on_sample(sample: Any) -> None:
        received[0] += 1

    with zenoh.open(zenoh_config(listen=endpoint)) as server:
        with zenoh.open(zenoh_config(connect=endpoint)) as client:
            sub = client.declare_subscriber("bench/command", on_sample)
            pub = server.declare_publisher("bench/command")
            deadline = time.monotonic() + 5.0
            while received[0] == 0 and time.monotonic() < deadline:
                pub.put(payload)
                time.sleep(0.01)
            out = np.empty(n, dtype=np.int64)
            for i in range(n):
                t0 = time.perf_counter_ns()
                pub.put(payload)
                out[i] = time.perf_counter_ns() - t0
                time.sleep(0.0002)
            del sub  # undeclared when the session closes
    return summarize(ns_to_us(out))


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
        from taskctl.serve.service import recorder_batch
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


@dataclass(frozen=True)
class ProfileRow:
    """One function of the cProfile, per tick [µs] (profiler overhead included)."""

    where: str
    calls_per_tick: float
    tottime_per_call_us: float
    tottime_per_tick_us: float
    cumtime_per_tick_us: float


@dataclass
class Profile:
    """cProfile of taskctl hqp ticks on one arm, sorted by own time."""

    robot: str
    ticks: int
    total_per_tick_us: float
    rows: list[ProfileRow]
    cumulative: list[ProfileRow]
    """taskctl's own functions, sorted by cumulative time."""


def _short(path: str) -> str:
    for marker in ("site-packages/", "/work/main/", "lib/python3.11/"):
        if marker in path:
            return path.split(marker, 1)[1]
    return path


def profile(name: str, *, steps: int, switch_every: int = 500, top: int = 18) -> Profile:
    """Profile `steps` ticks of taskctl hqp on arm `name` along the step trajectory."""
    robot, rf = load_arm(name)
    goals = random_goals(robot, 8, salt=1)
    controller = Controller.from_robot_file(rf, robot, solver="hqp", dt=STEP_DT)
    sim = SimulatedRobot(robot)
    q = sim.q
    controller.tick(q, goals[0].goal, STEP_DT)  # warm-up outside the profile
    prof = cProfile.Profile()
    for i in range(steps):
        goal = goals[(i // switch_every) % len(goals)].goal
        prof.enable()
        result = controller.tick(q, goal, STEP_DT)
        prof.disable()
        q = sim.step(result.qdot, STEP_DT)
    st = pstats.Stats(prof)
    raw: dict[Any, Any] = st.stats  # type: ignore[attr-defined]
    rows: list[ProfileRow] = []
    total = 0.0
    for (path, line, func), (_cc, nc, tt, ct, _callers) in raw.items():
        total += tt
        where = f"{_short(path)}:{line}:{func}" if path != "~" else func
        rows.append(
            ProfileRow(
                where=where,
                calls_per_tick=nc / steps,
                tottime_per_call_us=tt / nc * 1e6 if nc else 0.0,
                tottime_per_tick_us=tt / steps * 1e6,
                cumtime_per_tick_us=ct / steps * 1e6,
            )
        )
    ours = sorted(
        (r for r in rows if r.where.startswith("taskctl/")),
        key=lambda r: r.cumtime_per_tick_us,
        reverse=True,
    )
    rows.sort(key=lambda r: r.tottime_per_tick_us, reverse=True)
    return Profile(
        robot=name,
        ticks=steps,
        total_per_tick_us=total / steps * 1e6,
        rows=rows[:top],
        cumulative=ours[:12],
    )
