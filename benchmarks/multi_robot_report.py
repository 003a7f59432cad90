"""The report's multi-robot serve section, its figure and its rows (issue 13)."""

from __future__ import annotations

import math
from pathlib import Path

from benchmarks.multi_robot import CountResult
from benchmarks.report_figures import pyplot
from benchmarks.stats import fmt_us, markdown_table

FIGURE = "bench-serve-robots.png"


def _num(value: float | None) -> float:
    return math.nan if value is None else float(value)


def multi_robot_section(rows: list[CountResult], figure: str = FIGURE) -> str:
    """Section: one serve process driving 1, 2, 4 and 8 robots; table, figure, method."""
    if not rows:
        return ""
    from benchmarks import multi_robot

    doc = (multi_robot.__doc__ or "").split("\n\n", 1)[1].strip()
    table = [
        [
            str(r.robots),
            fmt_us(_num(r.lateness_us.get("p50"))),
            fmt_us(_num(r.lateness_us.get("p99"))),
            fmt_us(_num(r.lateness_us.get("max"))),
            str(r.overruns),
            f"{r.tick_rate_hz:.0f}",
            f"{r.serve_cpu_per_robot_pct:.1f}%",
            f"{r.robot_cpu_pct:.1f}%",
            f"{r.converged_or_tracking}/{r.robots}",
        ]
        if r.measured
        else [str(r.robots), f"not measured: {r.reason[:200]}", *[""] * 7]
        for r in rows
    ]
    header = [
        "robots",
        "lateness p50 µs",
        "lateness p99 µs",
        "lateness max µs",
        "overruns",
        "ticks/s per robot (min)",
        "serve CPU per robot",
        "robot process CPU (each)",
        "robots commanded",
    ]
    return "\n".join(
        [
            "## 5b. One serve, 1-8 robots at 1 kHz",
            "",
            doc,
            "",
            markdown_table(header, table),
            "",
            f"![serve with N robots]({figure})",
            "",
        ]
    )


def plot_multi_robot(rows: list[CountResult], path: Path) -> None:
    """Tick lateness p99 and serve CPU per robot against the robot count."""
    measured = [r for r in rows if r.measured]
    if not measured:
        return
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    n = [r.robots for r in measured]
    a1.plot(n, [_num(r.lateness_us.get("p99")) for r in measured], "o-", label="p99")
    a1.plot(n, [_num(r.lateness_us.get("p50")) for r in measured], "s--", label="p50")
    a1.axhline(1000.0, color="tab:red", ls=":", label="one period (1 ms)")
    a1.set_yscale("log")
    a1.set_xlabel("robots served by one process")
    a1.set_ylabel("tick lateness [µs]")
    a1.set_xticks(n)
    a1.legend(fontsize=7)
    a2.plot(n, [r.serve_cpu_per_robot_pct for r in measured], "o-", label="serve, per robot")
    a2.plot(n, [r.robot_cpu_pct for r in measured], "s--", label="each robot process")
    a2.set_xlabel("robots served by one process")
    a2.set_ylabel("CPU [% of one core]")
    a2.set_xticks(n)
    a2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
