/* taskctl.control._tick: one whole Controller tick in C, for the robot file's task stack.
 *
 *   run(plan, q, dt, moving, orientation[, scene, nearest]) -> None | tuple
 *   result(plan, q, dt, moving, orientation, kinds, watch, position_tolerance,
 *          orientation_tolerance[, recovery]) -> None | TickResult
 *   step(plan, q, dt, moving, orientation, out, active[, scene, nearest]) -> int
 *   levels(plan, q, dt, moving, orientation, work[, scene, nearest]) -> int
 *   finish(plan, q, dt, work, qdot) -> None | tuple
 *   solved(plan, q, dt, moving, orientation, work, solve, models[, scene, nearest])
 *       -> None | tuple
 *   distances(plan, scene, q, out) -> int
 *   kinematics(plan, q, pose, jacobian) -> None
 *
 * The tick of taskctl/control/controller.py `Controller.tick` for the stack it is given most
 * often: a distance task (level 1), an alignment task (level 2, used when `orientation`) on
 * one frame, a posture task (last level, optional), the joint position limit's velocity damper and the
 * velocity limit, strict priorities on the kernel backend, the Levenberg-Marquardt damping of
 * solvers/assemble.py. The same numbers, in one call:
 *
 *   1. forward kinematics of a serial chain of 1-DOF joints (revolute or prismatic about a
 *      unit axis in the joint frame, Pinocchio's oMi = oMi−1 · placement_i · motion_i(q_i)),
 *      the frame's world pose and its LOCAL_WORLD_ALIGNED 6×n Jacobian ([linear; angular]);
 *   2. the errors η = p* − p [m], ρ = log3(R* Rᵀ) [rad] (world axes), q_rest − q, the targets
 *      v = gain·e (+ the feed-forward when `moving`), saturated to max_velocity, rows scaled
 *      by sqrt(weight), each level's λ (assemble.py `level_damping`);
 *   3. the box max(k(q_min − q), −v_max) <= q̇ <= min(k(q_max − q), v_max), k = gain/dt,
 *      within q̇_prev ± a_max·dt with the acceleration limit (PLAN_ACCELERATION), and the hard
 *      rows of the end-effector speed caps (the frame's Jacobian rows, ±cap);
 *   4. the damped levels' targets (assemble.py `damp_levels`, _lm.c's closed-form steps);
 *   5. the strict hierarchy over the box, certified (_hqp.c's solver and certificate);
 *   6. q_next = clip(q + q̇·dt, q_min, q_max), the active flags (_kernel.c `integrate`) and
 *      the distance task's ηᵀJq̇ (the Controller's unreachable test).
 *
 * plan: a float64 array laid out by taskctl/control/fused_tick.py (PLAN_* below); out: float64
 * (3n + 25): q̇, q_next, η, ρ, q_rest − q, the frame's 4×4 world pose (row-major), then ‖η‖,
 * ‖ρ‖ and ηᵀJ_v q̇; active: bool (n,). Returns 0 when the tick is done, 1 when this path does
 * not settle it (an empty or nan box, a damped step not in closed form, an answer the solver
 * cannot certify): the caller then runs the general tick, which decides; out is unspecified.
 * With a collision scene (collision/_capsules.h: capsule and sphere segments on the chain's
 * joints, the checked pairs, d_i) step first measures every pair exactly, writes the closest
 * pair's index and signed distance [m] into nearest (2,), and returns 2 (nothing else done)
 * when that distance is below d_i: the caller's collision rows then come from coal.
 * run is step with its own arrays: None where step does not return 0, else the tuple
 * (q̇, q_next, η, ρ, q_rest − q, pose 4×4, active, ‖η‖, ‖ρ‖, ηᵀJ_v q̇), the arrays views of
 * one new out (NumPy's C API: the views cost the Controller no Python slicing per tick).
 * result is run without a scene that also does the Controller's bookkeeping of a settled tick
 * (controller.py `_tick_fused`, `_tick_steady`; None also for a q that is not a 1-D C-contiguous
 * native float64 ndarray of exactly n entries): the converged test (‖η‖ < position_tolerance [m]
 * and, when aligned, ‖ρ‖ < orientation_tolerance [rad]), the unreachable watch's update
 * (unreachable.py UnreachableWatch, its `state` array as watch) and the TickResult itself, an
 * instance of kinds[0] (a tuple subclass) whose task errors are keyed by kinds[1..3] (the
 * distance, alignment and posture tasks' names), solve_time_us this call's tick in C, and q copied
 * into kinds[4] (float64, n: FusedTick.seen_q, the q the Controller's configuration is to take);
 * with a recovery array (global_ik.py StallRecovery.watch, the caller's while the recovery is
 * `quiet` for its goal; None: none) also the stall recovery's bookkeeping (`recovery_update`).
 * levels and finish split the tick around step 5 for the daqp and osqp backends: levels does
 * steps 1-4 into work (work_layout: the errors and pose in run's layout, the stacked level rows
 * J at fixed offsets (distance 0-2, alignment 3-5, posture from 6), their damped targets v,
 * the box, the hard rows C, c_lower, c_upper; work[0..2]: aligned, posture, rows) and returns
 * step's codes; finish does step 6 for a q̇ (clipped into the box, as Backend.optimal does;
 * None when not finite) and returns run's tuple. work is the caller's, so nothing is kept
 * between the two calls. solved is levels, a C solver and finish in one call, for a solver
 * that exports its solve through a capsule (solvers/_daqp_api.h: the daqp backend's
 * _daqp.Model, bound to work's levels and hard rows, models[aligned]); None also where that
 * solver fails.
 * The GIL is held throughout (microseconds), which also guards the solvers' static workspace.
 */
#define TASKCTL_LM_CORE_ONLY
#include "solvers/_lm.c"
#undef AT1
#undef AT2
#define TASKCTL_HQP_CORE_ONLY
#include "solvers/_hqp.c"
#include "collision/_capsules.h"
#include "solvers/_daqp_api.h"

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <time.h>

enum { DONE = 0, NOT_SETTLED = 1, NEAR = 2 };

/* The plan's header (doubles); the arrays follow at PLAN_ARRAYS. */
enum {
    PLAN_N,                /* joints n */
    PLAN_FRAME_JOINT,      /* joints that move the frame (1..n): the frame's parent joint */
    PLAN_D_GAIN,           /* distance: gain [1/s], weight, max_velocity (0: none) */
    PLAN_D_WEIGHT,
    PLAN_D_MAXV,
    PLAN_A_GAIN,           /* alignment: gain, weight, max_velocity (0: none) */
    PLAN_A_WEIGHT,
    PLAN_A_MAXV,
    PLAN_HAS_ALIGNMENT,    /* 1: the stack has an alignment level */
    PLAN_P_GAIN,           /* posture: gain, weight, max_velocity (0: none) */
    PLAN_P_WEIGHT,
    PLAN_P_MAXV,
    PLAN_DAMPING,          /* 1: singularity damping on, then its error, bias, time, nested */
    PLAN_DAMP_ERROR,
    PLAN_DAMP_BIAS,
    PLAN_DAMP_TIME,
    PLAN_DAMP_NESTED,
    PLAN_LIMIT_GAIN,       /* the position limit's gain (0, 1] */
    PLAN_RHO,              /* the problem's regularization ρ */
    PLAN_RTOL,             /* the certificate's RESIDUAL_RTOL, KKT_RTOL, ACTIVE_RTOL */
    PLAN_KKT_RTOL,
    PLAN_ACTIVE_RTOL,
    PLAN_RELEASE,          /* the soft hold's HOLD_RELEASE and HOLD_CAP */
    PLAN_CAP,
    PLAN_HAS_POSTURE,      /* 1: the stack ends with a posture level */
    PLAN_ACCELERATION,     /* 1: the acceleration limit's box (a_max, previous q̇ below) */
    PLAN_LINEAR_CAP,       /* the end-effector speed limit's caps [m/s], [rad/s] (0: none) */
    PLAN_ANGULAR_CAP,
    PLAN_ARRAYS = 32
};

/* Offsets of the plan's arrays for n joints (in doubles from the plan's start). */
typedef struct {
    Py_ssize_t goal_p, goal_r, ff_lin, ff_ang, rest, q_min, q_max, near_min, near_max, lim_min,
        lim_max, v_max, a_max, previous, kind, axis, placement, frame, size;
} Layout;

