/* Exact capsule and sphere distances for the fused C tick (taskctl/control/_tick.c).
 *
 * A scene (float64, built by taskctl/control/collision/capsule_scene.py) lists G geometries,
 * each a segment a-b with a radius in the frame of one Pinocchio joint (its body; 0: the
 * world, i.e. the robot's base), and P checked pairs of geometry indices:
 *
 *   [0] G, [1] P, [2] d_i [m], [3] the highest body that carries a geometry, [4..7] unused;
 *   geometry g at SCENE_HEADER + 8g: body, a (3), b (3) [m, body frame], radius [m];
 *   pair k at SCENE_HEADER + 8G + 2k: geometry i, geometry j.
 *
 * A capsule is the set of points within `radius` of its segment, a sphere a segment with
 * a = b. The signed distance of a pair is the distance between the two segments minus both
 * radii [m] (negative: penetrating), the value coal's computeDistances gives for capsules and
 * spheres. Pure C: no Python here.
 */
#ifndef TASKCTL_CAPSULES_H
#define TASKCTL_CAPSULES_H

#include <math.h>
#include <stddef.h>

enum {
    SCENE_GEOMS,     /* G */
    SCENE_PAIRS,     /* P */
    SCENE_DETECTION, /* d_i [m] */
    SCENE_BODIES,    /* the highest body carrying a geometry (0..n) */
    SCENE_HEADER = 8,
    SCENE_GEOM_SIZE = 8,
    SCENE_MAX_GEOMS = 256
};

static double dot3(const double *a, const double *b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static double clamp01(double s) { return s < 0.0 ? 0.0 : (s > 1.0 ? 1.0 : s); }

/* The distance [m] between segments p1-q1 and p2-q2 (either may be a point): the closest
 * points by Ericson's clamped minimisation (Real-Time Collision Detection, 5.1.9). */
static double segment_distance(const double *p1, const double *q1, const double *p2,
                               const double *q2) {
    double d1[3], d2[3], r[3], c[3];
    for (int i = 0; i < 3; i++) d1[i] = q1[i] - p1[i], d2[i] = q2[i] - p2[i], r[i] = p1[i] - p2[i];
    double a = dot3(d1, d1), e = dot3(d2, d2), f = dot3(d2, r), s = 0.0, t = 0.0;
    const double tiny = 1e-30;
    if (a <= tiny && e <= tiny) {
        s = t = 0.0;
    } else if (a <= tiny) {
        t = clamp01(f / e);
    } else {
        double cc = dot3(d1, r);
        if (e <= tiny) {
            s = clamp01(-cc / a);
        } else {
            double b = dot3(d1, d2), denom = a * e - b * b;
            s = denom > 0.0 ? clamp01((b * f - cc * e) / denom) : 0.0;
            t = (b * s + f) / e;
            if (t < 0.0) {
                t = 0.0;
                s = clamp01(-cc / a);
            } else if (t > 1.0) {
                t = 1.0;
                s = clamp01((b - cc) / a);
            }
        }
    }
    for (int i = 0; i < 3; i++) c[i] = (p1[i] + d1[i] * s) - (p2[i] + d2[i] * t);
    return sqrt(dot3(c, c));
}

/* The scene's fault for a robot of n joints and `size` doubles, or NULL when it fits. */
static const char *scene_fault(const double *scene, ptrdiff_t size, int n) {
    if (size < SCENE_HEADER) return "shorter than its header";
    double gd = scene[SCENE_GEOMS], pd = scene[SCENE_PAIRS], bd = scene[SCENE_BODIES];
    if (!(gd >= 0.0 && gd <= SCENE_MAX_GEOMS && gd == (int)gd)) return "bad geometry count";
    if (!(pd >= 0.0 && pd <= 1e7 && pd == (ptrdiff_t)pd)) return "bad pair count";
    if (!(bd >= 0.0 && bd <= n && bd == (int)bd)) return "bad highest body";
    if (!isfinite(scene[SCENE_DETECTION])) return "detection distance not finite";
    int G = (int)gd;
    ptrdiff_t P = (ptrdiff_t)pd;
    if (size < SCENE_HEADER + SCENE_GEOM_SIZE * G + 2 * P) return "too short for its counts";
    for (int g = 0; g < G; g++) {
        double body = scene[SCENE_HEADER + SCENE_GEOM_SIZE * g];
        if (!(body >= 0.0 && body <= bd && body == (int)body)) return "a geometry's body";
    }
    const double *pairs = scene + SCENE_HEADER + SCENE_GEOM_SIZE * G;
    for (ptrdiff_t k = 0; k < 2 * P; k++)
        if (!(pairs[k] >= 0.0 && pairs[k] < G && pairs[k] == (int)pairs[k]))
            return "a pair's geometry index";
    return NULL;
}

/* Every pair's signed distance [m] (into `all` when not NULL) at the bodies' world poses
 * (poses: 12 doubles per body 0..SCENE_BODIES, R row-major then p); *best the smallest, the
 * return value its pair index (the first of equal ones; -1 without pairs, *best = +inf).
 * A nan distance makes *best nan. */
static ptrdiff_t scene_nearest(const double *scene, const double *poses, double *all,
                               double *best) {
    static double ends[6 * SCENE_MAX_GEOMS];
    int G = (int)scene[SCENE_GEOMS];
    ptrdiff_t P = (ptrdiff_t)scene[SCENE_PAIRS], k = -1;
    const double *geom = scene + SCENE_HEADER, *pairs = geom + SCENE_GEOM_SIZE * G;
    for (int g = 0; g < G; g++) {
        const double *x = geom + SCENE_GEOM_SIZE * g, *M = poses + 12 * (int)x[0];
        for (int e = 0; e < 2; e++) {
            const double *v = x + 1 + 3 * e;
            for (int i = 0; i < 3; i++)
                ends[6 * g + 3 * e + i] =
                    M[3 * i] * v[0] + M[3 * i + 1] * v[1] + M[3 * i + 2] * v[2] + M[9 + i];
        }
    }
    double low = INFINITY;
    int nan = 0;
    for (ptrdiff_t p = 0; p < P; p++) {
        int i = (int)pairs[2 * p], j = (int)pairs[2 * p + 1];
        double d = segment_distance(ends + 6 * i, ends + 6 * i + 3, ends + 6 * j, ends + 6 * j + 3) -
                   geom[SCENE_GEOM_SIZE * i + 7] - geom[SCENE_GEOM_SIZE * j + 7];
        if (all != NULL) all[p] = d;
        if (d < low) low = d, k = p;
        else if (d != d) nan = 1;
    }
    *best = nan ? NAN : low;
    return k;
}

#endif
