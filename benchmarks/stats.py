"""Percentiles and formatting shared by every benchmark section (times in µs)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Summary:
    """Distribution of n samples [µs]: median, p90, p99, mean and max."""

    n: int
    median: float
    p90: float
    p99: float
    mean: float
    max: float

    def as_dict(self) -> dict[str, float]:
        """The fields as a plain dict (for the JSON dump)."""
        return {
            "n": float(self.n),
            "median": self.median,
            "p90": self.p90,
            "p99": self.p99,
            "mean": self.mean,
            "max": self.max,
        }


NAN_SUMMARY = Summary(0, math.nan, math.nan, math.nan, math.nan, math.nan)


def summarize(samples_us: Sequence[float] | FloatArray) -> Summary:
    """Summary of samples in µs (NaN fields for an empty sequence)."""
    x = np.asarray(samples_us, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return NAN_SUMMARY
    p50, p90, p99 = np.percentile(x, [50.0, 90.0, 99.0])
    return Summary(
        n=int(x.size),
        median=float(p50),
        p90=float(p90),
        p99=float(p99),
        mean=float(np.mean(x)),
        max=float(np.max(x)),
    )


def ns_to_us(samples_ns: Sequence[int] | NDArray[np.int64]) -> FloatArray:
    """perf_counter_ns differences to µs."""
    out: FloatArray = np.asarray(samples_ns, dtype=float) / 1e3
    return out


def ratio(peer: float, ours: float) -> float:
    """Return peer / ours: how many times faster we are (> 1 is faster); NaN when undefined."""
    if not (math.isfinite(peer) and math.isfinite(ours)) or ours <= 0.0:
        return math.nan
    return peer / ours


def fmt_us(value: float) -> str:
    """A time in µs with 3 significant digits ("n/a" for NaN)."""
    if not math.isfinite(value):
        return "n/a"
    if value >= 1000.0:
        return f"{value:,.0f}"
    if value >= 100.0:
        return f"{value:.0f}"
    if value >= 10.0:
        return f"{value:.1f}"
    return f"{value:.2f}"


def fmt_ratio(value: float) -> str:
    """A ratio like 2.7x ("n/a" for NaN)."""
    if not math.isfinite(value):
        return "n/a"
    return f"{value:.2f}x" if value < 10.0 else f"{value:.1f}x"


def fmt_pct(value: float) -> str:
    """A fraction in [0, 1] as a percentage."""
    if not math.isfinite(value):
        return "n/a"
    return f"{100.0 * value:.1f}%"


def verdict(ok: bool | None) -> str:
    """PASS / FAIL / n/a for a target check."""
    if ok is None:
        return "n/a"
    return "PASS" if ok else "**FAIL**"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)
