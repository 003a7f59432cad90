"""`python -m benchmarks.run [--quick] [--out docs/benchmarks.md]`: the whole suite, one report.

Sections (see each module): 1 step (benchmarks.step), 2 where the time goes
(benchmarks.breakdown), 3 convergence (benchmarks.convergence), 4 scaling
(benchmarks.scaling), 5 serve at 1 kHz (benchmarks.serve), 6 the controller against the MuJoCo
robot (benchmarks.physics), 7 collision avoidance (benchmarks.collision). Timed sections run
one at a time in
this process; the convergence section (not timed) uses two worker processes.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from benchmarks.breakdown import breakdown
from benchmarks.collision import bench_collision_step, collision_scenario
from benchmarks.convergence import convergence
from benchmarks.goals import ARMS, CONVERGENCE_ARMS
from benchmarks.hotspots import profile
from benchmarks.recording_cost import recording_cost
from benchmarks.report import write_report
from benchmarks.report_results import OURS, PEER_FAST, PEER_OSQP, Results
from benchmarks.scaling import joints_sweep, levels_sweep
from benchmarks.serve import bench_serve, result_json
from benchmarks.stats import fmt_pct, fmt_ratio, fmt_us, ratio
from benchmarks.step import bench_robot
from benchmarks.wire_cost import publish_cost

T = TypeVar("T")

SECTIONS = (
    "step",
    "breakdown",
    "convergence",
    "settle",
    "fuzz",
    "scaling",
    "serve",
    "robots",
    "physics",
    "collision",
)


@dataclass(frozen=True)
class Sizes:
    """Sample counts of one mode."""

    steps: int
    breakdown_steps: int
    profile_steps: int
    goals: int
    scaling_steps: int
    serve_s: float
    obstacle_goals: int
    settle_trials: int
    robots_s: float
    fuzz_problems: int


FULL = Sizes(
    steps=2000,
    breakdown_steps=2000,
    profile_steps=1000,
    goals=200,
    scaling_steps=600,
    serve_s=60,
    obstacle_goals=200,
    settle_trials=3,
    robots_s=20,
    fuzz_problems=400,
)
QUICK = Sizes(
    steps=300,
    breakdown_steps=300,
    profile_steps=200,
    goals=20,
    scaling_steps=100,
    serve_s=5,
    obstacle_goals=10,
    settle_trials=1,
    robots_s=3,
    fuzz_problems=40,
)


def _log(text: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def _timed(res: Results, name: str, fn: Callable[[], T]) -> T:
    t0 = time.perf_counter()
    _log(f"{name} …")
    try:
        return fn()
    finally:
        res.section_wall_s[name] = time.perf_counter() - t0
        _log(f"{name} done in {res.section_wall_s[name]:.0f} s")


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.run", description=__doc__)
    p.add_argument("--quick", action="store_true", help="fewer samples (< 1 min)")
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks.md"), help="report path")
    p.add_argument(
        "--only", nargs="+", choices=SECTIONS, help="run only these sections (report says so)"
    )
    p.add_argument("--goals", type=int, help="convergence goals per arm (default 200, quick 20)")
    p.add_argument(
        "--physics-goals",
        type=int,
        help="goals per arm on the MuJoCo robot (default: --goals; 200 x 6 arms takes hours)",
    )
    p.add_argument("--obstacle-goals", type=int, help="goals per arm of the obstacle scenario")
    p.add_argument("--fuzz-problems", type=int, help="problems per fuzz run (default 400)")
    p.add_argument("--workers", type=int, default=2, help="processes for convergence")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the suite and write the report; returns 0 (benchmarks never fail on numbers)."""
    args = parse_args(argv)
    sizes = QUICK if args.quick else FULL
    command = "python -m benchmarks.run" + (
        " " + shlex.join(sys.argv[1:] if argv is None else list(argv))
        if (sys.argv[1:] if argv is None else argv)
        else ""
    )
    res = Results(
        command=command.strip(),
        quick=args.quick,
        started=dt.datetime.now().astimezone(),
        load_before=os.getloadavg(),
    )
    only = set(args.only or SECTIONS)
    arms = list(ARMS)
    seven = ["iiwa14", "panda"]

    if "step" in only:

        def steps() -> None:
            for arm in arms:
                res.steps += bench_robot(arm, steps=sizes.steps)

        _timed(res, "step", steps)
    if "breakdown" in only:

        def parts() -> None:
            for arm in seven if not args.quick else seven[:1]:
                res.breakdowns.append(breakdown(arm, steps=sizes.breakdown_steps))
            res.recording = recording_cost("iiwa14", steps=sizes.breakdown_steps)
            res.publish = publish_cost(iiwa14_model())
            res.profile = profile("iiwa14", steps=sizes.profile_steps)

        _timed(res, "breakdown", parts)
    if "convergence" in only:
        res.n_goals = args.goals or sizes.goals
        res.convergence = _timed(
            res,
            "convergence",
            lambda: convergence(
                list(CONVERGENCE_ARMS) if not args.quick else arms,
                res.n_goals,
                workers=args.workers,
            ),
        )
    if "settle" in only:
        from benchmarks.settle import settle

        res.settle = _timed(res, "settle", lambda: settle(sizes.settle_trials))
    if "fuzz" in only:
        from benchmarks.fuzz_report import fuzz_runs

        res.fuzz = _timed(
            res, "fuzz", lambda: fuzz_runs(args.fuzz_problems or sizes.fuzz_problems)
        )
    if "scaling" in only:

        def scale() -> None:
            res.joints = joints_sweep(steps=sizes.scaling_steps)
            res.levels = levels_sweep(steps=sizes.scaling_steps)

        _timed(res, "scaling", scale)
    if "serve" in only:
        res.serve = _timed(res, "serve", lambda: bench_serve("iiwa14", duration=sizes.serve_s))
    if "robots" in only:
        from benchmarks.multi_robot import bench_multi_robot

        res.robots = _timed(
            res, "robots", lambda: bench_multi_robot("iiwa14", duration=sizes.robots_s)
        )
    if "physics" in only:
        from benchmarks.physics import physics

        res.physics_goals = args.physics_goals or args.goals or sizes.goals
        res.physics, res.physics_rtf = _timed(
            res,
            "physics",
            lambda: physics(
                list(CONVERGENCE_ARMS) if not args.quick else ["iiwa14", "ur5"],
                res.physics_goals,
                workers=args.workers,
            ),
        )
    if "collision" in only:

        def collide() -> None:
            for arm in seven:
                res.collision_steps.append(bench_collision_step(arm, steps=sizes.steps))
            for arm in seven:
                res.collision_scenarios.append(
                    collision_scenario(arm, args.obstacle_goals or sizes.obstacle_goals)
                )

        _timed(res, "collision", collide)
    res.load_after = os.getloadavg()
    files = write_report(res, args.out)
    dump = args.out.with_suffix(".json")
    dump.write_text(json.dumps(_as_json(res), indent=1, default=str) + "\n", encoding="utf-8")
    files.append(dump)
    _headline(res)
    _log("wrote " + ", ".join(str(f) for f in files))
    return 0


