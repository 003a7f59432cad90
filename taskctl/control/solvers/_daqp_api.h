/* The C interface of taskctl.control.solvers._daqp: its SOLVE_LEVELS capsule.
 *
 * int solve_levels(PyObject *model, double *x): a bound _daqp.Model's levels solved into x
 * (the model's n doubles), as Model.solve_levels; daqp's exit flag (> 0 solved, < 0 failed:
 * the model then sets up afresh next time), or SOLVE_LEVELS_ERROR with a Python exception
 * set. Fetched with PyCapsule_Import(SOLVE_LEVELS_NAME, 0).
 */
#ifndef TASKCTL_DAQP_API_H
#define TASKCTL_DAQP_API_H

#define SOLVE_LEVELS_NAME "taskctl.control.solvers._daqp.SOLVE_LEVELS"
#define SOLVE_LEVELS_ERROR (-1000)

typedef int (*SolveLevels)(PyObject *model, double *x);

#endif
