"""The report's collision section and its target rows (issue 17)."""

from __future__ import annotations

import math

from benchmarks.collision import CollisionTiming, ScenarioResult
from benchmarks.stats import fmt_us, markdown_table, verdict

TARGET_COLLISION_MEDIAN_US = 60.0
"""Step median with self-collision on, 7-DOF arms [µs] (issue 17)."""


def collision_target_rows(
    timings: list[CollisionTiming], scenarios: list[ScenarioResult]
) -> list[list[str]]:
    """Target rows: step median with self-collision on; zero collisions in the scenario."""
    rows = []
    for t in timings:
        ok = None if not math.isfinite(t.on.median) else t.on.median <= TARGET_COLLISION_MEDIAN_US
        rows.append(
            [
                f"step median with self-collision, {t.robot}",
                f"<= {TARGET_COLLISION_MEDIAN_US:g} µs",
                fmt_us(t.on.median) + " µs",
                verdict(ok),
            ]
        )
    for s in scenarios:
        tried = s.goals - s.skipped
        rows.append(
            [
                f"obstacle scenario, {s.robot}: runs with a pair below the margin",
                "0",
                f"{s.collisions} of {tried}",
                verdict(s.collisions == 0),
            ]
        )
    return rows


def collision_section(timings: list[CollisionTiming], scenarios: list[ScenarioResult]) -> str:
    """Section 6: the two tables and how they were measured."""
    if not timings and not scenarios:
        return ""
    from benchmarks import collision

    doc = (collision.__doc__ or "").split("\n\n", 1)[1].strip()
    step_rows = [
        [
            t.robot,
            str(t.pairs),
            fmt_us(t.off.median),
            fmt_us(t.on.median),
            fmt_us(t.on.p99),
            fmt_us(t.on.median - t.off.median),
            f"{t.rows_mean:.2f}",
            f"{100 * t.ticks_with_rows:.1f}%",
        ]
        for t in timings
    ]
    scenario_rows = [
        [
            s.robot,
            str(s.goals),
            str(s.skipped),
            f"{s.converged} of {s.goals - s.skipped}",
            str(s.collisions),
            f"{1000 * s.min_distance:.3f} mm",
            "n/a" if math.isnan(s.steps_median) else f"{s.steps_median:.0f}",
            f"{s.wall_s:.0f} s",
        ]
        for s in scenarios
    ]
    parts = ["## 7. Collision avoidance (issue 17)", "", doc, ""]
    if step_rows:
        parts += [
            markdown_table(
                [
                    "arm",
                    "pairs",
                    "off median µs",
                    "on median µs",
                    "on p99 µs",
                    "cost µs",
                    "rows per tick",
                    "ticks with rows",
                ],
                step_rows,
            ),
            "",
        ]
    if scenario_rows:
        parts += [
            markdown_table(
                [
                    "arm",
                    "goals",
                    "skipped",
                    "converged",
                    "runs with a collision",
                    "closest approach",
                    "steps median",
                    "wall",
                ],
                scenario_rows,
            ),
            "",
        ]
    return "\n".join(parts)


__all__ = ["TARGET_COLLISION_MEDIAN_US", "collision_section", "collision_target_rows"]