def iiwa14_model() -> Any:
    """The iiwa14 model (for the publish cost)."""
    from benchmarks.goals import load_arm

    return load_arm("iiwa14")[0]


def _as_json(res: Results) -> dict[str, Any]:
    """Machine-readable numbers (no raw samples)."""
    out: dict[str, Any] = {"command": res.command, "quick": res.quick, "date": str(res.started)}
    out["step"] = [
        {"robot": m.robot, "method": m.method, **m.summary.as_dict(), "limits": m.limit_fraction}
        for m in res.steps
    ]
    out["breakdown"] = [
        {
            "robot": b.robot,
            "plain": b.plain_tick.as_dict(),
            "parts": {p.name: {"ran": p.ran, "mean_per_tick": p.per_tick_mean} for p in b.parts},
        }
        for b in res.breakdowns
    ]
    out["convergence"] = [
        {
            "arm": c.arm,
            "method": c.method,
            "rate": c.rate,
            "steps_median": c.steps_median,
            "steps_p90": c.steps_p90,
            "failed": c.failed,
        }
        for c in res.convergence
    ]
    out["joints"] = [
        {"x": p.x, "ours": p.ours.as_dict(), "peer": p.peer.as_dict()} for p in res.joints
    ]
    out["levels"] = [
        {"x": p.x, "ours": p.ours.as_dict(), "peer": p.peer.as_dict()} for p in res.levels
    ]
    if res.serve is not None:
        out["serve"] = result_json(res.serve)
    out["physics"] = [
        {
            "arm": p.arm,
            "driver": p.driver,
            "rate": p.rate,
            "converge_s_median": p.median("converge_s"),
            "rest_s_median": p.median("rest_s"),
            "tracking_q_p99": p.p99("tracking_q"),
            "tracking_qdot_p99": p.p99("tracking_qdot"),
        }
        for p in res.physics
    ]
    out["physics_rtf"] = res.physics_rtf
    out["collision_step"] = [
        {"robot": t.robot, "off": t.off.as_dict(), "on": t.on.as_dict(), "rows": t.rows_mean}
        for t in res.collision_steps
    ]
    out["collision_scenario"] = [
        {
            "robot": s.robot,
            "goals": s.goals,
            "skipped": s.skipped,
            "converged": s.converged,
            "collisions": s.collisions,
            "min_distance": s.min_distance,
        }
        for s in res.collision_scenarios
    ]
    out["settle"] = [vars(f) for f in res.settle]
    out["fuzz"] = [
        {
            "kind": r.kind,
            "problems": r.tally.problems,
            "disagreements": r.tally.disagree,
            "with_failure": r.tally.with_failure,
            "wall_s": r.wall_s,
        }
        for r in res.fuzz
    ]
    out["robots"] = [vars(r) for r in res.robots]
    out["section_wall_s"] = res.section_wall_s
    return out


def _headline(res: Results) -> None:
    for robot in dict.fromkeys(m.robot for m in res.steps):
        by = {m.method: m.summary for m in res.steps if m.robot == robot}
        o, f, s = by.get(OURS), by.get(PEER_FAST), by.get(PEER_OSQP)
        if o is None:
            continue
        line = f"{robot}: taskctl hqp median {fmt_us(o.median)} µs p99 {fmt_us(o.p99)} µs"
        for label, peer in (("Pink+daqp", f), ("Pink+osqp", s)):
            if peer is not None:
                r = fmt_ratio(ratio(peer.median, o.median))
                line += f"; {label} {fmt_us(peer.median)}/{fmt_us(peer.p99)} µs ({r})"
        _log(line)
    for c in res.convergence:
        _log(f"convergence {c.arm} {c.method}: {fmt_pct(c.rate)}")
    for p in res.physics:
        _log(f"physics {p.arm} {p.driver}: {fmt_pct(p.rate)} converged")
    for arm, factor in res.physics_rtf.items():
        _log(f"physics {arm}: {factor:.1f}x real time")


if __name__ == "__main__":
    raise SystemExit(main())
