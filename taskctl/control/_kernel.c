/* taskctl._kernel: the numerical hot path of a controller tick, in C.
 *
 * solve_stack(levels, lower, upper, damping, out, C=None, c_lower=None, c_upper=None,
 *             level_ns=None) -> int
 *
 * levels: a sequence of (J, v, identity) (taskctl.stack.LevelProblem), highest priority first;
 * J (m, n) and v (m,) float64, any strides. Level k solves
 *
 *     min ½ xᵀ H_k x − g_kᵀ x,   H_k = J_kᵀ J_k + damping·I,   g_k = J_kᵀ v_k
 *     s.t. J_j x = J_j x*_{k−1} for every j < k,   lower <= x <= upper,
 *          c_lower <= C x <= c_upper   (±inf sides are absent),
 *
 * i.e. ‖J_k x − v_k‖² + damping·‖x‖² under the achieved velocities of the levels above, and
 * x*_k (clipped into the box) is written to `out` (n,) after the last level. level_ns, a
 * float64 array with an entry per level, receives each level's time [ns] (for profiling).
 *
 * Each level is one dense QP solved exactly by the dual active-set method of Goldfarb and
 * Idnani (Math. Programming 27, 1983), in the form of quadprog: H = L Lᵀ, the working matrix
 * W = L⁻ᵀ Q with Wᵀ N = [R; 0] for the active normals N, kept up to date by Givens rotations
 * when a constraint enters or leaves. Equalities enter first and never leave; a dependent and
 * consistent equality (a rank-deficient stack) is skipped.
 *
 * Returns the number of leading levels whose optimum has no active inequality (0..K), or −1
 * when a level cannot be solved here (H not positive definite, e.g. damping 0; infeasible or
 * dependent constraints within round-off; the iteration cap; a nan or inf in J or v): the caller then solves the
 * problem by other means. Sizes beyond the static workspace also return −1. The GIL is held
 * throughout (a call takes microseconds), which also guards the static workspace.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>
#include <time.h>

#define MAX_N 64       /* joint velocities */
#define MAX_EQ 256     /* stacked rows of the levels above (equalities) */
#define MAX_ROWS 64    /* general inequality rows (C) */
#define MAX_LEVELS 32
#define MAX_CONSTRAINTS (MAX_EQ + 2 * MAX_N + 2 * MAX_ROWS)

static const double BOUND_TOL = 1e-12;   /* violation [rad/s] that makes a constraint enter */
static const double DEPENDENT = 1e-10;   /* ‖d₂‖ <= DEPENDENT·‖d‖: the normal is dependent */
static const double CONSISTENT = 1e-9;   /* |residual| under which an implied constraint holds */

/* A strided 2-D float64 view. */
typedef struct {
    const char *base;
    Py_ssize_t rows, cols, s0, s1; /* strides in bytes */
} Mat;

static inline double mat_at(const Mat *m, Py_ssize_t i, Py_ssize_t j) {
    return *(const double *)(m->base + i * m->s0 + j * m->s1);
}

/* The workspace of one level's QP (static: the GIL is held). */
typedef struct {
    int n;
    double W[MAX_N * MAX_N];  /* working matrix, row-major n×n; columns q.. span the free space */
    double R[MAX_N * MAX_N];  /* upper triangular q×q (row-major n×n storage) */
    double u[MAX_N + 1];      /* multipliers of the active constraints */
    int act[MAX_N + 1];       /* active constraint ids */
    int q;                    /* number of active constraints */
} Work;

static Work work;
static double E_all[MAX_EQ * MAX_N];  /* the stacked rows of every level, row-major */
static double e_all[MAX_EQ];
static double Cmat[MAX_ROWS * MAX_N];
static double c_lo[MAX_ROWS], c_hi[MAX_ROWS];

/* Constraint ids: [0, me) equalities E x = e; then lower bounds, upper bounds (n each);
 * then row lower, row upper (p each). Every constraint is written nᵀx >= b. */
typedef struct {
    int n, me, p;
    const double *E, *e, *lo, *hi, *C, *clo, *chi;
} Constraints;

