"""The report's first section: every target, its measured value and whether it is met."""

from __future__ import annotations

import math

from benchmarks.collision_report import collision_target_rows
from benchmarks.report_results import (
    OURS,
    PEER_FAST,
    PEER_OSQP,
    TARGET_CONVERGED,
    TARGET_GOAL_MEDIAN_US,
    TARGET_GOAL_P99_US,
    TARGET_LATENESS_P99_US,
    TARGET_MEDIAN_US,
    TARGET_OVERRUNS,
    TARGET_P99_US,
    TARGET_RECORD_US,
    TARGET_VS_FAST,
    TARGET_VS_OSQP,
    Results,
    find_timing,
    meets_target,
    robots_in,
)
from benchmarks.stats import (
    fmt_pct,
    fmt_ratio,
    fmt_us,
    markdown_table,
    ratio,
    verdict,
)

OURS_OSQP = "taskctl hqp (osqp)"
SEVEN_DOF = ("iiwa14", "panda")
TARGET_FASTEST_US = 20.0
TARGET_DAQP_US = 40.0
TARGET_OSQP_VS_PINK = 5.0


def backend_target_rows(res: Results) -> list[list[str]]:
    """Issue 13's step targets for the 7-DOF arms: fastest backend, daqp, osqp vs Pink+OSQP."""
    rows: list[list[str]] = []
    for robot in SEVEN_DOF:
        ours = [m for m in res.steps if m.robot == robot and m.method.startswith(OURS)]
        daqp = find_timing(res.steps, robot, OURS)
        osqp = find_timing(res.steps, robot, OURS_OSQP)
        pink = find_timing(res.steps, robot, PEER_OSQP)
        if not ours or daqp is None:
            continue
        best = min(ours, key=lambda m: m.summary.median)
        rows.append(
            [
                f"step median, fastest backend ({best.method}), {robot}",
                f"<= {TARGET_FASTEST_US:g} µs",
                f"{fmt_us(best.summary.median)} µs (p99 {fmt_us(best.summary.p99)})",
                verdict(meets_target(best.summary.median, TARGET_FASTEST_US)),
            ]
        )
        rows.append(
            [
                f"step median, daqp backend, {robot}",
                f"<= {TARGET_DAQP_US:g} µs",
                f"{fmt_us(daqp.summary.median)} µs (p99 {fmt_us(daqp.summary.p99)})",
                verdict(meets_target(daqp.summary.median, TARGET_DAQP_US)),
            ]
        )
        if osqp is not None and pink is not None:
            r = ratio(pink.summary.median, osqp.summary.median)
            rows.append(
                [
                    f"osqp backend vs Pink + osqp (median), {robot}",
                    f">= {TARGET_OSQP_VS_PINK:g}x faster",
                    f"{fmt_ratio(r)} ({fmt_us(osqp.summary.median)} vs "
                    f"{fmt_us(pink.summary.median)} µs; p99 {fmt_us(osqp.summary.p99)} vs "
                    f"{fmt_us(pink.summary.p99)})",
                    verdict(meets_target(r, TARGET_OSQP_VS_PINK, below=False)),
                ]
            )
    for run in res.fuzz:
        t = run.tally
        rows.append(
            [
                f"fuzz, {run.kind} problems: disagreements between backends",
                "0 (failures allowed, reported)",
                f"{t.disagree} of {t.problems} ({t.with_failure} with a failure)",
                verdict(t.disagree == 0),
            ]
        )
    for s in res.settle:
        rows.append(
            [
                f"settle at the boundary, {s.arm}: joints alternating sign in the last second",
                "0",
                f"{s.alternating} ({s.flips} sign changes, last |q̇| {s.last_speed:.1e}, "
                f"{s.unreachable}/{s.trials} unreachable)",
                verdict(s.alternating == 0),
            ]
        )
    return rows


