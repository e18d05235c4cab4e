/* ehservo's compiled kernels in C99 (the controllers, state sources and plants of the
 * simulation loop), written in the operation order of the numba code so that a build with
 * -ffp-contract=off gives the same numbers bit for bit (exp, log, pow, sqrt, tanh from the same
 * libm). Each function names the Python kernel it mirrors; tests/test_export_kernels.py
 * compares them on random inputs (hypothesis) and fails on any drift.
 *
 * The packed parameter arrays keep ehservo's layouts (ehservo.core.layout.Layout); the offsets
 * (EHS_PID_KP ...) are generated from those layouts into ehs_layout.h.
 *
 * ehs_real is double, or float with -DEHS_REAL_FLOAT (the controller's float build); the
 * plants are double only.
 */
#ifndef EHS_KERNELS_H
#define EHS_KERNELS_H

#include <math.h>
#include "ehs_layout.h"

#ifdef EHS_REAL_FLOAT
typedef float ehs_real;
#define EHS_R(x) ((float)(x))
#define EHS_SQRT sqrtf
#define EHS_EXP expf
#define EHS_LOG logf
#define EHS_POW powf
#define EHS_TANH tanhf
#define EHS_RINT rintf
#define EHS_FABS fabsf
#else
typedef double ehs_real;
#define EHS_R(x) (x)
#define EHS_SQRT sqrt
#define EHS_EXP exp
#define EHS_LOG log
#define EHS_POW pow
#define EHS_TANH tanh
#define EHS_RINT rint
#define EHS_FABS fabs
#endif

#define EHS_TINY EHS_R(1e-150)

/* Python's max/min of two floats (the first unless the second compares greater/smaller) */
static inline ehs_real ehs_max(ehs_real a, ehs_real b) { return b > a ? b : a; }
static inline ehs_real ehs_min(ehs_real a, ehs_real b) { return b < a ? b : a; }
/* np.sign */
static inline ehs_real ehs_sign(ehs_real x)
{
    if (x > EHS_R(0.0))
        return EHS_R(1.0);
    if (x < EHS_R(0.0))
        return EHS_R(-1.0);
    return x; /* 0 (with its sign) or NaN */
}

/* ehservo.sim.loop.quantize */
static inline ehs_real ehs_quantize(ehs_real v, ehs_real bits, ehs_real full_scale)
{
    if (bits <= EHS_R(0.0))
        return v;
    const ehs_real q = EHS_R(2.0) * full_scale / EHS_POW(EHS_R(2.0), bits);
    v = EHS_RINT(v / q) * q;
    if (v > full_scale)
        v = full_scale;
    else if (v < -full_scale)
        v = -full_scale;
    return v;
}

/* ehservo.sim.actuator.deadband_inverse: u + u_lap sat(u / band) */
static inline ehs_real ehs_deadband_inverse(ehs_real u, ehs_real u_lap, ehs_real band)
{
    ehs_real w = u / band;
    if (w > EHS_R(1.0))
        w = EHS_R(1.0);
    else if (w < EHS_R(-1.0))
        w = EHS_R(-1.0);
    return u + u_lap * w;
}

/* ------------------------------------------------------------------ controllers */
/* ehservo.control.pid.pid_step; cs[0] is the error integral [V s] */
static inline ehs_real ehs_pid_step(const ehs_real *cp, ehs_real *cs, const ehs_real *rd,
                                    const ehs_real *xh, ehs_real ts, ehs_real *log)
{
    const ehs_real e1 = rd[0] - xh[0];
    const ehs_real e2 = rd[1] - xh[1];
    const ehs_real u = cp[EHS_PID_KP] * e1 + cp[EHS_PID_KI] * cs[0] + cp[EHS_PID_KD] * e2;
    const ehs_real u0 = cp[EHS_PID_U0];
    if (!((u > u0 && e1 > EHS_R(0.0)) || (u < -u0 && e1 < EHS_R(0.0))))
        cs[0] += e1 * ts;
    log[0] = cs[0];
    return u;
}

