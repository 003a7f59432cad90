/* taskctl.control.solvers._daqp: one daqp workspace per problem structure, called from C.
 *
 * daqp (Arnström, Bemporad, Axehill; MIT, third_party/daqp: the C sources of the daqp 0.11.0
 * wheel, linked in statically) solves the whole hierarchy of daqp_backend.py in one call.
 * Its Python binding costs more than the solve itself on a 7-joint tick (update: three array
 * conversions; solve: a result dict and two copies), so this Model keeps daqp's workspace
 * and points its problem at arrays the caller owns, exactly as daqp's own `daqp.Model` does:
 *
 *   Model(A, bu, bl, sense, breaks, primal_tol, iter_limit)
 *       A (rows, n), bu and bl (n + rows) float64, sense (n + rows) and breaks int32, all
 *       C-contiguous and kept: the problem min ½‖x‖² over bl <= [x; A x] <= bu in the
 *       levels breaks[k] (daqp's break_points; H = I, f = 0).
 *   solve(x, lam=None) -> int      daqp's exit flag; x (n) and lam (n + rows) are written. The
 *                                  first solve (and the first after `reset`) sets daqp up;
 *                                  later ones update A, bu, bl and keep the working set
 *                                  (warm start), as daqp.Model.update + solve do.
 *   bind(upper, lower, levels, rows=None)
 *                                  levels: ((J, v, identity), ...), task rows only; rows:
 *                                  (C, c_lower, c_upper), the model's p hard rows (breaks[0]
 *                                  = n + p); all kept.
 *   solve_levels(x) -> int         bu[:n] = upper, bl[:n] = lower, C, c_upper, c_lower into
 *                                  A, bu, bl (bounds clipped to daqp's ±1e30), each level's
 *                                  rows into A and bu (T J, T v: _equalize.h; as given when
 *                                  identity), bl = bu on them, then `solve` (daqp_backend.py's
 *                                  `_Model.solve`, for the fused tick's levels).
 *   reset()                        the next solve sets daqp up afresh.
 *   SOLVE_LEVELS                   a capsule of solve_levels for C (see _daqp_api.h); like
 *                                  it, a failed solve (flag < 0) resets the model.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "_daqp_api.h"
#include "_equalize.h"
#include "api.h"
#include "utils.h"

#define MAX_LEVELS 16

typedef struct {
    PyObject_HEAD
    Py_buffer A, bu, bl, sense, breaks;
    int held; /* how many of the five buffers above are held */
    int n, rows, ready, allocated;
    double *H, *f, primal_tol;
    int iter_limit;
    DAQPWorkspace *work;
    DAQPProblem qp;
    /* bind: the box and the levels' (J, v) */
    Py_buffer upper, lower, J[MAX_LEVELS], v[MAX_LEVELS];
    Py_buffer C, c_lower, c_upper; /* the hard rows (held when hard > 0) */
    int identity[MAX_LEVELS], bound, levels, hard;
    double *scratch; /* equalize_rows_into's scratch and a contiguous copy of J, v */
} Model;

static void release_bound(Model *self) {
    if (self->bound) {
        PyBuffer_Release(&self->upper);
        PyBuffer_Release(&self->lower);
        for (int k = 0; k < self->levels; k++) {
            PyBuffer_Release(&self->J[k]);
            PyBuffer_Release(&self->v[k]);
        }
        if (self->hard > 0) {
            PyBuffer_Release(&self->C);
            PyBuffer_Release(&self->c_lower);
            PyBuffer_Release(&self->c_upper);
        }
    }
    self->bound = 0;
    self->levels = 0;
    self->hard = 0;
    free(self->scratch);
    self->scratch = NULL;
}