def targets_section(res: Results) -> str:
    """The issue's targets, each with the value measured here and PASS/FAIL."""
    rows: list[list[str]] = backend_target_rows(res)
    for robot in robots_in(res.steps):
        ours = find_timing(res.steps, robot, OURS)
        fast = find_timing(res.steps, robot, PEER_FAST)
        slow = find_timing(res.steps, robot, PEER_OSQP)
        if ours is None:
            continue
        s = ours.summary
        rows.append(
            [
                f"step median, {robot}",
                "<= 40 µs",
                fmt_us(s.median) + " µs",
                verdict(meets_target(s.median, TARGET_MEDIAN_US)),
            ]
        )
        rows.append(
            [
                f"step p99, {robot}",
                "<= 150 µs",
                fmt_us(s.p99) + " µs",
                verdict(meets_target(s.p99, TARGET_P99_US)),
            ]
        )
        if fast is not None:
            r = ratio(fast.summary.median, s.median)
            rows.append(
                [
                    f"vs Pink + daqp (median), {robot}",
                    ">= 2.5x faster",
                    fmt_ratio(r),
                    verdict(meets_target(r, TARGET_VS_FAST, below=False)),
                ]
            )
        if slow is not None:
            r = ratio(slow.summary.median, s.median)
            rows.append(
                [
                    f"vs Pink + osqp (median), {robot}",
                    ">= 20x faster",
                    fmt_ratio(r),
                    verdict(meets_target(r, TARGET_VS_OSQP, below=False)),
                ]
            )
    for c in res.convergence:
        if c.method == OURS:
            rows.append(
                [
                    f"converged, {c.arm} ({len(c.outcomes)} goals)",
                    ">= 99%",
                    fmt_pct(c.rate),
                    verdict(meets_target(c.rate, TARGET_CONVERGED, below=False)),
                ]
            )
    rec = res.recording
    if rec is not None and rec.log_tick is not None:
        rows.append(
            [
                "recording cost per tick (log_tick mean)",
                "<= 20 µs",
                fmt_us(rec.log_tick.mean) + " µs",
                verdict(meets_target(rec.log_tick.mean, TARGET_RECORD_US)),
            ]
        )
    sv = res.serve
    if sv is not None and sv.measured and sv.serve_lateness.get("p99") is not None:
        p99 = float(sv.serve_lateness["p99"] or math.nan)
        over = sv.serve_overruns / max(1, sv.serve_ticks)
        rows.append(
            [
                "serve: tick lateness p99 (tick start − deadline, serve's own)",
                "<= 250 µs",
                fmt_us(p99) + " µs",
                verdict(meets_target(p99, TARGET_LATENESS_P99_US)),
            ]
        )
        rows.append(
            [
                "serve: overruns (serve's own count)",
                "< 0.1%",
                f"{sv.serve_overruns} of {sv.serve_ticks} ({100 * over:.3f}%)",
                verdict(over < TARGET_OVERRUNS),
            ]
        )
        if sv.goal_latency is not None:
            g = sv.goal_latency
            rows.append(
                [
                    "serve: goal → first command computed with it, median",
                    "<= 1.0 ms",
                    fmt_us(g.median) + " µs",
                    verdict(meets_target(g.median, TARGET_GOAL_MEDIAN_US)),
                ]
            )
            rows.append(
                [
                    "serve: goal → first command computed with it, p99",
                    "<= 2.5 ms",
                    fmt_us(g.p99) + " µs",
                    verdict(meets_target(g.p99, TARGET_GOAL_P99_US)),
                ]
            )
    elif sv is not None:
        rows.append(["serve targets", "see issue", f"not measured: {sv.reason}", "n/a"])
    rows += collision_target_rows(res.collision_steps, res.collision_scenarios)
    return "## Targets (issues 6, 13, 17; issue 15's are in section 6)\n\n" + markdown_table(
        ["target", "goal", "measured", "verdict"], rows
    )
