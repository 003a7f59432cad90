/* taskctl.control._kernel: the controller tick's joint box and integration, in C.
 *
 * velocity_box(q, k, k_lower, k_upper, v_min, v_max, lower, upper) -> bool
 * integrate(q, dq, dt, q_min, q_max, near_min, near_max, lower, upper, q_next, active)
 * collision_rows(witness, J, masks, found, distances, aim, slope, dt, C, lower)
 *
 * Pure functions on float64 arrays (any strides), each the counterpart of a numpy expression
 * that tests/taskctl/test_kernel.py compares it with. (The strict-priority solve is the solver
 * seam's: taskctl/control/solvers, the C fast path in solvers/_hqp.c.)
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

/* Get a float64 buffer with ndim dims; 0 or −1 with an exception set. */
static int get_view(PyObject *obj, Py_buffer *view, int ndim, int writable, const char *what) {
    int flags = PyBUF_STRIDES | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) != 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a float64 array", what);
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

/* Views of `count` 1-D float64 vectors of one length, writable from index `first_writable` on.
 * *got counts the views acquired (release them also on failure); returns -1 on error. */
static int get_vectors(PyObject *const *objs, Py_buffer *views, int count, int first_writable,
                       const char *const *names, int *got) {
    for (*got = 0; *got < count; (*got)++)
        if (get_view(objs[*got], &views[*got], 1, *got >= first_writable, names[*got]) != 0)
            return -1;
    for (int i = 1; i < count; i++) {
        if (views[i].shape[0] != views[0].shape[0]) {
            PyErr_Format(PyExc_ValueError, "%s: expected length %zd", names[i],
                         views[0].shape[0]);
            return -1;
        }
    }
    return 0;
}



/* velocity_box(q, k, k_lower, k_upper, v_min, v_max, lower, upper) -> bool
 * The joint box of the position and velocity limits at q: lower = max(k_lower − k·q, v_min),
 * upper = min(k_upper − k·q, v_max) (k = gain/dt, k_lower = k·q_min, k_upper = k·q_max).
 * False when some lower > upper (a joint outside its range) or a value is nan. */
static PyObject *kernel_velocity_box(PyObject *self, PyObject *args) {
    PyObject *o[7];
    double k;
    (void)self;
    if (!PyArg_ParseTuple(args, "OdOOOOOO", &o[0], &k, &o[1], &o[2], &o[3], &o[4], &o[5], &o[6]))
        return NULL;
    static const char *names[7] = {"q", "k_lower", "k_upper", "v_min", "v_max", "lower", "upper"};
    Py_buffer b[7];
    int got = 0, ok = 1;
    PyObject *ret = NULL;
    if (get_vectors(o, b, 7, 5, names, &got) != 0) goto done;
    Py_ssize_t n = b[0].shape[0];
#define AT(j, i) (*(double *)((char *)b[j].buf + (i) * b[j].strides[0]))
    for (Py_ssize_t i = 0; i < n; i++) {
        double kq = k * AT(0, i);
        double lo = fmax(AT(1, i) - kq, AT(3, i)), hi = fmin(AT(2, i) - kq, AT(4, i));
        AT(5, i) = lo;
        AT(6, i) = hi;
        ok &= (lo <= hi) && (kq == kq); /* fmax/fmin drop a nan: test q itself */
    }
#undef AT
    ret = PyBool_FromLong(ok);
done:
    for (int i = 0; i < got; i++) PyBuffer_Release(&b[i]);
    return ret;
}

/* integrate(q, dq, dt, q_min, q_max, near_min, near_max, lower, upper, q_next, active)
 * q_next = clip(q + dq·dt, q_min, q_max); active[i] (bool) = q_i < near_min_i or
 * q_i > near_max_i (inside a limit's activation margin) or dq_i within 1e-9 of the box
 * [lower_i, upper_i]. */