/* ehservo.control.sliding.switch_function */
static inline ehs_real ehs_switch_function(ehs_real s, int code, ehs_real phi)
{
    if (code == 1) {
        const ehs_real x = s / phi;
        if (x > EHS_R(1.0))
            return EHS_R(1.0);
        if (x < EHS_R(-1.0))
            return EHS_R(-1.0);
        return x;
    }
    if (code == 2)
        return EHS_TANH(s / phi);
    if (s > EHS_R(0.0))
        return EHS_R(1.0);
    if (s < EHS_R(0.0))
        return EHS_R(-1.0);
    return EHS_R(0.0);
}

/* ehservo.control.smc.smc_step (with sliding.paper_surface); logs s, u_eq, u_reach */
static inline ehs_real ehs_smc_step(const ehs_real *cp, ehs_real *cs, const ehs_real *rd,
                                    const ehs_real *xh, ehs_real ts, ehs_real *log)
{
    (void)cs;
    (void)ts;
    const ehs_real c1 = cp[EHS_SMC_C1], c2 = cp[EHS_SMC_C2], eps = cp[EHS_SMC_EPS];
    const ehs_real k = cp[EHS_SMC_K], a2 = cp[EHS_SMC_A2], a3 = cp[EHS_SMC_A3], b = cp[EHS_SMC_B];
    const ehs_real e1 = rd[0] - xh[0];
    const ehs_real e2 = rd[1] - xh[1];
    const ehs_real e3 = rd[2] - xh[2];
    const ehs_real s = c1 * e1 + c2 * e2 + e3;
    const ehs_real u_eq = (c1 * e2 + c2 * e3 + a2 * xh[1] + a3 * xh[2] + rd[3]) / b;
    const ehs_real u_reach =
        (eps * ehs_switch_function(s, (int)cp[EHS_SMC_SWITCHING], cp[EHS_SMC_PHI]) + k * s) / b;
    log[0] = s;
    log[1] = u_eq;
    log[2] = u_reach;
    return u_eq + u_reach;
}

/* ehservo.control.dsvsc.dsvsc_selection */
typedef struct {
    ehs_real a, c, g, alpha, beta, lo, hi, kappa;
} ehs_dsvsc_sel;

static inline ehs_dsvsc_sel ehs_dsvsc_selection(const ehs_real *cp, const ehs_real *x, ehs_real uff)
{
    ehs_dsvsc_sel r;
    const ehs_real u0 = cp[EHS_DSVSC_U0], mu0 = cp[EHS_DSVSC_MU0], mu = cp[EHS_DSVSC_MU];
    const ehs_real pmax = cp[EHS_DSVSC_P];
    const ehs_real ub = u0 / (EHS_R(1.0) + mu);
    const ehs_real a = cp[EHS_DSVSC_L] * x[0] + cp[EHS_DSVSC_L + 1] * x[1] + cp[EHS_DSVSC_L + 2] * x[2];
    const ehs_real c = cp[EHS_DSVSC_K] * x[0] + cp[EHS_DSVSC_K + 1] * x[1] + cp[EHS_DSVSC_K + 2] * x[2];
    const ehs_real g =
        (cp[EHS_DSVSC_RB] * x[0] + cp[EHS_DSVSC_RB + 1] * x[1] + cp[EHS_DSVSC_RB + 2] * x[2]) * a;
    const ehs_real w = uff - c;
    ehs_real lower, upper;
    if (a > EHS_R(0.0)) {
        lower = (w - ub) / a;
        upper = (w + ub) / a;
    } else if (a < EHS_R(0.0)) {
        lower = (w + ub) / a;
        upper = (w - ub) / a;
    } else if (EHS_FABS(w) <= ub) {
        lower = -(ehs_real)INFINITY;
        upper = (ehs_real)INFINITY;
    } else {
        lower = EHS_R(0.0);
        upper = EHS_R(0.0);
    }
    ehs_real alpha = ehs_max(-pmax, lower);
    ehs_real beta = ehs_min(pmax, upper);
    if (alpha > beta) {
        if (lower > pmax) {
            alpha = pmax;
            beta = pmax;
        } else {
            alpha = -pmax;
            beta = -pmax;
        }
    }
    const ehs_real lo = ehs_min(alpha, EHS_R(0.0));
    const ehs_real hi = ehs_max(beta, EHS_R(0.0));
    ehs_real delta;
    if (a != EHS_R(0.0))
        delta = mu * ehs_min(pmax, ub / EHS_FABS(a));
    else
        delta = mu * pmax;
    r.kappa = ehs_max(mu0, (EHS_FABS(g) + mu0 * ehs_max(EHS_FABS(lo), EHS_FABS(hi))) / delta);
    r.a = a;
    r.c = c;
    r.g = g;
    r.alpha = alpha;
    r.beta = beta;
    r.lo = lo;
    r.hi = hi;
    return r;
}

