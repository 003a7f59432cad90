"""A BuiltStack's levels at a configuration: the tasks' rows and targets, λ of each level."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from taskctl.control.solvers.assemble import Damping, assemble_level, level_damping
from taskctl.control.solvers.problem import LevelProblem
from taskctl.control.task_stack import BuiltStack
from taskctl.model.configuration import Configuration

FloatArray = NDArray[np.float64]


def stack_levels(
    stack: BuiltStack,
    configuration: Configuration,
    damping: Damping | None,
    orientation: bool,
    moving: bool,
    step: float,
    errors: dict[str, FloatArray],
    measured: list[float | None],
) -> tuple[list[LevelProblem], list[float]]:
    """The stack's levels at the configuration (its tasks stacked per level), λ of each.

    Alignment is skipped without a goal orientation. Fills `errors` by task name (a name
    already there is kept: the stack in force first) and `measured` = [position error,
    orientation error] from the first stack that has the task. λ: Σ `level_damping`.
    """
    cfg = configuration
    levels: list[LevelProblem] = []
    lambdas: list[float] = []
    nested = False  # a damped level is above this one
    for tasks in stack.levels:
        parts: list[LevelProblem] = []
        lam = 0.0
        for task in tasks:
            if task is stack.alignment and not orientation:
                continue
            e = task.compute_error(cfg)
            if task is stack.alignment and measured[1] is None:
                measured[1] = math.sqrt(e @ e)
            elif task is stack.distance and measured[0] is None:
                measured[0] = math.sqrt(e @ e)
            errors.setdefault(task.name, e)
            parts.append(assemble_level(task, cfg, e, moving=moving))
            lam += level_damping(task, e, damping, step, nested)
        if len(parts) == 1:
            levels.append(parts[0])
        elif parts:
            J = np.vstack([p.J for p in parts])
            levels.append(LevelProblem(J, np.concatenate([p.v for p in parts])))
        if parts:
            lambdas.append(lam)
            nested = nested or lam > 0.0
    return levels, lambdas
