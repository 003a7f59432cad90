/* taskctl.control.solvers._hqp: the kernel backend's fast path, one C call per solve.
 *
 * solve(levels, lower, upper, dq, info, residuals, rho, rtol, kkt_rtol, active_rtol) -> int
 * certify(levels, lower, upper, x, info, rtol, kkt_rtol, active_rtol) -> int
 *
 * levels: a tuple of LevelProblem (J (m, n), v (m,), identity, G, ...), highest priority first;
 * lower, upper (n,): the box; rho: the problem's relative regularization ρ. solve writes q̇
 * into dq (n,) and ‖J_k q̇ − v_k‖ into residuals (K,); both write into info (2 + 2K floats)
 * the iterations, the first level not certified (−1: none) and per level the certificate's
 * (bound, allowed). certify checks a given x with the same certificate. The hierarchy is
 * problem.py's, without hard rows C and inequality rows G: level k minimises
 *
 *     ‖J_k x − v_k‖²/r_k² (+ ρ‖x‖²),   r_k² = ‖J_k‖_F²/m_k,
 *     over lower <= x <= upper and J_j x = J_j x_j (the achieved task velocity, j < k).
 *
 * Solve: a primal active set on the box per level, started from the level above's answer
 * (feasible for this level), in the null space of the held rows: Zk, an orthonormal basis
 * of what the levels above leave free (after each level, Zk ← Zk·null((J_k Zk)ᵀ) by a pivoted
 * Householder QR of the normalised rows; a row within DEPENDENT of the held span adds nothing),
 * and W, the joints fixed at a bound. The step x + Z y (Z = Zk·null((Zk's rows of W)ᵀ): the
 * directions that keep W and the held rows) minimises the level in the limit ρ → 0 where J Z
 * is well conditioned (EXACT_TOL): the least squares of J Z y = v − J x (pivoted QR of J Z) or,
 * with fewer rows than free directions, its exact solution of least ‖x + Z y‖ (pivoted QR of
 * (J Z)ᵀ); elsewhere by a Cholesky factorisation of Zᵀ(JᵀJ/r² + ρ'I)Z, ρ' = RHO_SCALE·ρ. The
 * longest feasible part of the step is taken and a blocking bound enters W; at the step's end
 * a bound whose multiplier has the wrong sign leaves W. ρ only breaks ties (it selects the
 * optimum's component that no level sees): its limit is the unregularised optimum that the
 * certificate (and daqp) measure, where ρ = 1e-9 itself would move q̇ by up to sqrt(ρ) of the
 * box along what a level hardly sees, more than the residual tolerance absorbs.
 *
 * Certificate (at the final q̇, level by level, as certificate.py): f_k = ‖J_k x − v_k‖²/r²
 * (ρ left out), multipliers of the box rows active at q̇ (within active_rtol of the bound,
 * relative to max(1, |bound|)) by NNLS after the held rows' (free) multipliers are projected
 * out, the stationarity residual s = ∇f_k + Aᵀλ split into J_kᵀw (pivoted QR of the
 * normalised rows) and s_N, and, for every feasible y (convexity),
 *
 *     f_k(q̇) − f_k(y) <= ¼ r²‖w‖² + Σ|λ_i|·slack_i + max over the box of (−s_Nᵀ(y − q̇)) = δ_k
 *
 * (the last term, linear, is what certificate.py leaves to its KKT tolerance; it matters where
 * ρ moved q̇ along directions a level hardly sees). The level's task velocity is then within
 * r·sqrt(δ_k) of the optimum's (plus ‖J's dropped rows‖ times the box's diagonal), to which
 * the held levels' own errors add through their multipliers (first order, as certificate.py).
 * Certified when every level's bound is at most ½·rtol·(‖v‖ + r‖q̇‖ + r) and the scaled KKT
 * conditions of certificate.py hold (‖s_N‖ and each |λ_i|·slack_i within kkt_rtol of the size
 * of the gradient's terms).
 *
 * Returns 0 (certified), 1 (not certified; solve still writes dq), 2 (declined: inequality
 * rows, sizes beyond the static workspace, no joints or levels), 3 (iteration cap or a
 * breakdown), 4 (a nan or inf in J or v, or a nan box side), 5 (an empty box); raises on
 * arrays that are not float64 or do not fit. The GIL is held throughout (a call takes
 * microseconds), which also guards the static workspace.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define MAX_N 64
#define MAX_LEVELS 16
#define MAX_ROWS 256

enum { CERTIFIED = 0, UNCERTIFIED = 1, DECLINED = 2, BROKE = 3, NON_FINITE = 4, EMPTY_BOX = 5 };

static const double DEPENDENT = 1e-10; /* a held row this close to the held span adds nothing */
static const double RANK_TOL = 1e-10;  /* pivoted QR: a column this small (normalised) is dropped */
static const double RHO_SCALE = 1e-5;  /* the solve's ρ, relative to the problem's (module doc) */
static const double EXACT_TOL = 1e-8;  /* J Z better conditioned than this: the exact step */

static double Jall[MAX_ROWS * MAX_N]; /* every level's rows, row-major */
static double vall[MAX_ROWS], rnorm[MAX_ROWS];
static int off[MAX_LEVELS + 1], ident[MAX_LEVELS];
static double s2[MAX_LEVELS], vnorm[MAX_LEVELS], err_of[MAX_LEVELS];
static double lo[MAX_N], hi[MAX_N], x[MAX_N];
static int fixed_[MAX_N]; /* 0 free, +1 at upper, -1 at lower, 2 lower == upper */
static double Zk[MAX_N * MAX_N]; /* the held rows' null space: n × dk, orthonormal columns */
static double JZk[MAX_ROWS * MAX_N]; /* J_k Zk (m × dk) */
static double JZ[MAX_ROWS * MAX_N], Hr[MAX_N * MAX_N];
static double tau[MAX_ROWS], t1[MAX_ROWS], t2[MAX_ROWS], t3[MAX_N], g[MAX_N];
static double wv[MAX_ROWS];
static int perm[MAX_ROWS], F[MAX_N], act[MAX_N];

/* ---- small dense linear algebra (column-major, leading dimension ld) ---- */

/* Pivoted Householder QR of A (rows × cols): R above the diagonal, reflectors below, tau and
 * perm (column j of R is column perm[j] of A). Returns the rank: it stops when the largest
 * remaining column norm is at most tol·max(the largest column norm of A, floor). */
static double qr_first, qr_least; /* qr_pivot's first and smallest accepted pivot norm */

