"""TickResult: what one controller tick computed.

The contract that serve, the recorder and `taskctl run` read.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class TickResult(NamedTuple):
    """What one controller tick computed, at the state it was given.

    qdot: joint velocities [rad/s or m/s]; q_next: q + qdot·dt, inside the limits.
    position_error: ‖p_goal − p_ee‖ [m] before the step (nan without a goal).
    orientation_error: rotation angle from ee to goal [rad] before the step; None when no
    alignment task is active (no alignment task, or a goal without orientation).
    task_errors: each task's error vector by task name (distance: η [m], alignment: ρ [rad],
    posture: q_rest − q). active_limits: per joint, True where a limit constraint is active.
    end_effector: 4×4 world pose of the end effector at q. solve_time_us: the solver's wall
    time for this tick [µs]. found: False when a solver failed and the tick holds (qdot = 0).
    unreachable: the goal is not met and the arm has come to rest as near it as it gets
    (position_error is then the remaining distance [m]; see Controller).
    """

    qdot: FloatArray
    q_next: FloatArray
    position_error: float
    orientation_error: float | None
    converged: bool
    task_errors: dict[str, FloatArray]
    active_limits: NDArray[np.bool_]
    end_effector: FloatArray
    solve_time_us: float
    found: bool = True
    message: str = ""
    unreachable: bool = False
