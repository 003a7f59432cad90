"""Type stub of the C extension taskctl.control._kernel (source: taskctl/_kernel.c)."""

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

def solve_stack(
    levels: Sequence[tuple[Any, ...]],
    lower: FloatArray,
    upper: FloatArray,
    damping: float,
    out: FloatArray,
    C: FloatArray | None = None,
    c_lower: FloatArray | None = None,
    c_upper: FloatArray | None = None,
    level_ns: FloatArray | None = None,
) -> int:
    """Strict-priority stack solved into out (n,); leading levels with nothing active, or -1.

    level_ns (one float64 per level): each level's time [ns], for profiling.
    """

def velocity_box(
    q: FloatArray,
    k: float,
    k_lower: FloatArray,
    k_upper: FloatArray,
    v_min: FloatArray,
    v_max: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
) -> bool:
    """Lower = max(k_lower − k·q, v_min), upper = min(k_upper − k·q, v_max); False if empty."""

def integrate(
    q: FloatArray,
    dq: FloatArray,
    dt: float,
    q_min: FloatArray,
    q_max: FloatArray,
    near_min: FloatArray,
    near_max: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    q_next: FloatArray,
    active: NDArray[np.bool_],
) -> None:
    """q_next = clip(q + dq·dt); active = inside a limit's margin or q̇ at the box."""
