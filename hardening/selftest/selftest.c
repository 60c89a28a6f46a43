/*
 * SelfTest: a minimal FMI 2.0 Co-Simulation FMU (y' = u - k y) that exists only to test the
 * fuzz harness hardening/fuzz_fmu.c.  Built clean (SELFTEST_DEFECT 0) the harness must find
 * nothing; built with one planted defect (selftest_defect.h, written by the test) it must find it.
 * It is not part of the product and has no state machine beyond what the harness checks.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "selftest_defect.h"

#ifndef SELFTEST_DEFECT
#define SELFTEST_DEFECT 0
#endif
/* 1: fmi2GetReal writes one value past the caller's array (heap overflow)
 * 2: logs under a category that modelDescription.xml does not declare
 * 3: fmi2Instantiate accepts a wrong GUID
 * 4: fmi2DoStep returns fmi2Error without logging a reason */

#define GUID "{5e1f7e57-0000-4000-8000-000000000001}"

typedef struct {
    fmi2CallbackFunctions cb;
    char name[64];
    int state; /* 0 instantiated, 1 init mode, 2 stepping, 3 terminated */
    double t, u, y, k;
    int n, b;
} inst;

typedef struct {
    double t, u, y, k;
    int n, b, state;
} snap;

static fmi2Status err(inst *i, const char *msg)
{
    i->cb.logger(i->cb.componentEnvironment, i->name, fmi2Error, SELFTEST_DEFECT == 2 ? "logUndeclared" : "logStatusError",
                 msg);
    return fmi2Error;
}

#define CHECK_INST(c)                                                                              \
    inst *i = (inst *)(c);                                                                         \
    if (i == NULL)                                                                                 \
    return fmi2Error

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[])
{
    CHECK_INST(c);
    (void)on, (void)cats;
    return n == 0 ? fmi2OK : err(i, "no categories to switch");
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging)
{
    (void)res, (void)visible, (void)logging;
    if (cb == NULL || cb->logger == NULL)
        return NULL;
    int guid_ok = guid != NULL && (SELFTEST_DEFECT == 3 || strcmp(guid, GUID) == 0);
    if (cb->allocateMemory == NULL || cb->freeMemory == NULL || name == NULL || name[0] == 0 || !guid_ok ||
        type != fmi2CoSimulation) {
        cb->logger(cb->componentEnvironment, name ? name : "", fmi2Error, "logStatusError", "bad instantiate");
        return NULL;
    }
    inst *i = cb->allocateMemory(1, sizeof *i);
    if (i == NULL)
        return NULL;
    i->cb = *cb;
    strncpy(i->name, name, sizeof i->name - 1);
    i->k = 1;
    return i;
}

void fmi2FreeInstance(fmi2Component c)
{
    inst *i = c;
    if (i != NULL)
        i->cb.freeMemory(i);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_def, fmi2Real tol, fmi2Real t0, fmi2Boolean stop_def,
                               fmi2Real stop)
{
    CHECK_INST(c);
    (void)tol_def, (void)tol, (void)stop_def, (void)stop;
    if (i->state != 0 || !isfinite(t0))
        return err(i, "illegal call sequence or start time");
    i->t = t0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    CHECK_INST(c);
    if (i->state != 0)
        return err(i, "illegal call sequence");
    i->state = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    CHECK_INST(c);
    if (i->state != 1)
        return err(i, "illegal call sequence");
    i->state = 2;
    i->y = i->k * i->u;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    CHECK_INST(c);
    if (i->state != 2)
        return err(i, "illegal call sequence");
    i->state = 3;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    CHECK_INST(c);
    i->state = 0;
    i->t = i->u = i->y = 0;
    i->k = 1;
    i->n = i->b = 0;
    return fmi2OK;
}

