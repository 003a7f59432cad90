"""Section 6: the controller against dynamics (the MuJoCo robot) and the physics' own speed.

Protocol: serve's controller settings (hqp, dt = 2 ms, max joint acceleration 20 rad/s², the
robot file's tasks) drive a robot driver in the same process, faster than real time: each
tick reads the driver's MEASURED q, ticks the controller, commands the q̇, steps the driver by
dt. The goals are the convergence section's (same seed), from the initial configuration, up to
30 s of simulated time each; converged = the controller's own criterion on the measured q
(1e-4 m, 1e-3 rad). Goal-to-rest time: the simulated time from which the measured pose stays
converged for SETTLE_S (1 s; the run ends then). Drivers: `mujoco` (default options: gravity
on, 1 ms steps, servo bandwidth 50 rad/s) and `kinematic` (the exact integrator), same goals.
Tracking error per run: the largest |q_target − q_measured| over its ticks, q_target being the
previous tick's commanded position (q_measured + q̇·dt), and the largest |q̇_cmd − q̇_measured|.
Physics real-time factor: simulated seconds per wall second of MujocoDriver.step (servo law
and mj_step) alone, unthrottled, one process, while tracking a sinusoidal velocity command;
the best of RTF_REPEATS runs of RTF_SECONDS. Goals are dealt to the workers in chunks, driver
by driver and, within a driver, arm by arm in turn (chunk 1 of every arm, then chunk 2, …), so a
run stopped early has run about as many goals on every arm; every finished chunk is appended to
a JSON-lines results file (benchmarks.physics_results) that a later run resumes or reports from.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from benchmarks.goals import CONVERGENCE_ARMS, load_arm, random_goals
from benchmarks.machine import git_revision
from benchmarks.physics_report import physics_markdown
from benchmarks.physics_results import (
    PhysicsResult,
    Run,
    Stored,
    append_meta,
    append_rtf,
    append_runs,
    load,
)
from benchmarks.records import deadline
from taskctl.control.controller import Controller
from taskctl.control.goal import Goal
from taskctl.robot.drivers.driver import DriverContext, RobotDriver, load_driver

FloatArray = NDArray[np.float64]

DT = 0.002
"""Controller tick [s] (serve's 500 Hz)."""
DURATION = 30.0
"""Simulated time budget per goal [s]."""
MAX_ACCELERATION = 20.0
"""serve's default max_joint_acceleration [rad/s²]."""
SETTLE_S = 1.0
"""A run is at rest at its goal once it has stayed converged this long [s]."""
DRIVERS = ("mujoco", "kinematic")
GOAL_SALT = 0
"""The convergence section's goal set."""
RTF_SECONDS = 2.0
"""Simulated seconds stepped for the real-time factor, per repeat."""
RTF_REPEATS = 5
HEALTH_TICKS = 50
"""Ticks between reads of the driver's health (saturation share over that window)."""

Job = tuple[str, str, list[int]]
"""(arm, driver, goal indices): one chunk."""


def _wrapped(diff: FloatArray, revolute: NDArray[np.bool_]) -> FloatArray:
    """Joint differences, revolute ones the short way round (the kinematic robot wraps)."""
    out = diff.copy()
    out[revolute] = np.mod(out[revolute] + math.pi, 2.0 * math.pi) - math.pi
    return out


def _run_goal(
    driver: RobotDriver,
    controller: Controller,
    goal: Goal,
    index: int,
    revolute: NDArray[np.bool_],
) -> Run:
    t0 = time.perf_counter()
    first = settled = math.nan
    worst_q = worst_qdot = saturation = 0.0
    target: FloatArray | None = None
    pe = oe = math.nan
    unreachable = False

    def run(converged: bool, rest: float) -> Run:
        return Run(
            index,
            converged,
            first,
            rest,
            worst_q,
            worst_qdot,
            saturation > 0.0,
            position_error=pe,
            orientation_error=oe,
            unreachable=unreachable,
            saturation=saturation,
            wall_s=time.perf_counter() - t0,
        )

    for k in range(math.ceil(DURATION / DT)):
        sim_t = k * DT
        state = driver.read()
        if target is not None:
            worst_q = max(worst_q, float(np.max(np.abs(_wrapped(target - state.q, revolute)))))
        result = controller.tick(state.q, goal, DT)
        pe = result.position_error
        oe = math.nan if result.orientation_error is None else result.orientation_error
        unreachable = result.unreachable
        if result.converged:
            first = sim_t if math.isnan(first) else first
            settled = sim_t if math.isnan(settled) else settled
            if sim_t - settled >= SETTLE_S:
                return run(True, settled)
        else:
            settled = math.nan
        driver.command_velocity(result.qdot)
        driver.step(DT)
        measured = driver.read().qdot
        worst_qdot = max(worst_qdot, float(np.max(np.abs(result.qdot - measured))))
        target = state.q + result.qdot * DT
        if k % HEALTH_TICKS == HEALTH_TICKS - 1:
            saturation = max(saturation, *driver.health().get("saturation", [0.0]))
    return run(not math.isnan(first), math.nan)


def _clock(sim: list[float]) -> Callable[[], float]:
    return lambda: sim[0]


def run_chunk(
    arm: str, driver_name: str, indices: list[int], n_goals: int, deadline: float = math.inf
) -> list[Run]:
    """Goals `indices` of arm's n_goals set on one driver (a worker's share).

    No goal is started after `deadline` (time.time() [s]); the goals before it are returned.
    """
    robot, rf = load_arm(arm)
    goals = random_goals(robot, n_goals, salt=GOAL_SALT)
    cls = load_driver(driver_name)
    out: list[Run] = []
    for i in indices:
        if time.time() >= deadline:
            break
        context = DriverContext(robot, rf, rate_hz=1.0 / DT, clock=_clock([0.0]))
        with cls(context) as driver:
            controller = Controller.from_robot_file(
                rf, robot, solver="hqp", dt=DT, max_joint_acceleration=MAX_ACCELERATION
            )
            out.append(_run_goal(driver, controller, goals[i].goal, i, robot.revolute))
    return out


def real_time_factor(arm: str, seconds: float = RTF_SECONDS, repeats: int = RTF_REPEATS) -> float:
    """Simulated / wall seconds of the MuJoCo robot stepping `seconds` in ticks of DT.

    The best of `repeats` runs (as timeit takes the minimum): on a shared machine the others
    measure the neighbours as much as the physics.
    """
    robot, rf = load_arm(arm)
    phase = np.arange(robot.nq)
    ticks = int(seconds / DT)
    best = 0.0
    for _ in range(repeats):
        with load_driver("mujoco")(DriverContext(robot, rf)) as driver:
            t0 = time.perf_counter()
            for k in range(ticks):
                driver.command_velocity(0.3 * np.sin(2.0 * math.pi * 0.5 * k * DT + phase))
                driver.step(DT)
            best = max(best, ticks * DT / (time.perf_counter() - t0))
    return best


def plan_jobs(
    arms: Sequence[str],
    drivers: Sequence[str],
    n_goals: int,
    chunk: int,
    done: Stored | None = None,
) -> list[Job]:
    """Chunks driver by driver, arms in turn within a driver, skipping goals in `done`."""
    jobs: list[Job] = []
    for d in drivers:
        todo = {
            a: sorted(set(range(n_goals)) - (done.done(a, d) if done else set())) for a in arms
        }
        for s in range(0, n_goals, chunk):
            for a in arms:
                idx = todo[a][s : s + chunk]
                if idx:
                    jobs.append((a, d, idx))
    return jobs


def _log(text: str) -> None:
    print(f"[physics {time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def physics(
    arms: list[str],
    n_goals: int,
    *,
    workers: int = 2,
    chunk: int = 5,
    drivers: Sequence[str] = DRIVERS,
    out: Path | None = None,
    resume: bool = False,
    deadline: float = math.inf,
    rtf: bool = True,
) -> tuple[list[PhysicsResult], dict[str, float]]:
    """Every driver on every arm's goals (untimed, in workers), then each arm's RTF (timed).

    With `out`, each finished chunk is appended to that results file and a progress line goes
    to stderr; `resume` skips the goals `out` already holds and reports them with the new
    ones. No goal starts after `deadline` (time.time() [s]); the report then says how many
    goals ran. The RTF is measured (one process, after the workers are done) for the arms
    run on the MuJoCo robot.
    """
    stored = load(out) if resume and out is not None and out.exists() else Stored()
    jobs = plan_jobs(arms, drivers, n_goals, chunk, stored)
    if out is not None:
        append_meta(
            out,
            n_goals=n_goals,
            arms=list(arms),
            drivers=list(drivers),
            chunk=chunk,
            workers=workers,
            resume=resume,
            date=str(_dt.datetime.now().astimezone()),
            revision=git_revision(),
            argv=sys.argv,
            loadavg=list(os.getloadavg()),
        )
    start = time.perf_counter()

    def finished(arm: str, d: str, runs: list[Run]) -> None:
        if out is not None:
            append_runs(out, arm, d, runs)
        by_index = stored.runs.setdefault((arm, d), {})
        by_index.update({r.index: r for r in runs})
        converged = sum(r.converged for r in by_index.values())
        work, elapsed = sum(r.wall_s for r in runs), time.perf_counter() - start
        _log(
            f"{arm} {d}: {len(by_index)}/{n_goals} goals, {converged} converged; chunk of "
            f"{len(runs)} in {work:.0f} s of work; elapsed {elapsed:.0f} s"
        )

    _log(
        f"{len(jobs)} chunks of up to {chunk} goals, {workers} workers"
        + (f", results to {out}" if out is not None else "")
    )
    if workers <= 1:
        for arm, d, idx in jobs:
            finished(arm, d, run_chunk(arm, d, idx, n_goals, deadline))
    elif jobs:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures: dict[Future[list[Run]], Job] = {
                pool.submit(run_chunk, a, d, idx, n_goals, deadline): (a, d, idx)
                for a, d, idx in jobs
            }
            for fut in as_completed(futures):
                arm, d, _ = futures[fut]
                finished(arm, d, fut.result())
    factors: dict[str, float] = {}
    if rtf:
        for arm in arms:
            if stored.runs.get((arm, "mujoco")):
                factors[arm] = real_time_factor(arm)
                _log(f"{arm}: physics {factors[arm]:.1f}x real time")
                if out is not None:
                    append_rtf(out, arm, factors[arm])
    return stored.results(arms, drivers), {**stored.rtf, **factors}


def physics_section(
    results: list[PhysicsResult], rtf: dict[str, float], n_goals: int, provenance: str = ""
) -> str:
    """Markdown of section 6 (this module's docstring is its protocol)."""
    return physics_markdown(__doc__ or "", results, rtf, n_goals, provenance)


def provenance(stored: Stored, source: Path) -> str:
    """Where a results file's numbers come from: each run's command, date, revision, load."""
    runs = [
        f"`python -m benchmarks.physics {shlex.join(m.get('argv', [])[1:])}` from "
        f"{str(m.get('date', '?'))[:16]} at revision {m.get('revision', '?')} "
        f"(load {'/'.join(f'{x:.1f}' for x in m.get('loadavg', []))})"
        for m in stored.meta
    ]
    return (
        f"Measured apart from the other sections, by {'; then '.join(runs) or 'unknown runs'}; "
        f"reported from {source} (`python -m benchmarks.physics --from {source}`)."
    )


def splice(document: Path, section: str) -> None:
    """Put `section` in place of the document's section 6, or before section 7, or last."""
    lines = document.read_text(encoding="utf-8").splitlines()
    new = section.rstrip("\n").splitlines()
    start = next((i for i, t in enumerate(lines) if t.startswith("## 6. ")), None)
    if start is None:
        at = next((i for i, t in enumerate(lines) if t.startswith("## 7. ")), len(lines))
        lines[at:at] = [*new, ""]
    else:
        end = next(
            (i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines)
        )
        lines[start:end] = [*new, ""]
    document.write_text("\n".join(lines).rstrip("\n") + "\n", encoding="utf-8")


def _names(text: str, valid: Sequence[str], what: str) -> list[str]:
    names = [n for n in text.split(",") if n]
    bad = [n for n in names if n not in valid]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown {what} {bad}; {what}s: {list(valid)}")
    return names


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options."""
    arms, drivers = list(CONVERGENCE_ARMS), list(DRIVERS)
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.physics",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("goals", nargs="?", type=int, default=200, help="goals per arm (200)")
    p.add_argument("arm", nargs="*", help=f"arms (as --arms): {', '.join(arms)}")
    p.add_argument("--arms", type=lambda t: _names(t, arms, "arm"), help="comma-separated")
    p.add_argument(
        "--drivers",
        type=lambda t: _names(t, drivers, "driver"),
        default=drivers,
        help="comma-separated, in the order run (default mujoco,kinematic)",
    )
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--chunk", type=int, default=5, help="goals per chunk (5)")
    p.add_argument("--out", type=Path, help="results file (default out/physics-DATE.jsonl)")
    p.add_argument("--resume", action="store_true", help="skip the goals --out already holds")
    p.add_argument("--from", dest="source", type=Path, help="report from this file, run none")
    p.add_argument(
        "--into", type=Path, help="with --from: replace section 6 of this markdown file"
    )
    p.add_argument(
        "--until",
        type=deadline,
        default=math.inf,
        help="HH:MM local: start no goal after it, then report",
    )
    p.add_argument("--no-rtf", action="store_true", help="skip the real-time factor")
    args = p.parse_args(argv)
    bad = [a for a in args.arm if a not in arms]
    if bad:
        p.error(f"unknown arm {bad}; arms: {arms}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m benchmarks.physics [GOALS] [options]`: print section 6 (markdown)."""
    args = parse_args(argv)
    if args.source is not None:
        stored = load(args.source)
        arms = args.arms or args.arm or stored.arms()
        drivers = [d for d in args.drivers if d in stored.drivers()]
        n = stored.n_goals or args.goals
        if stored.skipped_lines:
            _log(f"{args.source}: skipped {stored.skipped_lines} incomplete lines")
        section = physics_section(
            stored.results(arms, drivers), stored.rtf, n, provenance(stored, args.source)
        )
        if args.into is not None:
            splice(args.into, section)
            _log(f"section 6 written into {args.into}")
        else:
            print(section)
        return 0
    arms = args.arms or args.arm or list(CONVERGENCE_ARMS)
    out = args.out or Path("out") / f"physics-{time.strftime('%Y%m%d-%H%M%S')}.jsonl"
    results, rtf = physics(
        arms,
        args.goals,
        workers=args.workers,
        chunk=args.chunk,
        drivers=args.drivers,
        out=out,
        resume=args.resume,
        deadline=args.until,
        rtf=not args.no_rtf,
    )
    print(physics_section(results, rtf, args.goals))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
