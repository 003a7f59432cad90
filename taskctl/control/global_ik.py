"""Global inverse kinematics: multi-start Levenberg-Marquardt on Pinocchio.

A purely local controller stalls at joint limits and local minima (the goal needs the other
elbow or wrist branch). `solve_ik` searches the joint box from several starts for a q whose
end-effector pose is the goal; the Controller then moves to it in joint space (its recovery).
Poses are in the world (base) frame, errors as the tasks define them: η = p_goal − p [m] and
ρ = log(R_goal·Rᵀ) [rad], both in world axes.
"""

from __future__ import annotations

import math
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.model.robot_model import RobotModel, joint_window

FloatArray = NDArray[np.float64]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
BEST, SINCE_BEST, PROGRESS, STALL_TIME, TRIED, ASK = range(6)
"""The entries of StallRecovery.watch."""
_NOT_QUIET = object()


@dataclass(frozen=True)
class IkSettings:
    """Search settings for `solve_ik`.

    starts: the seed, the robot's rest q, then uniform random in the box; iterations per start;
    success tolerances [m, rad]; how many solutions to compare (the nearest the seed wins).
    """

    starts: int = 48
    iterations: int = 80
    position_tolerance: float = 1e-6
    orientation_tolerance: float = 1e-5
    solutions: int = 4
    seed: int = 0


@dataclass(frozen=True)
class IkSolution:
    """A joint configuration q [rad or m] inside the joint box, with its residual errors."""

    q: FloatArray
    position_error: float
    orientation_error: float
    starts_tried: int


def pose_error(
    robot: RobotModel,
    data: pin.Data,
    q: FloatArray,
    position: FloatArray,
    rotation: FloatArray | None,
) -> tuple[FloatArray, FloatArray]:
    """Task error e = [η; ρ] (η alone without rotation) and its Jacobian J (6×n or 3×n).

    ė = −J·q̇ with J the LOCAL_WORLD_ALIGNED end-effector Jacobian.
    """
    fid = robot.end_effector_id
    J = pin.computeFrameJacobian(robot.model, data, q, fid, _LWA)
    M = pin.updateFramePlacement(robot.model, data, fid)
    eta = position - M.translation
    if rotation is None:
        return eta, J[:3]
    rho = pin.log3(rotation @ M.rotation.T)
    return np.concatenate([eta, rho]), J


def _descend(
    robot: RobotModel,
    data: pin.Data,
    q0: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    position: FloatArray,
    rotation: FloatArray | None,
    settings: IkSettings,
) -> tuple[FloatArray, float, float]:
    """Box-projected Levenberg-Marquardt (damping λ = ‖e‖² + 1e-6) from q0; (q, ‖η‖, ‖ρ‖)."""
    q = np.clip(q0, lo, hi)
    n = robot.nq
    eye = np.eye(n)
    e, J = pose_error(robot, data, q, position, rotation)
    for _ in range(settings.iterations):
        pe = float(np.linalg.norm(e[:3]))
        oe = float(np.linalg.norm(e[3:])) if rotation is not None else 0.0
        if pe < settings.position_tolerance and oe < settings.orientation_tolerance:
            break
        damping = float(e @ e) + 1e-6
        dq = np.linalg.solve(J.T @ J + damping * eye, J.T @ e)
        q = np.clip(q + dq, lo, hi)
        e, J = pose_error(robot, data, q, position, rotation)
    pe = float(np.linalg.norm(e[:3]))
    oe = float(np.linalg.norm(e[3:])) if rotation is not None else 0.0
    return q, pe, oe


def solve_ik(
    robot: RobotModel,
    position: FloatArray,
    rotation: FloatArray | None,
    seed_q: FloatArray,
    settings: IkSettings | None = None,
) -> IkSolution | None:
    """A q in the joint box whose end-effector pose is the goal, or None when no start converges.

    The box is the simulated robot's joint window (`joint_window`); the goal is position [m]
    and rotation (3×3, or None for position only) in the world frame. Deterministic.
    """
    s = settings or IkSettings()
    lo, hi = joint_window(robot)
    rng = np.random.default_rng(s.seed)
    data = robot.model.createData()
    position = np.asarray(position, dtype=float)
    seed = np.clip(np.asarray(seed_q, dtype=float), lo, hi)
    found: list[IkSolution] = []
    for k in range(s.starts):
        if k == 0:
            start = seed
        elif k == 1:
            start = robot.rest_q
        else:
            start = rng.uniform(lo, hi)
        q, pe, oe = _descend(robot, data, start, lo, hi, position, rotation, s)
        if pe < s.position_tolerance and oe < s.orientation_tolerance:
            found.append(
                IkSolution(q=q, position_error=pe, orientation_error=oe, starts_tried=k + 1)
            )
            if len(found) >= s.solutions:
                break
    if not found:
        return None
    return min(found, key=lambda sol: float(np.linalg.norm(sol.q - seed)))


def _same_goal(
    a: tuple[FloatArray, FloatArray | None], b: tuple[FloatArray, FloatArray | None]
) -> bool:
    if not np.array_equal(a[0], b[0]):
        return False
    if a[1] is None or b[1] is None:
        return a[1] is None and b[1] is None
    return bool(np.array_equal(a[1], b[1]))


