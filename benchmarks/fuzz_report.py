"""Section 3c: differential fuzzing of the QP backends (issue 13), as the report shows it."""

from __future__ import annotations

from dataclasses import dataclass

from benchmarks.fuzz import Tally, fuzz
from benchmarks.stats import markdown_table


@dataclass
class FuzzRun:
    """One fuzz run: its kind ('conditioned' or 'harsh'), the tally and its wall time [s]."""

    kind: str
    tally: Tally
    wall_s: float


def fuzz_runs(count: int) -> list[FuzzRun]:
    """`count` conditioned and `count` harsh problems (<= 50 joints, seed 0), two processes."""
    import time

    runs = []
    for harsh in (False, True):
        start = time.perf_counter()
        tally = fuzz(count, chunk=max(1, count // 8), workers=2, harsh=harsh)
        runs.append(
            FuzzRun("harsh" if harsh else "conditioned", tally, time.perf_counter() - start)
        )
    return runs


def fuzz_section(runs: list[FuzzRun]) -> str:
    """The report's table: problems, disagreements, problems with a failure, statuses."""
    if not runs:
        return ""
    from benchmarks import fuzz as module

    doc = (module.__doc__ or "").split("\n\n", 1)[1].strip()
    rows = []
    for r in runs:
        t = r.tally
        statuses = ", ".join(f"{b} {s} {n}" for (b, s), n in sorted(t.statuses.items()))
        rows.append(
            [
                r.kind,
                str(t.problems),
                str(t.disagree),
                str(t.with_failure),
                statuses,
                f"{r.wall_s:.0f}",
            ]
        )
    header = ["problems", "count", "disagreements", "with a failure", "statuses", "wall s"]
    examples = [f"- {e}" for r in runs for e in r.tally.examples]
    return "\n".join(
        [
            "## 3c. Differential fuzzing of the QP backends",
            "",
            doc,
            "",
            markdown_table(header, rows),
            "",
            *(["Disagreements (first few):", "", *examples, ""] if examples else []),
        ]
    )