static int qr_pivot(double *A, int rows, int cols, int ld, double tol, double floor, double *tau,
                    int *perm) {
    static double cn[MAX_ROWS + MAX_N], c0[MAX_ROWS + MAX_N]; /* remaining column norms² */
    int kmax = rows < cols ? rows : cols;
    double first = 0.0;
    qr_least = INFINITY;
    for (int j = 0; j < cols; j++) {
        double s = 0.0;
        for (int i = 0; i < rows; i++) s += A[i + j * ld] * A[i + j * ld];
        perm[j] = j;
        cn[j] = c0[j] = s;
    }
    for (int k = 0; k < kmax; k++) {
        int best = k;
        for (int j = k + 1; j < cols; j++)
            if (cn[j] > cn[best]) best = j;
        if (cn[best] < 1e-6 * c0[best]) { /* downdated too far: recompute them all */
            for (int j = k; j < cols; j++) {
                double s = 0.0;
                for (int i = k; i < rows; i++) s += A[i + j * ld] * A[i + j * ld];
                cn[j] = c0[j] = s;
            }
            for (int j = k + 1; j < cols; j++)
                if (cn[j] > cn[best]) best = j;
        }
        double bn = sqrt(cn[best] > 0.0 ? cn[best] : 0.0); /* fmax(cn, 0), nan → 0 */
        if (k == 0) qr_first = first = bn;
        if (bn <= tol * (first > floor ? first : floor) || bn == 0.0) return k;
        if (bn < qr_least) qr_least = bn;
        if (best != k) {
            for (int i = 0; i < rows; i++) {
                double t = A[i + k * ld];
                A[i + k * ld] = A[i + best * ld];
                A[i + best * ld] = t;
            }
            int t = perm[k];
            perm[k] = perm[best];
            perm[best] = t;
            double u = cn[k];
            cn[k] = cn[best];
            cn[best] = u;
            u = c0[k];
            c0[k] = c0[best];
            c0[best] = u;
        }
        double *a = A + k * ld;
        double alpha = a[k], xn = 0.0;
        for (int i = k + 1; i < rows; i++) xn += a[i] * a[i];
        if (xn == 0.0) {
            tau[k] = 0.0;
        } else {
            double beta = -copysign(sqrt(alpha * alpha + xn), alpha);
            tau[k] = (beta - alpha) / beta;
            double sc = 1.0 / (alpha - beta);
            for (int i = k + 1; i < rows; i++) a[i] *= sc;
            a[k] = beta;
        }
        for (int j = k + 1; j < cols; j++) { /* apply H_k to the remaining columns */
            double *c = A + j * ld, d = c[k];
            for (int i = k + 1; i < rows; i++) d += a[i] * c[i];
            d *= tau[k];
            c[k] -= d;
            for (int i = k + 1; i < rows; i++) c[i] -= d * a[i];
            cn[j] -= c[k] * c[k];
        }
    }
    return kmax;
}

/* b ← H_k b for one reflector of qr_pivot's A. */
static void reflect(const double *restrict A, int rows, int ld, int k, const double *restrict tau,
                    double *restrict b) {
    const double *a = A + k * ld;
    double d = b[k];
    for (int i = k + 1; i < rows; i++) d += a[i] * b[i];
    d *= tau[k];
    b[k] -= d;
    for (int i = k + 1; i < rows; i++) b[i] -= d * a[i];
}

/* b ← Qᵀ b (first `rank` reflectors). */
static void apply_qt(const double *A, int rows, int ld, int rank, const double *tau, double *b) {
    for (int k = 0; k < rank; k++) reflect(A, rows, ld, k, tau, b);
}

/* b ← Q b. */
static void apply_q(const double *A, int rows, int ld, int rank, const double *tau, double *b) {
    for (int k = rank - 1; k >= 0; k--) reflect(A, rows, ld, k, tau, b);
}

/* Least squares A y = b: b ← Qᵀb; y[perm[j]] = (R⁻¹ b)_j for j < rank, 0 beyond (y: cols). */
static void r_solve(const double *A, int cols, int ld, int rank, const int *perm, const double *b,
                    double *y);

static void qr_solve(const double *A, int rows, int cols, int ld, int rank, const double *tau,
                     const int *perm, double *b, double *y) {
    apply_qt(A, rows, ld, rank, tau, b);
    r_solve(A, cols, ld, rank, perm, b, y);
}

/* The back substitution of qr_solve, b already Qᵀb. */
static void r_solve(const double *A, int cols, int ld, int rank, const int *perm, const double *b,
                    double *y) {
    for (int j = 0; j < cols; j++) y[j] = 0.0;
    for (int j = rank - 1; j >= 0; j--) {
        double s = b[j];
        for (int l = j + 1; l < rank; l++) s -= A[j + l * ld] * y[perm[l]];
        y[perm[j]] = s / A[j + j * ld];
    }
}

/* Cholesky of the d×d symmetric H (lower, in place); 0 when not positive definite. */
static int cholesky(double *H, int d) {
    for (int j = 0; j < d; j++) {
        double s = H[j + j * d];
        for (int l = 0; l < j; l++) s -= H[j + l * d] * H[j + l * d];
        if (!(s > 0.0)) return 0;
        s = sqrt(s);
        H[j + j * d] = s;
        for (int i = j + 1; i < d; i++) {
            double t = H[i + j * d];
            for (int l = 0; l < j; l++) t -= H[i + l * d] * H[j + l * d];
            H[i + j * d] = t / s;
        }
    }
    return 1;
}

static void chol_solve(const double *L, int d, double *b) {
    for (int i = 0; i < d; i++) {
        double s = b[i];
        for (int l = 0; l < i; l++) s -= L[i + l * d] * b[l];
        b[i] = s / L[i + i * d];
    }
    for (int i = d - 1; i >= 0; i--) {
        double s = b[i];
        for (int l = i + 1; l < d; l++) s -= L[l + i * d] * b[l];
        b[i] = s / L[i + i * d];
    }
}

static double norm(const double *a, int n) {
    double s = 0.0;
    for (int i = 0; i < n; i++) s += a[i] * a[i];
    return sqrt(s);
}

/* ---- the problem ---- */

static int n_, K_, dk;
static int zk_eye; /* Zk is still the identity (dk == n_): Zk a = a + 0.0, exactly the product */

/* Every entry of a (n) finite: then I·a computed as a sum of products is a + 0.0 exactly. */
static int finite_all(const double *a, int n) {
    for (int i = 0; i < n; i++)
        if (!isfinite(a[i])) return 0;
    return 1;
}

