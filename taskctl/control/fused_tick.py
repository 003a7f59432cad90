"""FusedTick: the Controller's tick in one C call (`_tick.run`) for the robot file's stack.

The general tick (controller.py) assembles a StackProblem in Python and hands it to the
solver seam: about 30 NumPy and C calls per tick. For the stack a robot file gives (distance,
then alignment, then a posture if any, one task per level, on one frame of a serial chain)
with the Controller's limits (the joint position damper and the velocity limit, and the
acceleration limit and end-effector speed caps that serve's envelopes set) and strict
priorities, _tick.c computes the same tick: the chain's kinematics, the tasks, the damped
targets of solvers/assemble.py, and the integration. On the kernel backend the certified
hierarchy of solvers/_hqp.c is solved inside that one call (without speed caps: _hqp.c has no
hard rows); otherwise the C call writes the levels (`_tick.levels`, the very StackProblem the
general tick would build, as views of one work array), the backend solves them
(`Backend.solve_levels`), and `_tick.finish` integrates. Where a tick is not settled (an empty
box, a damped step past a speed cap, a step the kernel cannot certify, a backend that fails)
the Controller runs the general tick, which decides.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from taskctl.control import _tick
from taskctl.control.collision.capsule_scene import CapsuleScene
from taskctl.control.collision.collision_limit import CollisionLimit
from taskctl.control.limits.acceleration_limit import AccelerationLimit
from taskctl.control.limits.joint_limit import JointPositionLimit
from taskctl.control.limits.speed_limit import EndEffectorSpeedLimit
from taskctl.control.limits.velocity_limit import VelocityLimit
from taskctl.control.solvers._daqp import SOLVE_LEVELS
from taskctl.control.solvers._daqp import Model as CModel
from taskctl.control.solvers.assemble import HOLD_CAP, HOLD_RELEASE, Damping
from taskctl.control.solvers.certificate import ACTIVE_RTOL, KKT_RTOL
from taskctl.control.solvers.daqp_backend import DaqpBackend
from taskctl.control.solvers.kernel_backend import KernelBackend
from taskctl.control.solvers.osqp_backend import OsqpBackend
from taskctl.control.solvers.problem import (
    RESIDUAL_RTOL,
    Backend,
    LevelProblem,
    StackProblem,
)
from taskctl.control.task_stack import BuiltStack
from taskctl.control.tasks import AlignmentTask, PositionTask, PostureTask
from taskctl.control.tick_result import TickResult
from taskctl.control.unreachable import UnreachableWatch
from taskctl.model.robot_model import RobotModel
from taskctl.model.serial_chain import serial_chain

FloatArray = NDArray[np.float64]
_L = TypeVar("_L")
_clock = time.perf_counter
Settled = tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_],
    float, float, float,
]  # fmt: skip
"""`_tick.run`'s answer: q̇, q_next, η [m], ρ [rad], q_rest − q and the frame's 4×4 world pose
(views of one new float64 array, as slices of it would be), the active flags (bool, n), then
‖η‖ [m], ‖ρ‖ [rad] and ηᵀJ_v q̇ [m²/s]."""

# the plan's header, in the order of _tick.c's PLAN_* enum
(
    N,
    FRAME_JOINT,
    D_GAIN,
    D_WEIGHT,
    D_MAXV,
    A_GAIN,
    A_WEIGHT,
    A_MAXV,
    HAS_ALIGNMENT,
    P_GAIN,
    P_WEIGHT,
    P_MAXV,
    DAMPING,
    DAMP_ERROR,
    DAMP_BIAS,
    DAMP_TIME,
    DAMP_NESTED,
    LIMIT_GAIN,
    RHO,
    RTOL,
    KKT,
    ACTIVE,
    RELEASE,
    CAP,
    HAS_POSTURE,
    ACCELERATION,
    LINEAR_CAP,
    ANGULAR_CAP,
) = range(28)


def _max_velocity(value: float | None) -> float:
    """A task's max_velocity for the plan (0: none)."""
    return 0.0 if value is None else float(value)