/* nᵀx − b of constraint id at x (for an equality: E_j x − e_j, the sign chosen by the caller). */
static double slack(const Constraints *c, int id, const double *x) {
    int n = c->n;
    if (id < c->me) {
        const double *row = c->E + (size_t)id * n;
        double s = 0.0;
        for (int i = 0; i < n; i++) s += row[i] * x[i];
        return s - c->e[id];
    }
    id -= c->me;
    if (id < n) return x[id] - c->lo[id];
    id -= n;
    if (id < n) return c->hi[id] - x[id];
    id -= n;
    const double *row = c->C + (size_t)(id % c->p) * n;
    double s = 0.0;
    for (int i = 0; i < n; i++) s += row[i] * x[i];
    return id < c->p ? s - c->clo[id] : c->chi[id - c->p] - s;
}

/* d = Wᵀ (sign·normal of id). */
static void normal_times_W(const Constraints *c, const Work *w, int id, double sign, double *d) {
    int n = c->n;
    if (id >= c->me && id < c->me + 2 * n) {
        int i = id - c->me;
        double sg = sign;
        if (i >= n) {
            i -= n;
            sg = -sign;
        }
        const double *wi = w->W + (size_t)i * n;
        for (int k = 0; k < n; k++) d[k] = sg * wi[k];
        return;
    }
    const double *row;
    double sg = sign;
    if (id < c->me) {
        row = c->E + (size_t)id * n;
    } else {
        int r = id - c->me - 2 * n;
        if (r >= c->p) {
            r -= c->p;
            sg = -sign;
        }
        row = c->C + (size_t)r * n;
    }
    for (int k = 0; k < n; k++) d[k] = 0.0;
    for (int i = 0; i < n; i++) {
        double a = sg * row[i];
        if (a == 0.0) continue;
        const double *wi = w->W + (size_t)i * n;
        for (int k = 0; k < n; k++) d[k] += a * wi[k];
    }
}

/* Rotate columns a and b of W: (W_a, W_b) <- (c W_a + s W_b, −s W_a + c W_b). */
static void rotate_columns(Work *w, int a, int b, double c, double s) {
    int n = w->n;
    for (int i = 0; i < n; i++) {
        double *wi = w->W + (size_t)i * n;
        double x = wi[a], y = wi[b];
        wi[a] = c * x + s * y;
        wi[b] = -s * x + c * y;
    }
}

/* Enter the constraint with d = Wᵀ n (‖d[q:]‖ > 0) and multiplier u_p. */
static void add_active(Work *w, double *d, int id, double u_p) {
    int n = w->n, q = w->q;
    for (int k = n - 1; k > q; k--) {
        double b = d[k];
        if (b == 0.0) continue;
        double a = d[k - 1], h = hypot(a, b), c = a / h, s = b / h;
        d[k - 1] = h;
        d[k] = 0.0;
        rotate_columns(w, k - 1, k, c, s);
    }
    if (d[q] < 0.0) {
        d[q] = -d[q];
        for (int i = 0; i < n; i++) w->W[(size_t)i * n + q] = -w->W[(size_t)i * n + q];
    }
    for (int i = 0; i <= q; i++) w->R[(size_t)i * n + q] = d[i];
    w->act[q] = id;
    w->u[q] = u_p;
    w->q = q + 1;
}

/* Remove active constraint number l, restoring R to upper triangular. */
static void drop_active(Work *w, int l) {
    int n = w->n, q = w->q;
    for (int j = l; j < q - 1; j++) {
        for (int i = 0; i <= j + 1; i++) w->R[(size_t)i * n + j] = w->R[(size_t)i * n + j + 1];
        w->act[j] = w->act[j + 1];
        w->u[j] = w->u[j + 1];
    }
    for (int j = l; j < q - 1; j++) {
        double a = w->R[(size_t)j * n + j], b = w->R[(size_t)(j + 1) * n + j];
        double h = hypot(a, b);
        if (h == 0.0) continue;
        double c = a / h, s = b / h;
        for (int k = j; k < q - 1; k++) {
            double r1 = w->R[(size_t)j * n + k], r2 = w->R[(size_t)(j + 1) * n + k];
            w->R[(size_t)j * n + k] = c * r1 + s * r2;
            w->R[(size_t)(j + 1) * n + k] = -s * r1 + c * r2;
        }
        rotate_columns(w, j, j + 1, c, s);
        if (w->R[(size_t)j * n + j] < 0.0) {
            for (int k = j; k < q - 1; k++) w->R[(size_t)j * n + k] = -w->R[(size_t)j * n + k];
            for (int i = 0; i < n; i++) w->W[(size_t)i * n + j] = -w->W[(size_t)i * n + j];
        }
    }
    w->q = q - 1;
}