static Layout layout_of(Py_ssize_t n) {
    Layout L;
    Py_ssize_t at = PLAN_ARRAYS;
    L.goal_p = at, at += 3;      /* p* [m], world */
    L.goal_r = at, at += 9;      /* R* row-major, world */
    L.ff_lin = at, at += 3;      /* the goal's linear velocity [m/s] */
    L.ff_ang = at, at += 3;      /* the goal's angular velocity [rad/s] */
    L.rest = at, at += n;        /* the posture's q_rest */
    L.q_min = at, at += n;       /* the robot's joint range (integration clip) */
    L.q_max = at, at += n;
    L.near_min = at, at += n;    /* the limit's activation window (active flags) */
    L.near_max = at, at += n;
    L.lim_min = at, at += n;     /* the position limit's bounds (the damper's box) */
    L.lim_max = at, at += n;
    L.v_max = at, at += n;       /* velocity limits */
    L.a_max = at, at += n;       /* acceleration limits (with PLAN_ACCELERATION) */
    L.previous = at, at += n;    /* the acceleration limit's previous q̇ (the caller's, per tick) */
    L.kind = at, at += n;        /* 0 revolute, 1 prismatic */
    L.axis = at, at += 3 * n;    /* unit axis in the joint frame */
    L.placement = at, at += 12 * n; /* joint placement in its parent: R row-major, then p */
    L.frame = at, at += 12;      /* the frame's placement in its parent joint */
    L.size = at;
    return L;
}

/* ---- kinematics ---- */

typedef struct {
    double R[9], p[3];
} Pose;

/* a·b (rotations row-major, then a.p + a.R b.p). */
static Pose compose(const Pose *a, const double *bR, const double *bp) {
    Pose c;
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++)
            c.R[3 * i + j] =
                a->R[3 * i] * bR[j] + a->R[3 * i + 1] * bR[3 + j] + a->R[3 * i + 2] * bR[6 + j];
        c.p[i] = a->p[i] + a->R[3 * i] * bp[0] + a->R[3 * i + 1] * bp[1] + a->R[3 * i + 2] * bp[2];
    }
    return c;
}

/* Rodrigues: the rotation by angle t about the unit axis u (row-major). */
static void axis_rotation(const double *u, double t, double *R) {
    double c = cos(t), s = sin(t), v = 1.0 - c;
    double x = u[0], y = u[1], z = u[2];
    R[0] = c + x * x * v, R[1] = x * y * v - z * s, R[2] = x * z * v + y * s;
    R[3] = y * x * v + z * s, R[4] = c + y * y * v, R[5] = y * z * v - x * s;
    R[6] = z * x * v - y * s, R[7] = z * y * v + x * s, R[8] = c + z * z * v;
}

/* T as 12 doubles (R row-major, then p) at dst. */
static void put_pose(double *dst, const Pose *T) {
    memcpy(dst, T->R, 9 * sizeof(double));
    memcpy(dst + 9, T->p, 3 * sizeof(double));
}

/* The frame's world pose and its LOCAL_WORLD_ALIGNED Jacobian J (6 × n, row-major); with
 * `poses` (not NULL) also the world pose of joints 0..upto (12 doubles each: R row-major, p;
 * joint 0 the world), also beyond the frame's joint. */
static void chain_forward(const double *plan, const Layout *L, int n, const double *q, Pose *frame,
                          double *J, int upto, double *poses) {
    static double origin[MAX_N * 3], world_axis[MAX_N * 3];
    int moving = (int)plan[PLAN_FRAME_JOINT];
    Pose T = {{1, 0, 0, 0, 1, 0, 0, 0, 1}, {0, 0, 0}};
    Pose at_frame_joint = T;
    int last = poses != NULL && upto > moving ? upto : moving;
    if (poses != NULL) put_pose(poses, &T);
    for (int j = 0; j < last; j++) {
        const double *M = plan + L->placement + 12 * j, *u = plan + L->axis + 3 * j;
        T = compose(&T, M, M + 9);
        double motion[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, shift[3] = {0, 0, 0};
        if (plan[L->kind + j] == 0.0) axis_rotation(u, q[j], motion);
        else
            for (int i = 0; i < 3; i++) shift[i] = u[i] * q[j];
        T = compose(&T, motion, shift);
        for (int i = 0; i < 3; i++) {
            origin[3 * j + i] = T.p[i];
            world_axis[3 * j + i] = T.R[3 * i] * u[0] + T.R[3 * i + 1] * u[1] + T.R[3 * i + 2] * u[2];
        }
        if (poses != NULL) put_pose(poses + 12 * (j + 1), &T);
        if (j < moving) at_frame_joint = T;
    }
    const double *F = plan + L->frame;
    *frame = compose(&at_frame_joint, F, F + 9);
    for (int j = 0; j < n; j++) {
        double lin[3] = {0, 0, 0}, ang[3] = {0, 0, 0};
        if (j < moving) {
            const double *w = world_axis + 3 * j;
            if (plan[L->kind + j] == 0.0) {
                double r[3];
                for (int i = 0; i < 3; i++) r[i] = frame->p[i] - origin[3 * j + i];
                lin[0] = w[1] * r[2] - w[2] * r[1];
                lin[1] = w[2] * r[0] - w[0] * r[2];
                lin[2] = w[0] * r[1] - w[1] * r[0];
                for (int i = 0; i < 3; i++) ang[i] = w[i];
            } else {
                for (int i = 0; i < 3; i++) lin[i] = w[i];
            }
        }
        for (int i = 0; i < 3; i++) {
            J[i * n + j] = lin[i];
            J[(3 + i) * n + j] = ang[i];
        }
    }
}

/* The 4×4 homogeneous matrix of F, row-major, into pose (16). */
static void write_pose(const Pose *F, double *pose) {
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) pose[4 * i + j] = F->R[3 * i + j];
        pose[4 * i + 3] = F->p[i];
        pose[12 + i] = 0.0;
    }
    pose[15] = 1.0;
}

/* ρ = log3(R) [rad]: the rotation vector of R (row-major), angle in [0, π]. */
static void log3(const double *R, double *rho) {
    double w[3] = {R[7] - R[5], R[2] - R[6], R[3] - R[1]}; /* 2 sin θ · axis */
    double s = 0.5 * sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    double c = 0.5 * (R[0] + R[4] + R[8] - 1.0);
    double theta = atan2(s, c);
    if (theta < 1e-4) { /* θ/sin θ = 1 + θ²/6 + O(θ⁴) */
        double f = 0.5 * (1.0 + theta * theta / 6.0);
        for (int i = 0; i < 3; i++) rho[i] = f * w[i];
        return;
    }
    if (theta < M_PI - 1e-3) {
        double f = theta / (2.0 * s);
        for (int i = 0; i < 3; i++) rho[i] = f * w[i];
        return;
    }
    /* near π: the axis from the symmetric part, R + Rᵀ = 2(cos θ I + (1 − cos θ) u uᵀ) */
    double v = 1.0 - c, u[3];
    int k = 0;
    for (int i = 1; i < 3; i++)
        if (R[4 * i] > R[4 * k]) k = i;
    double uk = sqrt(fmax((R[4 * k] - c) / v, 0.0));
    for (int i = 0; i < 3; i++)
        u[i] = i == k ? uk : (R[3 * i + k] + R[3 * k + i]) / (2.0 * v * uk);
    double sign = u[0] * w[0] + u[1] * w[1] + u[2] * w[2] < 0.0 ? -1.0 : 1.0;
    for (int i = 0; i < 3; i++) rho[i] = sign * theta * u[i];
}

/* ---- the tick ---- */

/* v ← v·(max/‖v‖) when ‖v‖ > max > 0 (Task.target_velocity_from_error). */
static void saturate(double *v, int m, double max) {
    if (!(max > 0.0)) return;
    double s = 0.0;
    for (int i = 0; i < m; i++) s += v[i] * v[i];
    s = sqrt(s);
    if (s > max)
        for (int i = 0; i < m; i++) v[i] *= max / s;
}

static double norm3(const double *a) { return sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]); }

/* A row-major m × n matrix as the Py_buffer _lm.c's steps read (AT1/AT2 by strides). */
typedef struct {
    Py_buffer b;
    Py_ssize_t shape[2], strides[2];
} Matrix;

static void as_buffer(Matrix *M, const double *data, Py_ssize_t m, Py_ssize_t n, int ndim) {
    memset(&M->b, 0, sizeof(M->b));
    M->shape[0] = m, M->shape[1] = n;
    M->strides[0] = ndim == 2 ? n * (Py_ssize_t)sizeof(double) : (Py_ssize_t)sizeof(double);
    M->strides[1] = sizeof(double);
    M->b.buf = (void *)data;
    M->b.ndim = ndim;
    M->b.itemsize = sizeof(double);
    M->b.shape = M->shape;
    M->b.strides = M->strides;
}

