/* taskctl.control.solvers._fast: the solver seam's per-tick checks and row equalisation in C.
 *
 * Pure functions on float64 arrays, each the exact counterpart of a Python reference in
 * taskctl/control/solvers (problem.py, daqp_backend.py) that the tests compare it with:
 *   all_finite(*arrays)            every entry of every array is finite (None skipped)
 *   ordered(lo1, hi1, lo2, hi2...) no nan in any bound and lo <= hi entrywise, per pair
 *   residual(J, v, x)              ‖J x − v‖₂
 *   violation(lower, upper, x)     largest relative violation max((lo − x)/max(1,|lo|), ...)
 *   equalize_rows(J, v, TJ, Tv)    TJ = T J, Tv = T v with T orthogonal and the rows of T J of
 *                                  equal norm (Chan and Li's m − 1 plane rotations)
 *   null_space(E, out)             an orthonormal basis of {y : E y = 0} (pivoted QR)
 *   osqp_level(J, v, Z, x, ...)    one osqp level's P, q, A, l, u without inequality rows, in
 *                                  the workspace's value order (osqp_backend.py's assembly)
 * Everything else of the seam is Python; these run on every tick of every backend.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "_equalize.h"

/* A float64 view of any shape (strided); 0 or -1 with an exception set. */
static int view_of(PyObject *obj, Py_buffer *view, int writable, const char *what) {
    int flags = PyBUF_STRIDES | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) != 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a float64 array", what);
        return -1;
    }
    if (view->itemsize != 8 || view->format == NULL || strcmp(view->format, "d") != 0) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "%s: expected a float64 array", what);
        return -1;
    }
    return 0;
}

/* Entry i of a 1-D view, entry (i, j) of a 2-D view. */
#define AT1(b, i) (*(const double *)((const char *)(b).buf + (i) * (b).strides[0]))
#define AT2(b, i, j) \
    (*(const double *)((const char *)(b).buf + (i) * (b).strides[0] + (j) * (b).strides[1]))

/* Visit every entry of an N-D view; returns 0 at the first entry `ok` rejects. */
static int all_entries(const Py_buffer *b, int (*ok)(double)) {
    if (b->ndim == 0) return ok(*(const double *)b->buf);
    Py_ssize_t idx[8] = {0};
    if (b->ndim > 8) return -1;
    for (int d = 0; d < b->ndim; d++)
        if (b->shape[d] == 0) return 1;
    for (;;) {
        const char *p = (const char *)b->buf;
        for (int d = 0; d < b->ndim; d++) p += idx[d] * b->strides[d];
        if (!ok(*(const double *)p)) return 0;
        int d = b->ndim - 1;
        while (d >= 0 && ++idx[d] == b->shape[d]) idx[d--] = 0;
        if (d < 0) return 1;
    }
}

static int is_finite(double x) { return isfinite(x); }

static PyObject *fast_all_finite(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    for (Py_ssize_t k = 0; k < nargs; k++) {
        if (args[k] == Py_None) continue;
        Py_buffer b;
        if (view_of(args[k], &b, 0, "all_finite") != 0) return NULL;
        int r = all_entries(&b, is_finite);
        PyBuffer_Release(&b);
        if (r < 0) {
            PyErr_SetString(PyExc_ValueError, "all_finite: more than 8 dimensions");
            return NULL;
        }
        if (!r) Py_RETURN_FALSE;
    }
    Py_RETURN_TRUE;
}

static PyObject *fast_ordered(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs % 2) {
        PyErr_SetString(PyExc_TypeError, "ordered: expected pairs (lower, upper)");
        return NULL;
    }
    for (Py_ssize_t k = 0; k < nargs; k += 2) {
        if (args[k] == Py_None && args[k + 1] == Py_None) continue;
        Py_buffer lo, hi;
        if (view_of(args[k], &lo, 0, "ordered: lower") != 0) return NULL;
        if (view_of(args[k + 1], &hi, 0, "ordered: upper") != 0) {
            PyBuffer_Release(&lo);
            return NULL;
        }
        int ok = lo.ndim == 1 && hi.ndim == 1 && lo.shape[0] == hi.shape[0];
        for (Py_ssize_t i = 0; ok && i < lo.shape[0]; i++) ok = AT1(lo, i) <= AT1(hi, i);
        PyBuffer_Release(&lo);
        PyBuffer_Release(&hi);
        if (!ok) Py_RETURN_FALSE; /* a nan compares false: not ordered */
    }
    Py_RETURN_TRUE;
}