/* out = J_k x − v_k (m entries). */
static void task_error(int k, const double *xx, double *out) {
    int n = n_;
    for (int r = off[k]; r < off[k + 1]; r++) {
        const double *row = Jall + (size_t)r * MAX_N;
        double s = -vall[r];
        for (int i = 0; i < n; i++) s += row[i] * xx[i];
        out[r - off[k]] = s;
    }
}

/* The half gradient ½∇f_k = Jᵀ(Jx − v)/r² + ρx into g (all n entries). */
static void half_gradient(int k, double rho) {
    int n = n_;
    task_error(k, x, t1);
    for (int i = 0; i < n; i++) g[i] = rho * x[i];
    for (int r = off[k]; r < off[k + 1]; r++) {
        const double *row = Jall + (size_t)r * MAX_N;
        double e = t1[r - off[k]] / s2[k];
        for (int i = 0; i < n; i++) g[i] += row[i] * e;
    }
}

/* Z ← Zk·(columns first.. of the Q of qr_pivot's A, dk rows): an orthonormal basis of what the
 * factorised columns leave free, within Zk. Returns its number of columns. */
static int null_within(const double *A, int dk, int rank, const double *ta, double *Z) {
    static double Q[MAX_N * MAX_N]; /* the d columns of Q, reflected together (independent) */
    int d = dk - rank, n = n_;
    for (int c = 0; c < d; c++)
        for (int a = 0; a < dk; a++) Q[a + c * MAX_N] = a == rank + c ? 1.0 : 0.0;
    for (int k = rank - 1; k >= 0; k--)
        for (int c = 0; c < d; c++) reflect(A, dk, MAX_N, k, ta, Q + c * MAX_N);
    for (int c = 0; c < d; c++) {
        const double *q = Q + c * MAX_N;
        double *z = Z + c * MAX_N;
        if (zk_eye && finite_all(q, n)) { /* Zk = I */
            for (int i = 0; i < n; i++) z[i] = q[i] + 0.0;
            continue;
        }
        for (int i = 0; i < n; i++) z[i] = 0.0; /* z = Zk q, each z[i] summed over a in order */
        for (int a = 0; a < dk; a++) {
            const double *zk = Zk + a * MAX_N;
            double qa = q[a];
            for (int i = 0; i < n; i++) z[i] += zk[i] * qa;
        }
    }
    return d;
}

/* The level's step y in Z's coordinates at ρ → 0 (the limit the certificate measures), when
 * J Z is well conditioned: m <= d, the rows met exactly, x + Z y of least norm (the pivoted QR
 * of (J Z)ᵀ, rows normalised); m > d, the least squares (the pivoted QR of J Z). 0: use ρ'. */
static double EA[MAX_ROWS * MAX_N], eta[MAX_ROWS]; /* exact_step's QR */
static int epa[MAX_ROWS];
static int ea_zk, ea_holds; /* EA: the level's (J Zk)ᵀ, full rank; hold_level's QR as well */

static int exact_step(int k, int m, int d, const double *Zu, const double *JZu, double *y) {
    static double c[MAX_ROWS], y0[MAX_N];
    double *A = EA, *ta = eta;
    int *pa = epa;
    int n = n_;
    task_error(k, x, t1); /* c = v − J x */
    for (int r = 0; r < m; r++) c[r] = -t1[r];
    if (m > d) {
        ea_zk = 0;
        for (int a = 0; a < d; a++)
            for (int r = 0; r < m; r++) A[r + a * MAX_ROWS] = JZu[r + a * MAX_ROWS];
        if (qr_pivot(A, m, d, MAX_ROWS, EXACT_TOL, 0.0, ta, pa) < d) return 0;
        qr_solve(A, m, d, MAX_ROWS, d, ta, pa, c, y);
        return 1;
    }
    if (!(Zu == Zk && ea_zk)) { /* (J Zk)ᵀ's QR is the same at every iteration of the level */
        for (int r = 0; r < m; r++) {
            double sc = 1.0 / rnorm[off[k] + r];
            for (int a = 0; a < d; a++) A[a + r * MAX_N] = JZu[r + a * MAX_ROWS] * sc;
        }
        ea_zk = 0;
        if (qr_pivot(A, d, m, MAX_N, EXACT_TOL, 0.0, ta, pa) < m) return 0;
        /* hold_level's QR of the same A stops where a pivot is <= DEPENDENT·max(first, 1) */
        ea_zk = Zu == Zk;
        ea_holds = qr_least > DEPENDENT * (qr_first > 1.0 ? qr_first : 1.0);
    }
    int eye = Zu == Zk && zk_eye && finite_all(x, n);
    for (int a = 0; a < d; a++) { /* y0 = −Zᵀx: the step to the least-norm x */
        const double *z = Zu + a * MAX_N;
        if (eye) {
            y0[a] = 0.0 - x[a];
            continue;
        }
        double t = 0.0;
        for (int i = 0; i < n; i++) t -= z[i] * x[i];
        y0[a] = t;
    }
    for (int j = 0; j < m; j++) { /* Rᵀ t = P ᵀ D (c − J Z y0), forward */
        int r = pa[j];
        double e = c[r];
        for (int a = 0; a < d; a++) e -= JZu[r + a * MAX_ROWS] * y0[a];
        e /= rnorm[off[k] + r];
        for (int l = 0; l < j; l++) e -= A[l + j * MAX_N] * y[l];
        y[j] = e / A[j + j * MAX_N];
    }
    for (int a = m; a < d; a++) y[a] = 0.0;
    apply_q(A, d, MAX_N, m, ta, y);
    for (int a = 0; a < d; a++) y[a] += y0[a];
    return 1;
}

