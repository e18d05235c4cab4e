/* Test entry points of the exported kernels (tests/test_export_kernels.py, through ctypes). */
#include "ehs_kernels.h"
#include "ehs_plant.h"

double probe_quantize(double v, double bits, double fs) { return ehs_quantize(v, bits, fs); }
double probe_switch(double s, int code, double phi) { return ehs_switch_function(s, code, phi); }
double probe_pid(const double *cp, double *cs, const double *rd, const double *xh, double ts, double *log)
{
    return ehs_pid_step(cp, cs, rd, xh, ts, log);
}
double probe_smc(const double *cp, double *cs, const double *rd, const double *xh, double ts, double *log)
{
    return ehs_smc_step(cp, cs, rd, xh, ts, log);
}
double probe_dsvsc(const double *cp, double *cs, const double *rd, const double *xh, double ts, double *log)
{
    return ehs_dsvsc_step(cp, cs, rd, xh, ts, log);
}
void probe_observer(const double *ep, double *es, double y, double u, double ts, double *xh)
{
    ehs_observer_update(ep, es, y, ts, xh);
    ehs_observer_predict(ep, es, u, ts);
}
void probe_fd(const double *ep, double *es, double y, double ts, double *xh) { ehs_fd_update(ep, es, y, ts, xh); }
void probe_levant(const double *ep, double *es, double y, double ts, double *xh)
{
    ehs_levant_update(ep, es, y, ts, xh);
}
void probe_bench_derivs(const double *pp, const double *x, double u, double load, double *d)
{
    ehs_bench_derivs(pp, x, ehs_bench_spool_command(pp, u), load, d);
}
void probe_bench_step(const double *pp, double *x, double u, double load, double ts, int nsub)
{
    ehs_bench_step(pp, x, u, load, ts, nsub);
}
void probe_linear_step(const double *pp, double *x, double u) { ehs_linear_step(pp, x, u); }