/* λ of a task's level (assemble.py `level_damping`) for error size `size`. */
static double level_lambda(const double *plan, double gain, double weight, double size, double dt,
                           int nested) {
    if (plan[PLAN_DAMPING] == 0.0) return 0.0;
    double length = plan[PLAN_DAMP_ERROR] * (nested ? plan[PLAN_DAMP_NESTED] : 1.0);
    return weight * (length * gain * fmax(dt, plan[PLAN_DAMP_TIME]) * size + plan[PLAN_DAMP_BIAS]);
}

/* The levels' damped targets (assemble.py `damp_levels` through _lm.c's closed-form steps):
 * 1 when every step settled (then v of each damped level is J q̇ of the last step), else 0. */
static int damp(int K, const double *const *J, const int *rows, double *const *v,
                const double *lambda, int n, const double *prior, const double *l,
                const double *u, double release, double cap, const double *C, const double *cl,
                const double *cu, int hard) {
    static double Q[N_MAX * N_MAX], G[N_MAX * N_MAX], last[N_MAX], step_[N_MAX];
    double none[1] = {0.0}, total = 0.0;
    int held = 0;
    for (int i = 0; i < n * n; i++) Q[i] = 0.0;
    for (int k = 0; k < K; k++) {
        if (!(lambda[k] > 0.0)) continue;
        total += lambda[k];
        Matrix Jb, vb;
        as_buffer(&Jb, J[k], rows[k], n, 2);
        as_buffer(&vb, v[k], rows[k], 1, 1);
        gram(&Jb.b, n, G);
        if (!solve(&Jb.b, G, &vb.b, total, prior, held ? Q : NULL, last, none, none, 0, l, u,
                   step_))
            return 0;
        for (int r = 0; r < hard; r++) { /* _lm.c rows_hold: the hard rows only checked */
            double s = 0.0;
            for (int j = 0; j < n; j++) s += C[r * n + j] * step_[j];
            if (!(cl[r] <= s && s <= cu[r])) return 0;
        }
        add_hold(G, n, release, cap, total, Q);
        memcpy(last, step_, (size_t)n * sizeof(double));
        held = 1;
    }
    if (!held) return 1;
    for (int k = 0; k < K; k++) {
        if (!(lambda[k] > 0.0)) continue;
        for (int r = 0; r < rows[k]; r++) {
            double s = 0.0;
            for (int j = 0; j < n; j++) s += J[k][r * n + j] * last[j];
            v[k][r] = s;
        }
    }
    return 1;
}

/* The levels of one tick, as the hierarchy receives them: the task rows stacked at fixed
 * offsets (distance rows 0..2, alignment rows 3..5, posture rows 6..6+n−1; row-major, n
 * columns), their damped targets v at the same offsets, the box l <= q̇ <= u, which levels
 * are in use, and what the integration needs (J_v: the distance rows of the frame's
 * Jacobian, unscaled), and the hard rows cl <= C q̇ <= cu (the end-effector speed limit's:
 * the frame's linear then angular Jacobian rows, ±cap; `rows` of them, 0, 3 or 6). Work of
 * `levels`/`finish` (a Python array), or _tick's own for `run`. */
typedef struct {
    double *J, *v, *l, *u, *Jv, *C, *cl, *cu;
    int aligned, posture, rows;
} Levels;

/* The tick up to the hierarchy (module header, steps 1-4): the errors, the frame's pose and
 * ‖η‖, ‖ρ‖ into out (run's layout, from 2n on), the levels into lv. scene (NULL: none) and
 * nearest: the collision scene (collision/_capsules.h) and its closest pair's index and
 * signed distance [m], written first; NEAR (nothing else done) when that distance is below
 * d_i or nan. DONE, or NOT_SETTLED (an empty or nan box, a damped step not in closed form). */
static int front(const double *plan, const Layout *L, int n, const double *q, double dt,
                 int moving, int orientation, double *out, Levels *lv, const double *scene,
                 double *nearest) {
    static double Jf[6 * MAX_N], prior[MAX_N];
    static double poses[12 * (MAX_N + 1)];
    double *eta = out + 2 * n, *rho = eta + 3, *post = rho + 3, *pose = post + n;
    double *scalars = pose + 16, *l = lv->l, *u = lv->u;
    double *Jd = lv->J, *Ja = lv->J + 3 * n, *Jp = lv->J + 6 * n;
    double *vd = lv->v, *va = lv->v + 3, *vp = lv->v + 6;
    Pose F;
    chain_forward(plan, L, n, q, &F, Jf, scene ? (int)scene[SCENE_BODIES] : 0,
                  scene ? poses : NULL);
    if (scene != NULL) {
        nearest[0] = (double)scene_nearest(scene, poses, NULL, &nearest[1]);
        if (!(nearest[1] >= scene[SCENE_DETECTION])) return NEAR;
    }
    /* errors */
    const double *goal = plan + L->goal_p, *Rg = plan + L->goal_r;
    for (int i = 0; i < 3; i++) eta[i] = goal[i] - F.p[i];
    double Re[9]; /* R* Rᵀ */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            Re[3 * i + j] =
                Rg[3 * i] * F.R[3 * j] + Rg[3 * i + 1] * F.R[3 * j + 1] + Rg[3 * i + 2] * F.R[3 * j + 2];
    log3(Re, rho);
    for (int i = 0; i < n; i++) post[i] = plan[L->rest + i] - q[i];
    int aligned = orientation && plan[PLAN_HAS_ALIGNMENT] != 0.0;
    /* the levels: rows scaled by sqrt(weight), targets gain·e (+ feed-forward) saturated */
    double wd = plan[PLAN_D_WEIGHT], wa = plan[PLAN_A_WEIGHT], wp = plan[PLAN_P_WEIGHT];
    double sd = wd != 1.0 ? sqrt(wd) : 1.0, sa = wa != 1.0 ? sqrt(wa) : 1.0;
    double sp = wp != 1.0 ? sqrt(wp) : 1.0;
    for (int i = 0; i < 3; i++) {
        vd[i] = plan[PLAN_D_GAIN] * eta[i] + (moving ? plan[L->ff_lin + i] : 0.0);
        va[i] = plan[PLAN_A_GAIN] * rho[i] + (moving ? plan[L->ff_ang + i] : 0.0);
    }
    saturate(vd, 3, plan[PLAN_D_MAXV]);
    saturate(va, 3, plan[PLAN_A_MAXV]);
    for (int i = 0; i < n; i++) vp[i] = plan[PLAN_P_GAIN] * post[i];
    saturate(vp, n, plan[PLAN_P_MAXV]);
    for (int i = 0; i < 3; i++) {
        vd[i] *= sd;
        va[i] *= sa;
        for (int j = 0; j < n; j++) {
            lv->Jv[i * n + j] = Jf[i * n + j];
            Jd[i * n + j] = sd * Jf[i * n + j];
            Ja[i * n + j] = sa * Jf[(3 + i) * n + j];
        }
    }
    for (int i = 0; i < n; i++) {
        vp[i] *= sp;
        for (int j = 0; j < n; j++) Jp[i * n + j] = i == j ? sp : 0.0;
    }
    double lambda[3] = {0.0, 0.0, 0.0};
    double size_d = norm3(eta), size_a = norm3(rho);
    lambda[0] = level_lambda(plan, plan[PLAN_D_GAIN], wd, size_d, dt, 0);
    if (aligned)
        lambda[1] = level_lambda(plan, plan[PLAN_A_GAIN], wa, size_a, dt, lambda[0] > 0.0);
    /* the levels in order: distance, alignment (if aligned), posture (if any) */
    int posture = plan[PLAN_HAS_POSTURE] != 0.0, K = 0;
    const double *Js[3];
    double *vs[3], lams[3];
    int rows[3];
    Js[K] = Jd, vs[K] = vd, rows[K] = 3, lams[K++] = lambda[0];
    if (aligned) Js[K] = Ja, vs[K] = va, rows[K] = 3, lams[K++] = lambda[1];
    if (posture) Js[K] = Jp, vs[K] = vp, rows[K] = n, lams[K++] = 0.0;
    lv->aligned = aligned, lv->posture = posture;
    /* the box (limit.py intersect_bounds: [acceleration], position, velocity; a stage that
     * would be empty is the general tick's to decide) */
    double k = plan[PLAN_LIMIT_GAIN] / dt;
    int accelerating = plan[PLAN_ACCELERATION] != 0.0;
    for (int i = 0; i < n; i++) {
        double kq = k * q[i];
        double lo = k * plan[L->lim_min + i] - kq, hi = k * plan[L->lim_max + i] - kq;
        if (accelerating) {
            double reach = plan[L->a_max + i] * dt, at = plan[L->previous + i];
            lo = fmax(at - reach, lo);
            hi = fmin(at + reach, hi);
            if (!(lo <= hi)) return NOT_SETTLED;
        }
        l[i] = fmax(lo, -plan[L->v_max + i]);
        u[i] = fmin(hi, plan[L->v_max + i]);
        if (!(l[i] <= u[i]) || kq != kq) return NOT_SETTLED; /* the general tick decides */
    }
    /* the hard rows: the end-effector speed caps on the frame's Jacobian rows */
    int hard = 0;
    for (int part = 0; part < 2; part++) {
        double cap = plan[part ? PLAN_ANGULAR_CAP : PLAN_LINEAR_CAP];
        if (!(cap > 0.0)) continue;
        for (int i = 0; i < 3; i++, hard++) {
            for (int j = 0; j < n; j++) lv->C[hard * n + j] = Jf[(3 * part + i) * n + j];
            lv->cl[hard] = -cap, lv->cu[hard] = cap;
        }
    }
    lv->rows = hard;
    for (int i = 0; i < n; i++) prior[i] = vp[i] / sp; /* the posture's joint velocity */
    if (!damp(K, Js, rows, vs, lams, n, posture ? prior : NULL, l, u, plan[PLAN_RELEASE],
              plan[PLAN_CAP], lv->C, lv->cl, lv->cu, hard))
        return NOT_SETTLED;
    write_pose(&F, pose);
    scalars[0] = size_d;
    scalars[1] = size_a;
    return DONE;
}

