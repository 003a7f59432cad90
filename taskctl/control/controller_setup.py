"""ControllerSetup: the Controller's parts and settings, built once; controller.py ticks them.

The robot, the task stacks and their ramp, the limits, the backends, the fused tick, the stall
recovery and the watches, and the accessors on them; the ticks themselves are controller.py's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray

from taskctl.control.collision.collision_limit import CollisionLimit
from taskctl.control.fused_tick import FusedTick, fused_tick
from taskctl.control.global_ik import IkSettings, StallRecovery
from taskctl.control.goal import Goal
from taskctl.control.goal_in_force import GoalInForce
from taskctl.control.limits.controller_limits import controller_limits
from taskctl.control.solvers import (
    DEFAULT_QP,
    REGULARIZATION,
    Backend,
    check_solver_choice,
    make_solver,
)
from taskctl.control.solvers.assemble import Damping, LimitConstraints
from taskctl.control.stack_ramp import StackRamp
from taskctl.control.task_stack import BuiltStack, robot_file_stack
from taskctl.control.tasks import AlignmentTask, PositionTask, Task
from taskctl.control.tick_result import TickResult
from taskctl.control.unreachable import UnreachableWatch
from taskctl.errors import TaskDefinitionError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel
from urdf_gen.robot_file import RobotFile, TaskSpec

FloatArray = NDArray[np.float64]
_UNSET = object()
"""Controller._steady when no goal is (a marker no goal is identical to)."""


class ControllerSetup:
    """The state a Controller ticks with (see Controller for every argument)."""

    def __init__(
        self,
        robot: RobotModel,
        tasks: Sequence[TaskSpec],
        *,
        solver: str = "hqp",
        qp: str = DEFAULT_QP,
        dt: float = 0.002,
        damping: float = 1e-6,
        regularization: float = REGULARIZATION,
        singularity_damping: Damping | None = Damping(),  # noqa: B008 - a frozen tuple
        unreachable_time: float = 20.0,
        qp_solver: str | None = None,
        limit_gain: float = 0.5,
        limit_margin: float = 0.02,
        max_joint_acceleration: float | Sequence[float] | FloatArray | None = None,
        max_linear_velocity: float | None = None,
        max_angular_velocity: float | None = None,
        max_ee_linear_speed: float | None = None,
        max_ee_angular_speed: float | None = None,
        position_tolerance: float = 1e-4,
        orientation_tolerance: float = 1e-3,
        global_ik: bool = True,
        stall_time: float = 1.0,
        approach_gain: float = 2.0,
        ik_settings: IkSettings | None = None,
        ik_in_background: bool = False,
        collision: CollisionLimit | None = None,
        fused: bool = True,
        **solver_options: Any,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise TaskDefinitionError(f"dt must be a positive number of seconds, got {dt}")
        check_solver_choice(solver, qp, qp_solver)
        if qp_solver is not None:
            solver_options["qp_solver"] = qp_solver
        self.robot = robot
        self.dt = float(dt)
        self.solver_name = solver
        self.qp_name = qp
        self.regularization = float(regularization)
        self.singularity_damping = singularity_damping
        self.unreachable_time = float(unreachable_time)
        self._unreachable = UnreachableWatch(unreachable_time, stall_time / 4.0)
        self.position_tolerance = position_tolerance
        self.orientation_tolerance = orientation_tolerance
        self.max_linear_velocity = max_linear_velocity
        self.max_angular_velocity = max_angular_velocity
        initial = robot_file_stack(
            robot,
            tasks,
            max_linear_velocity=max_linear_velocity,
            max_angular_velocity=max_angular_velocity,
        )
        self.limits, self._position_limit, self.acceleration_limit = controller_limits(
            robot,
            limit_gain=limit_gain,
            limit_margin=limit_margin,
            max_joint_acceleration=max_joint_acceleration,
            max_ee_linear_speed=max_ee_linear_speed,
            max_ee_angular_speed=max_ee_angular_speed,
        )
        self._limit_constraints = LimitConstraints(self.limits)
        self.collision = collision
        solver_options = {"certify": False, **solver_options}  # it costs more than a tick

        def new_solver() -> Backend:
            return make_solver(solver, qp=qp, damping=damping, **solver_options)

        self.ramp = StackRamp(initial, new_solver(), new_solver)
        self._configuration = Configuration(robot)
        self._stale_q: FloatArray | None = None
        """q of the last fused tick (FusedTick.seen_q), not yet in the configuration."""
        self.fused = fused
        self.fused_ticks = 0
        """Ticks done by the fused C tick (taskctl/control/fused_tick.py)."""
        self._fused_stack: BuiltStack | None = None
        self._fused: FusedTick | None = None
        self._steady: object = _UNSET
        """The goal of the last tick if `_fused` did it in one C call with nothing to change
        before the next (no goal change, stack change or collision): then `tick` goes there
        first (`_tick_steady`). Any other tick, set_stack and reset_motion unset it."""
        self.approach_gain = approach_gain
        self.recovery: StallRecovery | None = (
            StallRecovery(
                robot,
                stall_time=stall_time,
                settings=ik_settings,
                background=ik_in_background,
                gain=initial.distance.gain,
            )
            if global_ik and initial.distance is not None
            else None
        )
        self._eye = np.eye(robot.nq)
        self._eye.setflags(write=False)
        self._shape = (robot.nq,)
        self._goal = GoalInForce()
        margin = self._position_limit.margin
        near = (self._position_limit.lower + margin, self._position_limit.upper - margin)
        self._joint_window = (robot.lower, robot.upper, *near)

    @property
    def configuration(self) -> Configuration:
        """The configuration at the latest tick's q (FK and Jacobians computed on first use)."""
        if self._stale_q is not None:
            q, self._stale_q = self._stale_q, None
            self._configuration.update(q)
        return self._configuration

    @property
    def solver(self) -> Backend:
        """The backend solving the stack in force."""
        return self.ramp.solver

    @property
    def stack(self) -> BuiltStack:
        """The task stack in force (the newest one while it ramps in)."""
        return self.ramp.current

    @property
    def tasks(self) -> list[Task]:
        """The tasks of the stack in force, level by level."""
        return list(self.ramp.current.tasks)

    @property
    def distance(self) -> PositionTask | None:
        """The distance task of the stack in force (None: none)."""
        return self.ramp.current.distance

    @property
    def alignment(self) -> AlignmentTask | None:
        """The alignment task of the stack in force (None: none)."""
        return self.ramp.current.alignment

    @property
    def has_alignment(self) -> bool:
        """Whether the stack in force aligns the end effector with the goal's orientation."""
        return self.ramp.current.alignment is not None

    def set_stack(self, stack: BuiltStack) -> BuiltStack:
        """Bring in a new task stack (call between ticks; ramps over stack.spec.ramp_s)."""
        self._steady = _UNSET
        return self.ramp.offer(stack)

    @classmethod
    def from_robot_file(cls, rf: RobotFile, robot: RobotModel | None = None, **kw: Any) -> Self:
        """Controller for a parsed robot file (builds the model unless given)."""
        return cls(robot or RobotModel.from_robot_file(rf), rf.tasks, **kw)

    def reset_motion(self) -> None:
        """The robot is held (q̇ = 0): the next tick starts from rest, any stack change done.

        At rest there is no q̇ to blend: a ramp in progress ends (StackRamp.finish).
        """
        self._steady = _UNSET
        if self.acceleration_limit is not None:
            self.acceleration_limit.reset()
        self.ramp.finish()

    def _hold(self, q: FloatArray, message: str, found: bool = True) -> TickResult:
        self.reset_motion()
        q_next = np.clip(q, self.robot.lower, self.robot.upper)
        pose = self.configuration.end_effector_transform.homogeneous
        active = self._position_limit.active(q_next)
        return TickResult(
            np.zeros(self.robot.nq), q_next, math.nan, None, False, {}, active, np.array(pose),
            0.0, found, message,
        )  # fmt: skip

    def _set_goal(self, goal: Goal) -> bool:
        """Hand the goal to the tasks when it changed (by value); returns whether it moves."""
        if self.ramp.changed:  # a new stack: its goal tasks need the goal in force
            self.ramp.changed = False
            self._goal.forget()
        if self._goal.set(goal, self.ramp.stacks):
            self._unreachable.clear()
        return self._goal.moving

    def _recovery_target(
        self, q: FloatArray, e_p: float, e_o: float | None, done: bool, dt: float
    ) -> FloatArray | None:
        """The stall recovery's joint target (None: run the stack); e_p [m], e_o [rad]."""
        assert self.recovery is not None
        alignment = self.ramp.current.alignment  # aligned: e_o given
        rotation = alignment.target if e_o is not None and alignment is not None else None
        error = e_p + 0.1 * (e_o or 0.0)
        goal = self._goal
        return self.recovery.target(q, goal.position, rotation, error, done, dt, goal.key)

    def _fused_for(self, stack: BuiltStack) -> FusedTick | None:
        """The fused tick of the stack in force, or None where it does not apply."""
        if stack is not self._fused_stack:
            self._fused_stack = stack
            self._fused = fused_tick(
                self.robot,
                stack,
                self.limits,
                self.singularity_damping,
                self.regularization,
                solver=self.solver_name,
                backend=self.ramp.solver,
            )
        return self._fused if self.ramp.outgoing is None else None

    def close(self) -> None:
        """Release the background IK worker, if any (the controller still ticks after)."""
        if self.recovery is not None:
            self.recovery.close()

    def __repr__(self) -> str:
        return (
            f"Controller(robot={self.robot.name!r}, tasks={[t.name for t in self.tasks]}, "
            f"solver={self.solver!r}, dt={self.dt})"
        )