/* One level's active set (see the module doc); 0 on the iteration cap or a breakdown. */
static int solve_level(int k, double rho, int *iterations) {
    static double A[MAX_N * MAX_N], ta[MAX_N], Z[MAX_N * MAX_N], zg[MAX_N], tw[MAX_N];
    static int pa[MAX_N], W[MAX_N];
    int n = n_, m = off[k + 1] - off[k], last_released = -1, id = ident[k];
    double inv = 1.0 / s2[k];
    ea_zk = 0;
    if (!id) /* JZk = J_k Zk (m × dk) */
        for (int c = 0; c < dk; c++) {
            const double *z = Zk + c * MAX_N;
            for (int r = 0; r < m; r++) {
                const double *row = Jall + (size_t)(off[k] + r) * MAX_N;
                if (zk_eye) { /* J is finite (load_level) */
                    JZk[r + c * MAX_ROWS] = row[c] + 0.0;
                    continue;
                }
                double t = 0.0;
                for (int i = 0; i < n; i++) t += row[i] * z[i];
                JZk[r + c * MAX_ROWS] = t;
            }
        }
    for (int it = 0; it < 4 * n + 10; it++) {
        ++*iterations;
        /* the working set within Zk: A = (Zk's rows of W)ᵀ (dk × nw), its null space N */
        int nw = 0;
        for (int i = 0; i < n; i++)
            if (fixed_[i]) W[nw++] = i;
        for (int c = 0; c < nw; c++)
            for (int a = 0; a < dk; a++) A[a + c * MAX_N] = Zk[W[c] + a * MAX_N];
        int rw = nw ? qr_pivot(A, dk, nw, MAX_N, RANK_TOL, 1.0, ta, pa) : 0;
        const double *Zu = Zk, *JZu = JZk;
        int d = dk;
        if (rw > 0) { /* Z = Zk N, JZ = JZk N */
            d = null_within(A, dk, rw, ta, Z);
            for (int c = 0; c < d; c++) {
                double *z = Z + c * MAX_N;
                for (int b = 0; b < nw; b++) z[W[b]] = 0.0;
                if (id) continue;
                for (int r = 0; r < m; r++) {
                    const double *row = Jall + (size_t)(off[k] + r) * MAX_N;
                    double t = 0.0;
                    for (int i = 0; i < n; i++) t += row[i] * z[i];
                    JZ[r + c * MAX_ROWS] = t;
                }
            }
            Zu = Z;
            JZu = JZ;
        }
        if (d == 0) half_gradient(k, rho); /* g: the multipliers' (the steps below need none) */
        if (d > 0) {
            if (id) { /* y = Zᵀ(v/s − x): the least squares of s·Z y = v − s x */
                double sj = Jall[(size_t)off[k] * MAX_N];
                for (int i = 0; i < n; i++) tw[i] = vall[off[k] + i] / sj - x[i];
                for (int c = 0; c < d; c++) {
                    const double *z = Zu + c * MAX_N;
                    double t = 0.0;
                    for (int i = 0; i < n; i++) t += z[i] * tw[i];
                    t3[c] = t;
                }
            } else if (!exact_step(k, m, d, Zu, JZu, t3)) {
                half_gradient(k, rho);
                for (int c = 0; c < d; c++) { /* rhs = −Zᵀ g */
                    const double *z = Zu + c * MAX_N;
                    double t = 0.0;
                    for (int i = 0; i < n; i++) t += z[i] * g[i];
                    t3[c] = -t;
                }
                for (int c = 0; c < d; c++)
                    for (int e = c; e < d; e++) {
                        const double *a = JZu + c * MAX_ROWS, *b = JZu + e * MAX_ROWS;
                        double t = 0.0;
                        for (int r = 0; r < m; r++) t += a[r] * b[r];
                        Hr[e + c * d] = Hr[c + e * d] = t * inv + (c == e ? rho : 0.0);
                    }
                if (!cholesky(Hr, d)) return 0;
                chol_solve(Hr, d, t3);
            }
            /* p = Z y into t2; the ratio test over the free joints */
            double alpha = 1.0;
            int block = -1;
            if (Zu == Zk && zk_eye && finite_all(t3, d)) {
                for (int i = 0; i < n; i++) t2[i] = t3[i] + 0.0;
            } else {
                for (int i = 0; i < n; i++) t2[i] = 0.0;
                for (int c = 0; c < d; c++) {
                    const double *z = Zu + c * MAX_N;
                    for (int i = 0; i < n; i++) t2[i] += z[i] * t3[c];
                }
            }
            for (int i = 0; i < n; i++) {
                double s = t2[i];
                if (fixed_[i]) {
                    t2[i] = 0.0;
                } else if (s > 0.0 && isfinite(hi[i])) {
                    double room = (hi[i] - x[i]) / s;
                    if (room < alpha) alpha = room, block = i;
                } else if (s < 0.0 && isfinite(lo[i])) {
                    double room = (lo[i] - x[i]) / s;
                    if (room < alpha) alpha = room, block = i;
                }
            }
            if (alpha < 0.0) alpha = 0.0;
            for (int i = 0; i < n; i++) x[i] += alpha * t2[i];
            if (block >= 0) {
                int up = t2[block] > 0.0;
                x[block] = up ? hi[block] : lo[block];
                fixed_[block] = up ? 1 : -1;
                if (block == last_released && alpha == 0.0) return 1; /* degenerate: accept */
                continue;
            }
            if (nw > 0) half_gradient(k, rho); /* g at the step's end: the multipliers' */
        }
        /* at the working set's optimum: A t = Zkᵀg gives the bound multipliers μ_i = −fixed_i t_i
         * of g + Bλ − Σ t_i e_i = 0 (B: the held rows, Zkᵀ B = 0) */
        if (nw == 0) return 1;
        int eye = zk_eye && finite_all(g, n);
        for (int a = 0; a < dk; a++) {
            const double *z = Zk + a * MAX_N;
            if (eye) {
                zg[a] = g[a] + 0.0;
                continue;
            }
            double t = 0.0;
            for (int i = 0; i < n; i++) t += z[i] * g[i];
            zg[a] = t;
        }
        qr_solve(A, dk, nw, MAX_N, rw, ta, pa, zg, tw);
        double gs = norm(g, n) + 1e-300, worst = 0.0;
        int leave = -1;
        for (int c = 0; c < nw; c++) {
            int i = W[c];
            if (fixed_[i] == 2) continue;
            double mu = -fixed_[i] * tw[c];
            if (mu < worst) worst = mu, leave = i;
        }
        if (leave < 0 || worst >= -1e-9 * gs) return 1;
        fixed_[leave] = 0;
        last_released = leave;
    }
    return 0;
}

/* The first n_ entries of d columns (stride MAX_N) of src into dst. */
static void copy_columns(double *dst, const double *src, int d) {
    for (int c = 0; c < d; c++) memcpy(dst + c * MAX_N, src + c * MAX_N, sizeof(double) * (size_t)n_);
}

