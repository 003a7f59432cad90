"""Type stub of the C extension taskctl.control.solvers._fast (source: _fast.c beside it)."""

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

def all_finite(*arrays: FloatArray | None) -> bool:
    """Every entry of every array is finite (None arguments are skipped)."""

def ordered(*pairs: FloatArray | None) -> bool:
    """Arguments taken as (lower, upper) pairs: no nan, lower <= upper entrywise in each."""

def residual(J: FloatArray, v: FloatArray, x: FloatArray) -> float:
    """‖J x − v‖₂."""

def violation(
    lower: FloatArray,
    upper: FloatArray,
    x: FloatArray,
    C: FloatArray = ...,
    c_lower: FloatArray = ...,
    c_upper: FloatArray = ...,
) -> float:
    """Largest relative violation of lower <= x <= upper (and c_lower <= C x <= c_upper)."""

def equalize_rows(J: FloatArray, v: FloatArray, TJ: FloatArray, Tv: FloatArray) -> bool:
    """Write T J into TJ and T v into Tv (T orthogonal, rows of T J of equal norm)."""

def null_space(E: FloatArray, out: FloatArray) -> int:
    """An orthonormal basis of {y : E y = 0} (E: k × n) into out[:, :d] (out: (n, n)); d."""

def osqp_level(
    J: FloatArray,
    v: FloatArray,
    Z: FloatArray,
    x: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    rho: float,
    s2: float,
    first: bool,
    Px: FloatArray,
    q: FloatArray,
    Ax: FloatArray,
    l: FloatArray,
    u: FloatArray,
) -> None:
    """One osqp level's P (upper triangle, CSC order), q, A (column-major), l, u, no rows."""