static PyObject *fast_residual(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "residual(J, v, x)");
        return NULL;
    }
    Py_buffer J, v, x;
    if (view_of(args[0], &J, 0, "J") != 0) return NULL;
    if (view_of(args[1], &v, 0, "v") != 0) {
        PyBuffer_Release(&J);
        return NULL;
    }
    if (view_of(args[2], &x, 0, "x") != 0) {
        PyBuffer_Release(&J);
        PyBuffer_Release(&v);
        return NULL;
    }
    PyObject *ret = NULL;
    if (J.ndim != 2 || v.ndim != 1 || x.ndim != 1 || J.shape[0] != v.shape[0] ||
        J.shape[1] != x.shape[0]) {
        PyErr_SetString(PyExc_ValueError, "residual: J (m, n), v (m,), x (n,) expected");
    } else {
        double sum = 0.0;
        for (Py_ssize_t i = 0; i < J.shape[0]; i++) {
            double r = -AT1(v, i);
            for (Py_ssize_t j = 0; j < J.shape[1]; j++) r += AT2(J, i, j) * AT1(x, j);
            sum += r * r;
        }
        ret = PyFloat_FromDouble(sqrt(sum));
    }
    PyBuffer_Release(&J);
    PyBuffer_Release(&v);
    PyBuffer_Release(&x);
    return ret;
}

/* max over i of the relative violations of lower_i <= y_i <= upper_i (infinite sides never
 * violated); a nan y_i is an infinite violation. */
static double worst_violation(const Py_buffer *lo, const Py_buffer *hi, const double *y) {
    double worst = 0.0;
    for (Py_ssize_t i = 0; i < lo->shape[0]; i++) {
        double l = AT1(*lo, i), u = AT1(*hi, i), yi = y[i];
        if (isnan(yi)) return INFINITY;
        if (isfinite(l)) worst = fmax(worst, (l - yi) / fmax(1.0, fabs(l)));
        if (isfinite(u)) worst = fmax(worst, (yi - u) / fmax(1.0, fabs(u)));
    }
    return worst;
}

/* violation(lower, upper, x[, C, c_lower, c_upper]): the box on x, then the rows on C x. */
static PyObject *fast_violation(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 3 && nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "violation(lower, upper, x[, C, c_lower, c_upper])");
        return NULL;
    }
    Py_buffer b[6];
    int got = 0;
    PyObject *ret = NULL;
    double *cx = NULL;
    for (; got < (int)nargs; got++)
        if (view_of(args[got], &b[got], 0, "violation") != 0) goto done;
    Py_ssize_t n = b[2].shape[0];
    if (b[0].ndim != 1 || b[1].ndim != 1 || b[2].ndim != 1 || b[0].shape[0] != n ||
        b[1].shape[0] != n) {
        PyErr_SetString(PyExc_ValueError, "violation: lower, upper, x of one length expected");
        goto done;
    }
    double *x = malloc((size_t)(n ? n : 1) * sizeof(double));
    if (x == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t i = 0; i < n; i++) x[i] = AT1(b[2], i);
    double worst = worst_violation(&b[0], &b[1], x);
    if (nargs == 6) {
        Py_ssize_t p = b[3].ndim == 2 ? b[3].shape[0] : -1;
        if (p < 0 || b[3].shape[1] != n || b[4].ndim != 1 || b[5].ndim != 1 ||
            b[4].shape[0] != p || b[5].shape[0] != p) {
            free(x);
            PyErr_SetString(PyExc_ValueError, "violation: C (p, n), c_lower, c_upper (p,)");
            goto done;
        }
        cx = malloc((size_t)(p ? p : 1) * sizeof(double));
        if (cx == NULL) {
            free(x);
            PyErr_NoMemory();
            goto done;
        }
        for (Py_ssize_t i = 0; i < p; i++) {
            double s = 0.0;
            for (Py_ssize_t j = 0; j < n; j++) s += AT2(b[3], i, j) * x[j];
            cx[i] = s;
        }
        worst = fmax(worst, worst_violation(&b[4], &b[5], cx));
        if (worst != worst) worst = INFINITY;
    }
    free(x);
    ret = PyFloat_FromDouble(worst);
done:
    free(cx);
    for (int i = 0; i < got; i++) PyBuffer_Release(&b[i]);
    return ret;
}