static void Model_dealloc(Model *self) {
    release_bound(self);
    if (self->work != NULL) {
        free_daqp_workspace(self->work);
        free_daqp_ldp(self->work);
        free(self->work);
    }
    Py_buffer *held[5] = {&self->A, &self->bu, &self->bl, &self->sense, &self->breaks};
    for (int i = 0; i < self->held; i++) PyBuffer_Release(held[i]);
    free(self->H);
    free(self->f);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* A C-contiguous buffer of `format` ("d" or "i") with `ndim` dimensions; -1 with an error. */
static int contiguous(PyObject *obj, Py_buffer *view, const char *format, int ndim,
                      int writable, const char *what) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) != 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_ValueError, "%s: expected a C-contiguous %s array", what,
                     format[0] == 'd' ? "float64" : "int32");
        return -1;
    }
    size_t size = format[0] == 'd' ? sizeof(double) : sizeof(int);
    if (view->ndim != ndim || view->format == NULL || (size_t)view->itemsize != size ||
        strcmp(view->format, format) != 0) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "%s: expected a %d-D %s array", what, ndim,
                     format[0] == 'd' ? "float64" : "int32");
        return -1;
    }
    return 0;
}

/* A float64 view of `ndim` dimensions, any strides; -1 with an error. */
static int strided(PyObject *obj, Py_buffer *view, int ndim, const char *what) {
    if (PyObject_GetBuffer(obj, view, PyBUF_STRIDES | PyBUF_FORMAT) != 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_ValueError, "%s: expected a float64 array", what);
        return -1;
    }
    if (view->ndim != ndim || view->itemsize != 8 || view->format == NULL ||
        strcmp(view->format, "d") != 0) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "%s: expected a %d-D float64 array", what, ndim);
        return -1;
    }
    return 0;
}

/* Our settings on top of daqp's defaults (daqp_backend.py `_SETTINGS`). */
static void apply_settings(Model *self) {
    allocate_daqp_settings(self->work);
    self->work->settings->primal_tol = self->primal_tol;
    self->work->settings->iter_limit = self->iter_limit;
}

static int Model_init(Model *self, PyObject *args, PyObject *kwds) {
    static char *names[] = {"A", "bu", "bl", "sense", "breaks", "primal_tol", "iter_limit",
                            NULL};
    PyObject *obj[5];
    if (self->work != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Model: already initialised");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOOOdi", names, &obj[0], &obj[1], &obj[2],
                                     &obj[3], &obj[4], &self->primal_tol, &self->iter_limit))
        return -1;
    Py_buffer *views[5] = {&self->A, &self->bu, &self->bl, &self->sense, &self->breaks};
    const char *formats[5] = {"d", "d", "d", "i", "i"};
    const int dims[5] = {2, 1, 1, 1, 1};
    const char *what[5] = {"A", "bu", "bl", "sense", "breaks"};
    for (; self->held < 5; self->held++) {
        int i = self->held;
        if (contiguous(obj[i], views[i], formats[i], dims[i], i < 4, what[i]) != 0) return -1;
    }
    Py_ssize_t rows = self->A.shape[0], n = self->A.shape[1], m = n + rows;
    if (n < 1 || self->bu.shape[0] != m || self->bl.shape[0] != m ||
        self->sense.shape[0] != m) {
        PyErr_SetString(PyExc_ValueError,
                        "Model: A (rows, n) with n >= 1, bu, bl and sense (n + rows)");
        return -1;
    }
    const int *breaks = self->breaks.buf;
    for (Py_ssize_t k = 0; k < self->breaks.shape[0]; k++)
        if (breaks[k] < 0 || breaks[k] > m || (k > 0 && breaks[k] < breaks[k - 1])) {
            PyErr_SetString(PyExc_ValueError, "Model: breaks must rise within [0, n + rows]");
            return -1;
        }
    self->n = (int)n;
    self->rows = (int)rows;
    self->H = calloc((size_t)(n * n), sizeof(double));
    self->f = calloc((size_t)n, sizeof(double));
    self->work = calloc(1, sizeof(DAQPWorkspace));
    if (self->H == NULL || self->f == NULL || self->work == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) self->H[i * n + i] = 1.0;
    apply_settings(self);
    DAQPProblem qp = {(int)n, (int)m, (int)n, self->H, self->f,
                      rows ? self->A.buf : NULL, self->bu.buf, self->bl.buf,
                      self->sense.buf, self->breaks.shape[0] ? self->breaks.buf : NULL,
                      (int)self->breaks.shape[0], 0};
    self->qp = qp;
    return 0;
}

/* Set up (first time, as daqp.Model.setup) or update A, bu, bl (as daqp.Model.update), then
 * solve into x and lam. */
