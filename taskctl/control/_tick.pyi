"""Type stub of the C extension taskctl.control._tick (source: taskctl/control/_tick.c)."""

from typing import overload

import numpy as np
from numpy.typing import NDArray

from taskctl.control.tick_result import TickResult

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Settled = tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, BoolArray,
    float, float, float,
]  # fmt: skip

def run(
    plan: FloatArray,
    q: FloatArray,
    dt: float,
    moving: bool,
    orientation: bool,
    scene: FloatArray = ...,
    nearest: FloatArray = ...,
) -> Settled | None:
    """`step` with its own arrays: None where step does not return 0, else its outputs.

    (q̇, q_next, η, ρ, q_rest − q, the 4×4 pose, active: views of one new array; ‖η‖, ‖ρ‖,
    ηᵀJ_v q̇).
    """

def result(
    plan: FloatArray,
    q: FloatArray,
    dt: float,
    moving: bool,
    orientation: bool,
    kinds: tuple[type, str, str | None, str | None, FloatArray],
    watch: FloatArray,
    position_tolerance: float,
    orientation_tolerance: float,
    recovery: FloatArray | None = ...,
    previous: FloatArray | None = ...,
    solver: tuple[FloatArray, object, tuple[object, object]] | None = ...,
) -> TickResult | None:
    """`run` (or `solved`), then FusedTick.settle's bookkeeping: its TickResult (kinds[0]).

    None where `run` returns None, and for a q that is not a 1-D C-contiguous float64
    ndarray of exactly n entries (nothing is updated then).

    kinds: the result's type, the distance, alignment and posture tasks' names (the task
    errors' keys) and the array q is copied into; watch: UnreachableWatch.state, updated;
    the tolerances [m], [rad]; recovery: StallRecovery.watch while it is quiet for the goal,
    updated as its target would; previous: the acceleration limit's previous q̇, copied into
    the plan first and replaced by the tick's q̇ (AccelerationLimit.remember); solver: (work,
    SOLVE_LEVELS, models), the tick through `solved` instead of `run`.
    """

@overload
def step(
    plan: FloatArray,
    q: FloatArray,
    dt: float,
    moving: bool,
    orientation: bool,
    out: FloatArray,
    active: NDArray[np.bool_],
) -> int:
    """One fused tick at q into out and active: 0 done, 1 not settled (run the general tick)."""

@overload
def step(
    plan: FloatArray,
    q: FloatArray,
    dt: float,
    moving: bool,
    orientation: bool,
    out: FloatArray,
    active: NDArray[np.bool_],
    scene: FloatArray,
    nearest: FloatArray,
) -> int:
    """The same, first measuring the scene's pairs; 2 when the closest is within d_i.

    nearest: (the closest pair's index, its signed distance [m]); on 2 nothing else is done.
    """

def distances(plan: FloatArray, scene: FloatArray, q: FloatArray, out: FloatArray) -> int:
    """Every scene pair's signed distance [m] at q into out; the closest pair (-1: no pairs)."""

def kinematics(plan: FloatArray, q: FloatArray, pose: FloatArray, jacobian: FloatArray) -> None:
    """The plan's frame: its 4×4 world pose and 6×n LOCAL_WORLD_ALIGNED Jacobian (row-major)."""

def log3(R: FloatArray, out: FloatArray) -> None:
    """The rotation vector [rad] of R (9 floats, row-major) into out (3,)."""

def layout(n: int) -> dict[str, int]:
    """The plan's array offsets for n joints, and its size."""

def levels(
    plan: FloatArray,
    q: FloatArray,
    dt: float,
    moving: bool,
    orientation: bool,
    work: FloatArray,
    scene: FloatArray = ...,
    nearest: FloatArray = ...,
) -> int:
    """The tick up to the hierarchy into work: 0 done, 1 not settled, 2 a near pair."""

def finish(
    plan: FloatArray, q: FloatArray, dt: float, work: FloatArray, qdot: FloatArray
) -> Settled | None:
    """The tick after the hierarchy for qdot (clipped into the box): `run`'s tuple; None: nan."""

def solved(
    plan: FloatArray,
    q: FloatArray,
    dt: float,
    moving: bool,
    orientation: bool,
    work: FloatArray,
    solve: object,
    models: tuple[object, object],
    scene: FloatArray = ...,
    nearest: FloatArray = ...,
) -> Settled | None:
    """levels, a C solver (a SOLVE_LEVELS capsule) on models[aligned], finish: `run`'s tuple.

    None where the tick is not settled: levels' code is not 0, or the solver failed.
    """

def work_layout(n: int) -> dict[str, int]:
    """The work array's offsets for n joints (out, Jv, J, v, lower, upper), and its size."""
