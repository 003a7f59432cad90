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
the best of RTF_REPEATS runs of RTF_SECONDS.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context

import numpy as np
from numpy.typing import NDArray

from benchmarks.goals import load_arm, random_goals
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


@dataclass(frozen=True)
class Run:
    """One goal on one driver: converged, when [s], at rest when [s], tracking errors."""

    index: int
    converged: bool
    converge_s: float
    rest_s: float
    """Start of the first SETTLE_S-long converged stretch [s] (nan: none)."""
    tracking_q: float
    tracking_qdot: float
    saturated: bool


@dataclass
class PhysicsResult:
    """All runs of one driver on one arm."""

    arm: str
    driver: str
    runs: list[Run]
    rate: float = field(init=False)

    def __post_init__(self) -> None:
        self.rate = sum(r.converged for r in self.runs) / len(self.runs) if self.runs else math.nan

    def median(self, attr: str, converged_only: bool = True) -> float:
        """Median of a Run attribute over the (converged) runs."""
        values = [getattr(r, attr) for r in self.runs if r.converged or not converged_only]
        values = [v for v in values if math.isfinite(v)]
        return float(np.median(values)) if values else math.nan

    def p99(self, attr: str) -> float:
        """99th percentile of a Run attribute over every run."""
        values = [getattr(r, attr) for r in self.runs if math.isfinite(getattr(r, attr))]
        return float(np.percentile(values, 99)) if values else math.nan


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
    first = settled = math.nan
    worst_q = worst_qdot = 0.0
    target: FloatArray | None = None
    saturated = False
    for k in range(math.ceil(DURATION / DT)):
        sim_t = k * DT
        state = driver.read()
        if target is not None:
            worst_q = max(worst_q, float(np.max(np.abs(_wrapped(target - state.q, revolute)))))
        result = controller.tick(state.q, goal, DT)
        if result.converged:
            first = sim_t if math.isnan(first) else first
            settled = sim_t if math.isnan(settled) else settled
            if sim_t - settled >= SETTLE_S:
                return Run(index, True, first, settled, worst_q, worst_qdot, saturated)
        else:
            settled = math.nan
        driver.command_velocity(result.qdot)
        driver.step(DT)
        measured = driver.read().qdot
        worst_qdot = max(worst_qdot, float(np.max(np.abs(result.qdot - measured))))
        target = state.q + result.qdot * DT
        if k % 50 == 49:
            saturated = saturated or max(driver.health().get("saturation", [0.0])) > 0.0
    return Run(index, not math.isnan(first), first, math.nan, worst_q, worst_qdot, saturated)


def _clock(sim: list[float]) -> Callable[[], float]:
    return lambda: sim[0]


def run_chunk(arm: str, driver_name: str, indices: list[int], n_goals: int) -> list[Run]:
    """Goals `indices` of arm's n_goals set on one driver (a worker's share)."""
    robot, rf = load_arm(arm)
    goals = random_goals(robot, n_goals, salt=GOAL_SALT)
    cls = load_driver(driver_name)
    out: list[Run] = []
    for i in indices:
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


def physics(
    arms: list[str], n_goals: int, *, workers: int = 2, chunk: int = 10
) -> tuple[list[PhysicsResult], dict[str, float]]:
    """Every driver on every arm's goals (untimed, in workers), then each arm's RTF (timed)."""
    jobs = [
        (arm, d, list(range(s, min(n_goals, s + chunk))))
        for arm in arms
        for d in DRIVERS
        for s in range(0, n_goals, chunk)
    ]
    runs: dict[tuple[str, str], list[Run]] = {(a, d): [] for a in arms for d in DRIVERS}
    if workers <= 1:
        for arm, d, idx in jobs:
            runs[arm, d] += run_chunk(arm, d, idx, n_goals)
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = [(a, d, pool.submit(run_chunk, a, d, idx, n_goals)) for a, d, idx in jobs]
            for arm, d, fut in futures:
                runs[arm, d] += fut.result()
    results = [
        PhysicsResult(a, d, sorted(runs[a, d], key=lambda r: r.index))
        for a in arms
        for d in DRIVERS
    ]
    rtf = {arm: real_time_factor(arm) for arm in arms}
    return results, rtf


def _f(value: float, digits: int = 2) -> str:
    return "—" if not math.isfinite(value) else f"{value:.{digits}f}"


def physics_section(results: list[PhysicsResult], rtf: dict[str, float], n_goals: int) -> str:
    """Markdown of section 6."""
    lines = [
        "## 6. The controller against dynamics (MuJoCo robot)",
        "",
        "Protocol:",
        "",
        *(f"> {line}".rstrip() for line in (__doc__ or "").strip().splitlines()),
        "",
        f"{n_goals} goals per arm. Targets: ≥ 98% converge within 30 s on the MuJoCo robot; "
        "the 7-DOF arms' physics ≥ 5x real time.",
        "",
        "| arm | driver | converged | to goal, median [s] | to rest, median [s] | "
        "tracking q, median / p99 [mrad] | tracking q̇, median / p99 [rad/s] | runs saturated |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        saturated = sum(run.saturated for run in r.runs)
        lines.append(
            f"| {r.arm} | {r.driver} | {100 * r.rate:.1f}% | {_f(r.median('converge_s'))} | "
            f"{_f(r.median('rest_s'))} | {_f(1e3 * r.median('tracking_q', False))} / "
            f"{_f(1e3 * r.p99('tracking_q'))} | {_f(r.median('tracking_qdot', False), 3)} / "
            f"{_f(r.p99('tracking_qdot'), 3)} | {saturated} |"
        )
    lines += ["", "| arm | physics real-time factor (unthrottled) |", "|---|---|"]
    lines += [f"| {arm} | {factor:.1f}x |" for arm, factor in rtf.items()]
    lines += ["", "| target | measured | verdict |", "|---|---|---|"]
    for r in results:
        if r.driver == "mujoco":
            verdict = "PASS" if r.rate >= 0.98 else "FAIL"
            lines.append(
                f"| {r.arm}: ≥ 98% converge on MuJoCo | {100 * r.rate:.1f}% | {verdict} |"
            )
    for arm, factor in rtf.items():
        dof = load_arm(arm)[0].nq
        if dof >= 7:
            verdict = "PASS" if factor >= 5.0 else "FAIL"
            lines.append(
                f"| {arm} ({dof} DOF): physics ≥ 5x real time | {factor:.1f}x | {verdict} |"
            )
    lines.append("")
    return "\n".join(lines)


def main() -> int:
    """`python -m benchmarks.physics [GOALS [ARM ...]]`: print section 6 (markdown)."""
    import sys

    from benchmarks.goals import CONVERGENCE_ARMS

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    arms = sys.argv[2:] or list(CONVERGENCE_ARMS)
    results, rtf = physics(arms, n)
    print(physics_section(results, rtf, n))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