/* W = L⁻ᵀ for H = L Lᵀ (H row-major n×n, overwritten); 0, or −1 if H is not positive definite. */
static int init_W(Work *w, double *H) {
    int n = w->n;
    for (int j = 0; j < n; j++) { /* Cholesky, lower triangle of H becomes L */
        double dj = H[(size_t)j * n + j];
        for (int k = 0; k < j; k++) dj -= H[(size_t)j * n + k] * H[(size_t)j * n + k];
        if (!(dj > 0.0)) return -1;
        dj = sqrt(dj);
        H[(size_t)j * n + j] = dj;
        for (int i = j + 1; i < n; i++) {
            double s = H[(size_t)i * n + j];
            for (int k = 0; k < j; k++) s -= H[(size_t)i * n + k] * H[(size_t)j * n + k];
            H[(size_t)i * n + j] = s / dj;
        }
    }
    /* W = L⁻ᵀ is upper triangular: Lᵀ W = I, solved column by column from the bottom. */
    memset(w->W, 0, sizeof(double) * (size_t)n * n);
    for (int c = 0; c < n; c++) {
        for (int i = c; i >= 0; i--) {
            double s = (i == c) ? 1.0 : 0.0;
            for (int k = i + 1; k <= c; k++) s -= H[(size_t)k * n + i] * w->W[(size_t)k * n + c];
            w->W[(size_t)i * n + c] = s / H[(size_t)i * n + i];
        }
    }
    w->q = 0;
    return 0;
}

/* One level: min ½xᵀHx − gᵀx over the constraints; H is overwritten. x (n) is the result.
 * Returns 0 (no inequality active), 1 (some active) or −1 (not solved). */
static int solve_level(const Constraints *c, double *H, const double *g, double *x) {
    Work *w = &work;
    int n = c->n, total = c->me + 2 * n + 2 * c->p;
    double d[MAX_N], z[MAX_N], r[MAX_N + 1];
    w->n = n;
    if (init_W(w, H) != 0) return -1;
    { /* unconstrained optimum x = W Wᵀ g */
        double t[MAX_N];
        for (int k = 0; k < n; k++) {
            double s = 0.0;
            for (int i = 0; i <= k; i++) s += w->W[(size_t)i * n + k] * g[i];
            t[k] = s;
        }
        for (int i = 0; i < n; i++) {
            double s = 0.0;
            for (int k = i; k < n; k++) s += w->W[(size_t)i * n + k] * t[k];
            x[i] = s;
        }
    }
    char skipped[2 * MAX_N + 2 * MAX_ROWS]; /* inequalities found implied, within round-off */
    memset(skipped, 0, (size_t)(total - c->me));
    int next_eq = 0, iterations = 0, max_iterations = 4 * (total + n) + 20;
    for (;;) {
        int p = -1;
        double sign = 1.0, s = 0.0;
        int is_eq = 0;
        if (next_eq < c->me) {
            p = next_eq++;
            is_eq = 1;
            s = slack(c, p, x);
            if (s > 0.0) {
                sign = -1.0;
                s = -s;
            }
        } else { /* the most violated inequality not in the active set */
            double worst = -BOUND_TOL;
            for (int id = c->me; id < total; id++) {
                double si = slack(c, id, x);
                if (si < worst && !skipped[id - c->me]) {
                    int active = 0;
                    for (int j = 0; j < w->q; j++) active |= (w->act[j] == id);
                    if (!active) {
                        worst = si;
                        p = id;
                    }
                }
            }
            if (p < 0) break; /* every constraint holds: optimal */
            s = worst;
        }
        double u_p = 0.0;
        for (;;) { /* steps toward satisfying constraint p */
            if (++iterations > max_iterations) return -1;
            int q = w->q;
            normal_times_W(c, w, p, sign, d);
            double dn2 = 0.0, d2n2 = 0.0;
            for (int k = 0; k < n; k++) dn2 += d[k] * d[k];
            for (int k = q; k < n; k++) d2n2 += d[k] * d[k];
            int dependent = !(d2n2 > DEPENDENT * DEPENDENT * dn2);
            if (!dependent) {
                for (int i = 0; i < n; i++) {
                    double v = 0.0;
                    const double *wi = w->W + (size_t)i * n;
                    for (int k = q; k < n; k++) v += wi[k] * d[k];
                    z[i] = v;
                }
            }
            for (int i = q - 1; i >= 0; i--) { /* r = R⁻¹ d[:q] */
                double v = d[i];
                for (int k = i + 1; k < q; k++) v -= w->R[(size_t)i * n + k] * r[k];
                r[i] = v / w->R[(size_t)i * n + i];
            }
            double t1 = INFINITY;
            int l = -1;
            for (int j = 0; j < q; j++) {
                if (w->act[j] >= c->me && r[j] > 0.0) {
                    double ratio = w->u[j] / r[j];
                    if (ratio < t1) {
                        t1 = ratio;
                        l = j;
                    }
                }
            }
            double t2 = dependent ? INFINITY : -s / d2n2;
            if (dependent && l < 0) { /* p is implied by the active set */
                if (fabs(s) > CONSISTENT) return -1; /* inconsistent: infeasible */
                if (!is_eq) skipped[p - c->me] = 1;   /* round-off: holds as well as it can */
                break;
            }
            double t = t1 < t2 ? t1 : t2;
            if (!dependent) {
                for (int i = 0; i < n; i++) x[i] += t * z[i];
            }
            for (int j = 0; j < q; j++) w->u[j] -= t * r[j];
            u_p += t;
            if (!dependent && t2 <= t1) {
                add_active(w, d, p, u_p);
                break;
            }
            w->u[l] = 0.0;
            drop_active(w, l);
            s = sign * slack(c, p, x); /* still violated: step again toward it */
        }
    }
    int any = 0;
    for (int j = 0; j < w->q; j++) any |= (w->act[j] >= c->me);
    return any;
}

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