static PyObject *kernel_integrate(PyObject *self, PyObject *args) {
    PyObject *o[10];
    double dt;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOdOOOOOOOO", &o[0], &o[1], &dt, &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &o[9]))
        return NULL;
    static const char *names[10] = {"q", "dq", "q_min", "q_max", "near_min",
                                    "near_max", "lower", "upper", "q_next", "active"};
    Py_buffer b[10];
    int got = 0;
    PyObject *ret = NULL;
    if (get_vectors(o, b, 9, 8, names, &got) != 0) goto done;
    if (PyObject_GetBuffer(o[9], &b[9], PyBUF_STRIDES | PyBUF_FORMAT | PyBUF_WRITABLE) != 0) {
        PyErr_SetString(PyExc_TypeError, "active: expected a writable bool array");
        goto done;
    }
    got = 10;
    if (b[9].ndim != 1 || b[9].itemsize != 1 || b[9].format == NULL ||
        strcmp(b[9].format, "?") != 0) {
        PyErr_SetString(PyExc_ValueError, "active: expected a 1-D bool array");
        goto done;
    }
    Py_ssize_t n = b[0].shape[0];
    if (b[9].shape[0] != n) {
        PyErr_Format(PyExc_ValueError, "active: expected length %zd", n);
        goto done;
    }
#define AT(j, i) (*(double *)((char *)b[j].buf + (i) * b[j].strides[0]))
    for (Py_ssize_t i = 0; i < n; i++) {
        double q = AT(0, i), dq = AT(1, i);
        AT(8, i) = fmin(fmax(q + dq * dt, AT(2, i)), AT(3, i));
        double room = fmin(dq - AT(6, i), AT(7, i) - dq);
        *((char *)b[9].buf + i * b[9].strides[0]) =
            (char)(q < AT(4, i) || q > AT(5, i) || room <= 1e-9);
    }
#undef AT
    Py_INCREF(Py_None);
    ret = Py_None;
done:
    for (int i = 0; i < got; i++) PyBuffer_Release(&b[i]);
    return ret;
}

/* collision_rows(witness, J, masks, found, distances, aim, slope, dt, C, lower)
 * The collision limit's rows (taskctl/control/collision/collision_limit.py), for the m pairs
 * found[i] (m = len(found) = len(distances)): with witness[i] = (n, p1, p2) (unit normal from
 * p1 to p2 and the witness points, world frame [m]), J (6, nv) the WORLD joint Jacobians
 * (linear rows first) and masks (2, P, nv) the joints moving each pair's first and second
 * geometry,
 *   C[i] = masks[1, k] * (nᵀ J_v + (p2 × n)ᵀ J_ω) − masks[0, k] * (nᵀ J_v + (p1 × n)ᵀ J_ω),
 * k = found[i] (ḋ = nᵀ (v(p2) − v(p1)), v(p) = v_O + ω × p), and the velocity damper's bound
 *   lower[i] = 0 if e <= 0 else −min(slope·e, e/dt),  e = distances[i] − aim. */
static PyObject *kernel_collision_rows(PyObject *self, PyObject *args) {
    PyObject *ow, *oj, *om, *ofound, *odist, *oc, *olow;
    double aim, slope, dt;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOdddOO", &ow, &oj, &om, &ofound, &odist, &aim, &slope, &dt,
                          &oc, &olow))
        return NULL;
    Py_buffer b[5];
    int got = 0;
    PyObject *ret = NULL, *found = NULL, *dist = NULL;
    PyObject *objs[5] = {ow, oj, om, oc, olow};
    static const int ndims[5] = {3, 2, 3, 2, 1};
    static const char *names[5] = {"witness", "J", "masks", "C", "lower"};
    for (; got < 5; got++)
        if (get_view(objs[got], &b[got], ndims[got], got >= 3, names[got]) != 0) goto done;
    found = PySequence_Fast(ofound, "found: expected a sequence of ints");
    if (found == NULL) goto done;
    dist = PySequence_Fast(odist, "distances: expected a sequence of floats");
    if (dist == NULL) goto done;
    Py_ssize_t m = PySequence_Fast_GET_SIZE(found), nv = b[1].shape[1], pairs = b[2].shape[1];
    if (PySequence_Fast_GET_SIZE(dist) != m || b[0].shape[0] < m || b[0].shape[1] != 3 ||
        b[0].shape[2] != 3 || b[1].shape[0] != 6 || b[2].shape[0] != 2 ||
        b[2].shape[2] != nv || b[3].shape[0] != m || b[3].shape[1] != nv || b[4].shape[0] != m) {
        PyErr_SetString(PyExc_ValueError,
                        "collision_rows: expected witness (>=m, 3, 3), J (6, nv), masks "
                        "(2, P, nv), m distances, C (m, nv), lower (m,)");
        goto done;
    }
