/* ehservo's plant kernels in C99 (double precision), in the operation order of the numba code
 * (ehservo.model.bench, ehservo.model.linear): with -ffp-contract=off bit for bit the same.
 * tests/test_export_kernels.py compares them on random states and inputs (hypothesis).
 * pp is the packed parameter array of BenchPlant.pack / LinearPlant.pack (ehs_layout.h). */
#ifndef EHS_PLANT_H
#define EHS_PLANT_H

#include <math.h>
#include "ehs_layout.h"

#define EHS_RK4_LIMIT EHS_BENCH_RK4_LIMIT_VALUE
#define EHS_PLANT_TINY 1e-150
/* the bench's states: x_pos, x_vel, P1, P2, spool_pos, spool_vel, P_supply */
#define EHS_BENCH_NX 7

/* ehservo.model.bench._ssqrt */
static inline double ehs_ssqrt(double dp, double dpt) { return dp / sqrt(sqrt(dp * dp + dpt * dpt)); }

/* ehservo.model.bench._air_bulk_modulus: oil with entrained air at gauge pressure p */
static inline double ehs_air_bulk_modulus(const double *q, double p)
{
    const double beta = q[EHS_BENCH_BETA_E];
    const double pa = q[EHS_BENCH_P_ATM];
    double pabs = p + pa;
    if (pabs < 1e-3 * pa)
        pabs = 1e-3 * pa;
    const double r = q[EHS_BENCH_AIR_RATIO] *
                     exp((q[EHS_BENCH_LOG_P_ATM] - log(pabs)) * q[EHS_BENCH_INV_N] + (pabs - pa) / beta);
    return beta * (1.0 + r) / (1.0 + r * beta * q[EHS_BENCH_INV_N] / pabs);
}

