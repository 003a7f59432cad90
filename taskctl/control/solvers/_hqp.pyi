"""Type stub of the C extension taskctl.control.solvers._hqp (source: _hqp.c beside it)."""

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

def solve(
    levels: tuple[Any, ...],
    lower: FloatArray,
    upper: FloatArray,
    dq: FloatArray,
    info: FloatArray,
    residuals: FloatArray,
    rho: float,
    rtol: float,
    kkt_rtol: float,
    active_rtol: float,
) -> int:
    """The strict hierarchy over the box into dq, certified: 0 certified, 1 not, 2-5 declined."""

def certify(
    levels: tuple[Any, ...],
    lower: FloatArray,
    upper: FloatArray,
    x: FloatArray,
    info: FloatArray,
    rtol: float,
    kkt_rtol: float,
    active_rtol: float,
) -> int:
    """The certificate of solve for a given x: 0 certified, 1 not, 2-5 as solve."""