class FusedTick:
    """The plan of one stack's fused tick: constants, then the targets (`load_targets`).

    out of `step`: q̇ (n), q_next (n), η (3) [m], ρ (3) [rad], q_rest − q (n), the frame's 4×4
    world pose (16, row-major), ‖η‖, ‖ρ‖, ηᵀJ_v q̇ (see _tick.c).

    backend: None for the kernel, whose certified hierarchy is inside the C call; else the
    backend (daqp, osqp, or the kernel with speed caps' hard rows) that solves the levels
    `_tick.levels` writes into `work` (the StackProblem the general tick would build, as
    views of work: `problems`); `_tick.finish` does the rest of the tick. acceleration: the
    limit whose previous q̇ each step copies into the plan; rows: the speed caps' rows (0,
    3 or 6).
    """

    def __init__(
        self,
        plan: FloatArray,
        n: int,
        distance: PositionTask,
        alignment: AlignmentTask | None,
        posture: PostureTask | None,
        backend: Backend | None = None,
        acceleration: AccelerationLimit | None = None,
        rows: int = 0,
    ) -> None:
        self.plan = plan
        self.n = n
        self.backend = backend
        self.acceleration = acceleration
        self._previous = slice(0, 0)
        if acceleration is not None:
            at = _tick.layout(n)["previous"]
            self._previous = slice(at, at + n)
        self.work, self.problems = _work(plan, n, alignment is not None, posture is not None, rows)
        self._models: tuple[CModel, CModel] | None = None
        """daqp's C models of `problems` (plain, aligned) for _tick.solved, where it applies:
        on an uncertified daqp backend, and on the kernel with hard rows (its daqp)."""
        self.declined: KernelBackend | None = None
        """The kernel whose levels (with hard rows) its daqp solves: the Controller counts
        each settled tick (KernelBackend.count_declined)."""
        daqp = backend
        if type(backend) is KernelBackend and rows:
            daqp, self.declined = backend.fallback, backend
        if type(daqp) is DaqpBackend and not daqp.certify:
            problems = self.problems
            self._models = (daqp.bound(problems[False]), daqp.bound(problems[True]))
        self.out_size = 3 * n + 25
        self.distance = distance
        self.alignment = alignment
        self.posture = posture
        self.in_c = backend is None or self._models is not None
        """Whether `_tick.result` can do the tick and `settle`'s bookkeeping (no scene): the
        kernel's hierarchy in C, or the levels and daqp's C models (`solver`)."""
        self.previous = None if acceleration is None else acceleration.previous
        """The acceleration limit's previous q̇, which `_tick.result` reads and updates."""
        self.solver = None if self._models is None else (self.work, SOLVE_LEVELS, self._models)
        """`_tick.result`'s levels solver (work, the capsule, the models); None: the kernel."""
        self.seen_q = np.zeros(n)
        """q of the latest tick `settle` or `_tick.result` settled (the caller's to copy)."""
        self.kinds: tuple[type, str, str | None, str | None, FloatArray] = (
            TickResult,
            distance.name,
            None if alignment is None else alignment.name,
            None if posture is None else posture.name,
            self.seen_q,
        )
        """`_tick.result`'s kinds: the result's type, the task errors' names, seen_q."""
        self._layout: dict[str, int] = _tick.layout(n)
        self.goal_key: object = None
        """The Controller's goal key the targets were loaded for (None: not yet)."""
        self.rest: FloatArray | None = None
        """The posture's rest_q array loaded (reloaded when the task's changes)."""
        self.scene: CapsuleScene | None = None
        """The collision scene `step` measures first (None: none; see `takes`)."""
        self._collision: CollisionLimit | None = None

    def takes(self, collision: CollisionLimit | None) -> bool:
        """Whether `step` settles ticks under `collision` (None: off), and set it up to.

        It does with collision off, and where the collision model in use is a capsule scene
        (CollisionLimit.fused_scene): step then measures every pair first, settles only ticks
        without a pair within d_i, and notes the closest pair (note_nearest). Otherwise the
        caller computes the rows (coal) before any step.
        """
        self._collision = collision
        self.scene = None if collision is None else collision.fused_scene()
        return collision is None or self.scene is not None

    def load_targets(self, goal_key: object) -> None:
        """Copy the tasks' current targets into the plan (after a goal or rest change)."""
        plan, at = self.plan, self._layout
        d, a, n = self.distance, self.alignment, self.n
        if d.target is not None:
            plan[at["goal_p"] : at["goal_p"] + 3] = d.target
        ff = d.target_velocity
        plan[at["ff_lin"] : at["ff_lin"] + 3] = 0.0 if ff is None else ff
        if a is not None and a.target is not None:
            plan[at["goal_r"] : at["goal_r"] + 9] = a.target.reshape(9)
            ff = a.target_velocity
            plan[at["ff_ang"] : at["ff_ang"] + 3] = 0.0 if ff is None else ff
        if self.posture is not None:
            self.rest = self.posture.rest_q
            plan[at["rest"] : at["rest"] + n] = self.rest
        self.goal_key = goal_key

    def sync(self, goal_key: object) -> None:
        """Load the targets when the Controller's goal key or the posture's rest_q changed."""
        posture = self.posture
        if self.goal_key is not goal_key or (
            posture is not None and self.rest is not posture.rest_q
        ):
            self.load_targets(goal_key)

    def step(self, q: FloatArray, dt: float, moving: bool, orientation: bool) -> Settled | None:
        """One tick at q (`_tick.run`'s tuple), or None where the general tick must decide.

        With a `scene` (see `takes`), also None when a pair is within its d_i (the general
        tick's collision rows come from coal); else the closest pair is noted in the limit.
        """
        scene = self.scene
        backend = self.backend
        if self.acceleration is not None:  # the box around the last commanded q̇
            self.plan[self._previous] = self.acceleration.previous
        if backend is not None:
            return self._solved(backend, q, dt, moving, orientation)
        if scene is None:
            return _tick.run(self.plan, q, dt, moving, orientation)
        settled = _tick.run(self.plan, q, dt, moving, orientation, scene.array, scene.nearest)
        if settled is not None and self._collision is not None:
            self._collision.note_nearest(scene)
        return settled

    def _solved(
        self, backend: Backend, q: FloatArray, dt: float, moving: bool, orientation: bool
    ) -> Settled | None:
        """`step` through `backend`: _tick.levels, the backend's solve, _tick.finish.

        With daqp's C models, the three in one call (_tick.solved).
        """
        scene, plan, work = self.scene, self.plan, self.work
        models = self._models
        if models is not None:
            if scene is None:
                return _tick.solved(plan, q, dt, moving, orientation, work, SOLVE_LEVELS, models)
            settled = _tick.solved(
                plan, q, dt, moving, orientation, work, SOLVE_LEVELS, models,
                scene.array, scene.nearest,
            )  # fmt: skip
            if settled is not None and self._collision is not None:
                self._collision.note_nearest(scene)
            return settled
        if scene is None:
            code = _tick.levels(plan, q, dt, moving, orientation, work)
        else:
            code = _tick.levels(plan, q, dt, moving, orientation, work, scene.array, scene.nearest)
        if code:
            return None
        qdot = backend.solve_levels(self.problems[work[0] != 0.0])
        if qdot is None:
            return None  # the general tick decides (and reports the failure)
        settled = _tick.finish(plan, q, dt, work, qdot)
        if settled is not None and self._collision is not None and scene is not None:
            self._collision.note_nearest(scene)
        return settled

    def undo(self) -> None:
        """Give the acceleration limit back the q̇ before the last settled tick (see settle).

        The plan kept it; the recovery hands that tick to the general tick.
        """
        if self.acceleration is not None:
            self.acceleration.previous[:] = self.plan[self._previous]

    def settle(
        self,
        q: FloatArray,
        dt: float,
        moving: bool,
        orientation: bool,
        watch: UnreachableWatch,
        position_tolerance: float,
        orientation_tolerance: float,
    ) -> TickResult | None:
        """`step`, then the Controller's converged test and unreachable watch: its TickResult.

        Converged: ‖η‖ < position_tolerance [m] and, when aligned, ‖ρ‖ <
        orientation_tolerance [rad]. The acceleration limit remembers the tick's q̇ (`undo`
        takes it back). The reference of `_tick.result` (see _tick.c).
        """
        start = _clock()
        settled = self.step(q, dt, moving, orientation)
        solve_time = _clock() - start
        if settled is None:
            return None
        self.seen_q[:] = q
        if self.acceleration is not None:  # as `_tick.result` updates `previous`
            self.acceleration.remember(settled[0])
        position_error, size, approach = settled[7:]
        orientation_error = size if orientation and self.alignment is not None else None
        converged = position_error < position_tolerance and (
            orientation_error is None or orientation_error < orientation_tolerance
        )
        unreachable = False
        if converged:
            watch.clear()
        else:
            square = position_error * position_error
            unreachable = watch.update(approach, square, self.distance.gain, dt)
        return self.result(settled, orientation_error, converged, solve_time, unreachable)

    def result(
        self,
        settled: Settled,
        orientation_error: float | None,
        converged: bool,
        solve_time: float,
        unreachable: bool,
    ) -> TickResult:
        """The TickResult of a step that settled (its arrays are `settled`'s); solve_time [s].

        orientation_error: None when the alignment level was not used (no goal orientation).
        """
        qdot, q_next, eta, rho, posture_error, pose, active, position_error, _, _ = settled
        errors = {self.distance.name: eta}
        if orientation_error is not None and self.alignment is not None:
            errors[self.alignment.name] = rho
        if self.posture is not None:
            errors[self.posture.name] = posture_error
        fields = (
            qdot, q_next, position_error, orientation_error, converged, errors, active, pose,
            solve_time * 1e6, True, "", unreachable,
        )  # fmt: skip
        # tuple.__new__ directly: TickResult's generated __new__ is one more Python call
        return _new_tuple(TickResult, fields)


