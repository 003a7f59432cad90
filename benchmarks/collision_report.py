"""The report's collision section and its target rows (issue 17)."""

from __future__ import annotations

import math
from pathlib import Path

from benchmarks.collision_results import CollisionTiming, ScenarioResult
from benchmarks.splice import splice_section
from benchmarks.stats import fmt_us, markdown_table, verdict

TARGET_COLLISION_MEDIAN_US = 60.0
"""Step median with self-collision on, 7-DOF arms [µs] (issue 17)."""
TARGET_ROW_PREFIXES = ("| step median with self-collision", "| obstacle scenario, ")
"""The target table's rows this section owns (replaced by splice_collision)."""


def _mm(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{1000 * x:.3f} mm"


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
                f"{fmt_us(t.on.median)} µs (off {fmt_us(t.off.median)}: collision "
                f"+{fmt_us(t.on.median - t.off.median)}; "
                f"the limit alone {fmt_us(t.limit.median)})",
                verdict(ok),
            ]
        )
    for s in scenarios:
        tried = s.goals - s.skipped
        rows.append(
            [
                f"obstacle scenario, {s.robot}: runs with a pair below the margin",
                "0",
                f"{s.collisions} of {tried} ({s.goals} of {s.planned} goals run, "
                f"{s.skipped} skipped)",
                verdict(s.collisions == 0),
            ]
        )
    return rows


def collision_section(
    timings: list[CollisionTiming],
    scenarios: list[ScenarioResult],
    doc: str,
    provenance: str = "",
) -> str:
    """Section 7: the two tables and how they were measured (doc: benchmarks.collision's)."""
    if not timings and not scenarios:
        return ""
    protocol = doc.split("\n\n", 1)[1].strip()
    step_rows = [
        [
            t.robot,
            str(t.pairs),
            fmt_us(t.off.median),
            fmt_us(t.on.median),
            fmt_us(t.on.p99),
            fmt_us(t.on.median - t.off.median),
            fmt_us(t.limit.median),
            fmt_us(t.limit.p99),
            f"{t.rows_mean:.2f}",
            f"{100 * t.ticks_with_rows:.1f}%",
        ]
        for t in timings
    ]
    scenario_rows = [
        [
            s.robot,
            f"{s.goals} of {s.planned}",
            str(s.skipped),
            f"{s.through} of {s.goals - s.skipped}",
            f"{s.converged} of {s.goals - s.skipped}",
            str(s.blocked),
            str(s.stalled_elsewhere),
            f"{s.timed_out} ({s.timed_out_near} within 1 mm)",
            str(s.collisions),
            str(s.near_obstacle),
            _mm(s.min_distance),
            _mm(s.min_obstacle),
            "n/a" if math.isnan(s.steps_median) else f"{s.steps_median:.0f}",
            f"{s.wall_s:.0f} s",
        ]
        for s in scenarios
    ]
    parts = ["## 7. Collision avoidance (issue 17)", ""]
    if provenance:
        parts += [provenance, ""]
    parts += [protocol, ""]
    if step_rows:
        header = ["arm", "pairs", "off median µs", "on median µs", "on p99 µs", "overhead µs"]
        header += ["limit median µs", "limit p99 µs", "rows per tick", "ticks with rows"]
        parts += [markdown_table(header, step_rows), ""]
    if scenario_rows:
        header = ["arm", "goals run", "skipped", "through", "converged", "blocked"]
        header += ["stalled elsewhere", "timed out", "runs with a collision", "sphere near"]
        header += ["closest, any pair", "closest to the sphere", "steps median", "work"]
        parts += [markdown_table(header, scenario_rows), ""]
    return "\n".join(parts)


def splice_targets(
    document: Path, timings: list[CollisionTiming], scenarios: list[ScenarioResult]
) -> None:
    """Replace this section's rows of the targets table (where the first of them stood).

    Only the kinds given are replaced: without timings the old step rows stay, and so on.
    """
    lines = document.read_text(encoding="utf-8").splitlines()
    rows = ["| " + " | ".join(r) + " |" for r in collision_target_rows(timings, scenarios)]
    prefixes = tuple(
        p for p, given in zip(TARGET_ROW_PREFIXES, (timings, scenarios), strict=True) if given
    )
    owned = [i for i, t in enumerate(lines) if prefixes and t.startswith(prefixes)]
    if owned:
        at = owned[0]
        lines = [t for i, t in enumerate(lines) if i not in set(owned)]
    else:  # after the targets table's last row
        head = next((i for i, t in enumerate(lines) if t.startswith("## Targets")), None)
        if head is None:
            return
        at = head + 1
        while at < len(lines) and not lines[at].startswith("|"):
            at += 1
        while at < len(lines) and lines[at].startswith("|"):
            at += 1
    lines[at:at] = rows
    document.write_text("\n".join(lines).rstrip("\n") + "\n", encoding="utf-8")


def splice_collision(
    document: Path,
    section: str,
    timings: list[CollisionTiming],
    scenarios: list[ScenarioResult],
) -> None:
    """Section 7 and its target rows into `document`, every other line as it was."""
    splice_section(document, "## 7. ", section)
    splice_targets(document, timings, scenarios)


__all__ = [
    "TARGET_COLLISION_MEDIAN_US",
    "collision_section",
    "collision_target_rows",
    "splice_collision",
    "splice_targets",
]
