/* taskctl.control.solvers._lm: the constrained Levenberg-Marquardt step in C.
 *
 *   lm_closed(J, v, lam, prior, A, b, hold, hold_at, lower, upper, C, c_lower, c_upper, out)
 *       -> bool
 *
 * The step of solvers/assemble.py `lm_step`,
 *     q̇ = argmin ‖J q̇ − v‖² + λ‖q̇ − p‖² + (q̇ − x₀)ᵀQ(q̇ − x₀)  subject to  A q̇ = b,
 * Q = hold and x₀ = hold_at the soft hold of the damped levels above (assemble.py
 * `damp_levels`; None: no hold), A q̇ = b the levels held exactly; solved in closed form: over
 * the free joints, H = JᵀJ + λI + Q = L Lᵀ (Cholesky), Y = L⁻¹Aᵀ, z = L⁻¹(Jᵀv + λp + Qx₀),
 * S = YᵀY = M Mᵀ, μ = S⁻¹(Yᵀz − b), q̇ = L⁻ᵀ(z − Yμ); the box
 * lower <= q̇ <= upper by an active set on the bounds (a joint outside its bound is fixed at
 * it, a fixed joint whose multiplier has the wrong sign is freed, one per round). A step is
 * returned (True, written to `out`) only where the KKT conditions of the box-constrained
 * problem hold (multipliers' sign to 1e-12 of the gradient's scale): then it is that QP's
 * optimum; the rows c_lower <= C q̇ <= c_upper are only checked, not solved for. It returns
 * False, `out` untouched, where this does not settle it: a row violated, held rows that are
 * dependent (S not positive definite to 1e-12 relative), an empty or nan box, no settled
 * active set in 4n + 4 rounds, λ <= 0, n > 64 or more than 64 held rows. The caller then
 * solves the QP (daqp). prior (n,) or None (p = 0) is first scaled so that ‖J p‖ <= ‖v‖;
 * A (k, n) with k >= 0; hold (n, n) and hold_at (n,) both or neither; C and its bounds None
 * or (r, n), (r,), (r,).
 *
 *   damp_closed(levels, lambdas, release, cap, lower, upper, C, c_lower, c_upper, vout) -> bool
 *
 * The whole of `damp_levels` for a stack whose joint-space levels are postures (see there).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define N_MAX 64

#define AT1(b, i) (*(const double *)((const char *)(b).buf + (i) * (b).strides[0]))
#define AT2(b, i, j) \
    (*(const double *)((const char *)(b).buf + (i) * (b).strides[0] + (j) * (b).strides[1]))

/* In-place Cholesky of the n×n row-major G (lower triangle): 0, or -1 when a pivot is not
 * above rtol times the largest diagonal entry (not positive definite enough). */
