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
static int solve(const Py_buffer *J, const Py_buffer *v, double lam, const Py_buffer *p,
                 const Py_buffer *A_, const Py_buffer *b_, const Py_buffer *lo,
                 const Py_buffer *hi, double *x) {
    int m = (int)J->shape[0], n = (int)J->shape[1], k = (int)A_->shape[0];
    static double H[N_MAX * N_MAX], A[N_MAX * N_MAX];
    double g[N_MAX], b[N_MAX], mu[N_MAX], prior[N_MAX], l[N_MAX], u[N_MAX];
    int state[N_MAX]; /* 0 free, -1 at the lower bound, +1 at the upper */
    for (int i = 0; i < n; i++) {
        prior[i] = p ? AT1(*p, i) : 0.0;
        l[i] = AT1(*lo, i);
        u[i] = AT1(*hi, i);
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
    for (int c = 0; c < k; c++) {
        b[c] = AT1(*b_, c);
        for (int i = 0; i < n; i++) A[c * n + i] = AT2(*A_, c, i);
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
    double x[N_MAX];
    if (lam > 0.0 && n > 0 && n <= N_MAX && k <= N_MAX) {
        solved = solve(J, v, lam, have[3] ? &bufs[3] : NULL, A, b, lo, hi, x);
        for (Py_ssize_t i = 0; solved && i < rows; i++) {
            double s = 0.0;
            for (Py_ssize_t j = 0; j < n; j++) s += AT2(bufs[8], i, j) * x[j];
            solved = AT1(bufs[9], i) <= s && s <= AT1(bufs[10], i);
        }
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

static PyMethodDef methods[] = {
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