/* The tick after the hierarchy (step 6) for q̇ = dq: q̇, q_next, the active flags and the
 * distance task's approach ηᵀ J_v q̇ into out (run's layout; η at 2n, as front left it). */
static void back(const double *plan, const Layout *L, int n, const double *q, double dt,
                 const double *dq, const Levels *lv, double *out, char *active) {
    double *q_next = out + n, *eta = out + 2 * n, *scalars = out + 3 * n + 22;
    double approach = 0.0;
    if (out != dq)
        for (int i = 0; i < n; i++) out[i] = dq[i];
    for (int r = 0; r < 3; r++) {
        double s = 0.0;
        for (int j = 0; j < n; j++) s += lv->Jv[r * n + j] * out[j];
        approach += eta[r] * s;
    }
    for (int i = 0; i < n; i++) {
        q_next[i] = fmin(fmax(q[i] + out[i] * dt, plan[L->q_min + i]), plan[L->q_max + i]);
        double room = fmin(out[i] - lv->l[i], lv->u[i] - out[i]);
        active[i] = (char)(q[i] < plan[L->near_min + i] || q[i] > plan[L->near_max + i] ||
                           room <= 1e-9);
    }
    scalars[2] = approach;
}

/* _hqp.c's load_level for J = s·I (n × n) and v (n, contiguous): what it computes for such a
 * J, bit for bit, without reading J (the posture level, as front writes it). */
static int load_identity(int k, double s, const double *v) {
    int n = n_;
    off[k + 1] = off[k] + n;
    if (!isfinite(s)) return NON_FINITE;
    double rn = s * s, fro = 0.0, vv = 0.0; /* a row's Σ J_ri²: s² plus exact zeros */
    for (int r = 0; r < n; r++) {
        double *row = Jall + (size_t)(off[k] + r) * MAX_N;
        for (int i = 0; i < n; i++) row[i] = 0.0;
        row[r] = s;
        double b = v[r];
        if (!isfinite(b)) return NON_FINITE;
        vall[off[k] + r] = b;
        vv += b * b;
        fro += rn;
        rnorm[off[k] + r] = rn > 0.0 ? sqrt(rn) : 1.0;
    }
    s2[k] = fro / n;
    vnorm[k] = sqrt(vv);
    ident[k] = s2[k] > 0.0;
    return CERTIFIED;
}

/* The whole tick on the kernel (steps 1-6): front, the certified hierarchy of _hqp.c, back. */
static int tick(const double *plan, const Layout *L, int n, const double *q, double dt,
                int moving, int orientation, double *out, char *active, const double *scene,
                double *nearest) {
    static double J[(6 + MAX_N) * MAX_N], v[6 + MAX_N], l[MAX_N], u[MAX_N], Jv[3 * MAX_N];
    static double C[6 * MAX_N], cl[6], cu[6], info[2 + 2 * MAX_LEVELS];
    Levels lv = {J, v, l, u, Jv, C, cl, cu, 0, 0, 0};
    int code = front(plan, L, n, q, dt, moving, orientation, out, &lv, scene, nearest);
    if (code != DONE) return code;
    if (lv.rows) return NOT_SETTLED; /* _hqp.c's hierarchy has no hard rows: the levels' path */
    int K = 0, starts[3], rows[3];
    starts[K] = 0, rows[K++] = 3;
    if (lv.aligned) starts[K] = 3, rows[K++] = 3;
    if (lv.posture) starts[K] = 6, rows[K++] = n;
    n_ = n;
    K_ = K;
    off[0] = 0;
    for (int i = 0; i < n; i++) lo[i] = l[i], hi[i] = u[i];
    for (int j = 0; j < K; j++) { /* the posture's rows are exactly J[6 + i][i] = s·I (front) */
        const double *Jj = J + starts[j] * n, *vj = v + starts[j];
        int loaded = starts[j] == 6 ? load_identity(j, Jj[0], vj)
                                    : load_level(j, Jj, n, 1, rows[j], vj, 1, 0);
        if (loaded != CERTIFIED) return NOT_SETTLED;
    }
    if (!(plan[PLAN_RHO] > 0.0)) return NOT_SETTLED;
    if (solve_loaded(plan[PLAN_RHO], plan[PLAN_RTOL], plan[PLAN_KKT_RTOL], plan[PLAN_ACTIVE_RTOL],
                     info) != CERTIFIED)
        return NOT_SETTLED;
    back(plan, L, n, q, dt, x, &lv, out, active);
    return DONE;
}

/* ---- Python interface ---- */

/* Py_buffer's shape and strides are Py_ssize_t, NumPy's npy_intp: the same width here. */
typedef char npy_intp_is_py_ssize_t[sizeof(npy_intp) == sizeof(Py_ssize_t) ? 1 : -1];

/* obj as a 1-D C-contiguous array of `format` ("d" float64, "?" bool) with at_least entries,
 * writable if asked, in b (PyBuffer_Release it); -1 with a TypeError or ValueError naming
 * `what`. */
static int contiguous(PyObject *obj, Py_buffer *b, int writable, const char *format,
                      Py_ssize_t at_least, const char *what) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyArray_CheckExact(obj)) { /* an ndarray that fits: its data, without a buffer export */
        PyArrayObject *a = (PyArrayObject *)obj;
        int bool_ = format[0] == '?';
        if (PyArray_NDIM(a) == 1 && PyArray_IS_C_CONTIGUOUS(a) &&
            PyArray_TYPE(a) == (bool_ ? NPY_BOOL : NPY_DOUBLE) &&
            (bool_ || PyArray_ISNOTSWAPPED(a)) && (!writable || PyArray_ISWRITEABLE(a)) &&
            PyArray_DIM(a, 0) >= at_least) {
            memset(b, 0, sizeof(*b)); /* obj NULL: PyBuffer_Release does nothing */
            b->buf = PyArray_DATA(a);
            b->itemsize = PyArray_ITEMSIZE(a);
            b->len = PyArray_NBYTES(a);
            b->readonly = !PyArray_ISWRITEABLE(a);
            b->ndim = 1;
            b->format = (char *)format;
            b->shape = (Py_ssize_t *)PyArray_DIMS(a);
            b->strides = (Py_ssize_t *)PyArray_STRIDES(a);
            return 0;
        }
    }
    if (PyObject_GetBuffer(obj, b, flags) != 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "_tick: %s: expected a contiguous %s array", what,
                     writable ? "writable" : "");
        return -1;
    }
    if (b->format == NULL || strcmp(b->format, format) != 0 || b->ndim != 1 ||
        b->shape[0] < at_least) {
        PyBuffer_Release(b);
        PyErr_Format(PyExc_ValueError, "_tick: %s: expected a 1-D %s array of %zd or more", what,
                     strcmp(format, "?") == 0 ? "bool" : "float64", at_least);
        return -1;
    }
    return 0;
}

/* Whether obj is an ndarray of float64 (native order) in one C-contiguous row of n entries
 * (n < 0: of any length): the q that `result` ticks at without a copy. */
static int exact_vector(PyObject *obj, Py_ssize_t n) {
    if (!PyArray_CheckExact(obj)) return 0;
    PyArrayObject *a = (PyArrayObject *)obj;
    return PyArray_NDIM(a) == 1 && PyArray_IS_C_CONTIGUOUS(a) && PyArray_TYPE(a) == NPY_DOUBLE &&
           PyArray_ISNOTSWAPPED(a) && (n < 0 || PyArray_DIM(a, 0) == n);
}

