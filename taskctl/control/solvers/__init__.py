"""The solver seam: StackProblem → Backend.solve → StackSolution (see problem.py).

Strict-priority backends (`--qp`, QP_BACKENDS): kernel (the default: a certified C fast path
for a box and equality levels, daqp for the rest; 7-10x faster than daqp's solve on the arms,
measured), daqp (the reference: the whole hierarchy in one call) and osqp (one workspace per
level). Each certifies its own OPTIMAL answers
(certificate.py: a KKT certificate per level with scaled tolerances) and reports FAILED
when it cannot, so that two answers to one problem agree on every level's residual or one
of them says it failed. The soft `weighted` and the seed's `pinv` solvers sit on the same
seam (not certified: they do not solve the strict hierarchy).
"""

from __future__ import annotations

from typing import Any

from taskctl.control.solvers.blas import limit_blas_once
from taskctl.control.solvers.daqp_backend import DaqpBackend
from taskctl.control.solvers.kernel_backend import KernelBackend
from taskctl.control.solvers.osqp_backend import OsqpBackend
from taskctl.control.solvers.problem import (
    REGULARIZATION,
    RESIDUAL_RTOL,
    Backend,
    LevelProblem,
    StackProblem,
    StackSolution,
    Status,
    residuals_of,
)
from taskctl.errors import SolverError

SOLVERS: tuple[str, ...] = ("hqp", "weighted", "pinv")
"""Solver names: hqp (strict priorities, on a QP backend), weighted (soft), pinv (seed's J#)."""
QP_BACKENDS: tuple[str, ...] = ("kernel", "daqp", "osqp")
"""The strict-priority backends, selected by `--qp` (default first)."""
DEFAULT_QP = "kernel"

__all__ = [
    "DEFAULT_QP",
    "QP_BACKENDS",
    "REGULARIZATION",
    "RESIDUAL_RTOL",
    "SOLVERS",
    "Backend",
    "DaqpBackend",
    "KernelBackend",
    "LevelProblem",
    "OsqpBackend",
    "StackProblem",
    "StackSolution",
    "Status",
    "make_backend",
    "make_solver",
    "residuals_of",
]


def make_backend(name: str = DEFAULT_QP, **options: Any) -> Backend:
    """A strict-priority backend by name: "daqp" | "osqp" | "kernel"."""
    if name == "daqp":
        return DaqpBackend(**options)
    if name == "kernel":
        return KernelBackend(**options)
    if name == "osqp":
        return OsqpBackend(**options)
    raise SolverError(f"unknown QP backend {name!r}; backends: {', '.join(QP_BACKENDS)}")


def make_solver(
    name: str = "hqp",
    *,
    qp: str = DEFAULT_QP,
    damping: float = 1e-6,
    certify: bool = True,
    **options: Any,
) -> Backend:
    """A solver by name: "hqp" (on the QP backend `qp`) | "weighted" | "pinv".

    damping: the ‖q̇‖² weight of weighted; certify: whether hqp's backend certifies its
    answers (the others are not certified); options go to the solver's constructor.
    """
    limit_blas_once()
    if name == "hqp":
        return make_backend(qp, certify=certify, **options)
    if name == "weighted":
        from taskctl.control.solvers.weighted import WeightedSolver

        return WeightedSolver(damping=damping, **options)
    if name == "pinv":
        from taskctl.control.solvers.pinv import PinvSolver

        return PinvSolver(**options)
    raise SolverError(f"unknown solver {name!r}; solvers: {list(SOLVERS)}")


def check_solver_choice(solver: str, qp: str, qp_solver: str | None) -> None:
    """Raise SolverError (one line): an unknown solver or QP backend, a misplaced qp_solver.

    qp_solver (any qpsolvers backend) applies to the "weighted" solver only.
    """
    if solver not in SOLVERS:
        raise SolverError(f"unknown solver {solver!r}; solvers: {list(SOLVERS)}")
    if qp not in QP_BACKENDS:
        raise SolverError(f"unknown QP backend {qp!r}; backends: {', '.join(QP_BACKENDS)}")
    if qp_solver is not None and solver != "weighted":
        raise SolverError(
            f"qp_solver {qp_solver!r} applies to the 'weighted' solver only, not {solver!r}"
        )
