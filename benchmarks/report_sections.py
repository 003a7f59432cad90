"""The report's measurement sections (markdown): step, breakdown, convergence, scaling, serve."""

from __future__ import annotations

import math
import re

import numpy as np

from benchmarks.convergence import ConvergenceResult
from benchmarks.report_results import OURS, PEER_FAST, PEER_OSQP, Results, find_timing, robots_in
from benchmarks.scaling import ScalingPoint
from benchmarks.stats import (
    Summary,
    fmt_pct,
    fmt_ratio,
    fmt_us,
    markdown_table,
    ratio,
)


def step_section(res: Results, figure: str) -> str:
    """Section 1: step times and ratios."""
    out = [
        "## 1. Controller step",
        "",
        "Full step: taskctl `Controller.tick` (FK + Jacobians + task assembly + every QP level + "
        "integration into q_next) with distance, alignment and posture (strict priorities) and "
        "joint position + velocity limits; Pink `solve_ik` (frame task + posture, its "
        "configuration and velocity limits) + `integrate_inplace`. Each method runs its own "
        "closed loop from the robot file's initial configuration toward the same sequence of "
        "random reachable goals (a new goal every 500 steps, dt = 2 ms), methods interleaved "
        "in blocks of 250 steps; timed with `time.perf_counter_ns`. "
        "'limits active' is the fraction of steps with a joint within 0.02 rad of a limit "
        "(taskctl: as reported by the tick, including velocity bounds reached). "
        "How taskctl hqp solves a step: the tick builds one StackProblem (the tasks' levels "
        "with Levenberg-Marquardt targets, the limits' box and rows) and hands it to the QP "
        "backend of the solver seam (`taskctl/control/solvers`): daqp solves the whole "
        "hierarchy in one call on a workspace set up once, driven from C (`solvers/_daqp.c`, "
        "daqp's own C sources: third_party/daqp); osqp solves one workspace per "
        "level, set up once, updated and warm-started; kernel solves a box-constrained "
        "hierarchy in one C call (`solvers/_hqp.c`, an active set per level in the null space "
        "of the levels above) with a KKT certificate of its own on every answer, and hands "
        "daqp whatever it declines or cannot certify. The Controller takes the fused tick "
        "where it applies (`taskctl/control/_tick.c`: the robot file's stack, the default "
        "limits; the chain's kinematics, the tasks, the damped targets and the integration in "
        "C, the general tick deciding whatever it does not settle): on the kernel backend with "
        "that certified hierarchy inside the same C call; on daqp and osqp the C call writes "
        "the levels the general tick would build, the backend solves them, a second C call "
        "integrates (osqp's level data and null spaces in C too: `solvers/_fast.c`). The rows "
        "'(…, general tick)' are the same backends with `fused=False`. BLAS/LAPACK run "
        "single-threaded in this "
        "process (`taskctl.control.solvers.blas.limit_blas_threads`, for Pink too): OpenBLAS's "
        "thread pool cost "
        "milliseconds per tiny LAPACK call on this shared 2-core machine.",
        "",
        f"![step times]({figure})",
        "",
    ]
    for robot in robots_in(res.steps):
        fast = find_timing(res.steps, robot, PEER_FAST)
        slow = find_timing(res.steps, robot, PEER_OSQP)
        rows: list[list[str]] = []
        for m in (x for x in res.steps if x.robot == robot):
            s = m.summary
            rf = ratio(fast.summary.median, s.median) if fast else math.nan
            ro = ratio(slow.summary.median, s.median) if slow else math.nan
            rf99 = ratio(fast.summary.p99, s.p99) if fast else math.nan
            rows.append(
                [
                    m.method,
                    str(s.n),
                    fmt_us(s.median),
                    fmt_us(s.p90),
                    fmt_us(s.p99),
                    fmt_us(s.mean),
                    fmt_ratio(rf),
                    fmt_ratio(rf99),
                    fmt_ratio(ro),
                    fmt_pct(m.limit_fraction),
                ]
            )
        out += [
            f"### {robot}",
            "",
            markdown_table(
                [
                    "method",
                    "steps",
                    "median µs",
                    "p90 µs",
                    "p99 µs",
                    "mean µs",
                    "Pink+daqp median / this",
                    "Pink+daqp p99 / this",
                    "Pink+osqp median / this",
                    "limits active",
                ],
                rows,
            ),
            "",
        ]
    return "\n".join(out)


