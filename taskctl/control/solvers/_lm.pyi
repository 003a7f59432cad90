"""Type stub of the C extension taskctl.control.solvers._lm (source: _lm.c beside it)."""

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

def lm_closed(
    J: FloatArray,
    v: FloatArray,
    lam: float,
    prior: FloatArray | None,
    A: FloatArray,
    b: FloatArray,
    hold: FloatArray | None,
    hold_at: FloatArray | None,
    lower: FloatArray,
    upper: FloatArray,
    C: FloatArray | None,
    c_lower: FloatArray | None,
    c_upper: FloatArray | None,
    out: FloatArray,
) -> bool:
    """The constrained LM step argmin ‖J q̇ − v‖² + λ‖q̇ − p‖² + (q̇ − x₀)ᵀQ(q̇ − x₀) s.t. A q̇ = b.

    Q = hold (n, n), x₀ = hold_at (n,): the soft hold of the damped levels above (both None:
    none); solved in closed form.

    True with the step in `out` when it meets the box and rows (then it is also the optimum
    of the constrained problem); False where the closed form does not settle it (see _lm.c).
    The prior p is first scaled so that ‖J p‖ <= ‖v‖ (assemble.py `_bounded_prior`).
    """

def damp_closed(
    levels: Sequence[tuple[Any, ...]],
    lambdas: Sequence[float],
    release: float,
    cap: float,
    lower: FloatArray,
    upper: FloatArray,
    C: FloatArray | None,
    c_lower: FloatArray | None,
    c_upper: FloatArray | None,
    vout: FloatArray,
) -> bool:
    """assemble.damp_levels in C where every damped level's step settles (see _lm.c).

    True with the new targets J q̇_K (v itself for λ <= 0) in vout, every level's rows in
    order; False where a step does not settle (the caller then does every level).
    """
