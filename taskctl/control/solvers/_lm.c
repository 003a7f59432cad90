/* taskctl.control.solvers._lm: the constrained Levenberg-Marquardt step in C.
 *
 *   lm_closed(J, v, lam, prior, A, b, lower, upper, C, c_lower, c_upper, out) -> bool
 *
 * The step of solvers/assemble.py `lm_step`,
 *     q̇ = argmin ‖J q̇ − v‖² + λ‖q̇ − p‖²  subject to  A q̇ = b  (the levels above, held),
 * solved in closed form: over the free joints, H = JᵀJ + λI = L Lᵀ (Cholesky), Y = L⁻¹Aᵀ,
 * z = L⁻¹(Jᵀv + λp), S = YᵀY = M Mᵀ, μ = S⁻¹(Yᵀz − b), q̇ = L⁻ᵀ(z − Yμ); the box
 * lower <= q̇ <= upper by an active set on the bounds (a joint outside its bound is fixed at
 * it, a fixed joint whose multiplier has the wrong sign is freed, one per round). A step is
 * returned (True, written to `out`) only where the KKT conditions of the box-constrained
 * problem hold (multipliers' sign to 1e-12 of the gradient's scale): then it is that QP's
 * optimum; the rows c_lower <= C q̇ <= c_upper are only checked, not solved for. It returns
 * False, `out` untouched, where this does not settle it: a row violated, held rows that are
 * dependent (S not positive definite to 1e-12 relative), an empty or nan box, no settled
 * active set in 4n + 4 rounds, λ <= 0, n > 64 or more than 64 held rows. The caller then
 * solves the QP (daqp). prior (n,) or None (p = 0) is first scaled so that ‖J p‖ <= ‖v‖;
 * A (k, n) with k >= 0; C and its bounds None or (r, n), (r,), (r,).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define N_MAX 64

static int view_of(PyObject *obj, Py_buffer *view, int writable, const char *what) {
    int flags = PyBUF_STRIDES | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) != 0) {
        PyErr_Format(PyExc_TypeError, "lm_closed: %s: expected a float64 array", what);
        return -1;
    }
    if (view->itemsize != 8 || view->format == NULL || strcmp(view->format, "d") != 0) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "lm_closed: %s: expected a float64 array", what);
        return -1;
    }
    return 0;
}

#define AT1(b, i) (*(const double *)((const char *)(b).buf + (i) * (b).strides[0]))
#define AT2(b, i, j) \
    (*(const double *)((const char *)(b).buf + (i) * (b).strides[0] + (j) * (b).strides[1]))

/* In-place Cholesky of the n×n row-major G (lower triangle): 0, or -1 when a pivot is not
 * above rtol times the largest diagonal entry (not positive definite enough). */
static int cholesky(double *G, int n, double rtol) {
    double big = 0.0;
    for (int i = 0; i < n; i++)
        if (G[i * n + i] > big) big = G[i * n + i];
    if (!(big > 0.0)) return n == 0 ? 0 : -1;
    for (int j = 0; j < n; j++) {
        double d = G[j * n + j];
        for (int k = 0; k < j; k++) d -= G[j * n + k] * G[j * n + k];
        if (!(d > rtol * big)) return -1;
        d = sqrt(d);
        G[j * n + j] = d;
        for (int i = j + 1; i < n; i++) {
            double s = G[i * n + j];
            for (int k = 0; k < j; k++) s -= G[i * n + k] * G[j * n + k];
            G[i * n + j] = s / d;
        }
    }
    return 0;
}

/* x ← L⁻¹ x and x ← L⁻ᵀ x for the lower-triangular factor in G. */
static void forward(const double *G, int n, double *x) {
    for (int i = 0; i < n; i++) {
        double s = x[i];
        for (int k = 0; k < i; k++) s -= G[i * n + k] * x[k];
        x[i] = s / G[i * n + i];
    }
}

static void backward(const double *G, int n, double *x) {
    for (int i = n - 1; i >= 0; i--) {
        double s = x[i];
        for (int k = i + 1; k < n; k++) s -= G[k * n + i] * x[k];
        x[i] = s / G[i * n + i];
    }
}

/* The equality-constrained step over the free variables, the others fixed at x[i]:
 * minimise ½ xᵀHx − gᵀx subject to A x = b. H (n×n, full), g, A (k×n), b plain row-major.
 * Writes the free x[i] and the multipliers mu (k); 1 solved, 0 not settled (see header). */
