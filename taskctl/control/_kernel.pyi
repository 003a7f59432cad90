"""Type stub of the C extension taskctl.control._kernel (source: taskctl/control/_kernel.c)."""

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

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

def collision_rows(
    witness: FloatArray,
    J: FloatArray,
    masks: FloatArray,
    found: Sequence[int],
    distances: Sequence[float],
    aim: float,
    slope: float,
    dt: float,
    C: FloatArray,
    lower: FloatArray,
) -> None:
    """C[i]: ḋ's row of pair found[i] from its witness (n, p1, p2); lower[i]: its bound."""