/* The plan's n and layout, checked against its size; -1 with an error. */
static int plan_of(const Py_buffer *p, Layout *L) {
    double nd = p->shape[0] > PLAN_N ? ((const double *)p->buf)[PLAN_N] : 0.0;
    double fj = p->shape[0] > PLAN_FRAME_JOINT ? ((const double *)p->buf)[PLAN_FRAME_JOINT] : 0.0;
    int n = (int)nd;
    if (!(nd >= 1.0 && nd <= MAX_N && nd == n && fj >= 1.0 && fj <= nd)) {
        PyErr_SetString(PyExc_ValueError, "_tick: plan: bad joint count or frame joint");
        return -1;
    }
    *L = layout_of(n);
    if (p->shape[0] < L->size) {
        PyErr_SetString(PyExc_ValueError, "_tick: plan: too short for its joint count");
        return -1;
    }
    return n;
}

/* The plan and q as b[0], b[1] (checked against each other): n, or -1 with an error. */
static int plan_and_q(PyObject *plan, PyObject *q, Py_buffer *b, Layout *L) {
    int n;
    if (contiguous(plan, &b[0], 0, "d", PLAN_ARRAYS, "plan")) return -1;
    if ((n = plan_of(&b[0], L)) < 0 || contiguous(q, &b[1], 0, "d", n, "q")) {
        PyBuffer_Release(&b[0]);
        return -1;
    }
    return n;
}

/* The scene as b (checked against n joints); 0, or -1 with an error. */
static int scene_of(PyObject *obj, Py_buffer *b, int n) {
    if (contiguous(obj, b, 0, "d", SCENE_HEADER, "scene")) return -1;
    const char *fault = scene_fault((const double *)b->buf, b->shape[0], n);
    if (fault != NULL) {
        PyBuffer_Release(b);
        PyErr_Format(PyExc_ValueError, "_tick: scene: %s", fault);
        return -1;
    }
    return 0;
}

/* Release the first `held` buffers of b; return result (NULL: the error already set). */
static PyObject *released(Py_buffer *b, int held, PyObject *result) {
    for (int i = 0; i < held; i++) PyBuffer_Release(&b[i]);
    return result;
}

/* The optional (scene, nearest) at args[0..1] into b[*held], b[*held + 1]; *held counts the
 * buffers acquired (the caller releases them); 0, or -1 with an error. */
static int scene_args(PyObject *const *args, Py_buffer *b, int *held, int n) {
    if (scene_of(args[0], &b[*held], n)) return -1;
    ++*held;
    if (contiguous(args[1], &b[*held], 1, "d", 2, "nearest")) return -1;
    ++*held;
    return 0;
}

/* args[2..4] as dt [s], moving, orientation; 0, or -1 with an error. */
static int step_flags(PyObject *const *args, double *dt, int *moving, int *orientation) {
    *dt = PyFloat_AsDouble(args[2]);
    *moving = PyObject_IsTrue(args[3]);
    *orientation = PyObject_IsTrue(args[4]);
    return PyErr_Occurred() || *moving < 0 || *orientation < 0 ? -1 : 0;
}

/* The arguments common to run, step and levels: `base` of them, or base + 2 with (scene,
 * nearest); dt, moving, orientation from args[2..4]; the plan and q as b[0], b[1]. n, or -1
 * with an error (usage: the TypeError's text for a wrong count). */
static int step_args(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t base, const char *usage,
                     double *dt, int *moving, int *orientation, Py_buffer *b, Layout *L) {
    if (nargs != base && nargs != base + 2) {
        PyErr_SetString(PyExc_TypeError, usage);
        return -1;
    }
    if (step_flags(args, dt, moving, orientation)) return -1;
    return plan_and_q(args[0], args[1], b, L);
}

/* The tick on acquired buffers (scene, nearest: NULL without collision): DONE, NOT_SETTLED
 * (also for a dt that is not a positive number) or NEAR. */
static int settle(const Py_buffer *b, const Layout *L, int n, double dt, int moving,
                  int orientation, double *out, char *active, const Py_buffer *scene,
                  const Py_buffer *nearest) {
    if (!(dt > 0.0) || !isfinite(dt)) return NOT_SETTLED;
    return tick((const double *)b[0].buf, L, n, (const double *)b[1].buf, dt, moving,
                orientation, out, active, scene ? (const double *)scene->buf : NULL,
                nearest ? (double *)nearest->buf : NULL);
}

static PyObject *tick_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    double dt;
    int moving, orientation;
    Py_buffer b[6];
    Layout L;
    int code, held = 4;
    int n = step_args(args, nargs, 7,
                      "step(plan, q, dt, moving, orientation, out, active[, scene, nearest])", &dt,
                      &moving, &orientation, b, &L);
    if (n < 0) return NULL;
    if (contiguous(args[5], &b[2], 1, "d", 3 * n + 25, "out")) return released(b, 2, NULL);
    if (contiguous(args[6], &b[3], 1, "?", n, "active")) return released(b, 3, NULL);
    if (nargs == 9 && scene_args(args + 7, b, &held, n)) return released(b, held, NULL);
    code = settle(b, &L, n, dt, moving, orientation, (double *)b[2].buf, (char *)b[3].buf,
                  held == 6 ? &b[4] : NULL, held == 6 ? &b[5] : NULL);
    return released(b, held, PyLong_FromLong(code));
}

/* A float64 view of `count` (or 4×4 when square) doubles of base at data; NULL with an error. */
static PyObject *view_of(PyObject *base, double *data, npy_intp count, int square) {
    npy_intp dims[2] = {square ? 4 : count, 4};
    PyObject *v = PyArray_SimpleNewFromData(square ? 2 : 1, dims, NPY_DOUBLE, data);
    if (v == NULL) return NULL;
    Py_INCREF(base);
    if (PyArray_SetBaseObject((PyArrayObject *)v, base) < 0) {
        Py_DECREF(v);
        return NULL;
    }
    return v;
}

/* The tuple of run (see the file's header) over a settled out (3n + 25) and active. */
static PyObject *outputs(PyObject *out, PyObject *active, int n) {
    double *o = (double *)PyArray_DATA((PyArrayObject *)out);
    return Py_BuildValue("(NNNNNNOddd)", view_of(out, o, n, 0), view_of(out, o + n, n, 0),
                         view_of(out, o + 2 * n, 3, 0), view_of(out, o + 2 * n + 3, 3, 0),
                         view_of(out, o + 2 * n + 6, n, 0), view_of(out, o + 3 * n + 6, 16, 1),
                         active, o[3 * n + 22], o[3 * n + 23], o[3 * n + 24]);
}

static PyObject *tick_run(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    double dt;
    int moving, orientation;
    Py_buffer b[4];
    Layout L;
    int held = 2;
    int n = step_args(args, nargs, 5, "run(plan, q, dt, moving, orientation[, scene, nearest])",
                      &dt, &moving, &orientation, b, &L);
    if (n < 0) return NULL;
    if (nargs == 7 && scene_args(args + 5, b, &held, n)) return released(b, held, NULL);
    npy_intp size = 3 * n + 25, joints = n;
    PyObject *out = PyArray_SimpleNew(1, &size, NPY_DOUBLE);
    PyObject *active = PyArray_SimpleNew(1, &joints, NPY_BOOL);
    PyObject *result = NULL;
    if (out != NULL && active != NULL) {
        int code = settle(b, &L, n, dt, moving, orientation,
                          (double *)PyArray_DATA((PyArrayObject *)out),
                          (char *)PyArray_DATA((PyArrayObject *)active),
                          held == 4 ? &b[2] : NULL, held == 4 ? &b[3] : NULL);
        if (code == DONE) {
            result = outputs(out, active, n);
        } else {
            result = Py_None;
            Py_INCREF(result);
        }
    }
    Py_XDECREF(out);
    Py_XDECREF(active);
    return released(b, held, result);
}

