"""One BLAS thread: the solvers' matrices are tiny (n <= ~50)."""

from __future__ import annotations

import ctypes

_limited = False


def limit_blas_threads(threads: int = 1) -> list[str]:
    """Cap the threads of every OpenBLAS loaded in this process (numpy's and scipy's).

    A multi-threaded OpenBLAS wakes its thread pool for some LAPACK calls (getrf, trsm),
    which costs milliseconds on a busy 2-core machine and gains nothing at these sizes.
    Returns the libraries changed (what threadpoolctl does, without the dependency; Linux
    only, a no-op elsewhere).
    """
    global _limited
    _limited = True
    changed: list[str] = []
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower() and "/" in line}
    except OSError:
        return changed
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for symbol in (
            "openblas_set_num_threads",
            "openblas_set_num_threads64_",
            "scipy_openblas_set_num_threads",
            "scipy_openblas_set_num_threads64_",
        ):
            fn = getattr(lib, symbol, None)
            if fn is not None:
                fn(ctypes.c_int(threads))
                changed.append(path)
                break
    return changed


def limit_blas_once() -> None:
    """limit_blas_threads(1) the first time it is called."""
    if not _limited:
        limit_blas_threads(1)