static int solve_into(Model *self, double *x, double *lam) {
    int flag;
    DAQPWorkspace *work = self->work;
    if (!self->ready) {
        if (self->allocated) { /* a fresh setup: daqp's workspace as new */
            free_daqp_workspace(work);
            free_daqp_ldp(work);
            memset(work, 0, sizeof(*work));
            apply_settings(self);
        }
        self->qp.sense = self->sense.buf;
        DAQPSettings *settings = work->settings;
        double setup_time = 0.0;
        flag = setup_daqp_main(&self->qp, work, &setup_time, 0);
        self->allocated = 1;
        if (flag < 0) {
            work->settings = settings; /* setup lets go of the settings it did not allocate */
            return flag;
        }
        self->ready = 1;
    } else if (self->rows) {
        /* daqp.Model.update(A=, bupper=, blower=): the working set of the last solve stays */
        self->qp.sense = work->sense;
        flag = daqp_update_ldp(DAQP_UPDATE_M | DAQP_UPDATE_d | DAQP_UPDATE_sense, work,
                               &self->qp);
        if (flag < 0) return flag;
    } else {
        flag = daqp_update_ldp(DAQP_UPDATE_d, work, &self->qp);
        if (flag < 0) return flag;
    }
    DAQPResult res = {x, lam, 0.0, 0.0, 0, 0, 0, 0.0, 0.0};
    daqp_solve(&res, work);
    return res.exitflag;
}

static PyObject *Model_solve(Model *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs < 1 || nargs > 2) {
        PyErr_SetString(PyExc_TypeError, "solve(x, lam=None)");
        return NULL;
    }
    Py_buffer x, lam;
    int has_lam = nargs == 2 && args[1] != Py_None;
    if (contiguous(args[0], &x, "d", 1, 1, "x") != 0) return NULL;
    if (has_lam && contiguous(args[1], &lam, "d", 1, 1, "lam") != 0) {
        PyBuffer_Release(&x);
        return NULL;
    }
    PyObject *ret = NULL;
    if (x.shape[0] != self->n || (has_lam && lam.shape[0] != self->n + self->rows))
        PyErr_SetString(PyExc_ValueError, "solve: x (n) and lam (n + rows)");
    else
        ret = PyLong_FromLong(solve_into(self, x.buf, has_lam ? lam.buf : NULL));
    PyBuffer_Release(&x);
    if (has_lam) PyBuffer_Release(&lam);
    return ret;
}