_new_tuple = tuple.__new__


def _work(
    plan: FloatArray, n: int, alignment: bool, posture: bool, rows: int
) -> tuple[FloatArray, dict[bool, StackProblem]]:
    """The work array of `_tick.levels` and the StackProblems over views of it, by aligned.

    The levels are those the general tick gives the backend for this stack: distance rows,
    alignment rows (aligned only), the posture level (J = s·I), over the box and the `rows`
    hard rows (the end-effector speed caps), with the plan's ρ.
    """
    at = _tick.work_layout(n)
    work = np.zeros(at["size"])
    J = work[at["J"] : at["v"]].reshape(6 + n, n)
    v = work[at["v"] : at["lower"]]
    lower, upper = work[at["lower"] : at["upper"]], work[at["upper"] : at["C"]]
    distance = LevelProblem(J[0:3], v[0:3])
    tail = (LevelProblem(J[6:], v[6:], identity=True),) if posture else ()
    C = c_lower = c_upper = None
    if rows:
        C = work[at["C"] : at["C"] + rows * n].reshape(rows, n)
        c_lower = work[at["c_lower"] : at["c_lower"] + rows]
        c_upper = work[at["c_upper"] : at["c_upper"] + rows]
    plain = StackProblem(
        (distance, *tail), lower, upper, C, c_lower, c_upper, regularization=float(plan[RHO])
    )
    aligned = plain
    if alignment:
        aligned = plain._replace(levels=(distance, LevelProblem(J[3:6], v[3:6]), *tail))
    return work, {False: plain, True: aligned}