static void copy_vector(const Py_buffer *v, double *out) {
    for (Py_ssize_t i = 0; i < v->shape[0]; i++)
        out[i] = *(const double *)((const char *)v->buf + i * v->strides[0]);
}

static PyObject *kernel_solve(PyObject *self, PyObject *args, PyObject *kwargs) {
    static char *keywords[] = {"levels", "lower", "upper", "damping", "out",
                               "C", "c_lower", "c_upper", "level_ns", NULL};
    PyObject *levels_obj, *lower_obj, *upper_obj, *out_obj;
    PyObject *C_obj = Py_None, *clo_obj = Py_None, *chi_obj = Py_None, *ns_obj = Py_None;
    double damping;
    (void)self;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OOOdO|OOOO", keywords, &levels_obj,
                                     &lower_obj, &upper_obj, &damping, &out_obj, &C_obj,
                                     &clo_obj, &chi_obj, &ns_obj))
        return NULL;
    PyObject *levels = PySequence_Fast(levels_obj, "levels: expected a sequence");
    if (levels == NULL) return NULL;
    Py_ssize_t K = PySequence_Fast_GET_SIZE(levels);
    Py_buffer lo = {0}, hi = {0}, out = {0}, Cb = {0}, clob = {0}, chib = {0}, nsb = {0};
    Py_buffer Jb[MAX_LEVELS], vb[MAX_LEVELS];
    int identity[MAX_LEVELS];
    Py_ssize_t got = 0;
    long result = -1;
    int have_rows = C_obj != Py_None;
    PyObject *ret = NULL;
    if (get_view(lower_obj, &lo, 1, 0, "lower") != 0) goto done;
    if (get_view(upper_obj, &hi, 1, 0, "upper") != 0) goto done;
    if (get_view(out_obj, &out, 1, 1, "out") != 0) goto done;
    Py_ssize_t n = lo.shape[0];
    if (hi.shape[0] != n || out.shape[0] != n) {
        PyErr_SetString(PyExc_ValueError, "lower, upper and out must have the same length");
        goto done;
    }
    if (ns_obj != Py_None) {
        if (get_view(ns_obj, &nsb, 1, 1, "level_ns") != 0) goto done;
        if (nsb.shape[0] < K) {
            PyErr_SetString(PyExc_ValueError, "level_ns: needs one entry per level");
            goto done;
        }
    }
    if (have_rows) {
        if (get_view(C_obj, &Cb, 2, 0, "C") != 0) goto done;
        if (get_view(clo_obj, &clob, 1, 0, "c_lower") != 0) goto done;
        if (get_view(chi_obj, &chib, 1, 0, "c_upper") != 0) goto done;
        if (Cb.shape[1] != n || clob.shape[0] != Cb.shape[0] || chib.shape[0] != Cb.shape[0]) {
            PyErr_SetString(PyExc_ValueError, "C must be (p, n) with c_lower, c_upper (p,)");
            goto done;
        }
    }
    for (; got < K && got < MAX_LEVELS; got++) {
        PyObject *level = PySequence_Fast_GET_ITEM(levels, got);
        if (!PyTuple_Check(level) || PyTuple_GET_SIZE(level) < 3) {
            PyErr_SetString(PyExc_TypeError, "levels: expected (J, v, identity) tuples");
            goto done;
        }
        if (get_view(PyTuple_GET_ITEM(level, 0), &Jb[got], 2, 0, "J") != 0) goto done;
        if (get_view(PyTuple_GET_ITEM(level, 1), &vb[got], 1, 0, "v") != 0) {
            PyBuffer_Release(&Jb[got]);
            goto done;
        }
        identity[got] = PyObject_IsTrue(PyTuple_GET_ITEM(level, 2));
        if (Jb[got].shape[1] != n || vb[got].shape[0] != Jb[got].shape[0] || identity[got] < 0) {
            PyBuffer_Release(&Jb[got]);
            PyBuffer_Release(&vb[got]);
            if (!PyErr_Occurred())
                PyErr_SetString(PyExc_ValueError, "levels: J must be (m, n) and v (m,)");
            goto done;
        }
    }
    Py_ssize_t p = have_rows ? Cb.shape[0] : 0, rows_total = 0;
    for (Py_ssize_t k = 0; k < got; k++) rows_total += Jb[k].shape[0];
    if (K == 0 || K > MAX_LEVELS || n == 0 || n > MAX_N || p > MAX_ROWS || rows_total > MAX_EQ ||
        !(damping >= 0.0)) {
        result = -1; /* out of this kernel's range: the caller solves it */
        goto finish;
    }
    double lower[MAX_N], upper[MAX_N], x[MAX_N], H[MAX_N * MAX_N], g[MAX_N];
    copy_vector(&lo, lower);
    copy_vector(&hi, upper);
    for (Py_ssize_t i = 0; i < n; i++) {
        if (!(lower[i] <= upper[i])) goto finish; /* an empty box (or nan): not here */
        x[i] = lower[i] > 0.0 ? lower[i] : (upper[i] < 0.0 ? upper[i] : 0.0);
    }
    if (have_rows) {
        Mat Cm = {(const char *)Cb.buf, p, n, Cb.strides[0], Cb.strides[1]};
        for (Py_ssize_t i = 0; i < p; i++)
            for (Py_ssize_t j = 0; j < n; j++) Cmat[i * n + j] = mat_at(&Cm, i, j);
        copy_vector(&clob, c_lo);
        copy_vector(&chib, c_hi);
        for (Py_ssize_t i = 0; i < p; i++) { /* ±inf sides: never violated */
            if (!(c_lo[i] <= c_hi[i]) || c_lo[i] == INFINITY || c_hi[i] == -INFINITY)
                goto finish;
        }
    }
    Constraints cons = {(int)n, 0, (int)p, E_all, e_all, lower, upper, Cmat, c_lo, c_hi};
    long leading = 0;
    int still_leading = 1;
    Py_ssize_t m = 0;
    for (Py_ssize_t k = 0; k < K; k++) {
        struct timespec t0, t1;
        if (nsb.obj) clock_gettime(CLOCK_MONOTONIC, &t0);
        Mat J = {(const char *)Jb[k].buf, Jb[k].shape[0], n, Jb[k].strides[0], Jb[k].strides[1]};
        Py_buffer *v = &vb[k];
        Py_ssize_t rows = J.rows;
        double *Ek = E_all + m * n;
        for (Py_ssize_t i = 0; i < rows; i++)
            for (Py_ssize_t j = 0; j < n; j++) Ek[i * n + j] = mat_at(&J, i, j);
        double vk[MAX_N * 4];
        double *vv = rows <= MAX_N * 4 ? vk : NULL;
        if (vv == NULL) goto finish;
        copy_vector(v, vv);
        for (Py_ssize_t i = 0; i < rows; i++) { /* a nan or inf in J or v: not here */
            if (!isfinite(vv[i])) goto finish;
            for (Py_ssize_t j = 0; j < n; j++)
                if (!isfinite(Ek[i * n + j])) goto finish;
        }
        if (identity[k]) { /* s·I: H = (s² + λ)·I, g = s·v */
            double s = Ek[0];
            memset(H, 0, sizeof(double) * (size_t)(n * n));
            for (Py_ssize_t i = 0; i < n; i++) {
                H[i * n + i] = s * s + damping;
                g[i] = s * vv[i];
            }
        } else { /* H = JᵀJ + λI, g = Jᵀv */
            for (Py_ssize_t i = 0; i < n; i++) {
                g[i] = 0.0;
                for (Py_ssize_t j = 0; j <= i; j++) H[i * n + j] = 0.0;
            }
            for (Py_ssize_t r = 0; r < rows; r++) {
                const double *row = Ek + r * n;
                for (Py_ssize_t i = 0; i < n; i++) {
                    double a = row[i];
                    if (a == 0.0) continue;
                    g[i] += a * vv[r];
                    for (Py_ssize_t j = 0; j <= i; j++) H[i * n + j] += a * row[j];
                }
            }
            for (Py_ssize_t i = 0; i < n; i++) {
                H[i * n + i] += damping;
                for (Py_ssize_t j = 0; j < i; j++) H[j * n + i] = H[i * n + j];
            }
        }
        for (Py_ssize_t r = 0; r < m; r++) { /* e = E x*_{k−1}: the levels above keep theirs */
            const double *row = E_all + r * n;
            double s = 0.0;
            for (Py_ssize_t j = 0; j < n; j++) s += row[j] * x[j];
            e_all[r] = s;
        }
        cons.me = (int)m;
        int status = solve_level(&cons, H, g, x);
        if (status < 0) goto finish;
        for (Py_ssize_t i = 0; i < n; i++)
            if (!isfinite(x[i])) goto finish;
        for (Py_ssize_t i = 0; i < n; i++) x[i] = fmin(fmax(x[i], lower[i]), upper[i]);
        if (status == 0 && still_leading) leading++;
        else still_leading = 0;
        m += rows;
        if (nsb.obj) { /* this level: its Hessian, its QP, the clip [ns] */
            clock_gettime(CLOCK_MONOTONIC, &t1);
            *(double *)((char *)nsb.buf + k * nsb.strides[0]) =
                (double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec);
        }
    }
    for (Py_ssize_t i = 0; i < n; i++)
        *(double *)((char *)out.buf + i * out.strides[0]) = x[i];
    result = leading;
