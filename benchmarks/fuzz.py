"""`python -m benchmarks.fuzz [--count N] [--harsh]`: differential fuzz of the QP backends.

Every problem from taskctl.control.solvers.fuzz.random_stack is solved by every backend of
QP_BACKENDS, each certifying its own answers (taskctl.control.solvers.certificate), and by
"kernel-c": the kernel on its C certificate alone, as the controller runs it (its fallbacks,
daqp's uncertified answers, are counted as such and not compared); prints
how many each solved, failed (could not certify, or could not solve) or called infeasible,
and the disagreement count: two OPTIMAL answers whose residuals differ by more than
RESIDUAL_RTOL of a level's scale, or an INFEASIBLE next to an OPTIMAL. The contract is zero
disagreements; failures are allowed (a backend that cannot certify says so).

Problems are drawn in chunks of `--chunk`, chunk i from the seed sequence [seed, i], so a run
is reproducible whatever the number of workers (at most 2: the machine is shared). A 10^6 run
is `--count 1000000`; see the README for what it costs.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context

import numpy as np

from taskctl.control.solvers import QP_BACKENDS, Backend, Status, make_backend
from taskctl.control.solvers.fuzz import compare, random_stack

_BACKENDS: list[tuple[str, Backend]] = []
"""One set of (label, backend) per worker process (workspaces are reused across problems)."""
KERNEL_C = "kernel-c"
"""The label of the kernel without the Python certificate."""


@dataclass
class Tally:
    """Counts over some problems: statuses per backend, disagreements, problems with a failure."""

    problems: int = 0
    disagree: int = 0
    with_failure: int = 0
    statuses: Counter[tuple[str, str]] = field(default_factory=Counter)
    examples: list[str] = field(default_factory=list)

    def add(self, other: Tally) -> None:
        """Add another tally's counts (examples: the first few kept)."""
        self.problems += other.problems
        self.disagree += other.disagree
        self.with_failure += other.with_failure
        self.statuses.update(other.statuses)
        self.examples += other.examples[: max(0, 5 - len(self.examples))]


def run_chunk(seed: int, index: int, count: int, max_joints: int, harsh: bool) -> Tally:
    """Fuzz `count` problems of chunk `index` (seed sequence [seed, index])."""
    if not _BACKENDS:
        _BACKENDS.extend((name, make_backend(name)) for name in QP_BACKENDS)
        _BACKENDS.append((KERNEL_C, make_backend("kernel", certify=False)))
    rng = np.random.default_rng([seed, index])
    tally = Tally()
    for i in range(count):
        problem = random_stack(rng, max_joints, harsh=harsh)
        answers = [(label, b.solve(problem)) for label, b in _BACKENDS]
        solutions = [s for label, s in answers if label != KERNEL_C or s.backend == "kernel"]
        tally.problems += 1
        tally.statuses.update(
            (label, s.status.value if s.backend != "daqp" or label == "daqp" else "to daqp")
            for label, s in answers
        )
        tally.with_failure += any(s.status is Status.FAILED for s in solutions)
        verdict = compare(problem, solutions)
        if verdict.disagree:
            tally.disagree += 1
            if len(tally.examples) < 5:
                tally.examples.append(f"chunk {index} problem {i}: {verdict.why[:300]}")
    return tally


def fuzz(
    count: int,
    *,
    chunk: int = 1000,
    workers: int = 2,
    max_joints: int = 50,
    harsh: bool = False,
    seed: int = 0,
) -> Tally:
    """Fuzz `count` problems in chunks over `workers` (1 or 2) processes; prints progress."""
    sizes = [min(chunk, count - s) for s in range(0, count, chunk)]
    total = Tally()
    start = time.perf_counter()

    def report(done: int) -> None:
        wall = time.perf_counter() - start
        print(
            f"  {total.problems} problems, {total.disagree} disagreements, "
            f"{total.with_failure} with a failure ({wall:.0f} s, chunk {done}/{len(sizes)})",
            flush=True,
        )

    if workers <= 1:
        for i, n in enumerate(sizes):
            total.add(run_chunk(seed, i, n, max_joints, harsh))
            report(i + 1)
        return total
    with ProcessPoolExecutor(max_workers=min(workers, 2), mp_context=get_context("spawn")) as pool:
        futures = [
            pool.submit(run_chunk, seed, i, n, max_joints, harsh) for i, n in enumerate(sizes)
        ]
        for i, fut in enumerate(futures):
            total.add(fut.result())
            report(i + 1)
    return total


def main() -> None:
    """Parse the arguments, fuzz, print the counts."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.fuzz", description=__doc__)
    p.add_argument("--count", "--problems", type=int, default=1000, dest="count")
    p.add_argument("--harsh", action="store_true", help="rows 10^±3 and 1e-7 near-copies")
    p.add_argument("--max-joints", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--chunk", type=int, default=1000, help="problems per chunk")
    p.add_argument("--workers", type=int, default=2, choices=(1, 2))
    args = p.parse_args()
    start = time.perf_counter()
    tally = fuzz(
        args.count,
        chunk=args.chunk,
        workers=args.workers,
        max_joints=args.max_joints,
        harsh=args.harsh,
        seed=args.seed,
    )
    wall = time.perf_counter() - start
    kind = "harsh" if args.harsh else "conditioned"
    print(f"{tally.problems} {kind} problems (<= {args.max_joints} joints) in {wall:.0f} s")
    for (backend, status), n in sorted(tally.statuses.items()):
        print(f"  {backend:8s} {status:11s} {n}")
    print(f"problems with a failure (a backend could not certify or solve): {tally.with_failure}")
    print(f"disagreements: {tally.disagree} of {tally.problems}")
    for line in tally.examples:
        print(f"  {line}")


if __name__ == "__main__":
    main()
