"""Type stub of the C extension taskctl.control.solvers._daqp (source: _daqp.c beside it)."""

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intc]

class Model:
    """One daqp workspace over caller-owned, kept arrays.

    The problem: min ½‖x‖² over bl <= [x; A x] <= bu in the levels `breaks` (daqp's
    break_points).
    """

    def __init__(
        self,
        A: FloatArray,
        bu: FloatArray,
        bl: FloatArray,
        sense: IntArray,
        breaks: IntArray,
        primal_tol: float,
        iter_limit: int,
    ) -> None: ...
    def solve(self, x: FloatArray, lam: FloatArray | None = None) -> int:
        """Set up (first time, or after `reset`) or update A, bu, bl; solve into x, lam."""

    def bind(
        self,
        upper: FloatArray,
        lower: FloatArray,
        levels: Sequence[tuple[FloatArray, FloatArray, bool]],
        rows: tuple[FloatArray, FloatArray, FloatArray] | None = None,
    ) -> None:
        """What `solve_levels` reads (kept): the box, the levels, the p hard rows."""

    def solve_levels(self, x: FloatArray) -> int:
        """The bound box, hard rows and levels into A, bu, bl (rows equalised), then solve."""

    def reset(self) -> None:
        """The next solve sets daqp up afresh."""

SOLVE_LEVELS: object
"""A capsule of `Model.solve_levels` for C callers (_tick.solved; see _daqp_api.h)."""