static PyObject *Model_bind(Model *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3 && nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "bind(upper, lower, levels, rows=None)");
        return NULL;
    }
    release_bound(self);
    const int *breaks = self->breaks.buf;
    int hard = self->breaks.shape[0] ? breaks[0] - self->n : -1;
    if (hard < 0) {
        PyErr_SetString(PyExc_ValueError, "bind: the first level must hold the box");
        return NULL;
    }
    PyObject *levels = PySequence_Fast(args[2], "bind: levels must be a sequence");
    if (levels == NULL) return NULL;
    Py_ssize_t count = PySequence_Fast_GET_SIZE(levels);
    if (count < 1 || count > MAX_LEVELS) {
        PyErr_Format(PyExc_ValueError, "bind: 1 to %d levels", MAX_LEVELS);
        goto fail;
    }
    if (strided(args[0], &self->upper, 1, "upper") != 0) goto fail;
    if (strided(args[1], &self->lower, 1, "lower") != 0) {
        PyBuffer_Release(&self->upper);
        goto fail;
    }
    self->bound = 1;
    PyObject *rows_arg = nargs == 4 ? args[3] : Py_None;
    if ((rows_arg == Py_None) != (hard == 0)) {
        PyErr_Format(PyExc_ValueError, "bind: this model has %d hard rows", hard);
        goto fail;
    }
    if (hard > 0) {
        PyObject *C, *c_lower, *c_upper;
        if (!PyTuple_Check(rows_arg) ||
            !PyArg_ParseTuple(rows_arg, "OOO", &C, &c_lower, &c_upper)) {
            PyErr_SetString(PyExc_ValueError, "bind: rows is (C, c_lower, c_upper)");
            goto fail;
        }
        if (strided(C, &self->C, 2, "C") != 0) goto fail;
        if (strided(c_lower, &self->c_lower, 1, "c_lower") != 0) {
            PyBuffer_Release(&self->C);
            goto fail;
        }
        if (strided(c_upper, &self->c_upper, 1, "c_upper") != 0) {
            PyBuffer_Release(&self->C);
            PyBuffer_Release(&self->c_lower);
            goto fail;
        }
        self->hard = hard;
        if (self->C.shape[0] != hard || self->C.shape[1] != self->n ||
            self->c_lower.shape[0] != hard || self->c_upper.shape[0] != hard) {
            PyErr_SetString(PyExc_ValueError, "bind: C (p, n), c_lower and c_upper (p)");
            goto fail;
        }
    }
    Py_ssize_t rows = hard, widest = 0;
    for (Py_ssize_t k = 0; k < count; k++) {
        PyObject *level = PySequence_Fast_GET_ITEM(levels, k);
        PyObject *J, *v;
        int identity;
        if (!PyTuple_Check(level) || !PyArg_ParseTuple(level, "OOp", &J, &v, &identity)) {
            PyErr_SetString(PyExc_ValueError, "bind: each level is (J, v, identity)");
            goto fail;
        }
        if (strided(J, &self->J[k], 2, "J") != 0) goto fail;
        if (strided(v, &self->v[k], 1, "v") != 0) {
            PyBuffer_Release(&self->J[k]);
            goto fail;
        }
        self->identity[k] = identity;
        self->levels = (int)k + 1;
        Py_ssize_t m = self->J[k].shape[0];
        if (self->J[k].shape[1] != self->n || self->v[k].shape[0] != m) {
            PyErr_SetString(PyExc_ValueError, "bind: a level's J (m, n) and v (m)");
            goto fail;
        }
        rows += m;
        if (m > widest) widest = m;
    }
    if (rows != self->rows || self->upper.shape[0] != self->n ||
        self->lower.shape[0] != self->n) {
        PyErr_SetString(PyExc_ValueError,
                        "bind: the levels' rows must be A's, upper and lower (n)");
        goto fail;
    }
    self->scratch = malloc((size_t)(2 * widest * widest + widest + widest * (self->n + 1)) *
                           sizeof(double));
    if (self->scratch == NULL) {
        PyErr_NoMemory();
        goto fail;
    }
    Py_DECREF(levels);
    Py_RETURN_NONE;
fail:
    release_bound(self);
    Py_DECREF(levels);
    return NULL;
}

#define AT1(b, i) (*(const double *)((const char *)(b).buf + (i) * (b).strides[0]))
#define AT2(b, i, j) \
    (*(const double *)((const char *)(b).buf + (i) * (b).strides[0] + (j) * (b).strides[1]))

/* x within daqp's ±infinity (np.clip's: nan stays nan). */
static double clipped(double x) { return x > DAQP_INF ? DAQP_INF : x < -DAQP_INF ? -DAQP_INF : x; }

/* The bound levels into A, bu, bl, then solve into x: daqp's exit flag; after a failure
 * (flag < 0) the next solve sets daqp up afresh. */
static int solve_bound(Model *self, double *x) {
    const int n = self->n, p = self->hard;
    double *A = self->A.buf, *bu = self->bu.buf, *bl = self->bl.buf;
    for (int i = 0; i < n; i++) {
        bu[i] = clipped(AT1(self->upper, i));
        bl[i] = clipped(AT1(self->lower, i));
    }
    for (int i = 0; i < p; i++) {
        bu[n + i] = clipped(AT1(self->c_upper, i));
        bl[n + i] = clipped(AT1(self->c_lower, i));
        for (int j = 0; j < n; j++) A[i * n + j] = AT2(self->C, i, j);
    }
    int row = p;
    for (int k = 0; k < self->levels; k++) {
        const Py_buffer *J = &self->J[k], *v = &self->v[k];
        int m = (int)J->shape[0];
        double *TJ = A + (ptrdiff_t)row * n, *Tv = bu + n + row;
        if (self->identity[k] || m < 2) {
            for (int i = 0; i < m; i++) {
                Tv[i] = AT1(*v, i);
                for (int j = 0; j < n; j++) TJ[i * n + j] = AT2(*J, i, j);
            }
        } else {
            double *Jc = self->scratch + 2 * m * m + m, *vc = Jc + m * n;
            for (int i = 0; i < m; i++) {
                vc[i] = AT1(*v, i);
                for (int j = 0; j < n; j++) Jc[i * n + j] = AT2(*J, i, j);
            }
            equalize_rows_into(Jc, vc, m, n, self->scratch, TJ, Tv);
        }
        row += m;
    }
    memcpy(bl + n + p, bu + n + p, (size_t)(self->rows - p) * sizeof(double));
    int flag = solve_into(self, x, NULL);
    if (flag < 0) self->ready = 0;
    return flag;
}

