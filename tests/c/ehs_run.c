/* Replays n samples through an exported controller (tests/test_export.py, through ctypes). */
#include "ehservo_controller.h"

void ehs_run(long n, const double *ref, const double *y_meas, double *u)
{
    ehs_controller c;
    ehs_controller_init(&c);
    for (long k = 0; k < n; k++)
        u[k] = ehs_controller_step(&c, ref + 4 * k, y_meas[k]);
}