/* Zk ← the part of Zk that level k's rows (normalised) leave free: the levels below hold them. */
static void hold_level(int k) {
    static double A[MAX_N * MAX_ROWS], ta[MAX_N], Z[MAX_N * MAX_N];
    static int pa[MAX_ROWS];
    int m = off[k + 1] - off[k];
    if (ident[k]) { /* J = s·I holds every direction */
        dk = zk_eye = 0;
        return;
    }
    if (ea_zk && ea_holds) { /* the level's last exact step factorised this A, full rank */
        int d = null_within(EA, dk, m, eta, Z);
        copy_columns(Zk, Z, d);
        dk = d;
        zk_eye = 0;
        return;
    }
    for (int r = 0; r < m; r++) { /* A = (J_k Zk)ᵀ, rows normalised: dk × m */
        double sc = 1.0 / rnorm[off[k] + r];
        for (int a = 0; a < dk; a++) A[a + r * MAX_N] = JZk[r + a * MAX_ROWS] * sc;
    }
    int rank = qr_pivot(A, dk, m, MAX_N, DEPENDENT, 1.0, ta, pa);
    int d = null_within(A, dk, rank, ta, Z);
    copy_columns(Zk, Z, d);
    dk = d;
    zk_eye = 0;
}

/* Lawson-Hanson NNLS: min ‖A μ − b‖ over μ >= 0, A (p × q, ld MAX_N) kept; 0 on the cap. */
static int nnls(const double *A, int p, int q, const double *b, double *mu) {
    static double Ap[MAX_N * MAX_N], ta[MAX_N], z[MAX_N], rsd[MAX_N], bb[MAX_N];
    static int pa[MAX_N], inP[MAX_N], cols[MAX_N];
    for (int j = 0; j < q; j++) mu[j] = 0.0, inP[j] = 0;
    double scale = norm(b, p) + 1e-300;
    for (int outer = 0; outer < 3 * q + 3; outer++) {
        for (int i = 0; i < p; i++) { /* rsd = b − A μ, then the dual w = Aᵀ rsd */
            double t = b[i];
            for (int j = 0; j < q; j++) t -= A[i + j * MAX_N] * mu[j];
            rsd[i] = t;
        }
        int enter = -1;
        double best = 1e-14 * scale;
        for (int j = 0; j < q; j++) {
            if (inP[j]) continue;
            double w = 0.0;
            for (int i = 0; i < p; i++) w += A[i + j * MAX_N] * rsd[i];
            if (w > best) best = w, enter = j;
        }
        if (enter < 0) return 1;
        inP[enter] = 1;
        for (int inner = 0; inner < 3 * q + 3; inner++) {
            int np = 0;
            for (int j = 0; j < q; j++)
                if (inP[j]) cols[np++] = j;
            for (int c = 0; c < np; c++)
                for (int i = 0; i < p; i++) Ap[i + c * MAX_N] = A[i + cols[c] * MAX_N];
            int rk = qr_pivot(Ap, p, np, MAX_N, 1e-13, 0.0, ta, pa);
            for (int i = 0; i < p; i++) bb[i] = b[i];
            qr_solve(Ap, p, np, MAX_N, rk, ta, pa, bb, z);
            double alpha = 2.0;
            int hit = -1;
            for (int c = 0; c < np; c++) {
                if (z[c] > 0.0) continue;
                double m0 = mu[cols[c]], a = m0 / (m0 - z[c] + 1e-300);
                if (a < alpha) alpha = a, hit = cols[c];
            }
            if (alpha > 1.0) {
                for (int c = 0; c < np; c++) mu[cols[c]] = z[c];
                break;
            }
            for (int c = 0; c < np; c++) {
                int j = cols[c];
                mu[j] += alpha * (z[c] - mu[j]);
                if (mu[j] <= 1e-300 || j == hit) mu[j] = 0.0, inP[j] = 0;
            }
            if (inner == 3 * q + 2) return 0;
        }
    }
    return 0;
}

/* Level k's certificate at x (see the module doc): its bound into *bound (inf: no KKT). */
static double Jn[MAX_ROWS * MAX_N]; /* the rows normalised, of the levels with jn_ok */
static int jn_ok[MAX_LEVELS], jz_level, jz_rank; /* JZ, tau, perm: level jz_level's J QR */