static int cholesky_rel(double *G, int n, double rtol) {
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
    if (f > 0 && cholesky_rel(L, f, 1e-15) != 0) return 0;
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
        if (cholesky_rel(S, k, 1e-12) != 0) return 0;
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

/* G = JᵀJ (n × n, row-major, exactly symmetric): what `solve` and `add_hold` of one level
 * share. */
static void gram(const Py_buffer *J, Py_ssize_t n, double *restrict G) {
    Py_ssize_t m = J->shape[0], rs = J->strides[0], cs = J->strides[1];
    const char *base = (const char *)J->buf;
    for (Py_ssize_t i = 0; i < n; i++)
        for (Py_ssize_t j = 0; j <= i; j++) {
            const char *a = base + i * cs, *b = base + j * cs; /* columns i and j */
            double s = 0.0;
            for (Py_ssize_t t = 0; t < m; t++)
                s += *(const double *)(a + t * rs) * *(const double *)(b + t * rs);
            G[i * n + j] = G[j * n + i] = s;
        }
}

/* The step with the box by an active set on the bounds, one change per round: the free
 * joint furthest outside its bound is fixed at it; when none is outside, the fixed joint
 * whose multiplier is most negative is freed; when neither, the KKT conditions hold (the
 * answer is certified: 1). 0 where that does not happen in 4n + 4 rounds. */
static int solve(const Py_buffer *J, const double *G, const Py_buffer *v, double lam,
                 const double *p, const double *Q, const double *x0, const double *A,
                 const double *b, int k, const double *l, const double *u, double *x) {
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
            double s = G[i * n + j]; /* JᵀJ (gram) */
            if (Q) s += Q[i * n + j];
            H[i * n + j] = H[j * n + i] = s;
        }
        H[i * n + i] += lam;
        double s = lam * prior[i];
        for (int t = 0; t < m; t++) s += AT2(*J, t, i) * AT1(*v, t);
        if (Q)
            for (int j = 0; j < n; j++) s += Q[i * n + j] * x0[j];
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

/* Q ← Q + w G², w = min(1/(release·total)², cap/tr(G)), G = JᵀJ (gram): a damped level's
 * soft hold (assemble.py `hold_matrix`). */
static void add_hold(const double *G, Py_ssize_t n, double release, double cap, double total,
                     double *Q) {
    double trace = 0.0;
    for (Py_ssize_t i = 0; i < n; i++) trace += G[i * n + i];
    double w = 1.0 / ((release * total) * (release * total));
    if (trace > 0.0 && cap / trace < w) w = cap / trace;
    for (Py_ssize_t i = 0; i < n; i++) /* (G²)_ji = (G²)_ij bit for bit: G is exactly symmetric */
        for (Py_ssize_t j = 0; j <= i; j++) {
            const double *gi = G + i * n, *gj = G + j * n; /* G_tj = G_jt, exactly */
            double s = 0.0;
            for (Py_ssize_t t = 0; t < n; t++) s += gi[t] * gj[t];
            Q[i * n + j] += w * s;
            if (j != i) Q[j * n + i] += w * s;
        }
}

/* ---- Python interface ---- */
#ifndef TASKCTL_LM_CORE_ONLY /* _tick.c includes the step alone */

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
    enum { NARGS = 14 };
    if (nargs != NARGS) {
        PyErr_SetString(PyExc_TypeError,
                        "lm_closed(J, v, lam, prior, A, b, hold, hold_at, lower, upper, C, "
                        "c_lower, c_upper, out)");
        return NULL;
    }
    static const char *names[NARGS] = {"J",       "v",     "lam",   "prior", "A",
                                       "b",       "hold",  "hold_at", "lower", "upper",
                                       "C",       "c_lower", "c_upper", "out"};
    Py_buffer bufs[NARGS];
    int have[NARGS] = {0};
    PyObject *ret = NULL;
    double lam = PyFloat_AsDouble(args[2]);
    if (lam == -1.0 && PyErr_Occurred()) return NULL;
    for (int i = 0; i < NARGS; i++) {
        if (i == 2 || args[i] == Py_None) continue;
        if (view_of(args[i], &bufs[i], i == NARGS - 1, names[i]) != 0) goto done;
        have[i] = 1;
    }
    if (!have[0] || !have[1] || !have[4] || !have[5] || !have[8] || !have[9] || !have[13]) {
        PyErr_SetString(PyExc_TypeError,
                        "lm_closed: only prior, hold, hold_at and C, c_lower, c_upper may be None");
        goto done;
    }
    const Py_buffer *J = &bufs[0], *v = &bufs[1], *A = &bufs[4], *b = &bufs[5];
    const Py_buffer *lo = &bufs[8], *hi = &bufs[9], *out = &bufs[13];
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
    if (have[6] != have[7] ||
        (have[6] && (bufs[6].ndim != 2 || bufs[6].shape[0] != n || bufs[6].shape[1] != n ||
                     bufs[7].ndim != 1 || bufs[7].shape[0] != n))) {
        PyErr_SetString(PyExc_ValueError, "lm_closed: hold (n, n) and hold_at (n,), or neither");
        goto done;
    }
    Py_ssize_t rows = 0;
    if (have[10] || have[11] || have[12]) {
        if (!(have[10] && have[11] && have[12]) || bufs[10].ndim != 2 ||
            bufs[10].shape[1] != n || bufs[11].ndim != 1 || bufs[12].ndim != 1 ||
            bufs[11].shape[0] != bufs[10].shape[0] || bufs[12].shape[0] != bufs[10].shape[0]) {
            PyErr_SetString(PyExc_ValueError, "lm_closed: C (r, n), c_lower (r,), c_upper (r,)");
            goto done;
        }
        rows = bufs[10].shape[0];
    }
    int solved = 0;
    double x[N_MAX], prior[N_MAX], l[N_MAX], u[N_MAX], bb[N_MAX], x0[N_MAX];
    static double AA[N_MAX * N_MAX], Q[N_MAX * N_MAX], G[N_MAX * N_MAX];
    if (lam > 0.0 && n > 0 && n <= N_MAX && k <= N_MAX) {
        for (Py_ssize_t i = 0; i < n; i++) {
            l[i] = AT1(*lo, i);
            u[i] = AT1(*hi, i);
            prior[i] = have[3] ? AT1(bufs[3], i) : 0.0;
            if (have[6]) {
                x0[i] = AT1(bufs[7], i);
                for (Py_ssize_t j = 0; j < n; j++) Q[i * n + j] = AT2(bufs[6], i, j);
            }
        }
        for (Py_ssize_t c = 0; c < k; c++) {
            bb[c] = AT1(*b, c);
            for (Py_ssize_t i = 0; i < n; i++) AA[c * n + i] = AT2(*A, c, i);
        }
        gram(J, n, G);
        solved = solve(J, G, v, lam, have[3] ? prior : NULL, have[6] ? Q : NULL, x0, AA, bb,
                       (int)k, l, u, x) &&
                 rows_hold(&bufs[10], &bufs[11], &bufs[12], rows, n, x);
    }
    if (solved)
        for (Py_ssize_t i = 0; i < n; i++)
            *(double *)((char *)out->buf + i * out->strides[0]) = x[i];
    ret = PyBool_FromLong(solved);
done:
    for (int i = 0; i < NARGS; i++)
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

/* q̇_p of level k's step: v / J[0, 0] of the first identity level below it (1), else 0. */
static int posture_below(PyObject *levels, Py_ssize_t k, Py_ssize_t n, double *prior) {
    Py_ssize_t K = PySequence_Fast_GET_SIZE(levels);
    for (Py_ssize_t j = k + 1; j < K; j++) {
        Py_buffer Jb, vb;
        int id;
        if (level_views(PySequence_Fast_GET_ITEM(levels, j), &Jb, &vb, &id, n) != 0) return -1;
        int found = id && vb.shape[0] == n;
        if (found) {
            double s = AT2(Jb, 0, 0);
            for (Py_ssize_t i = 0; i < n; i++) prior[i] = AT1(vb, i) / s;
        }
        PyBuffer_Release(&Jb);
        PyBuffer_Release(&vb);
        if (found) return 1;
    }
    return 0;
}

/* damp_closed(levels, lambdas, release, cap, lower, upper, C, c_lower, c_upper, vout) -> bool:
 * assemble.py `damp_levels` for a stack whose joint-space levels are postures, where every
 * damped level's step settles in closed form. Level k's step (λ > 0) is that of lm_closed
 * with the cumulative damping Λ_k = Σ_{j<=k} λ_j, toward the joint velocity of the first
 * identity level below (v/J[0, 0]), softly holding the damped levels above (the hold Q summed
 * over them, at the previous step); then every damped level's target is J q̇ of the last step
 * (λ <= 0: v copied), written to vout (all levels' rows, in order). True when done; False,
 * vout unspecified, at the first step that does not settle (the caller solves them all). */
static PyObject *damp_closed(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 10) {
        PyErr_SetString(PyExc_TypeError, "damp_closed(levels, lambdas, release, cap, lower, "
                                         "upper, C, c_lower, c_upper, vout)");
        return NULL;
    }
    double release = PyFloat_AsDouble(args[2]), cap = PyFloat_AsDouble(args[3]);
    if (PyErr_Occurred()) return NULL;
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
    Py_ssize_t rows = 0, n = 0, total_rows = 0;
    int solved = 0;
    if (PySequence_Fast_GET_SIZE(lams) != K) {
        PyErr_SetString(PyExc_ValueError, "damp_closed: one λ per level");
        goto done;
    }
    if (!(release > 0.0) || !(cap > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "damp_closed: release and cap must be positive");
        goto done;
    }
    for (int i = 0; i < 6; i++) {
        if (args[i + 4] == Py_None && i >= 2 && i <= 4) continue;
        if (view_of(args[i + 4], &b[i], i == 5, names[i]) != 0) goto done;
        have[i] = 1;
    }
    n = b[0].shape[0];
    if (b[0].ndim != 1 || b[1].ndim != 1 || b[1].shape[0] != n || b[5].ndim != 1 ||
        b[5].strides[0] != sizeof(double)) {
        PyErr_SetString(PyExc_ValueError, "damp_closed: lower, upper (n,), vout contiguous 1-D");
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
    static double Q[N_MAX * N_MAX], G[N_MAX * N_MAX];
    double l[N_MAX], u[N_MAX], x[N_MAX], last[N_MAX], prior[N_MAX], none[1] = {0.0};
    double lambdas[N_MAX];
    if (n <= 0 || n > N_MAX || K > N_MAX) goto answer;
    for (Py_ssize_t i = 0; i < n; i++) l[i] = AT1(b[0], i), u[i] = AT1(b[1], i);
    for (Py_ssize_t i = 0; i < n * n; i++) Q[i] = 0.0;
    int held = 0;
    double total = 0.0;
    for (Py_ssize_t k = 0; k < K; k++) { /* the steps, level by level */
        Py_buffer J, v;
        int identity;
        if (level_views(PySequence_Fast_GET_ITEM(levels, k), &J, &v, &identity, n) != 0)
            goto done;
        total_rows += J.shape[0];
        double lam = lambdas[k] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(lams, k));
        int ok = !(lam == -1.0 && PyErr_Occurred());
        if (ok && lam > 0.0) {
            total += lam;
            int found = posture_below(levels, k, n, prior);
            if (found >= 0) gram(&J, n, G);
            ok = found >= 0 &&
                 solve(&J, G, &v, total, found ? prior : NULL, held ? Q : NULL, last, none,
                       none, 0, l, u, x) &&
                 rows_hold(&b[2], &b[3], &b[4], rows, n, x);
            if (ok) {
                add_hold(G, n, release, cap, total, Q);
                memcpy(last, x, (size_t)n * sizeof(double));
                held = 1;
            }
        }
        PyBuffer_Release(&J);
        PyBuffer_Release(&v);
        if (PyErr_Occurred()) goto done;
        if (!ok) goto answer;
    }
    if (total_rows > b[5].shape[0]) {
        PyErr_SetString(PyExc_ValueError, "damp_closed: vout too short");
        goto done;
    }
    double *out = (double *)b[5].buf;
    Py_ssize_t offset = 0;
    for (Py_ssize_t k = 0; k < K; k++) { /* every damped level's target: J q̇ of the last step */
        Py_buffer J, v;
        int identity;
        if (level_views(PySequence_Fast_GET_ITEM(levels, k), &J, &v, &identity, n) != 0)
            goto done;
        for (Py_ssize_t i = 0; i < J.shape[0]; i++) {
            double s = 0.0;
            if (lambdas[k] > 0.0)
                for (Py_ssize_t j = 0; j < n; j++) s += AT2(J, i, j) * last[j];
            else
                s = AT1(v, i);
            out[offset + i] = s;
        }
        offset += J.shape[0];
        PyBuffer_Release(&J);
        PyBuffer_Release(&v);
    }
    solved = 1;
answer:
    ret = PyBool_FromLong(solved);
done:
    for (int i = 0; i < 6; i++)
        if (have[i]) PyBuffer_Release(&b[i]);
    Py_DECREF(levels);
    Py_DECREF(lams);
    return ret;
}

static PyMethodDef methods[] = {
    {"damp_closed", (PyCFunction)(void (*)(void))damp_closed, METH_FASTCALL,
     "damp_closed(levels, lambdas, release, cap, lower, upper, C, c_lower, c_upper, vout) -> "
     "bool: "
     "the damped levels' LM targets in C (see _lm.c)"},
    {"lm_closed", (PyCFunction)(void (*)(void))lm_closed, METH_FASTCALL,
     "lm_closed(J, v, lam, prior, A, b, hold, hold_at, lower, upper, C, c_lower, c_upper, out) "
     "-> bool: the "
     "constrained LM step in closed form where it meets the box and rows (see _lm.c)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_lm",
    "The constrained Levenberg-Marquardt step in closed form (see the file's header).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__lm(void) { return PyModule_Create(&module); }
#endif /* TASKCTL_LM_CORE_ONLY */