/* equalize_rows(J, v, TJ, Tv) -> bool: writes T J and T v (or J and v when no rotation). */
static PyObject *fast_equalize_rows(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "equalize_rows(J, v, TJ, Tv)");
        return NULL;
    }
    Py_buffer b[4];
    int got = 0;
    PyObject *ret = NULL;
    double *work = NULL;
    for (; got < 4; got++)
        if (view_of(args[got], &b[got], got >= 2, got >= 2 ? "TJ/Tv" : "J/v") != 0) goto done;
    if (b[0].ndim != 2 || b[1].ndim != 1 || b[2].ndim != 2 || b[3].ndim != 1) {
        PyErr_SetString(PyExc_ValueError, "equalize_rows: J, TJ (m, n) and v, Tv (m,)");
        goto done;
    }
    Py_ssize_t m = b[0].shape[0], n = b[0].shape[1];
    if (b[1].shape[0] != m || b[2].shape[0] != m || b[2].shape[1] != n || b[3].shape[0] != m) {
        PyErr_SetString(PyExc_ValueError, "equalize_rows: shapes do not match");
        goto done;
    }
    size_t size = (size_t)(2 * m * m + m + 2 * (m * n + m) + 1);
    work = malloc(size * sizeof(double));
    if (work == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    double *scratch = work, *Jc = scratch + 2 * m * m + m, *vc = Jc + m * n;
    double *TJ = vc + m, *Tv = TJ + m * n;
    for (Py_ssize_t i = 0; i < m; i++) {
        vc[i] = AT1(b[1], i);
        for (Py_ssize_t j = 0; j < n; j++) Jc[i * n + j] = AT2(b[0], i, j);
    }
    int rotated = equalize_rows_into(Jc, vc, m, n, scratch, TJ, Tv);
    for (Py_ssize_t i = 0; i < m; i++) {
        *(double *)((char *)b[3].buf + i * b[3].strides[0]) = Tv[i];
        for (Py_ssize_t j = 0; j < n; j++)
            *(double *)((char *)b[2].buf + i * b[2].strides[0] + j * b[2].strides[1]) =
                TJ[i * n + j];
    }
    ret = PyBool_FromLong(rotated);
done:
    free(work);
    for (int i = 0; i < got; i++) PyBuffer_Release(&b[i]);
    return ret;
}

/* One osqp level's data without inequality rows (osqp_backend.py `_LevelQP`, r = 0, nothing
 * kept from above): over z = [y; w] (w the anchor), q̇ = x + Z y,
 *   P = 2ρI + (2/s2)(JZ)ᵀJZ (d × d, then 1 for w), q = 2ρZᵀx + (2/s2)(JZ)ᵀ(Jx − v) (then −1),
 *   A = [Z 0; 0 1], l = [min(lower − x, slack); 0], u = [max(upper − x, −slack); 0],
 * slack = OSQP's infinity on the first level, else 0. Px: P's upper triangle column by
 * column (CSC order), Ax: A column-major (dense CSC), as the workspace's patterns. */