/* ehservo.model.bench._derivs: the right-hand side; xcmd is the limited spool command */
static inline void ehs_bench_derivs(const double *q, const double *s, double xcmd, double load,
                                    double *d)
{
    const double x = s[0], v = s[1], p1 = s[2], p2 = s[3], xv = s[4], dxv = s[5], psup = s[6];
    const double plim = q[EHS_BENCH_PS];
    const double ps = q[EHS_BENCH_F_SUPPLY] != 0.0 ? psup : plim;
    const double xvmax = q[EHS_BENCH_XV_MAX];
    double ddxv, d_xv, xo;
    if (q[EHS_BENCH_F_VALVE] != 0.0) {
        const double w = q[EHS_BENCH_OMEGA_SV];
        ddxv = w * w * (xcmd - xv) - 2.0 * q[EHS_BENCH_XI_SV] * w * dxv;
        if (xv >= xvmax && dxv >= 0.0 && ddxv > 0.0)
            ddxv = 0.0;
        else if (xv <= -xvmax && dxv <= 0.0 && ddxv < 0.0)
            ddxv = 0.0;
        if (q[EHS_BENCH_F_RATE] != 0.0) { /* flow-limited pilot stage: |xv'| <= spool_rate_limit */
            const double vr = q[EHS_BENCH_SPOOL_RATE];
            if (dxv >= vr && ddxv > 0.0)
                ddxv = 0.0;
            else if (dxv <= -vr && ddxv < 0.0)
                ddxv = 0.0;
        }
        d_xv = dxv;
        xo = xv;
    } else {
        ddxv = 0.0;
        d_xv = 0.0;
        xo = xcmd;
    }
    if (xo > xvmax)
        xo = xvmax;
    else if (xo < -xvmax)
        xo = -xvmax;
    double q1, q2, qs;
    if (q[EHS_BENCH_F_LAP] != 0.0) { /* lapped edges: x_PA = x_BT = max(0, xv - e), x_AT = x_PB = max(0, -xv - e) */
        const double lap = q[EHS_BENCH_LAP];
        double xa = xo - lap;
        if (xa < 0.0)
            xa = 0.0;
        double xb = -xo - lap;
        if (xb < 0.0)
            xb = 0.0;
        if (q[EHS_BENCH_F_ORIFICE] != 0.0) {
            const double kor = q[EHS_BENCH_K_ORIFICE], dpt = q[EHS_BENCH_DP_T];
            const double qpa = kor * xa * ehs_ssqrt(ps - p1, dpt);
            const double qpb = kor * xb * ehs_ssqrt(ps - p2, dpt);
            q1 = qpa - kor * xb * ehs_ssqrt(p1, dpt);
            q2 = qpb - kor * xa * ehs_ssqrt(p2, dpt);
            qs = qpa + qpb;
        } else {
            const double qr = q[EHS_BENCH_Q_RATED];
            q1 = qr * (xa - xb);
            q2 = -q1;
            qs = qr * (xa + xb);
        }
    } else if (q[EHS_BENCH_F_ORIFICE] != 0.0) {
        const double kor = q[EHS_BENCH_K_ORIFICE], dpt = q[EHS_BENCH_DP_T];
        if (xo >= 0.0) {
            q1 = kor * xo * ehs_ssqrt(ps - p1, dpt);
            q2 = -kor * xo * ehs_ssqrt(p2, dpt);
            qs = q1;
        } else {
            q1 = kor * xo * ehs_ssqrt(p1, dpt);
            q2 = -kor * xo * ehs_ssqrt(ps - p2, dpt);
            qs = q2;
        }
    } else {
        q1 = q[EHS_BENCH_Q_RATED] * xo;
        q2 = -q1;
        qs = fabs(q1);
    }
    /* supply pressure: first-order lag to the static droop Ps - drop Q_s / Q_rated */
    double dps;
    if (q[EHS_BENCH_F_SUPPLY] != 0.0) {
        dps = (plim - q[EHS_BENCH_SUPPLY_GAIN] * qs - psup) * q[EHS_BENCH_INV_TAU];
        if (q[EHS_BENCH_F_PLIM] != 0.0 && ((psup >= plim && dps > 0.0) || (psup <= 0.0 && dps < 0.0)))
            dps = 0.0;
    } else {
        dps = 0.0;
    }
    const double kc = q[EHS_BENCH_KC];
    q1 += kc * (ps - 2.0 * p1);
    q2 += kc * (ps - 2.0 * p2);
    if (q[EHS_BENCH_F_LEAK] != 0.0) {
        const double qi = q[EHS_BENCH_CIP] * (p1 - p2);
        q1 -= qi + q[EHS_BENCH_CEP] * p1;
        q2 += qi - q[EHS_BENCH_CEP] * p2;
    }
    const double ap = q[EHS_BENCH_AP];
    const double v1 = q[EHS_BENCH_V0] + ap * x;
    const double v2 = q[EHS_BENCH_V02] - ap * x;
    if (v1 <= 0.0 || v2 <= 0.0) {
        for (int i = 0; i < EHS_BENCH_NX; i++)
            d[i] = NAN;
        return;
    }
    double dp1, dp2;
    if (q[EHS_BENCH_F_AIR] != 0.0) { /* entrained air: bulk modulus of each chamber's pressure */
        dp1 = ehs_air_bulk_modulus(q, p1) / v1 * (q1 - ap * v);
        dp2 = ehs_air_bulk_modulus(q, p2) / v2 * (q2 + ap * v);
    } else {
        const double g = q[EHS_BENCH_BETA_E] / (v1 * v2);
        dp1 = g * v2 * (q1 - ap * v);
        dp2 = g * v1 * (q2 + ap * v);
    }
    if (q[EHS_BENCH_F_PLIM] != 0.0) {
        if ((p1 >= plim && dp1 > 0.0) || (p1 <= 0.0 && dp1 < 0.0))
            dp1 = 0.0;
        if ((p2 >= plim && dp2 > 0.0) || (p2 <= 0.0 && dp2 < 0.0))
            dp2 = 0.0;
    }
    double force = ap * (p1 - p2) - q[EHS_BENCH_BP] * v - load;
    if (q[EHS_BENCH_F_FRICTION] != 0.0) {
        const double r = v * q[EHS_BENCH_INV_VS];
        const double fc = q[EHS_BENCH_FC];
        const double z = v * q[EHS_BENCH_INV_VT];
        const double e = exp(-2.0 * fabs(z));
        double th = (1.0 - e) / (1.0 + e);
        if (z < 0.0)
            th = -th;
        double ff = (fc + (q[EHS_BENCH_FS] - fc) * exp(-r * r)) * th;
        if (v < 0.0) /* retraction: Coulomb and break-away forces times the ratio */
            ff *= q[EHS_BENCH_FRICTION_RATIO];
        force -= ff;
    }
    double acc = force * q[EHS_BENCH_INV_MT];
    const double stroke = q[EHS_BENCH_STROKE];
    if (x >= stroke && v >= 0.0 && acc > 0.0)
        acc = 0.0;
    else if (x <= -stroke && v <= 0.0 && acc < 0.0)
        acc = 0.0;
    d[0] = v;
    d[1] = acc;
    d[2] = dp1;
    d[3] = dp2;
    d[4] = d_xv;
    d[5] = ddxv;
    d[6] = dps;
}

