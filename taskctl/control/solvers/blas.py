"""One BLAS thread: the solvers' matrices are tiny (n <= ~50)."""

from __future__ import annotations

from typing import Any

from threadpoolctl import threadpool_info, threadpool_limits

_limiter: Any = None
"""The threadpoolctl limiter in force (kept so the limit is not garbage-collected)."""


def limit_blas_threads(threads: int = 1) -> list[str]:
    """Cap the threads of every BLAS in this process (numpy's and scipy's) with threadpoolctl.

    A multi-threaded OpenBLAS wakes its thread pool for some LAPACK calls (getrf, trsm),
    which costs milliseconds on a busy 2-core machine and gains nothing at these sizes.
    Returns the paths of the BLAS libraries now limited.
    """
    global _limiter
    _limiter = threadpool_limits(limits=threads, user_api="blas")
    return sorted(
        str(info["filepath"]) for info in threadpool_info() if info["user_api"] == "blas"
    )


def limit_blas_once() -> None:
    """limit_blas_threads(1) the first time it is called."""
    if _limiter is None:
        limit_blas_threads(1)