static int solve_free(const double *H, const double *g, const double *A, const double *b,
                      int n, int k, const int *state, double *x, double *mu) {
    static double L[N_MAX * N_MAX], Y[N_MAX * N_MAX], S[N_MAX * N_MAX];
    int idx[N_MAX], f = 0;
    double z[N_MAX], r[N_MAX];
    for (int i = 0; i < n; i++)
        if (state[i] == 0) idx[f++] = i;
    for (int a = 0; a < f; a++) { /* reduced H and g − H_free,fixed x_fixed */
        int i = idx[a];
        for (int c = 0; c <= a; c++) L[a * f + c] = H[i * n + idx[c]];
        double s = g[i];
        for (int j = 0; j < n; j++)
            if (state[j] != 0) s -= H[i * n + j] * x[j];
        z[a] = s;
    }
    if (f > 0 && cholesky(L, f, 1e-15) != 0) return 0;
    forward(L, f, z);
    if (k > 0) {
        for (int c = 0; c < k; c++) { /* row c of Y = (L⁻¹ A_freeᵀ)ᵀ; r = b − A_fixed x_fixed */
            double *y = Y + c * N_MAX, s = b[c];
            for (int a = 0; a < f; a++) y[a] = A[c * n + idx[a]];
            for (int j = 0; j < n; j++)
                if (state[j] != 0) s -= A[c * n + j] * x[j];
            r[c] = s;
            forward(L, f, y);
        }
        for (int a = 0; a < k; a++) {
            double s = -r[a];
            for (int i = 0; i < f; i++) s += Y[a * N_MAX + i] * z[i];
            mu[a] = s;
            for (int c = 0; c <= a; c++) {
                double t = 0.0;
                for (int i = 0; i < f; i++) t += Y[a * N_MAX + i] * Y[c * N_MAX + i];
                S[a * k + c] = t;
            }
        }
        if (cholesky(S, k, 1e-12) != 0) return 0;
        forward(S, k, mu);
        backward(S, k, mu);
        for (int c = 0; c < k; c++)
            for (int i = 0; i < f; i++) z[i] -= Y[c * N_MAX + i] * mu[c];
    }
    backward(L, f, z);
    for (int a = 0; a < f; a++) {
        if (!isfinite(z[a])) return 0;
        x[idx[a]] = z[a];
    }
    return 1;
}

/* The step with the box by an active set on the bounds, one change per round: the free
 * joint furthest outside its bound is fixed at it; when none is outside, the fixed joint
 * whose multiplier is most negative is freed; when neither, the KKT conditions hold (the
 * answer is certified: 1). 0 where that does not happen in 4n + 4 rounds. */
static int solve(const Py_buffer *J, const Py_buffer *v, double lam, const double *p,
                 const double *A, const double *b, int k, const double *l, const double *u,
                 double *x) {
    int m = (int)J->shape[0], n = (int)J->shape[1];
    static double H[N_MAX * N_MAX];
    double g[N_MAX], mu[N_MAX], prior[N_MAX];
    int state[N_MAX]; /* 0 free, -1 at the lower bound, +1 at the upper */
    for (int i = 0; i < n; i++) {
        prior[i] = p ? p[i] : 0.0;
        if (!(l[i] <= u[i])) return 0; /* empty or nan: daqp reports it */
        state[i] = 0;
    }
    if (p) { /* the bound of assemble.py `_bounded_prior`: ‖J p‖ <= ‖v‖ */
        double leak = 0.0, demand = 0.0;
        for (int i = 0; i < m; i++) {
            double s = 0.0;
            for (int j = 0; j < n; j++) s += AT2(*J, i, j) * prior[j];
            leak += s * s;
            demand += AT1(*v, i) * AT1(*v, i);
        }
        if (leak > demand) {
            double scale = sqrt(demand) / sqrt(leak);
            for (int j = 0; j < n; j++) prior[j] *= scale;
        }
    }
    double scale = 0.0; /* of the gradient, for the multipliers' sign test */
    for (int i = 0; i < n; i++) {
        for (int j = 0; j <= i; j++) {
            double s = 0.0;
            for (int t = 0; t < m; t++) s += AT2(*J, t, i) * AT2(*J, t, j);
            H[i * n + j] = H[j * n + i] = s;
        }
        H[i * n + i] += lam;
        double s = lam * prior[i];
        for (int t = 0; t < m; t++) s += AT2(*J, t, i) * AT1(*v, t);
        g[i] = s;
        if (fabs(s) > scale) scale = fabs(s);
        x[i] = 0.0;
    }
    double tol = 1e-12 * (scale + 1e-300);
    for (int round = 0; round < 4 * n + 4; round++) {
        if (!solve_free(H, g, A, b, n, k, state, x, mu)) return 0;
        int worst = -1; /* the free joint furthest outside its bound, fixed at it */
        double excess = 0.0;
        for (int i = 0; i < n; i++) {
            double out = state[i] ? 0.0 : x[i] < l[i] ? l[i] - x[i] : x[i] - u[i];
            if (out > excess) excess = out, worst = i;
        }
        if (worst >= 0) {
            state[worst] = x[worst] < l[worst] ? -1 : 1;
            x[worst] = state[worst] < 0 ? l[worst] : u[worst];
            continue;
        }
        double wrong = tol; /* the fixed joint whose multiplier is most negative, freed */
        for (int i = 0; i < n; i++) {
            if (state[i] == 0) continue;
            double grad = -g[i]; /* (H x − g + Aᵀμ)_i: minus the multiplier at the upper bound */
            for (int j = 0; j < n; j++) grad += H[i * n + j] * x[j];
            for (int c = 0; c < k; c++) grad += A[c * n + i] * mu[c];
            double negative = state[i] > 0 ? grad : -grad;
            if (negative > wrong) wrong = negative, worst = i;
        }
        int changed = worst >= 0;
        if (changed) state[worst] = 0;
        if (!changed) return 1;
    }
    return 0;
}

