"""The report's PNG figures (matplotlib, headless)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.report_results import (
    OURS,
    PEER_FAST,
    TARGET_GOAL_MEDIAN_US,
    TARGET_GOAL_P99_US,
    TARGET_MEDIAN_US,
    TARGET_P99_US,
    Results,
    find_timing,
    robots_in,
)
from benchmarks.scaling import ScalingPoint
from benchmarks.serve import ServeResult
from benchmarks.stats import (
    fmt_ratio,
    fmt_us,
    ratio,
)


def pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_steps(res: Results, path: Path) -> None:
    """Median and p99 per method and robot (log scale), ratios to Pink + daqp in the labels."""
    plt = pyplot()
    robots = robots_in(res.steps)
    if not robots:
        return
    fig, axes = plt.subplots(1, len(robots), figsize=(5.2 * len(robots), 4.2), squeeze=False)
    for ax, robot in zip(axes[0], robots, strict=True):
        ms = [m for m in res.steps if m.robot == robot]
        fast = find_timing(res.steps, robot, PEER_FAST)
        y = np.arange(len(ms))
        med = [m.summary.median for m in ms]
        p99 = [m.summary.p99 for m in ms]
        ax.barh(y + 0.2, med, height=0.4, label="median", color="tab:blue")
        ax.barh(y - 0.2, p99, height=0.4, label="p99", color="tab:orange")
        labels = []
        for m in ms:
            r = ratio(fast.summary.median, m.summary.median) if fast else math.nan
            labels.append(f"{m.method}\n(Pink+daqp/this {fmt_ratio(r)})")
        ax.set_yticks(y, labels, fontsize=7)
        ax.set_xscale("log")
        ax.axvline(TARGET_MEDIAN_US, color="tab:blue", ls=":", lw=1)
        ax.axvline(TARGET_P99_US, color="tab:orange", ls=":", lw=1)
        ax.set_xlabel("step time [µs] (dotted: targets 40 / 150 µs)")
        ax.set_title(robot)
        ax.invert_yaxis()
    axes[0][0].legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_breakdown(res: Results, path: Path) -> None:
    """Mean cost per tick of each part."""
    plt = pyplot()
    bs = res.breakdowns
    if not bs:
        return
    fig, axes = plt.subplots(1, len(bs), figsize=(6.5 * len(bs), 4.0), squeeze=False)
    for ax, b in zip(axes[0], bs, strict=True):
        parts = [p for p in b.parts if not p.name.startswith("  ") and p.name != "solver total"]
        parts = [p for p in parts if not p.name.startswith("publish")]
        y = np.arange(len(parts))
        ax.barh(y, [p.per_tick_mean for p in parts], color="tab:blue", label="mean per tick")
        ax.barh(
            y,
            [p.when_run.p99 * p.ran for p in parts],
            color="none",
            edgecolor="tab:red",
            label="p99 when run × share of ticks",
        )
        ax.set_yticks(y, [p.name[:48] for p in parts], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel("µs per tick")
        ax.set_title(
            f"{b.robot}: tick median {fmt_us(b.plain_tick.median)} µs, p99 "
            f"{fmt_us(b.plain_tick.p99)} µs (no peer breakdown)",
            fontsize=9,
        )
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_convergence(res: Results, path: Path) -> None:
    """Rate and steps (median, p90) per arm, ours against Pink."""
    plt = pyplot()
    arms: list[str] = []
    for c in res.convergence:
        if c.arm not in arms:
            arms.append(c.arm)
    if not arms:
        return
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    x = np.arange(len(arms))
    for off, method, color in ((-0.2, OURS, "tab:blue"), (0.2, PEER_FAST, "tab:gray")):
        cs = [next(c for c in res.convergence if c.arm == a and c.method == method) for a in arms]
        a1.bar(x + off, [100 * c.rate for c in cs], width=0.4, label=method, color=color)
        a2.bar(
            x + off, [c.steps_median for c in cs], width=0.4, color=color, label=f"{method} median"
        )
        a2.errorbar(
            x + off,
            [c.steps_median for c in cs],
            yerr=[[0] * len(cs), [c.steps_p90 - c.steps_median for c in cs]],
            fmt="none",
            color="black",
            capsize=3,
        )
    a1.axhline(99, color="tab:red", ls=":", lw=1)
    a1.set_xticks(x, arms)
    a1.set_ylabel("converged [%] (dotted: 99% target)")
    a1.set_ylim(0, 105)
    a1.legend(fontsize=8, loc="lower right")
    a2.set_xticks(x, arms)
    a2.set_ylabel("steps to converge (bar: median, whisker: p90)")
    a2.legend(fontsize=8)
    fig.suptitle(f"{res.n_goals} random reachable full-pose goals per arm, dt 0.01 s", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_scaling(points: list[ScalingPoint], path: Path, *, xlabel: str, log: bool) -> None:
    """Median (solid) and p99 (dashed) of ours and Pink, and the ratio below."""
    plt = pyplot()
    if not points:
        return
    fig, (ax, axr) = plt.subplots(
        2, 1, figsize=(6.4, 5.6), sharex=True, gridspec_kw={"height_ratios": [3, 1.3]}
    )
    x = [p.x for p in points]
    ax.plot(x, [p.ours.median for p in points], "o-", color="tab:blue", label="taskctl median")
    ax.plot(x, [p.ours.p99 for p in points], "o--", color="tab:blue", label="taskctl p99")
    ax.plot(x, [p.peer.median for p in points], "s-", color="tab:gray", label="Pink+daqp median")
    ax.plot(x, [p.peer.p99 for p in points], "s--", color="tab:gray", label="Pink+daqp p99")
    ax.set_ylabel("step time [µs]")
    ax.set_yscale("log")
    if log:
        ax.set_xscale("log")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    axr.plot(x, [ratio(p.peer.median, p.ours.median) for p in points], "o-", label="median")
    axr.plot(x, [ratio(p.peer.p99, p.ours.p99) for p in points], "o--", label="p99")
    axr.axhline(1.0, color="black", lw=0.8)
    axr.set_ylabel("Pink / taskctl")
    axr.set_xlabel(xlabel)
    axr.legend(fontsize=7)
    axr.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_serve(sv: ServeResult | None, path: Path) -> None:
    """Histograms of tick lateness and goal latency."""
    plt = pyplot()
    if sv is None or not sv.measured or sv.inter_arrival_samples_us is None:
        return
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    gaps = sv.inter_arrival_samples_us
    a1.hist(gaps, bins=80, color="tab:blue", log=True)
    if sv.inter_arrival is not None:
        ia = sv.inter_arrival
        a1.axvline(ia.median, color="black", label=f"median {fmt_us(ia.median)}")
        a1.axvline(ia.p99, color="tab:red", label=f"p99 {fmt_us(ia.p99)}")
    late = sv.serve_lateness
    if late.get("p99") is not None:
        a1.plot([], [], " ", label=f"serve's tick lateness p99 {fmt_us(float(late['p99'] or 0))}")
    a1.set_xlabel("command inter-arrival at the client [µs]")
    a1.legend(fontsize=7)
    a1.set_title("command stream (no peer)", fontsize=9)
    lat = sv.latency_samples_us
    if lat is not None and lat.size:
        a2.hist(lat, bins=40, color="tab:green")
        if sv.goal_latency is not None:
            a2.axvline(
                sv.goal_latency.median,
                color="black",
                label=f"median {fmt_us(sv.goal_latency.median)}",
            )
            a2.axvline(
                sv.goal_latency.p99, color="tab:red", label=f"p99 {fmt_us(sv.goal_latency.p99)}"
            )
        a2.axvline(TARGET_GOAL_MEDIAN_US, color="black", ls=":", label="target median 1000")
        a2.axvline(TARGET_GOAL_P99_US, color="tab:red", ls=":", label="target p99 2500")
        a2.legend(fontsize=7)
    a2.set_xlabel("goal put → first command computed with it [µs]")
    a2.set_title("goal latency (no peer)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