/* ehservo.model.bench._spool_command */
static inline double ehs_bench_spool_command(const double *q, double u)
{
    double xc = q[EHS_BENCH_G_CMD] * u;
    const double lim = q[EHS_BENCH_AMP_LIMIT];
    if (xc > lim)
        xc = lim;
    else if (xc < -lim)
        xc = -lim;
    return xc;
}

/* ehservo.model.bench._rk4 */
static inline void ehs_bench_rk4(const double *q, const double *x, double xc, double load, double h,
                                 double *out)
{
    double a[EHS_BENCH_NX], b[EHS_BENCH_NX], c[EHS_BENCH_NX], d[EHS_BENCH_NX], t[EHS_BENCH_NX];
    ehs_bench_derivs(q, x, xc, load, a);
    const double hh = 0.5 * h;
    for (int i = 0; i < EHS_BENCH_NX; i++)
        t[i] = x[i] + hh * a[i];
    ehs_bench_derivs(q, t, xc, load, b);
    for (int i = 0; i < EHS_BENCH_NX; i++)
        t[i] = x[i] + hh * b[i];
    ehs_bench_derivs(q, t, xc, load, c);
    for (int i = 0; i < EHS_BENCH_NX; i++)
        t[i] = x[i] + h * c[i];
    ehs_bench_derivs(q, t, xc, load, d);
    const double s = h / 6.0;
    for (int i = 0; i < EHS_BENCH_NX; i++)
        out[i] = x[i] + s * (a[i] + 2.0 * (b[i] + c[i]) + d[i]);
}

/* ehservo.model.bench._project */
static inline void ehs_bench_project(const double *q, double *x)
{
    const double stroke = q[EHS_BENCH_STROKE];
    if (x[0] > stroke) {
        x[0] = stroke;
        if (x[1] > 0.0)
            x[1] = 0.0;
    } else if (x[0] < -stroke) {
        x[0] = -stroke;
        if (x[1] < 0.0)
            x[1] = 0.0;
    }
    const double xvmax = q[EHS_BENCH_XV_MAX];
    if (x[4] > xvmax) {
        x[4] = xvmax;
        if (x[5] > 0.0)
            x[5] = 0.0;
    } else if (x[4] < -xvmax) {
        x[4] = -xvmax;
        if (x[5] < 0.0)
            x[5] = 0.0;
    }
    if (q[EHS_BENCH_F_RATE] != 0.0) {
        const double vr = q[EHS_BENCH_SPOOL_RATE];
        if (x[5] > vr)
            x[5] = vr;
        else if (x[5] < -vr)
            x[5] = -vr;
    }
    if (q[EHS_BENCH_F_PLIM] != 0.0) {
        const double ps = q[EHS_BENCH_PS];
        if (x[2] < 0.0)
            x[2] = 0.0;
        else if (x[2] > ps)
            x[2] = ps;
        if (x[3] < 0.0)
            x[3] = 0.0;
        else if (x[3] > ps)
            x[3] = ps;
        if (x[6] < 0.0) /* the supply pressure (constant Ps without droop) */
            x[6] = 0.0;
        else if (x[6] > ps)
            x[6] = ps;
    }
}

