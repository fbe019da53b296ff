/* fmu_core.h - the model-agnostic part of every plant FMU, shared by the FMI 2.0 and 3.0 glue.
 *
 * Included after the generated model_gen.c, which defines the sizes (NX states, NU inputs,
 * NP parameters, NZ algebraic variables), the value-reference table VARS[NVR], the default
 * values and the CasADi-generated functions behind mdl_calc / mdl_start / mdl_ode / mdl_alg.
 *
 * doStep integrates x' = f(t, x, u, p) with the inputs held (zero-order hold) by an embedded
 * Dormand-Prince 5(4) pair with error control (Hairer, Norsett & Wanner, "Solving ODEs I",
 * sec. II.4-5): a step is accepted when the RMS of (x5 - x4)_i / (atol + rtol max(|x_i|, |x5_i|))
 * is <= 1; rtol, atol and the bound on steps per doStep are FMU parameters.
 * No mutable globals: any number of instances can live in one process.
 */
#ifndef DMPC_FMU_CORE_H
#define DMPC_FMU_CORE_H

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

/* Status values: identical numbering in FMI 2.0 and FMI 3.0. */
typedef enum { CORE_OK = 0, CORE_WARNING = 1, CORE_DISCARD = 2, CORE_ERROR = 3, CORE_FATAL = 4 } CoreStatus;

typedef enum {
    MODE_INSTANTIATED, /* parameters and inputs may be set */
    MODE_INIT,         /* initialization mode: parameters still settable, outputs readable */
    MODE_STEP,         /* step mode: only inputs settable, doStep allowed */
    MODE_TERMINATED,
    MODE_FAILED        /* a doStep failed: only getters and reset/free remain */
} Mode;

typedef void (*CoreLogger)(void *owner, int status, const char *category, const char *message);

typedef struct {
    Mode mode;
    double t;                              /* time of the current communication point */
    double x[ARR(NX)], u[ARR(NU)], p[ARR(NP)], z[ARR(NZ)];
    int z_valid;                           /* z matches (t, x, u, p) */
    int init_dirty;                        /* a parameter changed since p and x(0) were computed */
    double rtol, atol;
    int max_steps;
    double h;                              /* step size to try next (0: estimate one) */
    long n_steps, n_rejected;              /* accepted / rejected steps since instantiation */
    CoreLogger log;
    void *owner;
    int debug;                             /* log debug messages */
} Core;