class StallRecovery:
    """The Controller's way out of local minima, per goal.

    It watches the goal's error ε = ‖η‖ + 0.1 m/rad·‖ρ‖. When ε has not fallen by the fraction
    `progress` for `stall_time` seconds of ticks, it runs `solve_ik` once for that goal (seeded
    at the current q); if a solution exists, `target` returns it until the arm is within
    `arrival` [rad or m] of it (or converged), and the Controller tracks it in joint space — a
    straight line in the joint box, so every joint limit holds on the way — instead of the
    task stack. Then the
    task stack takes over again, at the goal pose. A new goal (a different position or
    orientation) starts afresh; re-sending the same goal does not.

    progress: by default a tenth of what the task's first-order law e(t) = e₀·exp(−gain·t)
    predicts over `stall_time` (gain [1/s] of the distance task; at least 1%): an arm
    crawling at 1%/s along a joint limit with gain 1 is stalled (panda: 26 s to trip at 1%).

    background: run the search on a worker thread (for a fixed-rate loop: the search takes
    milliseconds); the stack keeps ticking until the solution is there.
    """

    def __init__(
        self,
        robot: RobotModel,
        *,
        stall_time: float = 1.0,
        arrival: float = 1e-3,
        settings: IkSettings | None = None,
        background: bool = False,
        gain: float = 0.0,
    ) -> None:
        self.robot = robot
        progress = max(0.01, 0.1 * (1.0 - math.exp(-gain * stall_time)))
        self.watch = np.array([np.inf, 0.0, progress, float(stall_time), 0.0, 0.0])
        """The stall watch (BEST...ASK): the best ε, seconds since it, progress, stall_time,
        tried (1.0), and _tick.c's request to call `target` (1.0)."""
        self.quiet: object = _NOT_QUIET
        """The key of target's last call while it runs the stack, nothing pending or tracked:
        a caller holding that key may do target's bookkeeping on `watch` itself (_tick.c
        `recovery_update`) until target would try the search (then it asks, watch[ASK])."""
        self._executor = ThreadPoolExecutor(1, "global-ik") if background else None
        self._pending: Future[IkSolution | None] | None = None
        self.arrival = arrival
        self.settings = settings or IkSettings()
        self._goal: tuple[FloatArray, FloatArray | None] | None = None
        self._seen: tuple[object, object] = (None, None)
        """The position and rotation objects of the last call (same objects: same goal)."""
        self._target: FloatArray | None = None
        self.last_solution: IkSolution | None = None

    @property
    def progress(self) -> float:
        """The fraction by which ε must fall within stall_time (see the class)."""
        return float(self.watch[PROGRESS])

    @property
    def stall_time(self) -> float:
        """Seconds of ticks without progress before the search [s]."""
        return float(self.watch[STALL_TIME])

    @property
    def _best(self) -> float:
        return float(self.watch[BEST])

    @_best.setter
    def _best(self, value: float) -> None:
        self.watch[BEST] = value

    @property
    def _since_best(self) -> float:
        return float(self.watch[SINCE_BEST])

    @_since_best.setter
    def _since_best(self, value: float) -> None:
        self.watch[SINCE_BEST] = value

    @property
    def _tried(self) -> bool:
        return bool(self.watch[TRIED])

    @_tried.setter
    def _tried(self, value: bool) -> None:
        self.watch[TRIED] = float(value)

    @property
    def approaching(self) -> bool:
        """True while the arm is led to a global IK solution."""
        return self._target is not None

    def reset(self) -> None:
        """Forget the goal (next call starts afresh)."""
        self._goal = None
        self._seen = (None, None)
        self._target = None
        self._pending = None
        self.quiet = _NOT_QUIET

    def close(self) -> None:
        """Stop the worker thread (background mode); pending searches are dropped."""
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)

    def target(
        self,
        q: FloatArray,
        position: FloatArray,
        rotation: FloatArray | None,
        error: float,
        converged: bool,
        dt: float,
        key: object = None,
    ) -> FloatArray | None:
        """The joint configuration to move to this tick, or None to run the task stack.

        position and rotation are the goal: while they are the very objects of the last call
        they are taken as unchanged (pass new arrays for a new goal, never mutate them).
        key: the caller's identity of this goal (None: none), kept as `quiet` when it may.
        """
        target = self._target_for(q, position, rotation, error, converged, dt)
        quiet = key is not None and self._pending is None and self._target is None
        self.quiet = key if quiet else _NOT_QUIET
        self.watch[ASK] = 0.0
        return target

    def _target_for(
        self,
        q: FloatArray,
        position: FloatArray,
        rotation: FloatArray | None,
        error: float,
        converged: bool,
        dt: float,
    ) -> FloatArray | None:
        if position is not self._seen[0] or rotation is not self._seen[1]:
            # new array objects (the Controller passes the same ones until the goal changes):
            # compare values
            key = (
                np.asarray(position, dtype=float),
                None if rotation is None else np.asarray(rotation),
            )
            if self._goal is None or not _same_goal(self._goal, key):
                self._goal = (key[0].copy(), None if key[1] is None else key[1].copy())
                self._best, self._since_best, self._tried, self._target = np.inf, 0.0, False, None
                self.last_solution = None
                self._pending = None
            self._seen = (position, rotation)
        if converged:
            self._target = None
            return None
        if self._pending is not None:
            if not self._pending.done():
                return None
            return self._accept(self._pending.result())
        if self._target is not None:
            if float(np.max(np.abs(self._target - q))) < self.arrival:
                self._target = None
                self._best, self._since_best = error, 0.0
                return None
            return self._target
        if error < (1.0 - self.progress) * self._best:
            self._best, self._since_best = error, 0.0
            return None
        self._since_best += dt
        if self._since_best < self.stall_time or self._tried:
            return None
        self._tried = True
        goal = self._goal
        if goal is None:  # pragma: no cover - set above on the first call
            return None
        args = (self.robot, goal[0], goal[1], np.array(q), self.settings)
        if self._executor is not None:
            self._pending = self._executor.submit(solve_ik, *args)
            return None
        return self._accept(solve_ik(*args))

    def _accept(self, solution: IkSolution | None) -> FloatArray | None:
        self._pending = None
        self.last_solution = solution
        self._target = None if solution is None else solution.q
        return self._target