static void certify_level(int k, double kkt_rtol, double active_rtol, double xn, double D,
                          double *bound) {
    static double H[MAX_N * (MAX_ROWS + MAX_N)], tH[MAX_N], Ann[MAX_N * MAX_N], bn[MAX_N];
    static double tw3[MAX_N];
    static double mu[MAX_N], u[MAX_N], zl[MAX_ROWS + MAX_N];
    static int pH[MAX_ROWS + MAX_N], one[MAX_N];
    int n = n_, m = off[k + 1] - off[k];
    double r2 = s2[k], r = sqrt(r2);
    if (r2 == 0.0) {
        *bound = err_of[k] = 0.0;
        return;
    }
    task_error(k, x, t1); /* g = 2Jᵀ(Jx − v)/r² (ρ breaks ties only: not in f_k) */
    double res = norm(t1, m);
    for (int i = 0; i < n; i++) g[i] = 0.0;
    for (int row = off[k]; row < off[k + 1]; row++) {
        const double *a = Jall + (size_t)row * MAX_N;
        double e = 2.0 * t1[row - off[k]] / r2;
        for (int i = 0; i < n; i++) g[i] += a[i] * e;
    }
    /* H = [held rows (normalised) | e_i of two-sided active bounds], free multipliers */
    int held = 0, two = 0, q = 0, rH;
    for (int j = 0; j < k; j++)
        if (s2[j] != 0.0) held += off[j + 1] - off[j];
    for (int i = 0; i < n; i++) {
        double su = hi[i] - x[i], sl = x[i] - lo[i], ah = fabs(hi[i]), al = fabs(lo[i]);
        int up = isfinite(hi[i]) && su <= active_rtol * (ah > 1.0 ? ah : 1.0);
        int dn = isfinite(lo[i]) && sl <= active_rtol * (al > 1.0 ? al : 1.0);
        act[i] = up && dn ? 2 : up ? 1 : dn ? -1 : 0;
        if (act[i] == 2) F[two++] = i;
        else if (act[i]) one[q++] = i;
    }
    int cols = held + two;
    if (k > 0 && two == 0 && jz_level == k - 1 && held == off[k] - off[k - 1]) {
        /* H is the level above's normalised rows alone: its QR is that level's J's (below) */
        for (int c = 0; c < held; c++) {
            memcpy(H + c * MAX_N, JZ + c * MAX_N, sizeof(double) * (size_t)n);
            pH[c] = perm[c];
        }
        memcpy(tH, tau, sizeof(double) * (size_t)jz_rank);
        rH = jz_rank;
    } else {
        for (int j = 0, c = 0; j < k; j++) {
            if (s2[j] == 0.0) continue;
            for (int row = off[j]; row < off[j + 1]; row++, c++) {
                double *h = H + c * MAX_N;
                if (jn_ok[j]) memcpy(h, Jn + (size_t)row * MAX_N, sizeof(double) * (size_t)n);
                else
                    for (int i = 0; i < n; i++) h[i] = Jall[(size_t)row * MAX_N + i] / rnorm[row];
            }
        }
        for (int c = 0; c < two; c++)
            for (int l = 0; l < n; l++) H[l + (held + c) * MAX_N] = l == F[c] ? 1.0 : 0.0;
        rH = qr_pivot(H, n, cols, MAX_N, RANK_TOL, 0.0, tH, pH);
    }
    int p = n - rH;
    /* J_kᵀ's QR (normalised rows): range and null space of the level's quadratic; rows dropped
     * as dependent leave J's part off the kept span (tail), which moves J x by up to tail·D */
    int rj = 0;
    double tail = 0.0;
    jz_level = -1;
    if (!ident[k]) {
        for (int row = 0; row < m; row++) {
            double *jn = Jn + (size_t)(off[k] + row) * MAX_N;
            for (int i = 0; i < n; i++)
                jn[i] = Jall[(size_t)(off[k] + row) * MAX_N + i] / rnorm[off[k] + row];
            memcpy(JZ + row * MAX_N, jn, sizeof(double) * (size_t)n);
        }
        jn_ok[k] = 1;
        jz_rank = rj = qr_pivot(JZ, n, m, MAX_N, RANK_TOL, 0.0, tau, perm);
        jz_level = k;
        for (int c = rj; c < m; c++) {
            double t = 0.0;
            for (int i = rj; i < n; i++) t += JZ[i + c * MAX_N] * JZ[i + c * MAX_N];
            tail += t * rnorm[off[k] + perm[c]] * rnorm[off[k] + perm[c]];
        }
        tail = sqrt(tail);
    }
    /* one-sided bounds: μ >= 0 minimising ‖Q₂ᵀ(g + Σ sign_i μ_i e_i)‖ (NNLS) */
    for (int c = 0; c <= q; c++) {
        double *col = c < q ? Ann + c * MAX_N : bn;
        for (int l = 0; l < n; l++) u[l] = c < q ? (l == one[c] ? (double)act[one[c]] : 0.0) : -g[l];
        apply_qt(H, n, MAX_N, rH, tH, u);
        for (int l = 0; l < p; l++) col[l] = u[rH + l];
    }
    int kkt = q == 0 || p == 0 || nnls(Ann, p, q, bn, mu);
    if (p == 0)
        for (int c = 0; c < q; c++) mu[c] = 0.0;
    for (int l = 0; l < n; l++) u[l] = g[l];
    double size = norm(g, n), comp = 0.0, slack_sum = 0.0;
    for (int c = 0; c < q; c++) {
        int i = one[c];
        u[i] += act[i] * mu[c];
        double slack = fabs(act[i] == 1 ? hi[i] - x[i] : x[i] - lo[i]);
        size += mu[c];
        comp = fmax(comp, mu[c] * slack);
        slack_sum += mu[c] * slack;
    }
    /* the free multipliers z (H z = −u, least squares: Qᵀ(−u) = −Qᵀu exactly) and
     * s = u + H z = Q₂Q₂ᵀu (into t3) */
    for (int l = 0; l < n; l++) t3[l] = u[l];
    apply_qt(H, n, MAX_N, rH, tH, t3);
    for (int l = 0; l < rH; l++) tw3[l] = -t3[l];
    r_solve(H, cols, MAX_N, rH, pH, tw3, zl);
    for (int l = 0; l < rH; l++) t3[l] = 0.0;
    apply_q(H, n, MAX_N, rH, tH, t3);
    for (int c = 0; c < held; c++) size += fabs(zl[c]);
    for (int c = 0; c < two; c++) {
        int i = F[c];
        double l = fabs(zl[held + c]);
        size += l;
        comp = fmax(comp, l * fabs(hi[i] - x[i]));
        slack_sum += l * fabs(hi[i] - x[i]);
    }
    double nJ = sqrt(r2 * m);
    size += 2.0 * nJ * (nJ * xn + vnorm[k]) / r2 + 1e-300;
    /* s = Jᵀw + s_N: w by least squares on the normalised rows */
    double w2 = 0.0, sN = 0.0, lin = 0.0;
    if (ident[k]) {
        w2 = norm(t3, n) / fabs(Jall[(size_t)off[k] * MAX_N]);
        w2 *= w2;
    } else {
        for (int i = 0; i < n; i++) t2[i] = t3[i];
        qr_solve(JZ, n, m, MAX_N, rj, tau, perm, t2, wv);
        for (int row = 0; row < m; row++) {
            double w = wv[row] / rnorm[off[k] + row];
            w2 += w * w;
        }
        for (int i = 0; i < rj; i++) t2[i] = 0.0; /* t2 = Qᵀs: its tail is s_N's */
        sN = norm(t2, n);
        apply_q(JZ, n, MAX_N, rj, tau, t2); /* s_N: its worst over the box, linear */
        for (int i = 0; i < n; i++) {
            double room = t2[i] > 0.0 ? x[i] - lo[i] : hi[i] - x[i];
            lin += fabs(t2[i]) * (isfinite(room) && room < 1e6 ? room : 1e6); /* fmin, inline */
        }
    }
    kkt = kkt && sN <= kkt_rtol * size && comp <= kkt_rtol * size * (1.0 + xn);
    double err = r * sqrt(0.25 * r2 * w2 + slack_sum + lin) + tail * D;
    for (int j = 0, h = 0; j < k; j++) { /* the held levels' errors, through their λ */
        if (s2[j] == 0.0) continue;
        double l2 = 0.0;
        for (int row = off[j]; row < off[j + 1]; row++, h++) {
            double l = zl[h] / rnorm[row];
            l2 += l * l;
        }
        double push = sqrt(l2) * err_of[j];
        if (!isfinite(err_of[j])) {
            err = INFINITY;
        } else if (push > 0.0) {
            double a = res > 0.0 ? r2 * push / (2.0 * res) : INFINITY;
            err += fmin(a, r * sqrt(push));
        }
    }
    *bound = err;
    err_of[k] = kkt ? err : INFINITY;
}

/* Copy level k into the workspace: J (m × n_) at J[r·rs + i·cs], v at v[r·vs] (in doubles);
 * row norms, r², ‖v‖, the identity check. */
