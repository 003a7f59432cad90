"""The markdown report (docs/benchmarks.md), its PNG figures and the machine header."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from benchmarks import collision
from benchmarks.collision_report import collision_section
from benchmarks.fuzz_report import fuzz_section
from benchmarks.machine import header
from benchmarks.multi_robot_report import FIGURE as ROBOTS_FIGURE
from benchmarks.multi_robot_report import multi_robot_section, plot_multi_robot
from benchmarks.physics import physics_section
from benchmarks.report_figures import (
    plot_breakdown,
    plot_convergence,
    plot_scaling,
    plot_serve,
    plot_steps,
)
from benchmarks.report_results import Results
from benchmarks.report_sections import (
    breakdown_section,
    convergence_section,
    scaling_section,
    serve_section,
    step_section,
)
from benchmarks.report_targets import targets_section
from benchmarks.settle import settle_section

FIGURES = {
    "step": "bench-step.png",
    "breakdown": "bench-breakdown.png",
    "convergence": "bench-convergence.png",
    "joints": "bench-scaling-joints.png",
    "levels": "bench-scaling-levels.png",
    "serve": "bench-serve.png",
    "robots": ROBOTS_FIGURE,
}


def write_report(res: Results, out: Path) -> list[Path]:
    """Write the markdown report to `out` and the figures beside it; return the files."""
    out.parent.mkdir(parents=True, exist_ok=True)
    folder = out.parent
    written: list[Path] = [out]
    plots: dict[str, Callable[[Path], None]] = {
        "step": lambda p: plot_steps(res, p),
        "breakdown": lambda p: plot_breakdown(res, p),
        "convergence": lambda p: plot_convergence(res, p),
        "joints": lambda p: plot_scaling(res.joints, p, xlabel="joints", log=True),
        "levels": lambda p: plot_scaling(res.levels, p, xlabel="priority levels", log=False),
        "serve": lambda p: plot_serve(res.serve, p),
        "robots": lambda p: plot_multi_robot(res.robots, p),
    }
    for key, fn in plots.items():
        path = folder / FIGURES[key]
        fn(path)
        if path.exists():
            written.append(path)
    parts = [
        header(res),
        targets_section(res),
        "",
        step_section(res, FIGURES["step"]),
        breakdown_section(res, FIGURES["breakdown"]),
        convergence_section(res, FIGURES["convergence"]),
        settle_section(res.settle),
        fuzz_section(res.fuzz),
        scaling_section(res, FIGURES["joints"], FIGURES["levels"]),
        serve_section(res, FIGURES["serve"]),
        multi_robot_section(res.robots, FIGURES["robots"]),
        physics_section(res.physics, res.physics_rtf, res.physics_goals) if res.physics else "",
        collision_section(res.collision_steps, res.collision_scenarios, collision.__doc__ or ""),
    ]
    out.write_text("\n".join(parts).rstrip() + "\n", encoding="utf-8")
    return written