def breakdown_section(res: Results, figure: str) -> str:
    """Section 2: parts of the step, recording, publish, profile."""
    out = [
        "## 2. Where the time goes",
        "",
        "The real `Controller.tick` (hqp) along the same trajectory, with its collaborators "
        "wrapped by timers from outside (`Configuration.update`, the limits' box and rows "
        "(`limit_constraints`), the tasks' `compute_error` and `assemble_level` (Jacobian, "
        "target, Levenberg-Marquardt damping), the global-IK stall check, the backend's "
        "`solve` and the integration `_kernel.integrate`; the residuals are "
        "not called by the tick). 'ran' is the share of ticks in which a part ran; 'mean per "
        "tick' spreads its cost over all ticks, so those add up (to the instrumented tick, "
        "which carries the timers' overhead) — parts nested in 'solver total' are indented "
        "with their level names.",
        "",
        f"![breakdown]({figure})",
        "",
    ]
    for b in res.breakdowns:
        rows = []
        for p in b.parts:
            name = p.name
            if name.startswith(("level", "closed form", "every QP")) or name == "residuals":
                name = "  └ " + name
            rows.append(
                [
                    name,
                    fmt_pct(p.ran),
                    f"{p.calls_per_tick:.2f}",
                    fmt_us(p.when_run.median),
                    fmt_us(p.when_run.p99),
                    fmt_us(p.per_tick_mean),
                ]
            )
        out += [
            f"### {b.robot} ({b.ticks} ticks)",
            "",
            f"Plain tick: median {fmt_us(b.plain_tick.median)} µs, p99 "
            f"{fmt_us(b.plain_tick.p99)} µs, mean {fmt_us(b.plain_tick.mean)} µs; instrumented: "
            f"median {fmt_us(b.instrumented_tick.median)} µs, mean "
            f"{fmt_us(b.instrumented_tick.mean)} µs.",
            "",
            markdown_table(
                [
                    "part",
                    "ran",
                    "calls/tick",
                    "median µs when run",
                    "p99 µs when run",
                    "mean µs per tick",
                ],
                rows,
            ),
            "",
        ]
    pub = res.publish
    if isinstance(pub, Summary):
        out += [
            f"Publish (outside the tick): one Zenoh `put` of an encoded command to a "
            f"subscribed client session in this process: median {fmt_us(pub.median)} µs, p99 "
            f"{fmt_us(pub.p99)} µs.",
            "",
        ]
    elif isinstance(pub, str):
        out += [f"Publish: not measured: {pub}", ""]
    rec = res.recording
    out += ["### Recording cost (log_tick, serve's recorder)", ""]
    if rec is None:
        out += ["not measured: section not run", ""]
    elif rec.log_tick is None:
        out += [rec.note, ""]
    else:
        rows = []
        for label, s in (
            ("log_tick alone", rec.log_tick),
            ("tick without recording", rec.tick_without),
            ("tick with recording (writer thread running)", rec.tick_with),
            ("tick + log_tick with recording", rec.step_with),
        ):
            if s is not None:
                rows.append([label, fmt_us(s.median), fmt_us(s.p99), fmt_us(s.mean)])
        extra = extra_median = math.nan
        if rec.step_with is not None and rec.tick_without is not None:
            extra = rec.step_with.mean - rec.tick_without.mean
            extra_median = rec.step_with.median - rec.tick_without.median
        out += [
            rec.note + " Blocks of 250 ticks with and without recording are interleaved.",
            "",
            markdown_table(["", "median µs", "p99 µs", "mean µs"], rows),
            "",
            f"Cost of recording to the control thread: log_tick itself (the row above), and "
            f"tick + log_tick with recording minus tick without: {fmt_us(extra_median)} µs "
            f"(medians), {fmt_us(extra)} µs (means; the means carry the load spikes of this "
            f"shared machine, so the difference can even come out negative).",
            "",
        ]
    prof = res.profile
    if prof is not None:
        rows = [
            [
                f"`{r.where}`",
                f"{r.calls_per_tick:.2f}",
                fmt_us(r.tottime_per_call_us),
                fmt_us(r.tottime_per_tick_us),
                fmt_us(r.cumtime_per_tick_us),
            ]
            for r in prof.rows
        ]
        out += [
            f"### cProfile: taskctl hqp tick, {prof.robot}, {prof.ticks} ticks",
            "",
            f"Sorted by own time. The profiler inflates every call (total own time "
            f"{fmt_us(prof.total_per_tick_us)} µs per tick under the profiler); use the "
            f"proportions.",
            "",
            markdown_table(
                [
                    "function (file:line:name)",
                    "calls/tick",
                    "own µs/call",
                    "own µs/tick",
                    "cumulative µs/tick",
                ],
                rows,
            ),
            "",
        ]
        if prof.cumulative:
            rows = [
                [f"`{r.where}`", f"{r.calls_per_tick:.2f}", fmt_us(r.cumtime_per_tick_us)]
                for r in prof.cumulative
            ]
            out += [
                "taskctl's own functions by cumulative time:",
                "",
                markdown_table(["function", "calls/tick", "cumulative µs/tick"], rows),
                "",
            ]
    return "\n".join(out)