/* The seconds of CLOCK_MONOTONIC (time.perf_counter's clock on Linux). */
static double monotonic(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static PyObject *empty_message; /* "" (TickResult.message of a settled tick) */

/* The watch (unreachable.py UnreachableWatch.state: slow_s [s], horizon, after [s], the
 * slow_s before this tick) for a settled tick at ‖η‖ = e_p, ηᵀJ_v q̇ = approach: cleared
 * when converged, else one more slow tick or none (UnreachableWatch.update). */
static int watch_update(double *watch, int converged, double approach, double e_p, double gain,
                        double dt) {
    watch[3] = watch[0];
    if (converged) {
        watch[0] = 0.0;
        return 0;
    }
    int slow = approach * watch[1] <= gain * (e_p * e_p);
    watch[0] = slow ? watch[0] + dt : 0.0;
    return watch[0] >= watch[2];
}

/* The stall recovery's bookkeeping for a tick that runs the stack at error ε (global_ik.py
 * StallRecovery.target while `quiet`; R its watch: best ε, seconds since it, progress,
 * stall_time, tried, ask): R[ASK] = 1 and R untouched where target would start the search,
 * so that the caller calls it. */
static void recovery_update(double *R, int converged, double error, double dt) {
    enum { BEST, SINCE_BEST, PROGRESS, STALL_TIME, TRIED, ASK };
    R[ASK] = 0.0;
    if (converged) return;
    if (error < (1.0 - R[PROGRESS]) * R[BEST]) {
        R[BEST] = error, R[SINCE_BEST] = 0.0;
        return;
    }
    double since = R[SINCE_BEST] + dt;
    if (since < R[STALL_TIME] || R[TRIED] != 0.0) R[SINCE_BEST] = since;
    else R[ASK] = 1.0;
}

/* A new instance of the tuple subclass `type` (TickResult) holding `items` (stolen; NULL
 * entries: an error, then all released): tuple.__new__(type, items) without the tuple. */
static PyObject *new_tuple(PyTypeObject *type, PyObject **items, Py_ssize_t count) {
    PyObject *t = NULL;
    int complete = 1;
    for (Py_ssize_t i = 0; i < count; i++) complete &= items[i] != NULL;
    if (complete) t = type->tp_alloc(type, count);
    for (Py_ssize_t i = 0; i < count; i++) {
        if (t != NULL) PyTuple_SET_ITEM(t, i, items[i]);
        else Py_XDECREF(items[i]);
    }
    return t;
}

/* The TickResult of a settled tick (see tick_result) over out and active (references kept). */
static PyObject *settled_result(PyObject *out, PyObject *active, int n, PyObject *kinds,
                                int aligned, int posture, int converged, int unreachable,
                                double solve_time) {
    double *o = (double *)PyArray_DATA((PyArrayObject *)out);
    PyObject *errors = PyDict_New();
    if (errors == NULL) return NULL;
    PyObject *parts[3] = {view_of(out, o + 2 * n, 3, 0), NULL, NULL};
    PyObject *names[3] = {PyTuple_GET_ITEM(kinds, 1), PyTuple_GET_ITEM(kinds, 2),
                          PyTuple_GET_ITEM(kinds, 3)};
    if (aligned) parts[1] = view_of(out, o + 2 * n + 3, 3, 0);
    if (posture) parts[2] = view_of(out, o + 2 * n + 6, n, 0);
    int failed = 0;
    for (int i = 0; i < 3; i++) {
        if (i > 0 && !(i == 1 ? aligned : posture)) continue;
        failed |= parts[i] == NULL || PyDict_SetItem(errors, names[i], parts[i]) < 0;
        Py_XDECREF(parts[i]);
    }
    if (failed) {
        Py_DECREF(errors);
        return NULL;
    }
    Py_INCREF(active);
    Py_INCREF(empty_message);
    PyObject *items[12] = {
        view_of(out, o, n, 0),
        view_of(out, o + n, n, 0),
        PyFloat_FromDouble(o[3 * n + 22]),
        aligned ? PyFloat_FromDouble(o[3 * n + 23]) : Py_NewRef(Py_None),
        PyBool_FromLong(converged),
        errors,
        active,
        view_of(out, o + 3 * n + 6, 16, 1),
        PyFloat_FromDouble(solve_time * 1e6),
        Py_NewRef(Py_True),
        empty_message,
        PyBool_FromLong(unreachable),
    };
    return new_tuple((PyTypeObject *)PyTuple_GET_ITEM(kinds, 0), items, 12);
}


/* The work array of levels/finish for n joints (offsets in doubles): a header (aligned,
 * posture), run's out (3n + 25), J_v (3 × n), the stacked rows J ((6 + n) × n), v (6 + n),
 * l (n), u (n). */
typedef struct {
    Py_ssize_t out, Jv, J, v, l, u, C, cl, cu, size;
} WorkLayout;

static WorkLayout work_layout_of(Py_ssize_t n) {
    WorkLayout W;
    W.out = 8;
    W.Jv = W.out + 3 * n + 25;
    W.J = W.Jv + 3 * n;
    W.v = W.J + (6 + n) * n;
    W.l = W.v + 6 + n;
    W.u = W.l + n;
    W.C = W.u + n;
    W.cl = W.C + 6 * n;
    W.cu = W.cl + 6;
    W.size = W.cu + 6;
    return W;
}

static Levels levels_in(double *work, const WorkLayout *W) {
    Levels lv = {work + W->J,  work + W->v,  work + W->l,    work + W->u,
                 work + W->Jv, work + W->C,  work + W->cl,   work + W->cu,
                 work[0] != 0.0, work[1] != 0.0, (int)work[2]};
    return lv;
}

/* steps 1-4 into work on levels' buffers (b: plan, q, work[, scene, nearest]; held of them),
 * with work[0..2] = aligned, posture, rows: step's code (NOT_SETTLED for a dt that is not a
 * positive number). */
static int levels_into(const Py_buffer *b, int held, const Layout *L, const WorkLayout *W,
                       int n, double dt, int moving, int orientation, Levels *lv) {
    double *work = (double *)b[2].buf;
    *lv = levels_in(work, W);
    int code = NOT_SETTLED;
    if (dt > 0.0 && isfinite(dt))
        code = front((const double *)b[0].buf, L, n, (const double *)b[1].buf, dt, moving,
                     orientation, work + W->out, lv, held == 5 ? (const double *)b[3].buf : NULL,
                     held == 5 ? (double *)b[4].buf : NULL);
    work[0] = lv->aligned, work[1] = lv->posture, work[2] = lv->rows;
    return code;
}

static PyObject *tick_levels(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    double dt;
    int moving, orientation;
    Py_buffer b[5];
    Layout L;
    int held = 3;
    int n = step_args(args, nargs, 6,
                      "levels(plan, q, dt, moving, orientation, work[, scene, nearest])", &dt,
                      &moving, &orientation, b, &L);
    if (n < 0) return NULL;
    WorkLayout W = work_layout_of(n);
    if (contiguous(args[5], &b[2], 1, "d", W.size, "work")) return released(b, 2, NULL);
    if (nargs == 8 && scene_args(args + 6, b, &held, n)) return released(b, held, NULL);
    Levels lv;
    int code = levels_into(b, held, &L, &W, n, dt, moving, orientation, &lv);
    return released(b, held, PyLong_FromLong(code));
}

/* The tick after the hierarchy for qdot (n, clipped into the box) into o (run's out, 3n + 25)
 * and active: DONE, or NOT_SETTLED (nothing written) when qdot is not finite. */
static int finish_into(const double *plan, const Layout *L, int n, const double *q, double dt,
                       double *work, const WorkLayout *W, const double *qdot, double *o,
                       char *active) {
    double dq[MAX_N];
    Levels lv = levels_in(work, W);
    for (int i = 0; i < n; i++) {
        if (!isfinite(qdot[i])) return NOT_SETTLED;
        dq[i] = fmin(fmax(qdot[i], lv.l[i]), lv.u[i]); /* the backend's round-off (optimal) */
    }
    memcpy(o + 2 * n, work + W->out + 2 * n, (size_t)(n + 25) * sizeof(double));
    back(plan, L, n, q, dt, dq, &lv, o, active);
    return DONE;
}

/* finish_into with run's tuple (new arrays), or None when qdot is not finite. */
static PyObject *finished(const double *plan, const Layout *L, int n, const double *q,
                          double dt, double *work, const WorkLayout *W, const double *qdot) {
    npy_intp size = 3 * n + 25, joints = n;
    PyObject *out = PyArray_SimpleNew(1, &size, NPY_DOUBLE);
    PyObject *active = PyArray_SimpleNew(1, &joints, NPY_BOOL);
    PyObject *result = NULL;
    if (out != NULL && active != NULL) {
        if (finish_into(plan, L, n, q, dt, work, W, qdot,
                        (double *)PyArray_DATA((PyArrayObject *)out),
                        (char *)PyArray_DATA((PyArrayObject *)active)) == DONE)
            result = outputs(out, active, n);
        else
            result = Py_NewRef(Py_None);
    }
    Py_XDECREF(out);
    Py_XDECREF(active);
    return result;
}

static PyObject *tick_finish(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "finish(plan, q, dt, work, qdot)");
        return NULL;
    }
    double dt = PyFloat_AsDouble(args[2]);
    if (dt == -1.0 && PyErr_Occurred()) return NULL;
    Py_buffer b[4];
    Layout L;
    int n = plan_and_q(args[0], args[1], b, &L);
    if (n < 0) return NULL;
    WorkLayout W = work_layout_of(n);
    if (contiguous(args[3], &b[2], 0, "d", W.size, "work")) return released(b, 2, NULL);
    if (contiguous(args[4], &b[3], 0, "d", n, "qdot")) return released(b, 3, NULL);
    return released(b, 4,
                    finished((const double *)b[0].buf, &L, n, (const double *)b[1].buf, dt,
                             (double *)b[2].buf, &W, (const double *)b[3].buf));
}