/* c_lower <= C x <= c_upper for every row (C None: rows = 0). */
static int rows_hold(const Py_buffer *C, const Py_buffer *cl, const Py_buffer *cu,
                     Py_ssize_t rows, Py_ssize_t n, const double *x) {
    for (Py_ssize_t i = 0; i < rows; i++) {
        double s = 0.0;
        for (Py_ssize_t j = 0; j < n; j++) s += AT2(*C, i, j) * x[j];
        if (!(AT1(*cl, i) <= s && s <= AT1(*cu, i))) return 0;
    }
    return 1;
}

static PyObject *lm_closed(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 12) {
        PyErr_SetString(PyExc_TypeError,
                        "lm_closed(J, v, lam, prior, A, b, lower, upper, C, c_lower, c_upper, "
                        "out)");
        return NULL;
    }
    static const char *names[12] = {"J",     "v",     "lam", "prior",   "A",       "b",
                                    "lower", "upper", "C",   "c_lower", "c_upper", "out"};
    Py_buffer bufs[12];
    int have[12] = {0};
    PyObject *ret = NULL;
    double lam = PyFloat_AsDouble(args[2]);
    if (lam == -1.0 && PyErr_Occurred()) return NULL;
    for (int i = 0; i < 12; i++) {
        if (i == 2 || args[i] == Py_None) continue;
        if (view_of(args[i], &bufs[i], i == 11, names[i]) != 0) goto done;
        have[i] = 1;
    }
    if (!have[0] || !have[1] || !have[4] || !have[5] || !have[6] || !have[7] || !have[11]) {
        PyErr_SetString(PyExc_TypeError, "lm_closed: only prior and C, c_lower, c_upper may be None");
        goto done;
    }
    const Py_buffer *J = &bufs[0], *v = &bufs[1], *A = &bufs[4], *b = &bufs[5];
    const Py_buffer *lo = &bufs[6], *hi = &bufs[7], *out = &bufs[11];
    if (J->ndim != 2 || v->ndim != 1 || A->ndim != 2 || b->ndim != 1 || lo->ndim != 1 ||
        hi->ndim != 1 || out->ndim != 1) {
        PyErr_SetString(PyExc_ValueError, "lm_closed: J, A 2-D; v, b, lower, upper, out 1-D");
        goto done;
    }
    Py_ssize_t m = J->shape[0], n = J->shape[1], k = A->shape[0];
    if (v->shape[0] != m || A->shape[1] != n || b->shape[0] != k || lo->shape[0] != n ||
        hi->shape[0] != n || out->shape[0] != n ||
        (have[3] && (bufs[3].ndim != 1 || bufs[3].shape[0] != n))) {
        PyErr_SetString(PyExc_ValueError, "lm_closed: shapes do not match J (m, n)");
        goto done;
    }
    Py_ssize_t rows = 0;
    if (have[8] || have[9] || have[10]) {
        if (!(have[8] && have[9] && have[10]) || bufs[8].ndim != 2 || bufs[8].shape[1] != n ||
            bufs[9].ndim != 1 || bufs[10].ndim != 1 || bufs[9].shape[0] != bufs[8].shape[0] ||
            bufs[10].shape[0] != bufs[8].shape[0]) {
            PyErr_SetString(PyExc_ValueError, "lm_closed: C (r, n), c_lower (r,), c_upper (r,)");
            goto done;
        }
        rows = bufs[8].shape[0];
    }
    int solved = 0;
    double x[N_MAX], prior[N_MAX], l[N_MAX], u[N_MAX], bb[N_MAX];
    static double AA[N_MAX * N_MAX];
    if (lam > 0.0 && n > 0 && n <= N_MAX && k <= N_MAX) {
        for (Py_ssize_t i = 0; i < n; i++) {
            l[i] = AT1(*lo, i);
            u[i] = AT1(*hi, i);
            prior[i] = have[3] ? AT1(bufs[3], i) : 0.0;
        }
        for (Py_ssize_t c = 0; c < k; c++) {
            bb[c] = AT1(*b, c);
            for (Py_ssize_t i = 0; i < n; i++) AA[c * n + i] = AT2(*A, c, i);
        }
        solved = solve(J, v, lam, have[3] ? prior : NULL, AA, bb, (int)k, l, u, x) &&
                 rows_hold(&bufs[8], &bufs[9], &bufs[10], rows, n, x);
    }
    if (solved)
        for (Py_ssize_t i = 0; i < n; i++)
            *(double *)((char *)out->buf + i * out->strides[0]) = x[i];
    ret = PyBool_FromLong(solved);
