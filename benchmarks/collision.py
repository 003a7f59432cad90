"""Section 7: collision avoidance — step time with self-collision on, and obstacle scenarios.

Step: `Controller.tick` with and without the collision limit (self-collision, every pair of
the robot file checked each tick), on the same closed loop toward random reachable goals as
section 1 (a new goal every `switch_every` steps, dt = 2 ms), interleaved in blocks so a load
spike hits both alike; the stall recovery (global IK) is off in both, so only steps are timed.
Overhead: on minus off medians; limit: the collision limit's compute_rows alone, timed inside
the `on` ticks that call it (the capsule arms' pair distances are the fused C tick's, so only
ticks with a pair within d_i go through coal and compute_rows; n/a: none did).

Scenario: for each of `n` random reachable goals (the poses of random in-limit q), a sphere is
put between the start and the goal end-effector positions (centre at the midpoint, radius up
to 8 cm, shrunk so that it clears the arm at the start and at the goal configuration by d_s +
1 cm; goals where that leaves less than 2 cm are skipped and counted). The straight
end-effector path from the start to the goal passes through the sphere (checked per run: the
centre's distance to that segment is below the radius, "through"). The controller (robot file
tasks, collision on, the stall recovery on: it may lead the arm around the sphere in joint
space, under the same rows) runs from the initial configuration for up to 10 s of simulated
time. Every tick every checked pair's distance is measured independently of the controller
(its own Pinocchio data, computeDistances over all pairs at the simulated robot's q): a
collision is a run with a tick with a pair below d_s − 0.1 mm. Converged: position error <
1e-4 m and orientation error < 1e-3 rad (as section 3); a run that stalls (no joint moving more
than 1e-7 rad over 500 ticks) is stopped. An unconverged run is *blocked* when it ends with the
sphere within 1 mm of the damper's aim (d_s + 1 mm), i.e. stopped at the margin; else it
stalled elsewhere or ran out of time (the tasks converge exponentially, at gain 1/s some 9 s
from 0.5 m to 1e-4 m: a detour costs time; how many timed-out runs ended within 1 mm of the
goal is counted). "Sphere near": runs in which the sphere came within d_i of the arm (its rows
were active). Goals run in worker processes, chunk by chunk, each finished
chunk appended to a results file (`python -m benchmarks.collision --help`).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from benchmarks.collision_results import (
    CollisionTiming,
    ScenarioResult,
    StoredCollision,
    append_goals,
    append_meta,
    append_step,
    load,
    scenario_result,
)
from benchmarks.collision_scenario import GoalRun, run_scenario, scenario_chunk
from benchmarks.goals import load_arm, random_goals
from benchmarks.machine import git_revision
from benchmarks.records import deadline
from benchmarks.stats import ns_to_us, summarize
from taskctl.control.collision import build_collision_limit
from taskctl.control.controller import Controller
from taskctl.control.limits.limit import Rows
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel
from taskctl.robot.sim import SimulatedRobot

STEP_DT = 0.002
SEVEN_DOF = ("iiwa14", "panda")


def _interleaved(
    robot: RobotModel,
    loops: dict[str, Controller],
    steps: int,
    switch_every: int,
    block: int,
    rows: list[int],
) -> dict[str, list[int]]:
    goals = random_goals(robot, steps // switch_every + 1, salt=17)
    sims = {name: SimulatedRobot(robot, robot.initial_q) for name in loops}
    times: dict[str, list[int]] = {name: [] for name in loops}
    for start in range(0, steps, block):
        for name, controller in loops.items():
            sim = sims[name]
            for i in range(start, min(start + block, steps)):
                goal = goals[i // switch_every].goal
                t0 = time.perf_counter_ns()
                result = controller.tick(sim.q, goal, STEP_DT)
                times[name].append(time.perf_counter_ns() - t0)
                if controller.collision is not None:
                    rows.append(controller.collision.rows_last)
                sim.step(result.qdot, STEP_DT)
    return times


def bench_collision_step(
    arm: str, *, steps: int = 2000, switch_every: int = 500, block: int = 250
) -> CollisionTiming:
    """Tick times with self-collision off and on (same goals, interleaved blocks)."""
    robot, rf = load_arm(arm)
    limit = build_collision_limit(robot, rf)
    inner: list[int] = []
    compute_rows = limit.compute_rows

    def timed(configuration: Configuration, dt: float) -> Rows | None:
        t0 = time.perf_counter_ns()
        out = compute_rows(configuration, dt)
        inner.append(time.perf_counter_ns() - t0)
        return out

    limit.compute_rows = timed  # type: ignore[method-assign]
    rows: list[int] = []
    on = Controller.from_robot_file(rf, robot, collision=limit, dt=STEP_DT, global_ik=False)
    off = Controller.from_robot_file(rf, robot, dt=STEP_DT, global_ik=False)
    try:
        times = _interleaved(robot, {"off": off, "on": on}, steps, switch_every, block, rows)
    finally:
        on.close()
        off.close()
    counts = np.array(rows, dtype=float)
    return CollisionTiming(
        robot=arm,
        pairs=len(limit.collision_model.pairs),
        off=summarize(ns_to_us(times["off"])),
        on=summarize(ns_to_us(times["on"])),
        rows_mean=float(counts.mean()) if counts.size else 0.0,
        ticks_with_rows=float((counts > 0).mean()) if counts.size else 0.0,
        limit=summarize(ns_to_us(inner)),
    )


def collision_scenario(arm: str, n: int = 200) -> ScenarioResult:
    """Goals behind a sphere on the straight path, in this process (see the module docstring)."""
    return scenario_result(arm, scenario_chunk(arm, range(n), n), n)


def _log(text: str) -> None:
    print(f"[collision {time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def provenance(stored: StoredCollision, source: Path) -> str:
    """Where a results file's numbers come from: each run's command, date, revision, load."""
    runs = [
        f"`python -m benchmarks.collision {shlex.join(m.get('argv', [])[1:])}` from "
        f"{str(m.get('date', '?'))[:16]} at revision {m.get('revision', '?')} "
        f"(load {'/'.join(f'{x:.1f}' for x in m.get('loadavg', []))})"
        for m in stored.meta
    ]
    return (
        f"Measured apart from the other sections, by {'; then '.join(runs) or 'unknown runs'}; "
        f"reported from {source} (`python -m benchmarks.collision --from {source}`)."
    )


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.collision",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--goals", type=int, default=200, help="scenario goals per arm (0: none)")
    p.add_argument("--steps", type=int, default=2000, help="timed ticks per loop (0: none)")
    p.add_argument("--arms", type=lambda t: t.split(","), default=list(SEVEN_DOF))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--chunk", type=int, default=5, help="goals per chunk (5)")
    p.add_argument("--out", type=Path, help="results file (default out/collision-DATE.jsonl)")
    p.add_argument("--resume", action="store_true", help="skip the goals --out already holds")
    p.add_argument("--until", type=deadline, default=math.inf, help="HH:MM: start no goal after")
    p.add_argument("--from", dest="source", type=Path, help="report from this file, run none")
    p.add_argument("--into", type=Path, help="with --from: replace section 7 of this report")
    args = p.parse_args(argv)
    bad = [a for a in args.arms if a not in SEVEN_DOF]
    if bad:
        p.error(f"unknown arm {bad}; arms: {list(SEVEN_DOF)}")
    return args


def run(args: argparse.Namespace) -> StoredCollision:
    """Run the scenario goals, then the step timings, into the results file."""
    out: Path = args.out or Path("out") / f"collision-{time.strftime('%Y%m%d-%H%M%S')}.jsonl"
    stored = load(out) if args.resume and out.exists() else StoredCollision()
    append_meta(
        out,
        n_goals=args.goals,
        arms=list(args.arms),
        steps=args.steps,
        workers=args.workers,
        resume=args.resume,
        date=str(_dt.datetime.now().astimezone()),
        revision=git_revision(),
        argv=sys.argv,
        loadavg=list(os.getloadavg()),
    )
    stored.n_goals = max(stored.n_goals, args.goals)
    start = time.perf_counter()

    def finished(arm: str, runs: list[GoalRun]) -> None:
        append_goals(out, arm, runs)
        by_index = stored.goals.setdefault(arm, {})
        by_index.update({r.index: r for r in runs})
        s = scenario_result(arm, by_index.values())
        _log(
            f"{arm}: {s.goals}/{args.goals} goals, {s.skipped} skipped, {s.converged} converged,"
            f" {s.blocked} blocked, {s.collisions} collisions, closest "
            f"{1000 * s.min_distance:.3f} mm; elapsed {time.perf_counter() - start:.0f} s"
        )

    if args.goals > 0:
        run_scenario(
            args.arms,
            args.goals,
            workers=args.workers,
            chunk=args.chunk,
            done=stored.done(),
            finished=finished,
            deadline=args.until,
        )
    if args.steps > 0:
        for arm in args.arms:
            timing = bench_collision_step(arm, steps=args.steps)
            append_step(out, timing)
            stored.steps[arm] = timing
            _log(
                f"{arm}: step off {timing.off.median:.0f} µs, on {timing.on.median:.0f} µs, "
                f"limit {timing.limit.median:.1f} µs"
            )
    _log(f"results in {out}")
    return stored


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m benchmarks.collision [options]`: print (or splice) section 7 (markdown)."""
    from benchmarks.collision_report import collision_section, splice_collision

    args = parse_args(argv)
    source = args.source
    stored = load(source) if source is not None else run(args)
    if stored.skipped_lines:
        _log(f"{source}: skipped {stored.skipped_lines} incomplete lines")
    timings = [stored.steps[a] for a in args.arms if a in stored.steps]
    scenarios = stored.scenarios(args.arms)
    note = provenance(stored, source) if source is not None else ""
    section = collision_section(timings, scenarios, __doc__ or "", note)
    if args.into is not None and source is not None:
        splice_collision(args.into, section, timings, scenarios)
        _log(f"section 7 and its target rows written into {args.into}")
    else:
        print(section)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["CollisionTiming", "ScenarioResult", "bench_collision_step", "collision_scenario"]
