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
    lower: FloatArray,
    upper: FloatArray,
    C: FloatArray | None,
    c_lower: FloatArray | None,
    c_upper: FloatArray | None,
    out: FloatArray,
) -> bool:
    """The constrained LM step argmin ‖J q̇ − v‖² + λ‖q̇ − p‖² s.t. A q̇ = b in closed form.

    True with the step in `out` when it meets the box and rows (then it is also the optimum
    of the constrained problem); False where the closed form does not settle it (see _lm.c).
    The prior p is first scaled so that ‖J p‖ <= ‖v‖ (assemble.py `_bounded_prior`).
    """

def damp_closed(
    levels: Sequence[tuple[Any, ...]],
    lambdas: Sequence[float],
    lower: FloatArray,
    upper: FloatArray,
    C: FloatArray | None,
    c_lower: FloatArray | None,
    c_upper: FloatArray | None,
    vout: FloatArray,
) -> int:
    """How many leading levels of assemble.damp_levels the C step settles (see _lm.c).

    Their new targets J q̇ (v itself for λ <= 0) are written to vout, every level's rows in
    order.
    """
