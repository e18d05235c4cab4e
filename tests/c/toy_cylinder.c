/* A toy co-simulation FMU that ehservo did not write (tests/test_fmu_plant.py): a cylinder whose
 * rod velocity follows the valve command through a first-order lag,
 *     v' = (kv * valve_cmd - v) / tau,   x' = v,
 * integrated exactly over any communication step (the command held). Inputs: valve_cmd [V];
 * outputs: rod_pos [m], rod_vel [m/s]; parameters kv [m/(s V)], tau [s]. Hand-written FMI 2.0. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

typedef struct {
    double x, v, u, kv, tau;
} toy;

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    (void)c; (void)on; (void)n; (void)cat;
    return fmi2OK;
}
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String loc,
                              const fmi2CallbackFunctions *f, fmi2Boolean vis, fmi2Boolean log)
{
    (void)name; (void)guid; (void)loc; (void)f; (void)vis; (void)log;
    if (type != fmi2CoSimulation)
        return NULL;
    toy *t = calloc(1, sizeof(toy));
    t->kv = 0.1;
    t->tau = 0.01;
    return t;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real d, fmi2Boolean e, fmi2Real g)
{
    (void)c; (void)a; (void)b; (void)d; (void)e; (void)g;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c)
{
    toy *t = c;
    t->x = t->v = t->u = 0.0;
    return fmi2OK;
}
static double *ref(toy *t, fmi2ValueReference vr)
{
    switch (vr) {
    case 0: return &t->x;
    case 1: return &t->v;
    case 2: return &t->u;
    case 3: return &t->kv;
    case 4: return &t->tau;
    default: return NULL;
    }
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    for (size_t i = 0; i < n; i++) {
        double *p = ref(c, vr[i]);
        if (!p)
            return fmi2Error;
        v[i] = *p;
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    for (size_t i = 0; i < n; i++) {
        double *p = ref(c, vr[i]);
        if (!p || vr[i] < 2)
            return fmi2Error;
        *p = v[i];
    }
    return fmi2OK;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t0, fmi2Real h, fmi2Boolean nosave)
{
    (void)t0; (void)nosave;
    toy *t = c;
    const double vinf = t->kv * t->u, e = exp(-h / t->tau);
    const double v1 = vinf + (t->v - vinf) * e;
    t->x += vinf * h + (t->v - vinf) * t->tau * (1.0 - e);
    t->v = v1;
    return fmi2OK;
}
#define NO(name, ...) fmi2Status name(__VA_ARGS__) { return fmi2Error; }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) { (void)c; (void)s; (void)v; return fmi2Discard; }
NO(fmi2GetFMUstate, fmi2Component c, fmi2FMUstate *s)
NO(fmi2SetFMUstate, fmi2Component c, fmi2FMUstate s)
NO(fmi2FreeFMUstate, fmi2Component c, fmi2FMUstate *s)
NO(fmi2SerializedFMUstateSize, fmi2Component c, fmi2FMUstate s, size_t *n)
NO(fmi2SerializeFMUstate, fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
NO(fmi2DeSerializeFMUstate, fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
NO(fmi2GetDirectionalDerivative, fmi2Component c, const fmi2ValueReference a[], size_t na,
   const fmi2ValueReference b[], size_t nb, const fmi2Real d[], fmi2Real e[])
NO(fmi2SetRealInputDerivatives, fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2Integer o[],
   const fmi2Real x[])
NO(fmi2GetRealOutputDerivatives, fmi2Component c, const fmi2ValueReference v[], size_t n, const fmi2Integer o[],
   fmi2Real x[])
