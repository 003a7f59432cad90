/* The C interface of taskctl.control.solvers._daqp: its SOLVE_LEVELS capsule.
 *
 * int solve_levels(PyObject *model, int rows, double *x): a _daqp.Model's bound levels (with
 * `rows` hard rows) solved into x (the model's n doubles), as Model.solve_levels; daqp's exit
 * flag (> 0 solved, < 0 failed: the model then sets up afresh next time), or
 * SOLVE_LEVELS_ERROR with a Python exception set (not a Model bound with `rows` hard rows).
 * The capsule is _daqp.SOLVE_LEVELS (PyCapsule_GetPointer(capsule, SOLVE_LEVELS_NAME)).
 */
#ifndef TASKCTL_DAQP_API_H
#define TASKCTL_DAQP_API_H

#define SOLVE_LEVELS_NAME "taskctl.control.solvers._daqp.SOLVE_LEVELS"
#define SOLVE_LEVELS_ERROR (-1000)

typedef int (*SolveLevels)(PyObject *model, int rows, double *x);

#endif