#define W(i, r, c) \
    (*(double *)((char *)b[0].buf + (i) * b[0].strides[0] + (r) * b[0].strides[1] + \
                 (c) * b[0].strides[2]))
#define A2(j, r, c) (*(double *)((char *)b[j].buf + (r) * b[j].strides[0] + (c) * b[j].strides[1]))
#define MASK(s, k, c) \
    (*(double *)((char *)b[2].buf + (s) * b[2].strides[0] + (k) * b[2].strides[1] + \
                 (c) * b[2].strides[2]))
    for (Py_ssize_t i = 0; i < m; i++) {
        Py_ssize_t k = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(found, i));
        double d = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(dist, i));
        if (PyErr_Occurred()) goto done;
        if (k < 0 || k >= pairs) {
            PyErr_Format(PyExc_IndexError, "found[%zd] = %zd: expected 0 <= k < %zd", i, k, pairs);
            goto done;
        }
        double n[3] = {W(i, 0, 0), W(i, 0, 1), W(i, 0, 2)}, x[2][3];
        for (int s = 0; s < 2; s++) { /* x[s] = p × n, p = p1 (s = 0) or p2 (s = 1) */
            double p0 = W(i, s + 1, 0), p1 = W(i, s + 1, 1), p2 = W(i, s + 1, 2);
            x[s][0] = p1 * n[2] - p2 * n[1];
            x[s][1] = p2 * n[0] - p0 * n[2];
            x[s][2] = p0 * n[1] - p1 * n[0];
        }
        for (Py_ssize_t c = 0; c < nv; c++) {
            double along = n[0] * A2(1, 0, c) + n[1] * A2(1, 1, c) + n[2] * A2(1, 2, c);
            double r1 = x[0][0] * A2(1, 3, c) + x[0][1] * A2(1, 4, c) + x[0][2] * A2(1, 5, c);
            double r2 = x[1][0] * A2(1, 3, c) + x[1][1] * A2(1, 4, c) + x[1][2] * A2(1, 5, c);
            A2(3, i, c) = MASK(1, k, c) * (along + r2) - MASK(0, k, c) * (along + r1);
        }
        double e = d - aim;
        *(double *)((char *)b[4].buf + i * b[4].strides[0]) =
            e <= 0.0 ? 0.0 : -fmin(slope * e, e / dt);
    }
#undef W
#undef A2
#undef MASK
    Py_INCREF(Py_None);
    ret = Py_None;
done:
    Py_XDECREF(found);
    Py_XDECREF(dist);
    for (int i = 0; i < got; i++) PyBuffer_Release(&b[i]);
    return ret;
}

static PyMethodDef methods[] = {
    {"velocity_box", kernel_velocity_box, METH_VARARGS,
     "velocity_box(q, k, k_lower, k_upper, v_min, v_max, lower, upper) -> bool"},
    {"integrate", kernel_integrate, METH_VARARGS,
     "integrate(q, dq, dt, q_min, q_max, near_min, near_max, lower, upper, q_next, active)"},
    {"collision_rows", kernel_collision_rows, METH_VARARGS,
     "collision_rows(witness, J, masks, found, distances, aim, slope, dt, C, lower)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernel",
    "The numerical hot path of a controller tick in C (see the file's header).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
