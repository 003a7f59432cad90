"""Section 6 as markdown, from PhysicsResults that may cover only part of the goals planned."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from benchmarks.goals import load_arm
from benchmarks.physics_results import PhysicsResult, Run

TARGET_RATE = 0.98
"""Issue 15: share of goals converged within 30 s on the MuJoCo robot."""
TARGET_RTF = 5.0
"""Issue 15: a 7-DOF arm's physics steps at least this many times real time."""
MAX_LISTED = 12
"""Goals not converged listed per arm and driver."""


def _f(value: float, digits: int = 2) -> str:
    return "—" if not math.isfinite(value) else f"{value:.{digits}f}"


def _e(value: float) -> str:
    return "—" if not math.isfinite(value) else f"{value:.1e}"


def _runs_cell(r: PhysicsResult, n_goals: int) -> str:
    n = len(r.runs)
    return f"{n}" if n >= n_goals else f"**{n} of {n_goals}**"


def _paired(mujoco: PhysicsResult, kinematic: PhysicsResult) -> tuple[int, int, float, float]:
    """Goals run on both, of them converged on both, median rest_s of each over the latter."""
    kin = {r.index: r for r in kinematic.runs}
    both = [(m, kin[m.index]) for m in mujoco.runs if m.index in kin]
    ok = [(m, k) for m, k in both if math.isfinite(m.rest_s) and math.isfinite(k.rest_s)]
    if not ok:
        return len(both), 0, math.nan, math.nan
    return (
        len(both),
        len(ok),
        float(np.median([m.rest_s for m, _ in ok])),
        float(np.median([k.rest_s for _, k in ok])),
    )


def _failure(run: Run, other: dict[int, Run], other_name: str) -> str:
    parts = [
        f"goal {run.index}: {_e(run.position_error)} m / {_e(run.orientation_error)} rad",
    ]
    if run.unreachable:
        parts.append("declared unreachable")
    if run.saturated:
        parts.append(f"saturated (worst window {100 * run.saturation:.0f}% of steps)")
    parts.append(f"tracking {1e3 * run.tracking_q:.1f} mrad")
    if run.converged:
        parts.append(f"converged at {run.converge_s:.1f} s, never at rest for 1 s")
    twin = other.get(run.index)
    if twin is not None:
        parts.append(
            f"{other_name}: "
            + (
                f"converged at {twin.converge_s:.1f} s"
                if twin.converged
                else f"not converged ({_e(twin.position_error)} m)"
            )
        )
    return ", ".join(parts)


def physics_markdown(
    protocol: str,
    results: Sequence[PhysicsResult],
    rtf: dict[str, float],
    n_goals: int,
    provenance: str = "",
) -> str:
    """Markdown of section 6; results may be partial (the report says how many goals ran).

    provenance: a paragraph put first, saying which run measured the numbers.
    """
    partial = [r for r in results if len(r.runs) < n_goals]
    lines = [
        "## 6. The controller against dynamics (MuJoCo robot)",
        "",
        *([provenance, ""] if provenance else []),
        "Protocol:",
        "",
        *(f"> {line}".rstrip() for line in protocol.strip().splitlines()),
        "",
        f"{n_goals} goals per arm planned. Targets: ≥ 98% converge within 30 s on the MuJoCo "
        "robot; the 7-DOF arms' physics ≥ 5x real time.",
    ]
    if partial:
        lines += [
            "",
            "**Partial run:** "
            + "; ".join(f"{r.arm} {r.driver} {len(r.runs)} of {n_goals}" for r in partial)
            + " goals (the goals run are the first of the same fixed, seeded goal set; a rate "
            "over n goals has a 95% interval of about ±2·sqrt(p(1−p)/n)).",
        ]
    ran = {(r.arm, r.driver) for r in results}
    for driver in ("mujoco", "kinematic"):
        missing = [a for a in dict.fromkeys(r.arm for r in results) if (a, driver) not in ran]
        if missing:
            lines += ["", f"Not run on the {driver} robot: {', '.join(missing)}."]
    lines += [
        "",
        "| arm | driver | goals run | converged | to goal, median [s] | to rest, median [s] | "
        "tracking q, median / p99 [mrad] | tracking q̇, median / p99 [rad/s] | runs saturated |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        saturated = sum(run.saturated for run in r.runs)
        lines.append(
            f"| {r.arm} | {r.driver} | {_runs_cell(r, n_goals)} | {100 * r.rate:.1f}% | "
            f"{_f(r.median('converge_s'))} | {_f(r.median('rest_s'))} | "
            f"{_f(1e3 * r.median('tracking_q', False))} / {_f(1e3 * r.p99('tracking_q'))} | "
            f"{_f(r.median('tracking_qdot', False), 3)} / {_f(r.p99('tracking_qdot'), 3)} | "
            f"{saturated} |"
        )
    by = {(r.arm, r.driver): r for r in results}
    pairs = [
        (a, by[a, "mujoco"], by[a, "kinematic"])
        for a, d in by
        if d == "mujoco" and (a, "kinematic") in by
    ]
    if pairs:
        lines += [
            "",
            "Goal-to-rest, paired: the goals run on both drivers and at rest on both.",
            "",
            "| arm | goals on both | at rest on both | to rest, MuJoCo / kinematic, median [s] |",
            "|---|---|---|---|",
        ]
        for arm, m, k in pairs:
            both, ok, rm, rk = _paired(m, k)
            lines.append(f"| {arm} | {both} | {ok} | {_f(rm)} / {_f(rk)} |")
    failed = [
        r for r in results if any(not run.converged or math.isnan(run.rest_s) for run in r.runs)
    ]
    if failed:
        lines += [
            "",
            "Goals not converged or not at rest (final position / orientation error):",
            "",
        ]
        for r in failed:
            other_name = "kinematic" if r.driver == "mujoco" else "mujoco"
            other = (
                {run.index: run for run in by[r.arm, other_name].runs}
                if (r.arm, other_name) in by
                else {}
            )
            bad = [run for run in r.runs if not run.converged or math.isnan(run.rest_s)]
            shown = "; ".join(_failure(run, other, other_name) for run in bad[:MAX_LISTED])
            more = f"; … {len(bad) - MAX_LISTED} more" if len(bad) > MAX_LISTED else ""
            lines.append(f"- {r.arm} {r.driver} ({len(bad)}): {shown}{more}")
    lines += ["", "| arm | physics real-time factor (unthrottled) |", "|---|---|"]
    lines += [f"| {arm} | {_f(factor, 1)}x |" for arm, factor in rtf.items()]
    if not rtf:
        lines.append("| — | not measured in this run |")
    lines += ["", "| target | measured | verdict |", "|---|---|---|"]
    for r in results:
        if r.driver == "mujoco":
            verdict = "PASS" if r.rate >= TARGET_RATE else "**FAIL**"
            if len(r.runs) < n_goals:
                verdict += f" (on {len(r.runs)} of {n_goals} goals)"
            lines.append(
                f"| {r.arm}: ≥ 98% converge on MuJoCo | {100 * r.rate:.1f}% | {verdict} |"
            )
    for arm, factor in rtf.items():
        dof = load_arm(arm)[0].nq
        if dof >= 7:
            verdict = "PASS" if factor >= TARGET_RTF else "**FAIL**"
            lines.append(
                f"| {arm} ({dof} DOF): physics ≥ 5x real time | {_f(factor, 1)}x | {verdict} |"
            )
    lines.append("")
    return "\n".join(lines)
