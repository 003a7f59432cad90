/* Row equalisation for daqp's levels, shared by _fast.c (equalize_rows) and _daqp.c.
 *
 * daqp normalises every row before it weighs a level's violations, so a level's task rows
 * are rotated by an orthogonal T first (daqp_backend.py `equalize_rows`, the reference).
 */
#ifndef TASKCTL_EQUALIZE_H
#define TASKCTL_EQUALIZE_H

#include <math.h>
#include <stddef.h>

/* Chan and Li (1983): m − 1 plane rotations of the Gram matrix G = J Jᵀ, each setting one
 * diagonal entry to the mean μ; T accumulates them. Returns 1 when any rotation was made. */
static int equalize(double *G, double *T, double *d, ptrdiff_t m) {
    double mu = 0.0;
    for (ptrdiff_t i = 0; i < m; i++) mu += d[i] = G[i * m + i];
    mu /= (double)m;
    double tol = 1e-12 * mu;
    for (ptrdiff_t i = 0; i < m; i++)
        for (ptrdiff_t j = 0; j < m; j++) T[i * m + j] = i == j ? 1.0 : 0.0;
    int rotated = 0;
    for (ptrdiff_t it = 0; it + 1 < m; it++) {
        ptrdiff_t i = 0, j = 0; /* the first largest and first smallest diagonal entries */
        for (ptrdiff_t k = 1; k < m; k++) {
            if (d[k] > d[i]) i = k;
            if (d[k] < d[j]) j = k;
        }
        double a_i = d[i] - mu, a_j = d[j] - mu;
        if (a_i <= tol || a_j >= -tol) break;
        rotated = 1;
        double g = G[i * m + j];
        double t = (-g + sqrt(g * g - a_i * a_j)) / a_i;
        double c = 1.0 / sqrt(1.0 + t * t), s = t * c;
        double gii = G[i * m + i], gjj = G[j * m + j];
        for (ptrdiff_t k = 0; k < m; k++) {
            double gik = G[i * m + k], gjk = G[j * m + k];
            G[j * m + k] = c * gjk + s * gik;
            G[i * m + k] = c * gik - s * gjk;
        }
        for (ptrdiff_t k = 0; k < m; k++) {
            G[k * m + j] = G[j * m + k];
            G[k * m + i] = G[i * m + k];
        }
        G[j * m + j] = c * c * gjj + 2.0 * c * s * g + s * s * gii;
        G[i * m + i] = c * c * gii - 2.0 * c * s * g + s * s * gjj;
        G[i * m + j] = G[j * m + i] = (c * c - s * s) * g + c * s * (gii - gjj);
        d[j] = mu;
        d[i] = G[i * m + i];
        for (ptrdiff_t k = 0; k < m; k++) {
            double ti = T[i * m + k], tj = T[j * m + k];
            T[j * m + k] = c * tj + s * ti;
            T[i * m + k] = c * ti - s * tj;
        }
    }
    return rotated;
}

/* T J into TJ (m×n, row-major) and T v into Tv for J (m×n, row-major) and v, T from
 * `equalize` (the identity when no rotation is made: TJ = J, Tv = v); TJ and Tv must not
 * alias J and v; scratch: 2m² + m doubles. Returns 1 when any rotation was made. */
static int equalize_rows_into(const double *J, const double *v, ptrdiff_t m, ptrdiff_t n,
                              double *scratch, double *TJ, double *Tv) {
    double *G = scratch, *T = G + m * m, *d = T + m * m;
    for (ptrdiff_t i = 0; i < m; i++)
        for (ptrdiff_t k = i; k < m; k++) {
            double s = 0.0;
            for (ptrdiff_t j = 0; j < n; j++) s += J[i * n + j] * J[k * n + j];
            G[i * m + k] = G[k * m + i] = s;
        }
    int rotated = m >= 2 && equalize(G, T, d, m);
    for (ptrdiff_t i = 0; i < m; i++) {
        if (!rotated) {
            Tv[i] = v[i];
            for (ptrdiff_t j = 0; j < n; j++) TJ[i * n + j] = J[i * n + j];
            continue;
        }
        double s = 0.0;
        for (ptrdiff_t k = 0; k < m; k++) s += T[i * m + k] * v[k];
        Tv[i] = s;
        for (ptrdiff_t j = 0; j < n; j++) {
            double a = 0.0;
            for (ptrdiff_t k = 0; k < m; k++) a += T[i * m + k] * J[k * n + j];
            TJ[i * n + j] = a;
        }
    }
    return rotated;
}

#endif