static void core_log(Core *c, CoreStatus status, const char *category, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

#include <stdarg.h>
static void core_log(Core *c, CoreStatus status, const char *category, const char *fmt, ...) {
    char msg[512];
    va_list ap;
    if (!c->log || (status == CORE_OK && !c->debug)) return;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    c->log(c->owner, (int)status, category, msg);
}

static void core_defaults(Core *c) {
    int i;
    for (i = 0; i < NP; ++i) c->p[i] = P_DEFAULT[i];
    for (i = 0; i < NU; ++i) c->u[i] = U_DEFAULT[i];
    for (i = 0; i < NX; ++i) c->x[i] = 0.0;
    for (i = 0; i < NZ; ++i) c->z[i] = 0.0;
    c->t = 0.0;
    c->rtol = RTOL_DEFAULT;
    c->atol = ATOL_DEFAULT;
    c->max_steps = MAX_STEPS_DEFAULT;
    c->h = 0.0;
    c->n_steps = c->n_rejected = 0;
    c->z_valid = 0;
    c->init_dirty = 1;
    c->mode = MODE_INSTANTIATED;
}

/* Calculated parameters and initial states from the independent parameters. */
static CoreStatus core_refresh_init(Core *c) {
    double full[ARR(NP)];
    int i;
    if (!c->init_dirty) return CORE_OK;
    if (mdl_calc(c->p, full) || mdl_start(full, c->x)) {
        core_log(c, CORE_ERROR, "logStatusError", "evaluating parameters or initial states failed");
        return CORE_ERROR;
    }
    for (i = 0; i < NP; ++i) c->p[i] = full[i];
    for (i = 0; i < NX; ++i) {
        if (!isfinite(c->x[i])) {
            core_log(c, CORE_ERROR, "logStatusError", "initial value of state %d is not finite", i);
            return CORE_ERROR;
        }
    }
    c->init_dirty = 0;
    c->z_valid = 0;
    return CORE_OK;
}

/* ---- variable access ---------------------------------------------------------------------- */

static CoreStatus core_bad_vr(Core *c, unsigned vr, const char *what) {
    core_log(c, CORE_ERROR, "logStatusError", "%s: no variable with value reference %u", what, vr);
    return CORE_ERROR;
}

static CoreStatus core_get_real(Core *c, unsigned vr, double *value) {
    const VarInfo *v;
    if (vr >= NVR) return core_bad_vr(c, vr, "get");
    v = &VARS[vr];
    if ((c->mode == MODE_INSTANTIATED || c->mode == MODE_INIT) && v->kind != K_INPUT &&
        !(v->kind == K_PARAM && !P_IS_CALC[v->index]) && v->kind != K_RTOL && v->kind != K_ATOL) {
        if (c->mode == MODE_INSTANTIATED) {
            core_log(c, CORE_ERROR, "logStatusError", "%s can only be read after enterInitializationMode", v->name);
            return CORE_ERROR;
        }
        if (core_refresh_init(c) != CORE_OK) return CORE_ERROR;
    }
    switch (v->kind) {
    case K_TIME: *value = c->t; return CORE_OK;
    case K_STATE: *value = c->x[v->index]; return CORE_OK;
    case K_INPUT: *value = c->u[v->index]; return CORE_OK;
    case K_PARAM: *value = c->p[v->index]; return CORE_OK;
    case K_RTOL: *value = c->rtol; return CORE_OK;
    case K_ATOL: *value = c->atol; return CORE_OK;
    case K_ALG:
        if (!c->z_valid) {
            if (mdl_alg(c->t, c->x, c->u, c->p, c->z)) return CORE_ERROR;
            c->z_valid = 1;
        }
        *value = c->z[v->index];
        return CORE_OK;
    default:
        core_log(c, CORE_ERROR, "logStatusError", "%s is not a Real/Float64 variable", v->name);
        return CORE_ERROR;
    }
}

static int core_before_step(const Core *c) { return c->mode == MODE_INSTANTIATED || c->mode == MODE_INIT; }

static CoreStatus core_set_real(Core *c, unsigned vr, double value) {
    const VarInfo *v;
    if (vr >= NVR) return core_bad_vr(c, vr, "set");
    v = &VARS[vr];
    switch (v->kind) {
    case K_INPUT:
        if (c->mode == MODE_TERMINATED || c->mode == MODE_FAILED) break;
        if (!isfinite(value)) {
            core_log(c, CORE_ERROR, "logStatusError", "input %s: value %g is not finite", v->name, value);
            return CORE_ERROR;
        }
        c->u[v->index] = value;
        c->z_valid = 0;
        return CORE_OK;
    case K_PARAM:
        if (P_IS_CALC[v->index]) break;
        if (!core_before_step(c)) {
            core_log(c, CORE_ERROR, "logStatusError",
                     "parameter %s has variability fixed: set it before exitInitializationMode", v->name);
            return CORE_ERROR;
        }
        c->p[v->index] = value;
        c->init_dirty = 1;
        return CORE_OK;
    case K_RTOL:
    case K_ATOL:
        if (!core_before_step(c)) {
            core_log(c, CORE_ERROR, "logStatusError", "%s can only be set before exitInitializationMode", v->name);
            return CORE_ERROR;
        }
        if (!(value > 0.0) || !(value < 1.0)) {
            core_log(c, CORE_ERROR, "logStatusError", "%s must lie in (0, 1), got %g", v->name, value);
            return CORE_ERROR;
        }
        if (v->kind == K_RTOL) c->rtol = value; else c->atol = value;
        return CORE_OK;
    default:
        break;
    }
    core_log(c, CORE_ERROR, "logStatusError", "%s cannot be set in this state", v->name);
    return CORE_ERROR;
}

static CoreStatus core_get_int(Core *c, unsigned vr, int *value) {
    if (vr >= NVR) return core_bad_vr(c, vr, "get");
    switch (VARS[vr].kind) {
    case K_MAXSTEPS: *value = c->max_steps; return CORE_OK;
    case K_NSTEPS: *value = (int)(c->n_steps > 2147483647L ? 2147483647L : c->n_steps); return CORE_OK;
    case K_NREJECTED: *value = (int)(c->n_rejected > 2147483647L ? 2147483647L : c->n_rejected); return CORE_OK;
    default:
        core_log(c, CORE_ERROR, "logStatusError", "%s is not an Integer variable", VARS[vr].name);
        return CORE_ERROR;
    }
}

static CoreStatus core_set_int(Core *c, unsigned vr, int value) {
    if (vr >= NVR) return core_bad_vr(c, vr, "set");
    if (VARS[vr].kind != K_MAXSTEPS || !core_before_step(c)) {
        core_log(c, CORE_ERROR, "logStatusError", "%s cannot be set as an Integer in this state", VARS[vr].name);
        return CORE_ERROR;
    }
    if (value < 1) {
        core_log(c, CORE_ERROR, "logStatusError", "%s must be >= 1, got %d", VARS[vr].name, value);
        return CORE_ERROR;
    }
    c->max_steps = value;
    return CORE_OK;
}

/* ---- modes -------------------------------------------------------------------------------- */

static CoreStatus core_enter_init(Core *c, double start_time) {
    if (c->mode != MODE_INSTANTIATED) {
        core_log(c, CORE_ERROR, "logStatusError", "enterInitializationMode called twice or too late");
        return CORE_ERROR;
    }
    c->t = start_time;
    c->mode = MODE_INIT;
    return CORE_OK;
}

static CoreStatus core_exit_init(Core *c) {
    if (c->mode != MODE_INIT) {
        core_log(c, CORE_ERROR, "logStatusError", "exitInitializationMode outside initialization mode");
        return CORE_ERROR;
    }
    if (core_refresh_init(c) != CORE_OK) return CORE_ERROR;
    c->mode = MODE_STEP;
    return CORE_OK;
}

/* ---- Dormand-Prince 5(4) ------------------------------------------------------------------ */

static int core_rhs(Core *c, double t, const double *x, double *dx) {
    int i;
    if (mdl_ode(t, x, c->u, c->p, dx)) return 1;
    for (i = 0; i < NX; ++i)
        if (!isfinite(dx[i])) return 1;
    return 0;
}

static double core_norm(const Core *c, const double *v, const double *x) {
    double s = 0.0;
    int i;
    for (i = 0; i < NX; ++i) {
        double sc = c->atol + c->rtol * fabs(x[i]);
        s += (v[i] / sc) * (v[i] / sc);
    }
    return NX > 0 ? sqrt(s / NX) : 0.0;
}

/* Starting step size (Hairer, Norsett & Wanner, sec. II.4, "Starting Step Size"). */
static double core_initial_step(Core *c, double t, const double *x, const double *f0, double span) {
    double x1[ARR(NX)], f1[ARR(NX)], df[ARR(NX)];
    double d0 = core_norm(c, x, x), d1 = core_norm(c, f0, x), d2, h0, h1;
    int i;
    h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    if (h0 > span) h0 = span;
    for (i = 0; i < NX; ++i) x1[i] = x[i] + h0 * f0[i];
    if (core_rhs(c, t + h0, x1, f1)) return h0 * 1e-3;
    for (i = 0; i < NX; ++i) df[i] = f1[i] - f0[i];
    d2 = core_norm(c, df, x) / h0;
    h1 = (d1 > d2 ? d1 : d2) <= 1e-15 ? (h0 * 1e-3 > 1e-6 ? h0 * 1e-3 : 1e-6)
                                       : pow(0.01 / (d1 > d2 ? d1 : d2), 1.0 / 5.0);
    return 100.0 * h0 < h1 ? 100.0 * h0 : h1;
}

/* Integrate from c->t = t0 to t1 with the inputs held; on failure c->t/c->x stay at the last
 * accepted point and an error is logged. */
static CoreStatus core_integrate(Core *c, double t0, double t1) {
    /* Butcher tableau of Dormand & Prince (1980); E = b5 - b4 of the embedded pair */
    static const double a21 = 1.0 / 5.0;
    static const double a31 = 3.0 / 40.0, a32 = 9.0 / 40.0;
    static const double a41 = 44.0 / 45.0, a42 = -56.0 / 15.0, a43 = 32.0 / 9.0;
    static const double a51 = 19372.0 / 6561.0, a52 = -25360.0 / 2187.0, a53 = 64448.0 / 6561.0,
                        a54 = -212.0 / 729.0;
    static const double a61 = 9017.0 / 3168.0, a62 = -355.0 / 33.0, a63 = 46732.0 / 5247.0,
                        a64 = 49.0 / 176.0, a65 = -5103.0 / 18656.0;
    static const double b1 = 35.0 / 384.0, b3 = 500.0 / 1113.0, b4 = 125.0 / 192.0,
                        b5 = -2187.0 / 6784.0, b6 = 11.0 / 84.0;
    static const double e1 = 71.0 / 57600.0, e3 = -71.0 / 16695.0, e4 = 71.0 / 1920.0,
                        e5 = -17253.0 / 339200.0, e6 = 22.0 / 525.0, e7 = -1.0 / 40.0;
    static const double c2 = 1.0 / 5.0, c3 = 3.0 / 10.0, c4 = 4.0 / 5.0, c5 = 8.0 / 9.0;
    double k1[ARR(NX)], k2[ARR(NX)], k3[ARR(NX)], k4[ARR(NX)], k5[ARR(NX)], k6[ARR(NX)], k7[ARR(NX)];
    double xs[ARR(NX)], x5[ARR(NX)], er[ARR(NX)], sc;
    double t = t0, span = t1 - t0, h, err, fac;
    int i, attempts = 0, rejected = 0;

    if (NX == 0 || span <= 0.0) { c->t = t1; return CORE_OK; }
    if (core_rhs(c, t, c->x, k1)) {
        core_log(c, CORE_ERROR, "logStatusError", "derivatives are not finite at t=%.17g", t);
        return CORE_ERROR;
    }
    h = c->h > 0.0 ? c->h : core_initial_step(c, t, c->x, k1, span);
    while (t < t1) {
        double h_try = h;
        int last = 0;
        if (t + h >= t1 - 1e-12 * span) { h = t1 - t; last = 1; } /* land exactly on t1 */
        if (++attempts > c->max_steps) {
            core_log(c, CORE_ERROR, "logStatusError",
                     "more than solver.max_steps=%d steps needed in [%.17g, %.17g] (stuck at t=%.17g, h=%g)",
                     c->max_steps, t0, t1, t, h);
            return CORE_ERROR;
        }
        if (h <= 16.0 * DBL_EPSILON * (fabs(t) > 1.0 ? fabs(t) : 1.0)) {
            core_log(c, CORE_ERROR, "logStatusError", "step size underflow (h=%g) at t=%.17g", h, t);
            return CORE_ERROR;
        }
        for (i = 0; i < NX; ++i) xs[i] = c->x[i] + h * a21 * k1[i];
        if (core_rhs(c, t + c2 * h, xs, k2)) goto reject_nonfinite;
        for (i = 0; i < NX; ++i) xs[i] = c->x[i] + h * (a31 * k1[i] + a32 * k2[i]);
        if (core_rhs(c, t + c3 * h, xs, k3)) goto reject_nonfinite;
        for (i = 0; i < NX; ++i) xs[i] = c->x[i] + h * (a41 * k1[i] + a42 * k2[i] + a43 * k3[i]);
        if (core_rhs(c, t + c4 * h, xs, k4)) goto reject_nonfinite;
        for (i = 0; i < NX; ++i)
            xs[i] = c->x[i] + h * (a51 * k1[i] + a52 * k2[i] + a53 * k3[i] + a54 * k4[i]);
        if (core_rhs(c, t + c5 * h, xs, k5)) goto reject_nonfinite;
        for (i = 0; i < NX; ++i)
            xs[i] = c->x[i] + h * (a61 * k1[i] + a62 * k2[i] + a63 * k3[i] + a64 * k4[i] + a65 * k5[i]);
        if (core_rhs(c, t + h, xs, k6)) goto reject_nonfinite;
        for (i = 0; i < NX; ++i)
            x5[i] = c->x[i] + h * (b1 * k1[i] + b3 * k3[i] + b4 * k4[i] + b5 * k5[i] + b6 * k6[i]);
        if (core_rhs(c, t + h, x5, k7)) goto reject_nonfinite;
        err = 0.0;
        for (i = 0; i < NX; ++i) {
            er[i] = h * (e1 * k1[i] + e3 * k3[i] + e4 * k4[i] + e5 * k5[i] + e6 * k6[i] + e7 * k7[i]);
            sc = c->atol + c->rtol * (fabs(c->x[i]) > fabs(x5[i]) ? fabs(c->x[i]) : fabs(x5[i]));
            err += (er[i] / sc) * (er[i] / sc);
        }
        err = sqrt(err / NX);
        if (!isfinite(err)) goto reject_nonfinite;
        fac = err == 0.0 ? 5.0 : 0.9 * pow(err, -0.2);
        if (err <= 1.0) { /* accept; first-same-as-last: k7 is f at the new point */
            for (i = 0; i < NX; ++i) { c->x[i] = x5[i]; k1[i] = k7[i]; }
            t = last ? t1 : t + h;
            c->t = t;
            c->n_steps++;
            if (fac > 5.0) fac = 5.0;
            if (rejected && fac > 1.0) fac = 1.0;
            rejected = 0;
            /* a step shortened to land on t1 says little about the next one: keep the wider */
            h = (last ? (h_try > h ? h_try : h) : h) * (fac > 0.2 ? fac : 0.2);
            c->h = h;
        } else {
            c->n_rejected++;
            rejected = 1;
            h *= fac > 0.2 ? fac : 0.2;
        }
        continue;
    reject_nonfinite: /* a stage left the domain of f: retry with a quarter of the step */
        c->n_rejected++;
        rejected = 1;
        h *= 0.25;
    }
    c->t = t1;
    c->z_valid = 0;
    return CORE_OK;
}

static CoreStatus core_do_step(Core *c, double t_cur, double step) {
    double tol;
    CoreStatus st;
    if (c->mode != MODE_STEP) {
        core_log(c, CORE_ERROR, "logStatusError", "doStep outside step mode");
        return CORE_ERROR;
    }
    if (!(step >= 0.0) || !isfinite(t_cur)) {
        core_log(c, CORE_ERROR, "logStatusError", "doStep(%g, %g): invalid arguments", t_cur, step);
        return CORE_ERROR;
    }
    /* the master computes the communication points as k*dt; accept a rounding difference */
    tol = 1e-9 * (fabs(c->t) > 1.0 ? fabs(c->t) : 1.0);
    if (fabs(t_cur - c->t) > tol) {
        core_log(c, CORE_ERROR, "logStatusError",
                 "doStep at t=%.17g but the FMU is at t=%.17g", t_cur, c->t);
        return CORE_ERROR;
    }
    c->t = t_cur;
    st = core_integrate(c, t_cur, t_cur + step);
    if (st != CORE_OK) c->mode = MODE_FAILED;
    else c->t = t_cur + step;
    return st;
}

#endif