done:
    for (int i = 0; i < 12; i++)
        if (have[i]) PyBuffer_Release(&bufs[i]);
    return ret;
}

/* The (J, v, identity) of one LevelProblem tuple as float64 views; 0 or -1 with an error. */
static int level_views(PyObject *level, Py_buffer *J, Py_buffer *v, int *identity,
                       Py_ssize_t n) {
    if (!PyTuple_Check(level) || PyTuple_GET_SIZE(level) < 3) {
        PyErr_SetString(PyExc_TypeError, "damp_closed: levels must be LevelProblem tuples");
        return -1;
    }
    if (view_of(PyTuple_GET_ITEM(level, 0), J, 0, "level J") != 0) return -1;
    if (view_of(PyTuple_GET_ITEM(level, 1), v, 0, "level v") != 0) {
        PyBuffer_Release(J);
        return -1;
    }
    *identity = PyObject_IsTrue(PyTuple_GET_ITEM(level, 2));
    if (J->ndim != 2 || v->ndim != 1 || J->shape[1] != n || v->shape[0] != J->shape[0] ||
        *identity < 0) {
        PyBuffer_Release(J);
        PyBuffer_Release(v);
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "damp_closed: a level's J (m, n), v (m,)");
        return -1;
    }
    return 0;
}

/* damp_closed(levels, lambdas, lower, upper, C, c_lower, c_upper, vout) -> int: assemble.py
 * `damp_levels` for the leading levels that the closed form settles. Level by level (λ <= 0:
 * v copied), the step of lm_closed toward the joint velocity of the first identity level below
 * (v/J[0, 0]), holding the new targets of the damped levels above; the new target J q̇ goes to
 * vout (all levels' rows, in order). Returns how many leading levels it settled (all: the
 * number of levels); the caller takes over from the first it did not. */