/* ehservo.control.dsvsc._advance: exact solution after T of q p' = g - h(p) */
static inline ehs_real ehs_dsvsc_advance(ehs_real p, ehs_real g, ehs_real lo, ehs_real hi,
                                         ehs_real mu0, ehs_real kappa, ehs_real q, ehs_real T)
{
    ehs_real t = T;
    int piece = 1;
    if (p < lo)
        piece = 0;
    else if (p > hi)
        piece = 2;
    for (int it = 0; it < 4; it++) {
        ehs_real s, c0, edge;
        int step;
        if (piece == 0) {
            s = kappa;
            c0 = (mu0 - kappa) * lo;
        } else if (piece == 2) {
            s = kappa;
            c0 = (mu0 - kappa) * hi;
        } else {
            s = mu0;
            c0 = EHS_R(0.0);
        }
        const ehs_real peq = (g - c0) / s;
        if (peq > p) {
            if (piece == 2)
                return peq + (p - peq) * EHS_EXP(-s * t / q);
            edge = piece == 0 ? lo : hi;
            if (peq <= edge)
                return peq + (p - peq) * EHS_EXP(-s * t / q);
            step = 1;
        } else if (peq < p) {
            if (piece == 0)
                return peq + (p - peq) * EHS_EXP(-s * t / q);
            edge = piece == 2 ? hi : lo;
            if (peq >= edge)
                return peq + (p - peq) * EHS_EXP(-s * t / q);
            step = -1;
        } else {
            return p;
        }
        const ehs_real tau = (q / s) * EHS_LOG((p - peq) / (edge - peq));
        if (tau >= t)
            return peq + (p - peq) * EHS_EXP(-s * t / q);
        t -= tau;
        p = edge;
        piece += step;
    }
    return p;
}

/* ehservo.control.dsvsc.dsvsc_step; cs[0] is the selection parameter p;
 * logs p, alpha, beta, V */
static inline ehs_real ehs_dsvsc_step(const ehs_real *cp, ehs_real *cs, const ehs_real *rd,
                                      const ehs_real *xh, ehs_real ts, ehs_real *log)
{
    ehs_real x[3];
    x[0] = rd[0] - xh[0];
    x[1] = rd[1] - xh[1];
    x[2] = rd[2] - xh[2];
    const ehs_real uff = (cp[EHS_DSVSC_A2] * rd[1] + cp[EHS_DSVSC_A3] * rd[2] + rd[3]) / cp[EHS_DSVSC_B];
    const ehs_dsvsc_sel sel = ehs_dsvsc_selection(cp, x, uff);
    const ehs_real p = ehs_dsvsc_advance(cs[0], sel.g, sel.lo, sel.hi, cp[EHS_DSVSC_MU0], sel.kappa,
                                         cp[EHS_DSVSC_Q], ts);
    cs[0] = p;
    ehs_real v = EHS_R(0.0);
    for (int i = 0; i < 3; i++) {
        ehs_real acc = EHS_R(0.0);
        for (int j = 0; j < 3; j++)
            acc += cp[EHS_DSVSC_R + 3 * i + j] * x[j];
        v += x[i] * acc;
    }
    log[0] = p;
    log[1] = sel.alpha;
    log[2] = sel.beta;
    log[3] = v + cp[EHS_DSVSC_Q] * p * p;
    return uff - (sel.c + p * sel.a);
}

