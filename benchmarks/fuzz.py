"""`python -m benchmarks.fuzz [--problems N] [--harsh]`: differential fuzz of the QP backends.

Every problem from taskctl.control.solvers.fuzz.random_stack is solved by every backend;
prints how many each solved, failed or called infeasible, and the disagreement count
(two OPTIMAL answers whose residuals differ by more than RESIDUAL_RTOL of a level's scale, or
an INFEASIBLE next to an OPTIMAL). The issue's 10^6 problems take days on this machine at
~0.1-0.5 s a problem (OSQP at eps 1e-7 up to 50 joints): run fewer, and say how many.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np

from taskctl.control.solvers import QP_BACKENDS, make_backend
from taskctl.control.solvers.fuzz import compare, random_stack


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m benchmarks.fuzz", description=__doc__)
    p.add_argument("--problems", type=int, default=1000)
    p.add_argument("--harsh", action="store_true", help="rows 10^±3 and 1e-7 near-copies")
    p.add_argument("--max-joints", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    rng = np.random.default_rng(args.seed)
    backends = [make_backend(name) for name in QP_BACKENDS]
    statuses: Counter[tuple[str, str]] = Counter()
    disagree = 0
    start = time.perf_counter()
    for _ in range(args.problems):
        problem = random_stack(rng, args.max_joints, harsh=args.harsh)
        solutions = [b.solve(problem) for b in backends]
        statuses.update((s.backend, s.status.value) for s in solutions)
        disagree += compare(problem, solutions).disagree
    wall = time.perf_counter() - start
    kind = "harsh" if args.harsh else "conditioned"
    print(f"{args.problems} {kind} problems (<= {args.max_joints} joints) in {wall:.0f} s")
    for (backend, status), count in sorted(statuses.items()):
        print(f"  {backend:5s} {status:11s} {count}")
    print(f"disagreements: {disagree} of {args.problems}")


if __name__ == "__main__":
    main()