static int load_level(int k, const double *J, Py_ssize_t rs, Py_ssize_t cs, int m,
                      const double *v, Py_ssize_t vs, int identity) {
    int n = n_;
    off[k + 1] = off[k] + m;
    double fro = 0.0, vv = 0.0;
    for (int r = 0; r < m; r++) {
        double *row = Jall + (size_t)(off[k] + r) * MAX_N, rn = 0.0;
        int finite = 1;
        for (int i = 0; i < n; i++) row[i] = J[r * rs + i * cs];
        for (int i = 0; i < n; i++) finite &= isfinite(row[i]) != 0;
        if (!finite) return NON_FINITE;
        for (int i = 0; i < n; i++) rn += row[i] * row[i];
        double b = v[r * vs];
        if (!isfinite(b)) return NON_FINITE;
        vall[off[k] + r] = b;
        vv += b * b;
        fro += rn;
        rnorm[off[k] + r] = rn > 0.0 ? sqrt(rn) : 1.0;
    }
    s2[k] = m ? fro / m : 0.0;
    vnorm[k] = sqrt(vv);
    ident[k] = 0;
    if (identity && m == n && s2[k] > 0.0) { /* J = s·I exactly, else the general path */
        double s = Jall[(size_t)off[k] * MAX_N];
        int ok = 1;
        for (int r = 0; r < m; r++) {
            const double *row = Jall + (size_t)(off[k] + r) * MAX_N;
            for (int i = 0; i < n; i++) ok &= row[i] == (r == i ? s : 0.0);
        }
        ident[k] = ok;
    }
    return CERTIFIED;
}

/* Certify x level by level into info[1..] (first level not certified, (bound, allowed)s). */
static int certify_all(double rtol, double kkt_rtol, double active_rtol, double *info) {
    double xn = 0.0, D = 0.0; /* D: the box's diagonal, a side at infinity counted 1e6 away */
    for (int i = 0; i < n_; i++) {
        xn += x[i] * x[i];
        double w = hi[i] - lo[i] < 1e6 ? hi[i] - lo[i] : 1e6; /* fmin (nan → 1e6), inline */
        D += isfinite(w) ? w * w : 1e12;
    }
    xn = sqrt(xn);
    D = sqrt(D);
    int code = CERTIFIED;
    info[1] = -1.0;
    jz_level = -1;
    for (int k = 0; k < K_; k++) jn_ok[k] = 0;
    for (int k = 0; k < K_; k++) {
        double bound, r = sqrt(s2[k]);
        certify_level(k, kkt_rtol, active_rtol, xn, D, &bound);
        double allowed = 0.5 * rtol * (vnorm[k] + r * xn + r);
        info[2 + 2 * k] = bound;
        info[3 + 2 * k] = allowed;
        if (!(err_of[k] <= allowed) && code == CERTIFIED) {
            code = UNCERTIFIED;
            info[1] = k;
        }
    }
    return code;
}

/* The hierarchy loaded by load_level (levels 0..K_-1, n_ joints, the box in lo, hi): solve it
 * into x from 0 clipped into the box, then certify it (certify_all, into info). Returns
 * CERTIFIED, UNCERTIFIED (x still written) or BROKE; info[0] = the iterations. */
static int solve_loaded(double rho, double rtol, double kkt_rtol, double active_rtol,
                        double *info) {
    for (int i = 0; i < n_; i++) { /* start: 0 clipped into the box */
        x[i] = fmin(fmax(0.0, lo[i]), hi[i]);
        fixed_[i] = lo[i] == hi[i] ? 2 : x[i] > 0.0 ? -1 : x[i] < 0.0 ? 1 : 0;
    }
    dk = n_; /* Zk = I */
    zk_eye = 1;
    for (int j = 0; j < n_; j++) {
        memset(Zk + j * MAX_N, 0, sizeof(double) * (size_t)n_);
        Zk[j + j * MAX_N] = 1.0;
    }
    int iterations = 0, code = CERTIFIED;
    for (int k = 0; k < K_ && code == CERTIFIED && dk > 0; k++) {
        if (s2[k] == 0.0) continue;
        if (!solve_level(k, rho * RHO_SCALE, &iterations)) code = BROKE;
        else if (k + 1 < K_) hold_level(k); /* the last level holds nothing */
    }
    info[0] = iterations;
    for (int i = 0; i < n_ && code == CERTIFIED; i++) {
        x[i] = fmin(fmax(x[i], lo[i]), hi[i]);
        if (!isfinite(x[i])) code = BROKE;
    }
    return code == CERTIFIED ? certify_all(rtol, kkt_rtol, active_rtol, info) : code;
}

/* ---- Python interface ---- */
#ifndef TASKCTL_HQP_CORE_ONLY /* _tick.c includes the solver alone */


static int view(PyObject *obj, Py_buffer *b, int ndim, int writable, const char *what) {
    int flags = PyBUF_STRIDES | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, b, flags) != 0) return -1;
    if (b->ndim != ndim || b->itemsize != 8 || !b->format || strcmp(b->format, "d") != 0) {
        PyBuffer_Release(b);
        PyErr_Format(PyExc_ValueError, "%s: expected a %d-D float64 array", what, ndim);
        return -1;
    }
    return 0;
}

#define AT1(b, i) (*(double *)((char *)(b).buf + (i) * (b).strides[0]))
#define AT2(b, i, j) (*(const double *)((const char *)(b).buf + (i) * (b).strides[0] + (j) * (b).strides[1]))

/* Load the box and the levels into the workspace: CERTIFIED (0) when the fast path can go on,
 * another code when it cannot, −1 with an exception on a programming error. */