finish:
    ret = PyLong_FromLong(result);
done:
    for (Py_ssize_t k = 0; k < got; k++) {
        PyBuffer_Release(&Jb[k]);
        PyBuffer_Release(&vb[k]);
    }
    if (lo.obj) PyBuffer_Release(&lo);
    if (hi.obj) PyBuffer_Release(&hi);
    if (out.obj) PyBuffer_Release(&out);
    if (Cb.obj) PyBuffer_Release(&Cb);
    if (clob.obj) PyBuffer_Release(&clob);
    if (chib.obj) PyBuffer_Release(&chib);
    if (nsb.obj) PyBuffer_Release(&nsb);
    Py_DECREF(levels);
    return ret;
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

static PyMethodDef methods[] = {
    {"solve_stack", (PyCFunction)(void (*)(void))kernel_solve, METH_VARARGS | METH_KEYWORDS,
     "solve_stack(levels, lower, upper, damping, out, C=None, c_lower=None, c_upper=None,"
     " level_ns=None) -> int\n\n"
     "Strict-priority stack of damped least squares under a box and rows, written to out;\n"
     "returns the leading levels with nothing active, or -1 when not solved here."},
    {"velocity_box", kernel_velocity_box, METH_VARARGS,
     "velocity_box(q, k, k_lower, k_upper, v_min, v_max, lower, upper) -> bool"},
    {"integrate", kernel_integrate, METH_VARARGS,
     "integrate(q, dq, dt, q_min, q_max, near_min, near_max, lower, upper, q_next, active)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernel",
    "The numerical hot path of a controller tick in C (see the file's header).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