static PyObject *Model_solve_levels(Model *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 1) {
        PyErr_SetString(PyExc_TypeError, "solve_levels(x)");
        return NULL;
    }
    if (!self->bound) {
        PyErr_SetString(PyExc_RuntimeError, "solve_levels: bind the levels first");
        return NULL;
    }
    Py_buffer x;
    if (contiguous(args[0], &x, "d", 1, 1, "x") != 0) return NULL;
    if (x.shape[0] != self->n) {
        PyBuffer_Release(&x);
        PyErr_SetString(PyExc_ValueError, "solve_levels: x (n)");
        return NULL;
    }
    int flag = solve_bound(self, x.buf);
    PyBuffer_Release(&x);
    return PyLong_FromLong(flag);
}

static PyObject *Model_reset(Model *self, PyObject *unused) {
    (void)unused;
    self->ready = 0;
    Py_RETURN_NONE;
}

static PyMethodDef Model_methods[] = {
    {"solve", (PyCFunction)(void (*)(void))Model_solve, METH_FASTCALL,
     "solve(x, lam=None) -> int: set up or update, then solve; daqp's exit flag"},
    {"bind", (PyCFunction)(void (*)(void))Model_bind, METH_FASTCALL,
     "bind(upper, lower, levels, rows=None): the box, ((J, v, identity), ...) and the hard "
     "rows (C, c_lower, c_upper) solve_levels reads"},
    {"solve_levels", (PyCFunction)(void (*)(void))Model_solve_levels, METH_FASTCALL,
     "solve_levels(x) -> int: the bound levels into A, bu, bl, then solve"},
    {"reset", (PyCFunction)Model_reset, METH_NOARGS, "reset(): the next solve sets up afresh"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject ModelType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "taskctl.control.solvers._daqp.Model",
    .tp_basicsize = sizeof(Model),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "One daqp workspace over caller-owned A, bu, bl (see the module doc).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Model_init,
    .tp_dealloc = (destructor)Model_dealloc,
    .tp_methods = Model_methods,
};

/* SOLVE_LEVELS's function: `solve_levels` for C callers (_tick.c's `solved`), x of the
 * model's n. Returns daqp's exit flag, or SOLVE_LEVELS_ERROR with an exception set when
 * `model` is not a Model bound with `rows` hard rows. */
static int solve_levels_c(PyObject *model, int rows, double *x) {
    if (!PyObject_TypeCheck(model, &ModelType) || !((Model *)model)->bound) {
        PyErr_SetString(PyExc_TypeError, "solved: a bound _daqp.Model expected");
        return SOLVE_LEVELS_ERROR;
    }
    if (((Model *)model)->hard != rows) {
        PyErr_Format(PyExc_ValueError, "solved: the levels have %d hard rows, the model %d",
                     rows, ((Model *)model)->hard);
        return SOLVE_LEVELS_ERROR;
    }
    return solve_bound((Model *)model, x);
}

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_daqp",
    "daqp's workspace called from C (the daqp backend's solves; see _daqp.c).", -1, NULL,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__daqp(void) {
    if (PyType_Ready(&ModelType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    Py_INCREF(&ModelType);
    if (PyModule_AddObject(m, "Model", (PyObject *)&ModelType) < 0) {
        Py_DECREF(&ModelType);
        Py_DECREF(m);
        return NULL;
    }
    PyObject *api = PyCapsule_New((void *)solve_levels_c, SOLVE_LEVELS_NAME, NULL);
    if (api == NULL || PyModule_AddObject(m, "SOLVE_LEVELS", api) < 0) {
        Py_XDECREF(api);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