static int load_problem(PyObject *levels, const Py_buffer *bl, const Py_buffer *bu) {
    if (!PyTuple_Check(levels)) {
        PyErr_SetString(PyExc_TypeError, "levels must be a tuple");
        return -1;
    }
    Py_ssize_t K = PyTuple_GET_SIZE(levels), n = bl->shape[0];
    if (bu->shape[0] != n) {
        PyErr_SetString(PyExc_ValueError, "lower and upper differ in size");
        return -1;
    }
    if (n == 0 || n > MAX_N || K == 0 || K > MAX_LEVELS) return DECLINED;
    n_ = (int)n;
    K_ = (int)K;
    int code = CERTIFIED;
    for (int i = 0; i < n_; i++) {
        lo[i] = AT1(*bl, i);
        hi[i] = AT1(*bu, i);
        if (isnan(lo[i]) || isnan(hi[i])) code = NON_FINITE;
        else if (lo[i] > hi[i] && code == CERTIFIED) code = EMPTY_BOX;
    }
    off[0] = 0;
    for (int k = 0; k < K_ && code == CERTIFIED; k++) {
        PyObject *lv = PyTuple_GET_ITEM(levels, k);
        if (!PyTuple_Check(lv) || PyTuple_GET_SIZE(lv) < 4) {
            PyErr_SetString(PyExc_TypeError, "a level is not a LevelProblem");
            return -1;
        }
        if (PyTuple_GET_ITEM(lv, 3) != Py_None) return DECLINED; /* inequality rows: daqp's */
        int identity = PyObject_IsTrue(PyTuple_GET_ITEM(lv, 2));
        if (identity < 0) return -1;
        Py_buffer bJ, bv;
        if (view(PyTuple_GET_ITEM(lv, 0), &bJ, 2, 0, "J")) return -1;
        if (view(PyTuple_GET_ITEM(lv, 1), &bv, 1, 0, "v")) {
            PyBuffer_Release(&bJ);
            return -1;
        }
        int bad = bJ.shape[1] != n || bv.shape[0] != bJ.shape[0];
        if (!bad && off[k] + bJ.shape[0] > MAX_ROWS) code = DECLINED;
        else if (!bad)
            code = load_level(k, (const double *)bJ.buf, bJ.strides[0] / 8, bJ.strides[1] / 8,
                              (int)bJ.shape[0], (const double *)bv.buf, bv.strides[0] / 8,
                              identity);
        PyBuffer_Release(&bJ);
        PyBuffer_Release(&bv);
        if (bad) {
            PyErr_Format(PyExc_ValueError, "level %d: J must be (m, %zd), v (m,)", k + 1, n);
            return -1;
        }
    }
    return code;
}

/* The common arguments: levels, lower, upper, a vector (dq or x), info; then doubles. */
static int get_views(PyObject *const *args, Py_buffer *v, int vec_writable) {
    if (view(args[1], &v[0], 1, 0, "lower")) return -1;
    if (view(args[2], &v[1], 1, 0, "upper")) goto f0;
    if (view(args[3], &v[2], 1, vec_writable, "dq")) goto f1;
    if (view(args[4], &v[3], 1, 1, "info")) goto f2;
    if (v[2].shape[0] != v[0].shape[0] || v[3].shape[0] != 2 + 2 * PyTuple_Size(args[0]) ||
        v[3].strides[0] != sizeof(double)) {
        PyErr_SetString(PyExc_ValueError, "dq or info (contiguous) does not fit the problem");
        PyBuffer_Release(&v[3]);
        goto f2;
    }
    return 0;
f2:
    PyBuffer_Release(&v[2]);
f1:
    PyBuffer_Release(&v[1]);
f0:
    PyBuffer_Release(&v[0]);
    return -1;
}

static void release(Py_buffer *v, int count) {
    for (int i = 0; i < count; i++) PyBuffer_Release(&v[i]);
}

/* solve(levels, lower, upper, dq, info, residuals, rho, rtol, kkt_rtol, active_rtol) -> code */
static PyObject *hqp_solve(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 10) {
        PyErr_SetString(PyExc_TypeError, "solve: expected 10 arguments");
        return NULL;
    }
    double rho = PyFloat_AsDouble(args[6]), rtol = PyFloat_AsDouble(args[7]);
    double kkt_rtol = PyFloat_AsDouble(args[8]), active_rtol = PyFloat_AsDouble(args[9]);
    if (PyErr_Occurred()) return NULL;
    Py_buffer v[5];
    if (get_views(args, v, 1)) return NULL;
    if (view(args[5], &v[4], 1, 1, "residuals")) {
        release(v, 4);
        return NULL;
    }
    int code = v[4].shape[0] == PyTuple_Size(args[0]) ? load_problem(args[0], &v[0], &v[1]) : -2;
    if (code == -2) PyErr_SetString(PyExc_ValueError, "residuals does not fit the levels");
    if (code == CERTIFIED && !(rho > 0.0)) code = DECLINED;
    if (code == CERTIFIED) {
        code = solve_loaded(rho, rtol, kkt_rtol, active_rtol, (double *)v[3].buf);
    }
    if (code == CERTIFIED || code == UNCERTIFIED) {
        for (int i = 0; i < n_; i++) AT1(v[2], i) = x[i];
        for (int k = 0; k < K_; k++) {
            task_error(k, x, t1);
            AT1(v[4], k) = norm(t1, off[k + 1] - off[k]);
        }
    }
    release(v, 5);
    return code < 0 ? NULL : PyLong_FromLong(code);
}

/* certify(levels, lower, upper, x, info, rtol, kkt_rtol, active_rtol) -> code */
static PyObject *hqp_certify(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError, "certify: expected 8 arguments");
        return NULL;
    }
    double rtol = PyFloat_AsDouble(args[5]), kkt_rtol = PyFloat_AsDouble(args[6]);
    double active_rtol = PyFloat_AsDouble(args[7]);
    if (PyErr_Occurred()) return NULL;
    Py_buffer v[4];
    if (get_views(args, v, 0)) return NULL;
    int code = load_problem(args[0], &v[0], &v[1]);
    if (code == CERTIFIED) {
        for (int i = 0; i < n_; i++) {
            x[i] = AT1(v[2], i);
            if (!isfinite(x[i]) || x[i] < lo[i] || x[i] > hi[i]) code = UNCERTIFIED;
        }
        if (code == CERTIFIED) code = certify_all(rtol, kkt_rtol, active_rtol, (double *)v[3].buf);
    }
    release(v, 4);
    return code < 0 ? NULL : PyLong_FromLong(code);
}

static PyMethodDef methods[] = {
    {"solve", (PyCFunction)(void (*)(void))hqp_solve, METH_FASTCALL,
     "solve(levels, lower, upper, dq, info, residuals, rho, rtol, kkt_rtol, active_rtol) -> "
     "int: the strict hierarchy over the box, certified (see the module source)."},
    {"certify", (PyCFunction)(void (*)(void))hqp_certify, METH_FASTCALL,
     "certify(levels, lower, upper, x, info, rtol, kkt_rtol, active_rtol) -> int: solve's "
     "certificate of a given x (0: certified, 1: not; other codes as solve)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_hqp",
    "The kernel backend's fast path: a box-constrained strict hierarchy with its certificate.",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__hqp(void) { return PyModule_Create(&module); }
#endif /* TASKCTL_HQP_CORE_ONLY */