static PyObject *damp_closed(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError,
                        "damp_closed(levels, lambdas, lower, upper, C, c_lower, c_upper, vout)");
        return NULL;
    }
    PyObject *levels = PySequence_Fast(args[0], "damp_closed: levels must be a sequence");
    if (levels == NULL) return NULL;
    PyObject *lams = PySequence_Fast(args[1], "damp_closed: lambdas must be a sequence");
    if (lams == NULL) {
        Py_DECREF(levels);
        return NULL;
    }
    Py_ssize_t K = PySequence_Fast_GET_SIZE(levels);
    Py_buffer b[6];
    int have[6] = {0};
    static const char *names[6] = {"lower", "upper", "C", "c_lower", "c_upper", "vout"};
    PyObject *ret = NULL;
    Py_ssize_t settled = 0, rows = 0, n = 0;
    if (PySequence_Fast_GET_SIZE(lams) != K) {
        PyErr_SetString(PyExc_ValueError, "damp_closed: one λ per level");
        goto done;
    }
    for (int i = 0; i < 6; i++) {
        if (args[i + 2] == Py_None && i >= 2 && i <= 4) continue;
        if (view_of(args[i + 2], &b[i], i == 5, names[i]) != 0) goto done;
        have[i] = 1;
    }
    n = b[0].shape[0];
    if (b[0].ndim != 1 || b[1].ndim != 1 || b[1].shape[0] != n || b[5].ndim != 1) {
        PyErr_SetString(PyExc_ValueError, "damp_closed: lower, upper (n,), vout 1-D");
        goto done;
    }
    if (have[2] || have[3] || have[4]) {
        if (!(have[2] && have[3] && have[4]) || b[2].ndim != 2 || b[2].shape[1] != n ||
            b[3].ndim != 1 || b[4].ndim != 1 || b[3].shape[0] != b[2].shape[0] ||
            b[4].shape[0] != b[2].shape[0]) {
            PyErr_SetString(PyExc_ValueError, "damp_closed: C (r, n), c_lower (r,), c_upper (r,)");
            goto done;
        }
        rows = b[2].shape[0];
    }
    static double A[N_MAX * N_MAX];
    double hb[N_MAX], l[N_MAX], u[N_MAX], x[N_MAX], prior[N_MAX];
    int held = 0;
    Py_ssize_t offset = 0;
    if (n <= 0 || n > N_MAX) goto answer;
    for (Py_ssize_t i = 0; i < n; i++) l[i] = AT1(b[0], i), u[i] = AT1(b[1], i);
    for (Py_ssize_t k = 0; k < K; k++) {
        Py_buffer J, v;
        int identity;
        if (level_views(PySequence_Fast_GET_ITEM(levels, k), &J, &v, &identity, n) != 0)
            goto done;
        Py_ssize_t m = J.shape[0];
        double lam = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(lams, k));
        int ok = !(lam == -1.0 && PyErr_Occurred()) && offset + m <= b[5].shape[0];
        if (!ok) {
            PyBuffer_Release(&J);
            PyBuffer_Release(&v);
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "damp_closed: vout too short");
            goto done;
        }
        double *out = (double *)b[5].buf; /* contiguous: checked below */
        if (b[5].strides[0] != sizeof(double)) {
            PyBuffer_Release(&J);
            PyBuffer_Release(&v);
            PyErr_SetString(PyExc_ValueError, "damp_closed: vout must be contiguous");
            goto done;
        }
        if (!(lam > 0.0)) {
            for (Py_ssize_t i = 0; i < m; i++) out[offset + i] = AT1(v, i);
        } else {
            const double *p = NULL; /* the first identity level below: q̇_p = v / J[0, 0] */
            for (Py_ssize_t j = k + 1; j < K && p == NULL; j++) {
                Py_buffer Jb, vb;
                int id;
                if (level_views(PySequence_Fast_GET_ITEM(levels, j), &Jb, &vb, &id, n) != 0) {
                    PyBuffer_Release(&J);
                    PyBuffer_Release(&v);
                    goto done;
                }
                if (id && vb.shape[0] == n) {
                    double s = AT2(Jb, 0, 0);
                    for (Py_ssize_t i = 0; i < n; i++) prior[i] = AT1(vb, i) / s;
                    p = prior;
                }
                PyBuffer_Release(&Jb);
                PyBuffer_Release(&vb);
            }
            ok = held + m <= N_MAX && solve(&J, &v, lam, p, A, hb, held, l, u, x) &&
                 rows_hold(&b[2], &b[3], &b[4], rows, n, x);
            if (ok) { /* the new target J q̇, held by the levels below */
                for (Py_ssize_t i = 0; i < m; i++) {
                    double s = 0.0;
                    for (Py_ssize_t j = 0; j < n; j++) s += AT2(J, i, j) * x[j];
                    out[offset + i] = s;
                    hb[held] = s;
                    for (Py_ssize_t j = 0; j < n; j++) A[held * n + j] = AT2(J, i, j);
                    held++;
                }
            }
        }
        PyBuffer_Release(&J);
        PyBuffer_Release(&v);
        if (!ok) break;
        offset += m;
        settled = k + 1;
    }
answer:
    ret = PyLong_FromSsize_t(settled);
done:
    for (int i = 0; i < 6; i++)
        if (have[i]) PyBuffer_Release(&b[i]);
    Py_DECREF(levels);
    Py_DECREF(lams);
    return ret;
}

static PyMethodDef methods[] = {
    {"damp_closed", (PyCFunction)(void (*)(void))damp_closed, METH_FASTCALL,
     "damp_closed(levels, lambdas, lower, upper, C, c_lower, c_upper, vout) -> int: the "
     "leading levels' LM targets in C (see _lm.c)"},
    {"lm_closed", (PyCFunction)(void (*)(void))lm_closed, METH_FASTCALL,
     "lm_closed(J, v, lam, prior, A, b, lower, upper, C, c_lower, c_upper, out) -> bool: the "
     "constrained LM step in closed form where it meets the box and rows (see _lm.c)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_lm",
    "The constrained Levenberg-Marquardt step in closed form (see the file's header).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__lm(void) { return PyModule_Create(&module); }