def _exactly(limit: object, kind: type[_L]) -> _L | None:
    """`limit` when it is exactly of type `kind` (not a subclass), else None."""
    return limit if type(limit) is kind else None


def fused_tick(
    robot: RobotModel,
    stack: BuiltStack,
    limits: Sequence[object],
    damping: Damping | None,
    regularization: float,
    *,
    solver: str,
    backend: Backend,
) -> FusedTick | None:
    """The fused tick of `stack` over `limits`, or None where _tick.c does not apply.

    It applies to levels [distance], [alignment] (optional), [posture] (optional), each of
    exactly that task type, distance and alignment on one frame of a serial chain
    (SerialChain), limits exactly [AccelerationLimit], JointPositionLimit, VelocityLimit,
    [EndEffectorSpeedLimit on that frame] (controller_limits' order), solver "hqp" on an
    uncertified KernelBackend (the Python certificate is the general tick's; the hierarchy is
    then solved in C, except with the speed limit's hard rows, which _hqp.c does not take:
    then the kernel backend solves the levels C assembles, as daqp and osqp always do) or on a
    DaqpBackend or OsqpBackend. The caller checks that no ramp is in progress and, with a
    collision limit, that no pair is near (no rows this tick) or that `scene` measures the
    pairs, and hands each settled q̇ to the acceleration limit (`remember`).
    """
    kernel = type(backend) is KernelBackend
    if solver != "hqp" or (kernel and backend.certify):  # type: ignore[attr-defined]
        return None
    if not kernel and type(backend) not in (DaqpBackend, OsqpBackend):
        return None
    levels = [tuple(level) for level in stack.levels]
    if any(len(level) != 1 for level in levels) or not 1 <= len(levels) <= 3:
        return None
    distance, *tasks = [level[0] for level in levels]
    posture: PostureTask | None = None
    if tasks and type(tasks[-1]) is PostureTask:
        posture = tasks.pop()  # type: ignore[assignment]  # its type was just checked
    alignment: AlignmentTask | None = None
    if tasks and type(tasks[-1]) is AlignmentTask:
        alignment = tasks.pop()  # type: ignore[assignment]
    if type(distance) is not PositionTask or tasks:
        return None
    if stack.distance is not distance or stack.alignment is not alignment:
        return None
    limits = list(limits)
    acceleration = _exactly(limits[0], AccelerationLimit) if limits else None
    speed = _exactly(limits[-1], EndEffectorSpeedLimit) if limits else None
    limits = limits[acceleration is not None : len(limits) - (speed is not None)]
    if len(limits) != 2 or type(limits[0]) is not JointPositionLimit:
        return None
    position, velocity = limits[0], limits[1]
    if type(velocity) is not VelocityLimit:
        return None
    frame = robot.frame_id(distance.frame)
    if alignment is not None and robot.frame_id(alignment.frame) != frame:
        return None
    if speed is not None and speed.frame_id != frame:
        return None
    chain = serial_chain(robot, frame)
    n = robot.model.nv
    if chain is None or n > 64 or (posture is not None and posture.rest_q.shape != (n,)):
        return None
    at = _tick.layout(n)
    plan = np.zeros(at["size"])
    plan[N], plan[FRAME_JOINT] = n, chain.frame_joint
    plan[D_GAIN], plan[D_WEIGHT] = distance.gain, distance.weight
    plan[D_MAXV] = _max_velocity(distance.max_velocity)
    if alignment is not None:
        plan[A_GAIN], plan[A_WEIGHT] = alignment.gain, alignment.weight
        plan[A_MAXV] = _max_velocity(alignment.max_velocity)
        plan[HAS_ALIGNMENT] = 1.0
    if posture is not None:
        plan[P_GAIN], plan[P_WEIGHT] = posture.gain, posture.weight
        plan[P_MAXV] = _max_velocity(posture.max_velocity)
        plan[HAS_POSTURE] = 1.0
    if damping is not None:
        plan[DAMPING] = 1.0
        plan[DAMP_ERROR], plan[DAMP_BIAS] = damping.error, damping.bias
        plan[DAMP_TIME], plan[DAMP_NESTED] = damping.time, damping.nested
    plan[LIMIT_GAIN], plan[RHO] = position.gain, regularization
    plan[RTOL], plan[KKT], plan[ACTIVE] = RESIDUAL_RTOL, KKT_RTOL, ACTIVE_RTOL
    plan[RELEASE], plan[CAP] = HOLD_RELEASE, HOLD_CAP
    rows = 0
    if speed is not None:
        plan[LINEAR_CAP] = speed.max_linear or 0.0
        plan[ANGULAR_CAP] = speed.max_angular or 0.0
        rows = 3 * ((speed.max_linear is not None) + (speed.max_angular is not None))
    margin = position.margin
    arrays = {
        "q_min": robot.lower,
        "q_max": robot.upper,
        "near_min": position.lower + margin,
        "near_max": position.upper - margin,
        "lim_min": position.lower,
        "lim_max": position.upper,
        "v_max": velocity.velocity_limit,
        "a_max": np.zeros(n) if acceleration is None else acceleration.max_acceleration,
        "kind": chain.kinds.astype(float),
        "axis": chain.axes.reshape(-1),
        "placement": np.hstack(
            (chain.rotations.reshape(n, 9), chain.translations.reshape(n, 3))
        ).reshape(-1),
        "frame": np.concatenate((chain.frame_rotation.reshape(9), chain.frame_translation)),
    }
    for name, values in arrays.items():
        values = np.asarray(values, dtype=float).reshape(-1)
        plan[at[name] : at[name] + values.size] = values
    plan[at["goal_r"] : at["goal_r"] + 9] = np.eye(3).reshape(9)
    if acceleration is not None:
        plan[ACCELERATION] = 1.0
    solved_in_c = kernel and not rows
    return FusedTick(
        plan, n, distance, alignment, posture, None if solved_in_c else backend, acceleration, rows
    )