def convergence_section(res: Results, figure: str) -> str:
    """Section 3: convergence rates and steps."""
    from benchmarks.convergence import __doc__ as protocol

    rows = []
    arms: list[str] = []
    for c in res.convergence:
        if c.arm not in arms:
            arms.append(c.arm)
    for arm in arms:
        ours = next((c for c in res.convergence if c.arm == arm and c.method == OURS), None)
        peer = next((c for c in res.convergence if c.arm == arm and c.method == PEER_FAST), None)
        for c in (x for x in (ours, peer) if x is not None):
            rows.append(
                [
                    arm,
                    c.method,
                    f"{sum(o.converged for o in c.outcomes)}/{len(c.outcomes)}",
                    fmt_pct(c.rate),
                    f"{c.steps_median:.0f}",
                    f"{c.steps_p90:.0f}",
                    _failed(c),
                ]
            )
    text = (protocol or "").split("\n\n", 1)[1].strip() if protocol else ""
    return "\n".join(
        [
            "## 3. Convergence",
            "",
            f"{res.n_goals} goals per arm. " + " ".join(text.split()),
            "",
            f"![convergence]({figure})",
            "",
            markdown_table(
                [
                    "arm",
                    "method",
                    "converged",
                    "rate",
                    "steps median",
                    "steps p90",
                    "not converged (goal index: final position m / orientation rad)",
                ],
                rows,
            ),
            "",
        ]
    )


def _failed(c: ConvergenceResult, limit: int = 6) -> str:
    bad = [o for o in c.outcomes if not o.converged]
    parts = []
    for o in bad[:limit]:
        tag = " (stalled)" if o.stalled else ""
        parts.append(f"{o.index}: {o.position_error:.2g}/{o.orientation_error:.2g}{tag}")
    if len(bad) > limit:
        parts.append(f"… {len(bad) - limit} more")
    return "; ".join(parts) or "none"