static PyObject *fast_osqp_level(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 14) {
        PyErr_SetString(PyExc_TypeError,
                        "osqp_level(J, v, Z, x, lower, upper, rho, s2, first, Px, q, Ax, l, u)");
        return NULL;
    }
    double rho = PyFloat_AsDouble(args[6]), s2 = PyFloat_AsDouble(args[7]);
    int first = PyObject_IsTrue(args[8]);
    if (PyErr_Occurred() || first < 0) return NULL;
    Py_buffer b[13];
    int got = 0;
    PyObject *ret = NULL;
    double *work = NULL;
    for (; got < 6; got++)
        if (view_of(args[got], &b[got], 0, "osqp_level: inputs") != 0) goto done;
    for (; got < 11; got++)
        if (view_of(args[got + 3], &b[got], 1, "osqp_level: outputs") != 0) goto done;
    if (b[0].ndim != 2 || b[2].ndim != 2 || b[1].ndim != 1 || b[3].ndim != 1 || b[4].ndim != 1 ||
        b[5].ndim != 1) {
        PyErr_SetString(PyExc_ValueError, "osqp_level: J (m, n), Z (n, d), v, x, lower, upper 1-D");
        goto done;
    }
    Py_ssize_t m = b[0].shape[0], n = b[0].shape[1], d = b[2].shape[1], nz = d + 1, rows = n + 1;
    if (b[1].shape[0] != m || b[2].shape[0] != n || b[3].shape[0] != n || b[4].shape[0] != n ||
        b[5].shape[0] != n) {
        PyErr_SetString(PyExc_ValueError, "osqp_level: shapes do not match");
        goto done;
    }
    Py_ssize_t sizes[5] = {nz * (nz + 1) / 2, nz, rows * nz, rows, rows};
    for (int i = 0; i < 5; i++)
        if (b[6 + i].ndim != 1 || b[6 + i].shape[0] != sizes[i] ||
            b[6 + i].strides[0] != (Py_ssize_t)sizeof(double)) {
            PyErr_SetString(PyExc_ValueError, "osqp_level: Px, q, Ax, l, u: contiguous, sized "
                                              "for the level's workspace");
            goto done;
        }
    work = malloc((size_t)(m * d + m + d * d + 1) * sizeof(double));
    if (work == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    double *JZ = work, *r = JZ + m * d, *H = r + m;
    double *Px = b[6].buf, *q = b[7].buf, *Ax = b[8].buf, *l = b[9].buf, *u = b[10].buf;
    const double w = s2 > 0.0 ? 2.0 / s2 : 0.0, slack = first ? 1e30 : 0.0;
    for (Py_ssize_t i = 0; i < m; i++) { /* JZ and the residual J x − v */
        double s = 0.0;
        for (Py_ssize_t k = 0; k < n; k++) s += AT2(b[0], i, k) * AT1(b[3], k);
        r[i] = s - AT1(b[1], i);
        for (Py_ssize_t j = 0; j < d; j++) {
            double t = 0.0;
            for (Py_ssize_t k = 0; k < n; k++) t += AT2(b[0], i, k) * AT2(b[2], k, j);
            JZ[i * d + j] = t;
        }
    }
    for (Py_ssize_t j = 0; j < d; j++) {
        double zx = 0.0, g = 0.0;
        for (Py_ssize_t k = 0; k < n; k++) zx += AT2(b[2], k, j) * AT1(b[3], k);
        for (Py_ssize_t i = 0; i < m; i++) g += JZ[i * d + j] * r[i];
        q[j] = 2.0 * rho * zx + (w > 0.0 ? w * g : 0.0);
        for (Py_ssize_t i = 0; i <= j; i++) {
            double h = 0.0;
            for (Py_ssize_t k = 0; k < m; k++) h += JZ[k * d + i] * JZ[k * d + j];
            H[i * d + j] = (i == j ? 2.0 * rho : 0.0) + (w > 0.0 ? w * h : 0.0);
        }
    }
    q[d] = -1.0;
    Py_ssize_t at = 0;
    for (Py_ssize_t j = 0; j < nz; j++)
        for (Py_ssize_t i = 0; i <= j; i++) Px[at++] = j < d ? H[i * d + j] : (i == d ? 1.0 : 0.0);
    for (Py_ssize_t j = 0; j < nz; j++)
        for (Py_ssize_t i = 0; i < rows; i++)
            Ax[j * rows + i] = j < d ? (i < n ? AT2(b[2], i, j) : 0.0) : (i == n ? 1.0 : 0.0);
    for (Py_ssize_t i = 0; i < n; i++) {
        l[i] = fmin(AT1(b[4], i) - AT1(b[3], i), slack);
        u[i] = fmax(AT1(b[5], i) - AT1(b[3], i), -slack);
    }
    l[n] = u[n] = 0.0;
    Py_INCREF(Py_None);
    ret = Py_None;
done:
    free(work);
    for (int i = 0; i < got; i++) PyBuffer_Release(&b[i]);
    return ret;
}

/* An orthonormal basis of {y : E y = 0} (E: k × n) into the first d columns of out (n × n,
 * row-major, contiguous); returns d. By Householder QR of Eᵀ with column pivoting: the rank r
 * counts the pivots |R_ss| > 1e-10·|R_00| (0 when E is zero), and the basis is columns r..n−1
 * of Q = H_0 ⋯ H_{r−1} (osqp_backend.py's levels; its numpy reference is by SVD). */