/* ehservo.model.bench._crossing */
static inline double ehs_bench_crossing(double old, double new_, double lim)
{
    if (new_ > lim && old < lim)
        return (lim - old) / (new_ - old);
    if (new_ < -lim && old > -lim)
        return (-lim - old) / (new_ - old);
    return 2.0;
}

static inline double ehs_flush(double v) { return fabs(v) < EHS_PLANT_TINY ? 0.0 : v; }

/* ehservo.model.bench.bench_step: x advanced in place over ts by nsub RK4 sub-steps */
static inline void ehs_bench_step(const double *q, double *x, double u, double load, double ts,
                                  int nsub)
{
    const double xc = ehs_bench_spool_command(q, u);
    const double h = ts / nsub;
    if (h * q[EHS_BENCH_LAMBDA_MAX] > EHS_RK4_LIMIT) {
        for (int i = 0; i < EHS_BENCH_NX; i++)
            x[i] = NAN;
        return;
    }
    double s[EHS_BENCH_NX], n[EHS_BENCH_NX], m[EHS_BENCH_NX];
    for (int i = 0; i < EHS_BENCH_NX; i++)
        s[i] = x[i];
    if (q[EHS_BENCH_F_VALVE] == 0.0) {
        s[4] = xc;
        s[5] = 0.0;
    }
    const double stroke = q[EHS_BENCH_STROKE], xvmax = q[EHS_BENCH_XV_MAX];
    const double vr = q[EHS_BENCH_SPOOL_RATE]; /* INFINITY without a spool rate limit */
    for (int it = 0; it < nsub; it++) {
        ehs_bench_rk4(q, s, xc, load, h, n);
        const double tp = ehs_bench_crossing(s[0], n[0], stroke);
        const double tv = ehs_bench_crossing(s[4], n[4], xvmax);
        double theta = tv < tp ? tv : tp; /* min(tp, tv) */
        const double tr = ehs_bench_crossing(s[5], n[5], vr);
        if (tr < theta)
            theta = tr;
        if (theta <= 1.0) {
            ehs_bench_rk4(q, s, xc, load, theta * h, m);
            ehs_bench_project(q, m);
            if (tp == theta) {
                m[0] = n[0] > 0.0 ? stroke : -stroke;
                m[1] = 0.0;
            }
            if (tv == theta) {
                m[4] = n[4] > 0.0 ? xvmax : -xvmax;
                m[5] = 0.0;
            } else if (tr == theta) { /* the spool reaches its speed limit: exactly on it */
                m[5] = n[5] > 0.0 ? vr : -vr;
            }
            ehs_bench_rk4(q, m, xc, load, (1.0 - theta) * h, n);
        }
        ehs_bench_project(q, n);
        for (int i = 0; i < EHS_BENCH_NX; i++)
            s[i] = n[i];
    }
    for (int i = 0; i < EHS_BENCH_NX; i++)
        x[i] = ehs_flush(s[i]);
}

/* ehservo.model.bench.bench_mech: the acceleration from the force balance */
static inline double ehs_bench_acceleration(const double *q, const double *x, double load)
{
    double d[EHS_BENCH_NX];
    ehs_bench_derivs(q, x, 0.0, load, d);
    return d[1];
}

/* ehservo.model.linear.lti_step / linear3_step / linear5_step: x = Ad x + Bd u, in place */
static inline void ehs_linear_step(const double *pp, double *x, double u)
{
    const int n = (int)pp[0];
    double t[8];
    for (int i = 0; i < n; i++) {
        double acc = pp[1 + n * n + i] * u;
        const int row = 1 + i * n;
        for (int j = 0; j < n; j++)
            acc += pp[row + j] * x[j];
        t[i] = acc;
    }
    for (int i = 0; i < n; i++)
        x[i] = t[i];
}

#endif /* EHS_PLANT_H */