/* levels, the levels solved by a C solver (`solve`, a SOLVE_LEVELS capsule's function:
 * solvers/_daqp_api.h) on models[aligned], then finish into o and active: DONE, NOT_SETTLED
 * (levels did not settle, the solver failed, or a non-finite q̇), NEAR, or
 * SOLVE_LEVELS_ERROR with an exception set. b: plan, q, work[, scene, nearest]. */
static int solved_into(const Py_buffer *b, int held, const Layout *L, const WorkLayout *W,
                       int n, double dt, int moving, int orientation, SolveLevels solve,
                       PyObject *models, double *o, char *active) {
    Levels lv;
    int code = levels_into(b, held, L, W, n, dt, moving, orientation, &lv);
    if (code != DONE) return code;
    double qdot[MAX_N];
    int flag = solve(PyTuple_GET_ITEM(models, lv.aligned ? 1 : 0), lv.rows, qdot);
    if (flag == SOLVE_LEVELS_ERROR) return flag;
    if (flag < 0) return NOT_SETTLED;
    return finish_into((const double *)b[0].buf, L, n, (const double *)b[1].buf, dt,
                       (double *)b[2].buf, W, qdot, o, active);
}

/* The solver arguments of solved and result (work, solve, models) checked: the capsule's
 * function, or NULL with an error. */
static SolveLevels solver_of(PyObject *solve, PyObject *models) {
    SolveLevels f = (SolveLevels)PyCapsule_GetPointer(solve, SOLVE_LEVELS_NAME);
    if (f == NULL) return NULL;
    if (!PyTuple_Check(models) || PyTuple_GET_SIZE(models) != 2) {
        PyErr_SetString(PyExc_TypeError, "_tick: models is a tuple (plain, aligned)");
        return NULL;
    }
    return f;
}

/* levels, a C solver (see solved_into), finish: run's tuple, or None where not settled. */
static PyObject *tick_solved(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    double dt;
    int moving, orientation;
    Py_buffer b[5];
    Layout L;
    int held = 3;
    int n = step_args(
        args, nargs, 8,
        "solved(plan, q, dt, moving, orientation, work, solve, models[, scene, nearest])", &dt,
        &moving, &orientation, b, &L);
    if (n < 0) return NULL;
    WorkLayout W = work_layout_of(n);
    if (contiguous(args[5], &b[2], 1, "d", W.size, "work")) return released(b, 2, NULL);
    SolveLevels solve = solver_of(args[6], args[7]);
    if (solve == NULL) return released(b, 3, NULL);
    if (nargs == 10 && scene_args(args + 8, b, &held, n)) return released(b, held, NULL);
    npy_intp size = 3 * n + 25, joints = n;
    PyObject *out = PyArray_SimpleNew(1, &size, NPY_DOUBLE);
    PyObject *active = PyArray_SimpleNew(1, &joints, NPY_BOOL);
    PyObject *result = NULL;
    if (out != NULL && active != NULL) {
        int code = solved_into(b, held, &L, &W, n, dt, moving, orientation, solve, args[7],
                               (double *)PyArray_DATA((PyArrayObject *)out),
                               (char *)PyArray_DATA((PyArrayObject *)active));
        if (code == DONE)
            result = outputs(out, active, n);
        else if (code != SOLVE_LEVELS_ERROR)
            result = Py_NewRef(Py_None);
    }
    Py_XDECREF(out);
    Py_XDECREF(active);
    return released(b, held, result);
}

static PyObject *tick_result(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    double dt;
    int moving, orientation;
    Py_buffer b[7]; /* plan, q, watch, recovery, previous, work, plan (writable) */
    Layout L;
    if (nargs < 9 || nargs > 12) {
        PyErr_SetString(PyExc_TypeError, "result(plan, q, dt, moving, orientation, kinds, "
                                         "watch, position_tolerance, orientation_tolerance"
                                         "[, recovery[, previous[, solver]]])");
        return NULL;
    }
    if (!exact_vector(args[1], -1)) Py_RETURN_NONE; /* the caller checks (or copies) such a q */
    int n = step_args(args, 5, 5, "", &dt, &moving, &orientation, b, &L);
    if (n < 0) return NULL;
    if (!exact_vector(args[1], n)) return released(b, 2, Py_NewRef(Py_None));
    PyObject *kinds = args[5], *seen = NULL;
    if (PyTuple_CheckExact(kinds) && PyTuple_GET_SIZE(kinds) == 5) seen = PyTuple_GET_ITEM(kinds, 4);
    if (seen == NULL || !PyType_Check(PyTuple_GET_ITEM(kinds, 0)) ||
        !PyType_IsSubtype((PyTypeObject *)PyTuple_GET_ITEM(kinds, 0), &PyTuple_Type) ||
        !PyArray_CheckExact(seen) || PyArray_TYPE((PyArrayObject *)seen) != NPY_DOUBLE ||
        !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)seen) ||
        !PyArray_ISWRITEABLE((PyArrayObject *)seen) || PyArray_SIZE((PyArrayObject *)seen) != n) {
        PyErr_SetString(PyExc_TypeError,
                        "_tick: kinds: expected (a tuple subclass, distance, alignment, posture "
                        "names, a writable float64 array of n)");
        return released(b, 2, NULL);
    }
    if (contiguous(args[6], &b[2], 1, "d", 4, "watch")) return released(b, 2, NULL);
    double tolerance_p = PyFloat_AsDouble(args[7]), tolerance_o = PyFloat_AsDouble(args[8]);
    if (PyErr_Occurred()) return released(b, 3, NULL);
    /* b[3..5]: recovery, previous, work, each empty where not given (released as a no-op) */
    const int held = 6;
    memset(b + 3, 0, 4 * sizeof(Py_buffer));
    if (nargs >= 10 && args[9] != Py_None &&
        contiguous(args[9], &b[3], 1, "d", 6, "recovery"))
        return released(b, held, NULL);
    int recovery = b[3].buf != NULL, accelerated = nargs >= 11 && args[10] != Py_None;
    if (accelerated) { /* the acceleration limit's previous q̇ into the plan (FusedTick.step) */
        if (contiguous(args[10], &b[4], 1, "d", n, "previous") ||
            contiguous(args[0], &b[6], 1, "d", L.size, "plan"))
            return released(b, held, NULL);
        memcpy((double *)b[6].buf + L.previous, b[4].buf, (size_t)n * sizeof(double));
        PyBuffer_Release(&b[6]);
    }
    SolveLevels solve = NULL;
    PyObject *models = NULL;
    WorkLayout W = work_layout_of(n);
    if (nargs == 12 && args[11] != Py_None) { /* (work, solve, models): the levels' solver */
        PyObject *solver = args[11];
        if (!PyTuple_Check(solver) || PyTuple_GET_SIZE(solver) != 3) {
            PyErr_SetString(PyExc_TypeError, "_tick: solver is (work, solve, models)");
            return released(b, held, NULL);
        }
        models = PyTuple_GET_ITEM(solver, 2);
        if (contiguous(PyTuple_GET_ITEM(solver, 0), &b[5], 1, "d", W.size, "work") ||
            (solve = solver_of(PyTuple_GET_ITEM(solver, 1), models)) == NULL)
            return released(b, held, NULL);
    }
    const double *plan = (const double *)b[0].buf;
    npy_intp size = 3 * n + 25, joints = n;
    PyObject *out = PyArray_SimpleNew(1, &size, NPY_DOUBLE);
    PyObject *active = PyArray_SimpleNew(1, &joints, NPY_BOOL);
    PyObject *result = NULL;
    if (out != NULL && active != NULL) {
        double *o = (double *)PyArray_DATA((PyArrayObject *)out), start = monotonic();
        char *flags = (char *)PyArray_DATA((PyArrayObject *)active);
        int code;
        if (solve != NULL) {
            Py_buffer levels[3] = {b[0], b[1], b[5]};
            code = solved_into(levels, 3, &L, &W, n, dt, moving, orientation, solve, models, o,
                               flags);
        } else {
            code = settle(b, &L, n, dt, moving, orientation, o, flags, NULL, NULL);
        }
        double solve_time = monotonic() - start;
        if (code == DONE) {
            memcpy(PyArray_DATA((PyArrayObject *)seen), b[1].buf, (size_t)n * sizeof(double));
            if (accelerated) /* AccelerationLimit.remember: the box's next centre */
                memcpy(b[4].buf, o, (size_t)n * sizeof(double));
            int aligned = orientation && plan[PLAN_HAS_ALIGNMENT] != 0.0;
            double e_p = o[3 * n + 22];
            int converged = e_p < tolerance_p && (!aligned || o[3 * n + 23] < tolerance_o);
            int unreachable = watch_update((double *)b[2].buf, converged, o[3 * n + 24], e_p,
                                           plan[PLAN_D_GAIN], dt);
            if (recovery)
                recovery_update((double *)b[3].buf, converged,
                                e_p + 0.1 * (aligned ? o[3 * n + 23] : 0.0), dt);
            result = settled_result(out, active, n, kinds, aligned,
                                    plan[PLAN_HAS_POSTURE] != 0.0, converged, unreachable,
                                    solve_time);
        } else if (code != SOLVE_LEVELS_ERROR) {
            result = Py_NewRef(Py_None);
        }
    }
    Py_XDECREF(out);
    Py_XDECREF(active);
    return released(b, held, result);
}