def scaling_section(res: Results, fig_joints: str, fig_levels: str) -> str:
    """Section 4: joints and levels sweeps."""
    from benchmarks.scaling import __doc__ as method

    def table(points: list[ScalingPoint], xname: str) -> str:
        rows = [
            [
                str(p.x),
                p.label,
                fmt_us(p.ours.median),
                fmt_us(p.ours.p99),
                fmt_us(p.peer.median),
                fmt_us(p.peer.p99),
                fmt_ratio(ratio(p.peer.median, p.ours.median)),
                fmt_ratio(ratio(p.peer.p99, p.ours.p99)),
            ]
            for p in points
        ]
        return markdown_table(
            [
                xname,
                "",
                "taskctl median µs",
                "taskctl p99 µs",
                "Pink+daqp median µs",
                "Pink+daqp p99 µs",
                "median ratio (Pink/ours)",
                "p99 ratio",
            ],
            rows,
        )

    text = " ".join((method or "").split("\n\n", 1)[-1].split())
    out = ["## 4. Scaling", "", text, ""]
    if res.joints:
        out += [f"![joints]({fig_joints})", "", table(res.joints, "joints"), ""]
    if res.levels:
        out += [f"![levels]({fig_levels})", "", table(res.levels, "levels"), ""]
    return "\n".join(out)


def doc_markdown(doc: str) -> str:
    """A module docstring minus its summary line, as markdown (lists of "- " items kept)."""
    out = []
    for para in doc.split("\n\n")[1:]:
        items = re.split(r"\n(?=- )", para.strip())
        out.append("\n".join(" ".join(item.split()) for item in items))
    return "\n\n".join(out)


def serve_section(res: Results, figure: str) -> str:
    """Section 5: the service at 1 kHz."""
    from benchmarks.serve import __doc__ as method

    sv = res.serve
    out = ["## 5. Serve at 1 kHz over Zenoh", ""]
    if sv is None:
        return "\n".join([*out, "not measured: section not run", ""])
    if not sv.measured:
        return "\n".join([*out, f"not measured: {sv.reason}", ""])
    text = doc_markdown(method or "")
    rows: list[list[str]] = []

    def add(label: str, s: Summary | None) -> None:
        if s is not None:
            rows.append(
                [label, str(s.n), fmt_us(s.median), fmt_us(s.p90), fmt_us(s.p99), fmt_us(s.max)]
            )

    late = sv.serve_lateness
    if late.get("p99") is not None:
        rows.append(
            [
                "tick lateness: tick start − deadline (serve's status, whole run)",
                str(sv.serve_ticks),
                fmt_us(float(late["p50"] or math.nan)),
                "",
                fmt_us(float(late["p99"] or math.nan)),
                fmt_us(float(late["max"] or math.nan)),
            ]
        )
    add("command inter-arrival at the client", sv.inter_arrival)
    add("goal put → first command computed with it (goal epoch) received", sv.goal_latency)
    add("goal put → serve accepted it (the command's epoch_stamp, wall clocks)", sv.goal_to_accept)
    add("goal put → that command's publish stamp (wall clocks)", sv.goal_to_publish)
    rate = np.median(sv.status_rate_hz) if sv.status_rate_hz else math.nan
    out += [
        text,
        "",
        f"Robot {sv.robot}; {sv.duration_s:.1f} s of goals (one every 100 ms), recording on "
        f"({sv.recording}). Commands received: {sv.commands} over {sv.ticks} ticks (sequence "
        f"gaps: {sv.seq_gaps}); achieved rate from the stamps {sv.achieved_rate_hz:.0f} Hz, "
        f"status rate_hz median {rate:.0f} Hz (target 1000 Hz). Overruns (serve's count): "
        f"{sv.serve_overruns} of {sv.serve_ticks} ticks. SCHED_FIFO priority "
        f"{sv.realtime_priority or 'off'}. Goals sent {sv.goals_sent} (refused by serve: "
        f"{sv.goals_refused}), in a command (goal epoch) {sv.goals_matched}; the local replay "
        f"agrees that command reflects its goal in {sv.replay_agrees}. Exit codes: "
        f"{sv.exit_codes}. No peer: Pink has "
        "no service to compare with.",
        "",
        f"![serve]({figure})",
        "",
        markdown_table(["", "n", "median µs", "p90 µs", "p99 µs", "max µs"], rows),
        "",
    ]
    return "\n".join(out)
