"""Controller: one pure tick of task-priority inverse kinematics.

Its TickResult (tick_result.py) is the contract that the service, the recorder and `taskctl run`
read.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from taskctl.control import _kernel, _tick
from taskctl.control.controller_setup import _UNSET, ControllerSetup
from taskctl.control.fused_tick import FusedTick
from taskctl.control.global_ik import ASK
from taskctl.control.goal import Goal
from taskctl.control.limits import join_rows
from taskctl.control.limits.limit import Rows
from taskctl.control.solvers import LevelProblem, StackProblem
from taskctl.control.solvers.assemble import damp_levels
from taskctl.control.stack_levels import stack_levels
from taskctl.control.tick_result import TickResult
from taskctl.errors import TaskDefinitionError

FloatArray = NDArray[np.float64]
__all__ = ["Controller", "TickResult"]
_F64 = np.dtype(np.float64)
_Near = tuple[Rows | None] | None  # the collision rows at q once computed (None: not yet)
_Recovery = FloatArray | bool | None  # the stall recovery's answer (True: not asked yet)


class Controller(ControllerSetup):
    """Task-priority IK: from q and a goal, one tick's q̇ (pure: no I/O, no clock but timing).

    Priorities follow `tasks` (a robot file's TaskSpecs): each task is one level in the file's
    order, posture always last. `set_stack` replaces the stack at run time (a BuiltStack of
    taskctl.control.task_stack: any task kinds, several per level), ramping it in over its
    ramp time (taskctl.control.stack_ramp). Limits are always on: joint position limits
    (velocity damper `limit_gain`, activation `limit_margin` [rad or m]) and the robot's
    velocity limits.
    solver: "hqp" (strict priorities, default, on the QP backend `qp`: QP_BACKENDS, see
    taskctl.control.solvers) | "weighted" (soft; `qp_solver` names any qpsolvers backend;
    damping: its ‖q̇‖² weight) | "pinv" (SVO pseudo-inverse, clips at limits).
    regularization: the problem's relative ‖q̇‖² weight ρ (hqp). singularity_damping:
    λ = error·gain·max(dt, time)·‖e‖·(nested below a damped level) + bias of each task
    level's constrained LM step (None: off; see solvers/assemble.py `Damping`): at and beyond
    the workspace boundary the arm comes to rest without sign alternation at the (locally)
    closest reachable point, also with the state a few ticks late. A goal is
    `unreachable` (TickResult.unreachable) while not converged and the distance task predicts
    more than `unreachable_time` to go, for `stall_time`/4 of ticks (unreachable.py).
    Converged: position error < position_tolerance [m] and, with an active
    alignment task, orientation error < orientation_tolerance [rad].
    global_ik: when a goal's error stalls for `stall_time` seconds of ticks (a local minimum or
    a joint limit), find the goal's configuration by multi-start IK (taskctl.control.global_ik) and
    track it in joint space (gain `approach_gain` [1/s], limits still on), then hand back to
    the task stack at the goal pose. Needs a distance task. ik_in_background: search on a
    worker thread (fixed-rate loops), so a tick never waits for it.
    max_joint_acceleration: |q̈| cap [rad/s² or m/s²], one number or one per joint (None: off),
    as bounds q̇_prev ± a_max·dt on q̇ (AccelerationLimit); the position limit wins a conflict,
    and holds (no goal, solver failure, `reset_motion`) stop at once.
    max_ee_linear_speed [m/s], max_ee_angular_speed [rad/s]: caps on each world-axis component
    of the end effector's linear and angular velocity J q̇ (None: off), solver constraints at
    every priority level (EndEffectorSpeedLimit: a per-axis box, so the speed is at most
    sqrt(3)·cap); pinv meets them by scaling q̇.
    collision: self-collision and obstacle rows (taskctl.control.collision), constraints at
    every priority level like the joint limits (None: off); holds stay holds (q̇ = 0).
    fused: tick in one C call where it applies (fused_tick.py: the robot file's stack, default
    limits, hqp on kernel, no collision pair near, measured in C for capsules; the general
    tick decides the rest); False: the general tick only.
    Extra keyword options go to the solver (e.g. svo_threshold, certify=True: off by default).
    """

    def tick(self, q: FloatArray, goal: Goal | None, dt: float | None = None) -> TickResult:
        """One control step at joint positions q toward `goal` (None: hold, q̇ = 0).

        A tick toward the last tick's goal object, when that tick was one C call and nothing
        it depends on changed since (`_steady`), goes straight to `_tick_steady`.
        """
        step = self.dt if dt is None else float(dt)
        if goal is self._steady and self.collision is None:  # as the last tick: one C call
            result = self._tick_steady(q, goal, step)  # type: ignore[arg-type]  # not None
            if result is not None:
                return result
        self._steady = _UNSET
        if not 0.0 < step < math.inf:  # also nan
            raise TaskDefinitionError(f"dt must be a positive number of seconds, got {dt}")
        if type(q) is not np.ndarray or q.dtype is not _F64 or not q.flags.c_contiguous:
            q = np.array(q, dtype=float)  # a C-contiguous float64 copy (the C tick reads it)
        if q.shape != self._shape:
            raise TaskDefinitionError(f"q has shape {q.shape}, expected ({self.robot.nq},)")
        ramp = self.ramp  # the fused tick built for the stack in force, if it applies
        built = ramp.current is self._fused_stack and ramp.outgoing is None
        fused = (self._fused if built else self._fused_for(ramp.current)) if self.fused else None
        if fused is not None and goal is not None:
            # collision off and no scene: fused.takes(None) holds; a nan q: not settled
            if (self.collision is None and fused.scene is None) or fused.takes(self.collision):
                result = self._tick_fused(fused, q, goal, step, None)
                if result is not None:
                    if built and fused.in_c and fused.scene is None and not self._goal.moving:
                        self._steady = goal  # the next tick toward it: _tick_steady
                    return result
                fused = None  # the general tick decides this one (a near pair: coal's rows)
        if not math.isfinite(q @ q) and not np.isfinite(q).all():  # cheap test first
            return self._hold(q, "q has non-finite entries; holding", found=False)
        if goal is None:
            self._stale_q = None
            self._configuration.update(q)
            return self._hold(q, "no goal; holding")
        if fused is None or self.collision is None:
            return self._tick_general(q, goal, step)
        self._stale_q = None  # collision on: its rows first (a near pair: the general tick's)
        self._configuration.update(q)
        near = (self.collision.compute_rows(self._configuration, step),)
        result = None if near[0] is not None else self._tick_fused(fused, q, goal, step, near)
        return result if result is not None else self._tick_general(q, goal, step, near=near)

    def _tick_general(
        self,
        q: FloatArray,
        goal: Goal,
        step: float,
        recovery: _Recovery = True,
        near: _Near = None,
    ) -> TickResult:
        """The tick through the solver seam (any stack, limits, solver and backend).

        recovery: True asks the stall recovery (if any); else its answer, already asked for
        this tick (None: run the stack; an array: the joint-space approach to it). near: the
        collision rows already computed at q this tick (the configuration is then at q).
        """
        self._stale_q = None
        cfg = self._configuration
        if near is None:
            cfg.update(q)
        moving = self._set_goal(goal)
        orientation = goal.quat_xyzw is not None
        errors: dict[str, FloatArray] = {}
        measured: list[float | None] = [None, None]  # position, orientation error
        ramp = self.ramp
        damping = self.singularity_damping
        levels, lambdas = stack_levels(
            ramp.current,
            cfg,
            damping,
            orientation,
            moving,
            step,
            errors,
            measured,
        )
        old_levels: list[LevelProblem] | None = None
        old_lambdas: list[float] = []
        if ramp.outgoing is not None:
            old_levels, old_lambdas = stack_levels(
                ramp.outgoing, cfg, damping, orientation, moving, step, errors, measured
            )
        position_error = math.nan if measured[0] is None else measured[0]
        orientation_error = measured[1]
        pose = cfg.end_effector_transform
        if self.distance is None:
            eta = self._goal.position - pose.translation
            position_error = math.sqrt(eta @ eta)
        converged = position_error < self.position_tolerance and (
            orientation_error is None or orientation_error < self.orientation_tolerance
        )
        message = ""
        if self.recovery is not None and not moving and self.distance is not None:
            target = (
                self._recovery_target(q, position_error, orientation_error, converged, step)
                if recovery is True
                else recovery
            )
            if target is not None and not isinstance(target, bool):
                message = "recovering: joint-space approach to a global IK solution"
                v = self.approach_gain * (target - q)
                levels, lambdas = [LevelProblem(J=self._eye, v=v, identity=True)], [0.0]
                old_levels = None  # the approach replaces every stack
        lower, upper, C, c_lower, c_upper = self._limit_constraints(cfg, step)
        if self.collision is not None:
            rows = join_rows(
                None
                if C is None or c_lower is None or c_upper is None
                else Rows(C, c_lower, c_upper),
                self.collision.compute_rows(cfg, step) if near is None else near[0],
            )
            if rows is not None:
                C, c_lower, c_upper = rows.C, rows.lower, rows.upper
        base = StackProblem((), lower, upper, C, c_lower, c_upper, self.regularization)
        problem = damp_levels(base._replace(levels=tuple(levels)), lambdas)[0]
        solution = self.solver.solve(problem)
        found = solution.found
        message = solution.message or message
        dq = solution.dq if found else np.zeros(self.robot.nq)
        solve_time = solution.solve_time
        if old_levels is not None and ramp.outgoing_solver is not None:
            outgoing = damp_levels(base._replace(levels=tuple(old_levels)), old_lambdas)[0]
            old = ramp.outgoing_solver.solve(outgoing)
            solve_time += old.solve_time
            if found and old.found:  # the ramp: q̇ = s·q̇_new + (1 − s)·q̇_old
                s = ramp.activation(step)
                dq = s * dq + (1.0 - s) * old.dq
            elif found:
                found, message = False, f"outgoing stack: {old.message}"
                dq = np.zeros(self.robot.nq)
        ramp.advance(step)
        if found and not math.isfinite(dq @ dq):  # never command a nan or inf step: hold
            found = False
            message = f"solver {self.solver_name} returned a non-finite q̇; holding"
            dq = np.zeros(self.robot.nq)
        if self.acceleration_limit is not None:
            self.acceleration_limit.remember(dq)
        unreachable = False
        if self.distance is not None and found and not converged and not message:
            eta = errors[self.distance.name]
            approach = float(eta @ (self.distance.compute_jacobian(cfg) @ dq))  # ‖η‖·speed
            square = float(eta @ eta)
            unreachable = self._unreachable.update(approach, square, self.distance.gain, step)
        else:
            self._unreachable.clear()
        q_next = np.empty(self._shape)
        active = np.empty(self._shape, dtype=bool)
        _kernel.integrate(q, dq, step, *self._joint_window, lower, upper, q_next, active)
        return TickResult(
            dq, q_next, position_error, orientation_error, converged, errors, active,
            pose.homogeneous, solve_time * 1e6, found, message, unreachable,
        )  # fmt: skip

    def _tick_fused(
        self, fused: FusedTick, q: FloatArray, goal: Goal, step: float, near: _Near
    ) -> TickResult | None:
        """The tick in one C call (fused_tick.py), or None where the general tick must decide.

        Where FusedTick.in_c (the kernel's hierarchy or daqp's C models) and no capsule scene,
        `_tick.result` also does the converged test, the watches, the acceleration limit's
        q̇ and the TickResult; elsewhere FusedTick.settle does them in Python. Kept to plain
        attribute reads (each costs 20-150 ns here, of a tick of about 20 µs).
        """
        held, watch = self._goal, self._unreachable
        changed = goal is not held.goal or self.ramp.changed
        moving = self._set_goal(goal) if changed else held.moving
        posture = fused.posture  # fused.sync, inline
        if fused.goal_key is not held.key or (
            posture is not None and fused.rest is not posture.rest_q
        ):
            fused.load_targets(held.key)
        orientation = goal.quat_xyzw is not None
        rec = self.recovery
        book = None if rec is None or moving or rec.quiet is not held.key else rec.watch
        if fused.in_c and fused.scene is None:  # book: the recovery's bookkeeping in C too
            result: TickResult | None = _tick.result(
                fused.plan, q, step, moving, orientation, fused.kinds, watch.state,
                self.position_tolerance, self.orientation_tolerance, book, fused.previous,
                fused.solver,
            )  # fmt: skip
        else:
            tolerances = self.position_tolerance, self.orientation_tolerance
            result = fused.settle(q, step, moving, orientation, watch, *tolerances)
            book = None
        if result is None:
            return None
        return self._fused_done(fused, q, goal, step, near, result, book)

    def _tick_steady(self, q: FloatArray, goal: Goal, step: float) -> TickResult | None:
        """`_tick_fused` while `_steady` holds, or None (nothing done) where C declines.

        The goal, the stack and the fused tick are the last tick's, in C, not moving: only the
        posture's rest_q and the recovery's quiet key are checked again. On None, tick's full
        path decides (a q to copy or check, an empty box, a new rest_q).
        """
        fused = self._fused
        assert fused is not None
        posture, rec = fused.posture, self.recovery
        if posture is not None and fused.rest is not posture.rest_q:
            return None  # a new rest_q: _tick_fused loads it
        book = None if rec is None or rec.quiet is not fused.goal_key else rec.watch
        result: TickResult | None = _tick.result(
            fused.plan, q, step, False, goal.quat_xyzw is not None, fused.kinds,
            self._unreachable.state, self.position_tolerance, self.orientation_tolerance, book,
            fused.previous, fused.solver,
        )  # fmt: skip
        if result is None:
            return None
        if rec is not None and (book is None or book[ASK]):  # the recovery's word first
            return self._fused_done(fused, q, goal, step, None, result, book)
        self._stale_q = fused.seen_q  # _fused_done, inline
        self.fused_ticks += 1
        if fused.backend is None:
            self.ramp.solver.solves += 1  # type: ignore[attr-defined]  # a KernelBackend
        elif fused.declined is not None:
            fused.declined.count_declined()
        return result

    def _fused_done(
        self,
        fused: FusedTick,
        q: FloatArray,
        goal: Goal,
        step: float,
        near: _Near,
        result: TickResult,
        book: FloatArray | None,
    ) -> TickResult:
        """A fused tick's result after the stall recovery's word, and its counts."""
        rec = self.recovery
        if rec is not None and not self._goal.moving and (book is None or book[ASK]):
            e_p, e_o, done = result.position_error, result.orientation_error, result.converged
            target = self._recovery_target(q, e_p, e_o, done, step)
            if target is not None:
                self._unreachable.undo()  # the general tick's own update instead
                fused.undo()
                return self._tick_general(q, goal, step, recovery=target, near=near)
        if near is None:  # the configuration is not at q yet (seen_q: till the next tick)
            self._stale_q = fused.seen_q
        self.fused_ticks += 1
        if fused.backend is None:  # the kernel's hierarchy solved in C
            self.ramp.solver.solves += 1  # type: ignore[attr-defined]  # a KernelBackend
        elif fused.declined is not None:  # the kernel's daqp solved (the speed caps' rows)
            fused.declined.count_declined()
        return result