static double *real_ref(inst *i, fmi2ValueReference vr)
{
    return vr == 1 ? &i->u : vr == 2 ? &i->y : vr == 3 ? &i->k : NULL;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    CHECK_INST(c);
    if (n > 0 && (vr == NULL || v == NULL))
        return err(i, "NULL array");
    if (i->state == 0)
        return err(i, "illegal call sequence");
    for (size_t j = 0; j < n; j++) {
        double *p = real_ref(i, vr[j]);
        if (p == NULL)
            return err(i, "unknown value reference");
        v[j] = *p;
    }
    if (SELFTEST_DEFECT == 1 && n > 1)
        v[n] = 0.0;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    CHECK_INST(c);
    if (n > 0 && (vr == NULL || v == NULL))
        return err(i, "NULL array");
    for (size_t j = 0; j < n; j++) {
        double *p = real_ref(i, vr[j]);
        if (p == NULL || vr[j] == 2 || (vr[j] == 3 && i->state >= 2) || !isfinite(v[j]) || fabs(v[j]) > 1e6)
            return err(i, "not settable, or not finite, or beyond 1e6");
        *p = v[j];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
{
    CHECK_INST(c);
    if (n > 0 && (vr == NULL || v == NULL))
        return err(i, "NULL array");
    if (i->state == 0)
        return err(i, "illegal call sequence");
    for (size_t j = 0; j < n; j++) {
        if (vr[j] != 4)
            return err(i, "unknown value reference");
        v[j] = i->n;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
{
    CHECK_INST(c);
    if (n > 0 && (vr == NULL || v == NULL))
        return err(i, "NULL array");
    for (size_t j = 0; j < n; j++) {
        if (vr[j] != 4 || i->state >= 2)
            return err(i, "unknown value reference or fixed");
        i->n = v[j];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
{
    CHECK_INST(c);
    if (n > 0 && (vr == NULL || v == NULL))
        return err(i, "NULL array");
    if (i->state == 0)
        return err(i, "illegal call sequence");
    for (size_t j = 0; j < n; j++) {
        if (vr[j] != 5)
            return err(i, "unknown value reference");
        v[j] = i->b;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
{
    CHECK_INST(c);
    (void)vr, (void)v;
    return n == 0 ? fmi2OK : err(i, "b is an output");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{
    CHECK_INST(c);
    (void)vr, (void)v;
    return n == 0 ? fmi2OK : err(i, "no strings");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{
    CHECK_INST(c);
    (void)vr, (void)v;
    return n == 0 ? fmi2OK : err(i, "no strings");
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    CHECK_INST(c);
    if (s == NULL)
        return err(i, "NULL");
    snap *p = *s != NULL ? *s : i->cb.allocateMemory(1, sizeof *p);
    if (p == NULL)
        return err(i, "out of memory");
    *p = (snap){i->t, i->u, i->y, i->k, i->n, i->b, i->state};
    *s = p;
    return fmi2OK;
}

/* A state this FMU could have reached itself: the limits fmi2SetReal and fmi2DoStep enforce, and a
 * Boolean that is fmi2True or fmi2False.  Deserialized bytes come from anywhere, so they are held to
 * the same rules before they can become the instance's state. */
static const char *snap_invalid(const snap *p)
{
    if (p->state < 0 || p->state > 3)
        return "not a state of this FMU";
    if (p->b != fmi2False && p->b != fmi2True)
        return "Boolean b is neither fmi2True nor fmi2False";
    if (!isfinite(p->t) || !isfinite(p->y) || !isfinite(p->u) || !isfinite(p->k) || fabs(p->u) > 1e6 ||
        fabs(p->k) > 1e6)
        return "t, y not finite or u, k not finite or beyond 1e6";
    return NULL;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    CHECK_INST(c);
    if (s == NULL)
        return err(i, "NULL");
    const snap *p = s;
    const char *why = snap_invalid(p);
    if (why != NULL)
        return err(i, why);
    i->t = p->t, i->u = p->u, i->y = p->y, i->k = p->k, i->n = p->n, i->b = p->b, i->state = p->state;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    CHECK_INST(c);
    if (s == NULL)
        return err(i, "NULL");
    i->cb.freeMemory(*s);
    *s = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n)
{
    CHECK_INST(c);
    if (s == NULL || n == NULL)
        return err(i, "NULL");
    *n = sizeof(snap);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{
    CHECK_INST(c);
    if (s == NULL || b == NULL || n != sizeof(snap))
        return err(i, "NULL or wrong size");
    memcpy(b, s, n);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
{
    CHECK_INST(c);
    if (s == NULL || b == NULL || n != sizeof(snap))
        return err(i, "NULL or wrong size");
    snap tmp;
    memcpy(&tmp, b, n);
    const char *why = snap_invalid(&tmp);
    if (why != NULL)
        return err(i, why);
    snap *p = i->cb.allocateMemory(1, n);
    if (p == NULL)
        return err(i, "out of memory");
    *p = tmp;
    *s = p;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na,
                                        const fmi2ValueReference b[], size_t nb, const fmi2Real d[], fmi2Real e[])
{
    CHECK_INST(c);
    (void)a, (void)na, (void)b, (void)nb, (void)d, (void)e;
    return err(i, "not provided");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference a[], size_t n, const fmi2Integer o[],
                                       const fmi2Real d[])
{
    CHECK_INST(c);
    (void)a, (void)n, (void)o, (void)d;
    return err(i, "not provided");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference a[], size_t n,
                                        const fmi2Integer o[], fmi2Real d[])
{
    CHECK_INST(c);
    (void)a, (void)n, (void)o, (void)d;
    return err(i, "not provided");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior)
{
    CHECK_INST(c);
    (void)no_prior;
    if (i->state != 2)
        return err(i, "illegal call sequence");
    if (!(h > 0) || !isfinite(h) || h > 1.0 || !(fabs(t - i->t) <= 1e-9 * (1 + fabs(t))))
        return err(i, "bad step or communication point");
    if (SELFTEST_DEFECT == 4 && i->t > 0.2)
        return fmi2Error;
    double y = i->y + h * (i->u - i->k * i->y);
    if (!isfinite(y))
        return err(i, "y would not be finite");
    i->y = y;
    i->t = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    CHECK_INST(c);
    return err(i, "not asynchronous");
}

#define STATUS_GETTER(fn, T)                                                                       \
    fmi2Status fn(fmi2Component c, const fmi2StatusKind s, T *v)                                   \
    {                                                                                              \
        CHECK_INST(c);                                                                             \
        (void)s, (void)v;                                                                          \
        return err(i, "no status");                                                                \
    }
STATUS_GETTER(fmi2GetStatus, fmi2Status)
STATUS_GETTER(fmi2GetRealStatus, fmi2Real)
STATUS_GETTER(fmi2GetIntegerStatus, fmi2Integer)
STATUS_GETTER(fmi2GetBooleanStatus, fmi2Boolean)
STATUS_GETTER(fmi2GetStringStatus, fmi2String)