/* ------------------------------------------------------------------ state sources */
/* ehservo.sim.estimators.observer.observer_update */
static inline void ehs_observer_update(const ehs_real *ep, ehs_real *es, ehs_real y, ehs_real ts,
                                       ehs_real *xh)
{
    (void)ts;
    const int n = (int)ep[0];
    const int m0 = 1 + n * n + n;
    if (es[0] == EHS_R(0.0)) {
        es[0] = EHS_R(1.0);
        es[1] = y;
        for (int i = 1; i < n; i++)
            es[1 + i] = EHS_R(0.0);
    }
    const ehs_real innov = y - es[1];
    for (int i = 0; i < n; i++)
        es[1 + n + i] = es[1 + i] + ep[m0 + i] * innov;
    for (int i = 0; i < 3; i++)
        xh[i] = es[1 + n + i];
}

/* ehservo.sim.estimators.observer.observer_predict */
static inline void ehs_observer_predict(const ehs_real *ep, ehs_real *es, ehs_real u, ehs_real ts)
{
    (void)ts;
    const int n = (int)ep[0];
    const int b0 = 1 + n * n;
    for (int i = 0; i < n; i++) {
        ehs_real acc = ep[b0 + i] * u;
        const int row = 1 + i * n;
        for (int j = 0; j < n; j++)
            acc += ep[row + j] * es[1 + n + j];
        if (EHS_FABS(acc) < EHS_TINY)
            acc = EHS_R(0.0);
        es[1 + i] = acc;
    }
}

/* ehservo.sim.estimators.fd.fd_update */
static inline void ehs_fd_update(const ehs_real *ep, ehs_real *es, ehs_real y, ehs_real ts,
                                 ehs_real *xh)
{
    (void)ep;
    if (es[2] == EHS_R(0.0)) {
        es[0] = y;
        es[1] = EHS_R(0.0);
        es[2] = EHS_R(1.0);
    }
    const ehs_real v = (y - es[0]) / ts;
    const ehs_real a = (v - es[1]) / ts;
    xh[0] = y;
    xh[1] = v;
    xh[2] = a;
    es[0] = y;
    es[1] = v;
}

/* ehservo.sim.estimators.levant.levant_update */
static inline void ehs_levant_update(const ehs_real *ep, ehs_real *es, ehs_real y, ehs_real ts,
                                     ehs_real *xh)
{
    if (es[3] == EHS_R(0.0)) {
        es[0] = y;
        es[1] = EHS_R(0.0);
        es[2] = EHS_R(0.0);
        es[3] = EHS_R(1.0);
    }
    const ehs_real z0 = es[0], z1 = es[1], z2 = es[2];
    xh[0] = z0;
    xh[1] = z1;
    xh[2] = z2;
    const ehs_real e0 = z0 - y;
    const ehs_real v0 =
        z1 - ep[EHS_LEVANT_K2] * EHS_POW(EHS_FABS(e0), EHS_R(2.0) / EHS_R(3.0)) * ehs_sign(e0);
    const ehs_real e1 = z1 - v0;
    const ehs_real v1 = z2 - ep[EHS_LEVANT_K1] * EHS_SQRT(EHS_FABS(e1)) * ehs_sign(e1);
    es[0] = z0 + ts * v0 + EHS_R(0.5) * ts * ts * z2;
    es[1] = z1 + ts * v1;
    es[2] = z2 - ts * ep[EHS_LEVANT_K0] * ehs_sign(z2 - v1);
}

#endif /* EHS_KERNELS_H */