static PyObject *fast_null_space(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "null_space(E, out)");
        return NULL;
    }
    Py_buffer b[2];
    int got = 0;
    PyObject *ret = NULL;
    double *work = NULL;
    for (; got < 2; got++)
        if (view_of(args[got], &b[got], got == 1, got ? "null_space: out" : "null_space: E") != 0)
            goto done;
    if (b[0].ndim != 2 || b[1].ndim != 2) {
        PyErr_SetString(PyExc_ValueError, "null_space: E (k, n), out (n, n)");
        goto done;
    }
    Py_ssize_t k = b[0].shape[0], n = b[0].shape[1];
    if (b[1].shape[0] != n || b[1].shape[1] != n || b[1].strides[1] != (Py_ssize_t)sizeof(double) ||
        b[1].strides[0] != n * (Py_ssize_t)sizeof(double)) {
        PyErr_SetString(PyExc_ValueError, "null_space: out must be a contiguous (n, n) array");
        goto done;
    }
    work = malloc((size_t)(n * k + n * n + n) * sizeof(double));
    if (work == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    double *A = work, *V = A + n * k, *y = V + n * n, *out = b[1].buf, r00 = 0.0;
    for (Py_ssize_t j = 0; j < k; j++) /* A = Eᵀ, column j (E's row j) at A + j n */
        for (Py_ssize_t i = 0; i < n; i++) A[j * n + i] = AT2(b[0], j, i);
    Py_ssize_t rank = 0, steps = k < n ? k : n;
    for (Py_ssize_t s = 0; s < steps; s++) {
        Py_ssize_t p = s;
        double best = -1.0;
        for (Py_ssize_t j = s; j < k; j++) { /* the pivot: the largest remaining column */
            double t = 0.0;
            for (Py_ssize_t i = s; i < n; i++) t += A[j * n + i] * A[j * n + i];
            if (t > best) best = t, p = j;
        }
        if (p != s)
            for (Py_ssize_t i = 0; i < n; i++) {
                double t = A[s * n + i];
                A[s * n + i] = A[p * n + i], A[p * n + i] = t;
            }
        double norm = sqrt(best);
        if (s == 0) r00 = norm;
        if (!(norm > 1e-10 * r00) || norm == 0.0) break;
        double *v = V + s * n, x0 = A[s * n + s];
        double alpha = x0 >= 0.0 ? -norm : norm, vv = 0.0;
        for (Py_ssize_t i = 0; i < n; i++) v[i] = i < s ? 0.0 : A[s * n + i];
        v[s] -= alpha;
        for (Py_ssize_t i = s; i < n; i++) vv += v[i] * v[i];
        double scale = vv > 0.0 ? sqrt(vv) : 1.0;
        for (Py_ssize_t i = s; i < n; i++) v[i] /= scale;
        for (Py_ssize_t j = s; j < k; j++) { /* A ← (I − 2vvᵀ) A on the remaining columns */
            double t = 0.0;
            for (Py_ssize_t i = s; i < n; i++) t += v[i] * A[j * n + i];
            for (Py_ssize_t i = s; i < n; i++) A[j * n + i] -= 2.0 * t * v[i];
        }
        rank = s + 1;
    }
    for (Py_ssize_t c = rank; c < n; c++) { /* Q e_c = H_0 ⋯ H_{r−1} e_c */
        for (Py_ssize_t i = 0; i < n; i++) y[i] = i == c ? 1.0 : 0.0;
        for (Py_ssize_t s = rank - 1; s >= 0; s--) {
            const double *v = V + s * n;
            double t = 0.0;
            for (Py_ssize_t i = s; i < n; i++) t += v[i] * y[i];
            for (Py_ssize_t i = s; i < n; i++) y[i] -= 2.0 * t * v[i];
        }
        for (Py_ssize_t i = 0; i < n; i++) out[i * n + (c - rank)] = y[i];
    }
    ret = PyLong_FromSsize_t(n - rank);
done:
    free(work);
    for (int i = 0; i < got; i++) PyBuffer_Release(&b[i]);
    return ret;
}

static PyMethodDef methods[] = {
    {"all_finite", (PyCFunction)(void (*)(void))fast_all_finite, METH_FASTCALL,
     "all_finite(*arrays) -> bool: every entry finite (None arguments skipped)"},
    {"ordered", (PyCFunction)(void (*)(void))fast_ordered, METH_FASTCALL,
     "ordered(lo1, hi1, ...) -> bool: no nan and lo <= hi entrywise in every pair"},
    {"residual", (PyCFunction)(void (*)(void))fast_residual, METH_FASTCALL,
     "residual(J, v, x) -> float: ‖J x − v‖"},
    {"violation", (PyCFunction)(void (*)(void))fast_violation, METH_FASTCALL,
     "violation(lower, upper, x[, C, c_lower, c_upper]) -> float: largest relative violation"},
    {"equalize_rows", (PyCFunction)(void (*)(void))fast_equalize_rows, METH_FASTCALL,
     "equalize_rows(J, v, TJ, Tv) -> bool: T J, T v with rows of equal norm, T orthogonal"},
    {"null_space", (PyCFunction)(void (*)(void))fast_null_space, METH_FASTCALL,
     "null_space(E, out) -> int d: an orthonormal basis of E's null space in out[:, :d]"},
    {"osqp_level", (PyCFunction)(void (*)(void))fast_osqp_level, METH_FASTCALL,
     "osqp_level(J, v, Z, x, lower, upper, rho, s2, first, Px, q, Ax, l, u) -> None: one "
     "osqp level's data without inequality rows (see _fast.c)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_fast",
    "The solver seam's per-tick checks and row equalisation in C (see the file's header).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__fast(void) { return PyModule_Create(&module); }