/* A joint count argument (1..MAX_N); -1 with an error. */
static Py_ssize_t joints_arg(PyObject *arg) {
    Py_ssize_t n = PyLong_AsSsize_t(arg);
    if (n == -1 && PyErr_Occurred()) return -1;
    if (n < 1 || n > MAX_N) {
        PyErr_Format(PyExc_ValueError, "_tick: 1 to %d joints, got %zd", MAX_N, n);
        return -1;
    }
    return n;
}

static PyObject *tick_work_layout(PyObject *self, PyObject *arg) {
    (void)self;
    Py_ssize_t n = joints_arg(arg);
    if (n < 0) return NULL;
    WorkLayout W = work_layout_of(n);
    return Py_BuildValue("{sn,sn,sn,sn,sn,sn,sn,sn,sn,sn}", "out", W.out, "Jv", W.Jv, "J", W.J,
                         "v", W.v, "lower", W.l, "upper", W.u, "C", W.C, "c_lower", W.cl,
                         "c_upper", W.cu, "size", W.size);
}

static PyObject *tick_distances(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "distances(plan, scene, q, out)");
        return NULL;
    }
    static double poses[12 * (MAX_N + 1)], jacobian[6 * MAX_N];
    Py_buffer b[4];
    Layout L;
    int n = plan_and_q(args[0], args[2], b, &L);
    if (n < 0) return NULL;
    if (scene_of(args[1], &b[2], n)) return released(b, 2, NULL);
    const double *scene = (const double *)b[2].buf;
    if (contiguous(args[3], &b[3], 1, "d", (Py_ssize_t)scene[SCENE_PAIRS], "out"))
        return released(b, 3, NULL);
    Pose F;
    chain_forward((const double *)b[0].buf, &L, n, (const double *)b[1].buf, &F, jacobian,
                  (int)scene[SCENE_BODIES], poses);
    double best;
    Py_ssize_t k = scene_nearest(scene, poses, (double *)b[3].buf, &best);
    return released(b, 4, PyLong_FromSsize_t(k));
}

static PyObject *tick_kinematics(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "kinematics(plan, q, pose, jacobian)");
        return NULL;
    }
    Py_buffer b[4];
    Layout L;
    int n = plan_and_q(args[0], args[1], b, &L);
    if (n < 0) return NULL;
    if (contiguous(args[2], &b[2], 1, "d", 16, "pose")) return released(b, 2, NULL);
    if (contiguous(args[3], &b[3], 1, "d", 6 * n, "jacobian")) return released(b, 3, NULL);
    Pose F;
    chain_forward((const double *)b[0].buf, &L, n, (const double *)b[1].buf, &F, (double *)b[3].buf,
                  0, NULL);
    double *pose = (double *)b[2].buf;
    write_pose(&F, pose);
    Py_INCREF(Py_None);
    return released(b, 4, Py_None);
}

static PyObject *tick_log3(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "log3(R, out): R (9,) row-major, out (3,)");
        return NULL;
    }
    Py_buffer b[2];
    if (contiguous(args[0], &b[0], 0, "d", 9, "R")) return NULL;
    if (contiguous(args[1], &b[1], 1, "d", 3, "out")) {
        PyBuffer_Release(&b[0]);
        return NULL;
    }
    log3((const double *)b[0].buf, (double *)b[1].buf);
    PyBuffer_Release(&b[0]);
    PyBuffer_Release(&b[1]);
    Py_RETURN_NONE;
}

static PyObject *tick_layout(PyObject *self, PyObject *arg) {
    (void)self;
    Py_ssize_t n = joints_arg(arg);
    if (n < 0) return NULL;
    Layout L = layout_of(n);
    return Py_BuildValue("{sn,sn,sn,sn,sn,sn,sn,sn,sn,sn,sn,sn,sn,sn,sn,sn,sn,sn,sn}", "goal_p",
                         L.goal_p, "goal_r", L.goal_r, "ff_lin", L.ff_lin, "ff_ang", L.ff_ang,
                         "rest", L.rest, "q_min", L.q_min, "q_max", L.q_max, "near_min",
                         L.near_min, "near_max", L.near_max, "lim_min", L.lim_min, "lim_max",
                         L.lim_max, "v_max", L.v_max, "a_max", L.a_max, "previous",
                         L.previous, "kind", L.kind, "axis", L.axis,
                         "placement", L.placement, "frame", L.frame, "size", L.size);
}

static PyMethodDef methods[] = {
    {"run", (PyCFunction)(void (*)(void))tick_run, METH_FASTCALL,
     "run(plan, q, dt, moving, orientation[, scene, nearest]) -> None | (qdot, q_next, eta, "
     "rho, posture error, pose, active, |eta|, |rho|, eta.J.qdot): step with its own arrays"},
    {"result", (PyCFunction)(void (*)(void))tick_result, METH_FASTCALL,
     "result(plan, q, dt, moving, orientation, kinds, watch, position_tolerance, "
     "orientation_tolerance[, recovery]) -> None | TickResult: run, then the Controller's converged and "
     "unreachable tests, as the TickResult of kinds[0]"},
    {"step", (PyCFunction)(void (*)(void))tick_step, METH_FASTCALL,
     "step(plan, q, dt, moving, orientation, out, active) -> int: one tick (see _tick.c)"},
    {"levels", (PyCFunction)(void (*)(void))tick_levels, METH_FASTCALL,
     "levels(plan, q, dt, moving, orientation, work[, scene, nearest]) -> int: the tick up to "
     "the hierarchy into work (0 done, 1 not settled, 2 a near pair)"},
    {"finish", (PyCFunction)(void (*)(void))tick_finish, METH_FASTCALL,
     "finish(plan, q, dt, work, qdot) -> None | run's tuple: the tick after the hierarchy for "
     "qdot clipped into the box (None: qdot not finite)"},
    {"solved", (PyCFunction)(void (*)(void))tick_solved, METH_FASTCALL,
     "solved(plan, q, dt, moving, orientation, work, solve, models[, scene, nearest]) -> "
     "run's tuple or None: levels, a C solver's q̇ (a capsule), finish"},
    {"work_layout", (PyCFunction)tick_work_layout, METH_O,
     "work_layout(n) -> dict: the work array's offsets for n joints, and its size"},
    {"distances", (PyCFunction)(void (*)(void))tick_distances, METH_FASTCALL,
     "distances(plan, scene, q, out) -> int: every scene pair's signed distance [m] into out, "
     "the closest pair's index (-1: no pairs)"},
    {"kinematics", (PyCFunction)(void (*)(void))tick_kinematics, METH_FASTCALL,
     "kinematics(plan, q, pose, jacobian) -> None: the frame's 4x4 world pose and its 6xn "
     "LOCAL_WORLD_ALIGNED Jacobian (row-major)"},
    {"log3", (PyCFunction)(void (*)(void))tick_log3, METH_FASTCALL,
     "log3(R, out) -> None: the rotation vector of R (9 floats, row-major) into out (3,)"},
    {"layout", (PyCFunction)tick_layout, METH_O,
     "layout(n) -> dict: the plan's array offsets for n joints (the header is 32 floats)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_tick",
    "One whole Controller tick in C for the robot file's stack (see the file's header).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__tick(void) {
    import_array();
    empty_message = PyUnicode_FromString("");
    if (empty_message == NULL) return NULL;
    return PyModule_Create(&module);
}
