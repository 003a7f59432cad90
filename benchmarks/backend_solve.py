"""`python -m benchmarks.backend_solve [--arm iiwa14] [--ticks 2000]`: Backend.solve alone.

The StackProblems of a closed loop (Controller.tick on a SimulatedRobot toward the step
section's goals, a new goal every 250 ticks) are recorded once, then every QP backend solves
the same problems, interleaved in blocks of 200 so a load spike hits them alike; prints the
median and p99 of `solve` [µs] per backend and, for the kernel, how many answers it handed
to daqp. certify=False, as the controller runs them.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.goals import load_arm, random_goals
from taskctl.control.controller import Controller
from taskctl.control.solvers import QP_BACKENDS, StackProblem, StackSolution, make_backend
from taskctl.control.solvers.kernel_backend import KernelBackend
from taskctl.robot.sim import SimulatedRobot


def record_problems(arm: str, ticks: int) -> list[StackProblem]:
    """The problems a daqp controller hands its backend along `ticks` ticks on `arm`."""
    robot, rf = load_arm(arm)
    controller = Controller.from_robot_file(rf, robot, qp="daqp")
    goals = random_goals(robot, 8, salt=1)
    backend = controller.ramp.solver
    problems: list[StackProblem] = []
    solve = backend.solve

    def recording(problem: StackProblem) -> StackSolution:
        problems.append(problem)
        return solve(problem)

    setattr(backend, "solve", recording)  # noqa: B010 - the controller calls the attribute
    sim = SimulatedRobot(robot)
    q = sim.q
    for i in range(ticks):
        result = controller.tick(q, goals[(i // 250) % len(goals)].goal)
        q = sim.step(result.qdot, controller.dt)
    return problems


def main() -> None:
    """Record, time every backend on the same problems, print the summary."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.backend_solve", description=__doc__)
    p.add_argument("--arm", default="iiwa14")
    p.add_argument("--ticks", type=int, default=2000)
    args = p.parse_args()
    problems = record_problems(args.arm, args.ticks)
    backends = {name: make_backend(name, certify=False) for name in QP_BACKENDS}
    times: dict[str, list[int]] = {name: [] for name in backends}
    for b in backends.values():  # warm up: workspaces set up
        for problem in problems[:20]:
            b.solve(problem)
    for start in range(0, len(problems), 200):
        for name, b in backends.items():
            out = times[name]
            for problem in problems[start : start + 200]:
                t0 = time.perf_counter_ns()
                b.solve(problem)
                out.append(time.perf_counter_ns() - t0)
    shape = [lv.J.shape[0] for lv in problems[0].levels]
    print(f"{args.arm}: {len(problems)} problems, {problems[0].nv} joints, level rows {shape}")
    for name, ns in times.items():
        us = np.asarray(ns) / 1e3
        median, p99 = np.median(us), np.percentile(us, 99)
        line = f"  {name:7s} solve median {median:8.1f} µs  p99 {p99:8.1f} µs"
        b = backends[name]
        if isinstance(b, KernelBackend):
            line += f"  (to daqp: {b.fallbacks} of {b.solves}, {dict(b.reasons)})"
        print(line)


if __name__ == "__main__":
    main()
