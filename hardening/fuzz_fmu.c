/*
 * Coverage-guided fuzzer (libFuzzer) for any FMI 2.0 FMU, written against the standard API only.
 *
 * The FMU's own sources (its sources/ directory) are compiled into this binary with the same
 * instrumentation, and fuzz_fmu_info.h (generated from its modelDescription.xml by
 * hardening/fmu_info.py) tells the harness the value references, types, GUID and log categories.
 * Every FMI function is referenced weakly, so a function the FMU does not export is simply skipped
 * (the validators catch missing exports; this harness looks for crashes and broken contracts).
 *
 * The input is a program: a sequence of opcodes with their arguments, decoded byte by byte.  It is
 * free to call anything in any order with any values, including the wrong ones an importer sends
 * (wrong GUID, NULL callbacks, unknown value references, NaN steps, mutated serialized states).
 * The harness itself only keeps to what the caller of an FMU must keep to: it never passes a freed
 * instance or FMU state, and an array it passes is as long as the count it gives.
 *
 * Besides ASan/UBSan/LSan, it aborts (so that libFuzzer saves the input) when the FMU breaks a rule
 * that importers rely on: the logger gets a foreign componentEnvironment, an undeclared or NULL
 * category or a message that is a format string of caller data; an fmi2Error from a live instance
 * comes without a logged reason; instantiate accepts a wrong GUID, a NULL/empty name, NULL
 * callbacks or an unsupported fmuType; an OK output is not finite; a Boolean is not 0/1; a status
 * is out of range; memory from allocateMemory is not given back after fmi2FreeInstance; restoring
 * an FMU state (also deserialized) does not replay the same trajectory bit for bit; fmi2Reset does
 * not give the same values as a fresh instance; Model Exchange states do not read back as set, or
 * derivatives returned with fmi2OK are not finite.
 */
#define _POSIX_C_SOURCE 200809L /* clock_gettime */
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"
#include "fuzz_fmu_info.h"

/* Weak references: a missing export becomes a NULL pointer the harness checks. */
#pragma weak fmi2GetTypesPlatform
#pragma weak fmi2GetVersion
#pragma weak fmi2SetDebugLogging
#pragma weak fmi2Instantiate
#pragma weak fmi2FreeInstance
#pragma weak fmi2SetupExperiment
#pragma weak fmi2EnterInitializationMode
#pragma weak fmi2ExitInitializationMode
#pragma weak fmi2Terminate
#pragma weak fmi2Reset
#pragma weak fmi2GetReal
#pragma weak fmi2GetInteger
#pragma weak fmi2GetBoolean
#pragma weak fmi2GetString
#pragma weak fmi2SetReal
#pragma weak fmi2SetInteger
#pragma weak fmi2SetBoolean
#pragma weak fmi2SetString
#pragma weak fmi2GetFMUstate
#pragma weak fmi2SetFMUstate
#pragma weak fmi2FreeFMUstate
#pragma weak fmi2SerializedFMUstateSize
#pragma weak fmi2SerializeFMUstate
#pragma weak fmi2DeSerializeFMUstate
#pragma weak fmi2GetDirectionalDerivative
#pragma weak fmi2EnterEventMode
#pragma weak fmi2NewDiscreteStates
#pragma weak fmi2EnterContinuousTimeMode
#pragma weak fmi2CompletedIntegratorStep
#pragma weak fmi2SetTime
#pragma weak fmi2SetContinuousStates
#pragma weak fmi2GetDerivatives
#pragma weak fmi2GetEventIndicators
#pragma weak fmi2GetContinuousStates
#pragma weak fmi2GetNominalsOfContinuousStates
#pragma weak fmi2SetRealInputDerivatives
#pragma weak fmi2GetRealOutputDerivatives
#pragma weak fmi2DoStep
#pragma weak fmi2CancelStep
#pragma weak fmi2GetStatus
#pragma weak fmi2GetRealStatus
#pragma weak fmi2GetIntegerStatus
#pragma weak fmi2GetBooleanStatus
#pragma weak fmi2GetStringStatus

/* Oracles that are a matter of policy can be switched off with -D...=0 while a finding is open. */
#ifndef CHECK_ERROR_LOGGED
#define CHECK_ERROR_LOGGED 1 /* fmi2Error/fmi2Fatal from a live instance comes with a log line */
#endif
#ifndef CHECK_LOGGING_ON
#define CHECK_LOGGING_ON 1 /* no fmi2OK-level message while the harness has logging switched off */
#endif
#ifndef CHECK_FINITE_OUTPUTS
#define CHECK_FINITE_OUTPUTS 1 /* outputs read with fmi2OK are finite; 2: only right after an OK
                                  fmi2DoStep (while finding H3, non-finite outputs at init, is open) */
#endif
#ifndef CHECK_REPLAY
#define CHECK_REPLAY 1 /* FMU state restore (and deserialize) replays bit-identically */
#endif
#ifndef CHECK_RESET
#define CHECK_RESET 1 /* fmi2Reset gives the values of a fresh instance */
#endif

/* Bounded work per execution (default on).  A fixed-step FMU may legitimately spend ~10^7
 * sub-steps on one call (the plant's limit: 10^4 s with h_max = 1 ms takes ~1.5 s natively, ~40 s
 * under ASan), which would drown real hangs in libFuzzer timeouts.  So the harness keeps steps in
 * (1 s, 1e12 s) at 1 s (steps >= 1e12 stay: they must be refused at once, finding H1), sets no
 * nonzero Real below 1e-4 in magnitude (no tiny internal step sizes), and issues no further steps
 * once an execution has run for a second.  0 = strict: every value as decoded. */
#ifndef FUZZ_BOUNDED_STEPS
#define FUZZ_BOUNDED_STEPS 1
#endif
#define WORK_BUDGET_S 1.0

#define NSLOT 2     /* instances alive at once */
#define NSTATE 3    /* FMU states per instance */
#define MAX_OPS 200 /* per input, keeps executions fast */
#define MAX_N 10    /* value references per get/set call */
#define ENV_MAGIC 0x464d5553u

#define FAIL(...)                                                                                  \
    do {                                                                                           \
        fprintf(stderr, "fuzz_fmu (" FMU_MODEL_NAME "): contract broken: " __VA_ARGS__);           \
        fputc('\n', stderr);                                                                       \
        abort();                                                                                   \
    } while (0)

/* FUZZ_TRACE=1 in the environment prints every call: turns a saved input into a readable
 * reproducer (the harness's only global besides the allocation counter below). */
static int g_trace;

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    g_trace = getenv("FUZZ_TRACE") != NULL;
    return 0;
}

#define TRACE(...)                                                                                 \
    do {                                                                                           \
        if (g_trace)                                                                               \
            fprintf(stderr, "trace: " __VA_ARGS__);                                                \
    } while (0)

/* ---- input reader ------------------------------------------------------------------------- */

typedef struct {
    const uint8_t *p;
    size_t n;
} reader;

static uint8_t rd_u8(reader *r)
{
    if (r->n == 0)
        return 0;
    r->n--;
    return *r->p++;
}

static void rd_bytes(reader *r, void *dst, size_t n)
{
    uint8_t *d = dst;
    for (size_t i = 0; i < n; i++)
        d[i] = rd_u8(r);
}

static uint32_t rd_u32(reader *r)
{
    uint32_t v;
    rd_bytes(r, &v, sizeof v);
    return v;
}

static double rd_real_raw(reader *r, double typical);

/* A double that is often near `typical`, otherwise one of the values importers get wrong. */
static double rd_real(reader *r, double typical)
{
    double d = rd_real_raw(r, typical);
    if (FUZZ_BOUNDED_STEPS && d != 0.0 && fabs(d) < 1e-4)
        d = 0.0;
    return d;
}

static double rd_real_raw(reader *r, double typical)
{
    uint8_t sel = rd_u8(r);
    double d;
    switch (sel % 20) {
    case 0: return 0.0;
    case 1: return -0.0;
    case 2: return NAN;
    case 3: return INFINITY;
    case 4: return -INFINITY;
    case 5: return DBL_MAX;
    case 6: return -DBL_MAX;
    case 7: return DBL_MIN;
    case 8: return 4.9406564584124654e-324; /* smallest subnormal */
    case 9: return 1e300;
    case 10: return -1e-300;
    case 11: return (double)(int8_t)rd_u8(r);
    case 12: return (double)(int8_t)rd_u8(r) * 1000.0;
    case 13: rd_bytes(r, &d, sizeof d); return d;
    default: /* near the start value: the region where the model actually computes */
        return typical * (1.0 + (double)(int8_t)rd_u8(r) / 64.0) + (double)(int8_t)rd_u8(r) / 16.0;
    }
}

static int rd_int(reader *r)
{
    uint8_t sel = rd_u8(r);
    switch (sel % 10) {
    case 0: return 0;
    case 1: return -1;
    case 2: return INT_MAX;
    case 3: return INT_MIN;
    case 4: return (int)(int8_t)rd_u8(r);
    case 5: return (int)rd_u32(r);
    default: return (int)(rd_u8(r) % 6); /* 0..5: enumerations like fault_thruster, fault_type */
    }
}

/* ---- memory and logger callbacks ----------------------------------------------------------- */

/* The harness (not the FMU) counts what the FMU takes through allocateMemory. */
static long g_live_allocs;

static void *cb_alloc(size_t nobj, size_t size)
{
    void *p = calloc(nobj, size);
    if (p)
        g_live_allocs++;
    return p;
}

static void cb_free(void *p)
{
    if (p)
        g_live_allocs--;
    free(p);
}

typedef struct {
    unsigned magic;
    int slot;            /* -1: a scratch instance of the reset check */
    int logging_known;   /* the harness knows which categories are on */
    unsigned cat_on;     /* bit i: category i enabled */
    long n_logged;       /* messages received */
    int errored;         /* a call returned fmi2Error/fmi2Fatal since the last (re)start */
    int fresh_step;      /* the last value-changing call was an fmi2DoStep that returned fmi2OK */
} env_tag;

static int category_index(const char *cat)
{
    for (int i = 0; i < FMU_N_LOG_CATEGORIES; i++)
        if (strcmp(cat, fz_log_categories[i]) == 0)
            return i;
    return -1;
}

static void cb_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                      fmi2String category, fmi2String message, ...)
{
    env_tag *tag = env;
    if (tag == NULL || tag->magic != ENV_MAGIC)
        FAIL("logger called with a componentEnvironment that was not passed to fmi2Instantiate (%p)", env);
    if ((int)status < fmi2OK || (int)status > fmi2Pending)
        FAIL("logger status %d out of range", (int)status);
    if (category == NULL)
        FAIL("logger called with a NULL category");
    int ci = category_index(category);
    if (ci < 0)
        FAIL("logger category \"%s\" is not declared in modelDescription LogCategories", category);
    if (message == NULL)
        FAIL("logger called with a NULL message (category %s)", category);
    if (CHECK_LOGGING_ON && status == fmi2OK && tag->logging_known && !(tag->cat_on & (1u << ci)))
        FAIL("fmi2OK message in category %s while that category is switched off: \"%s\"", category, message);
    /* Formatting catches a message that is caller data used as a format string: the harness puts
     * %s conversions into instance names and resource URIs, which then read past the varargs. */
    char buf[1024];
    va_list ap;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap);
    va_end(ap);
    (void)name;
    tag->n_logged++;
}

/* ---- harness state -------------------------------------------------------------------------- */

typedef struct {
    fmi2Component c[NSLOT];
    env_tag env[NSLOT];
    fmi2CallbackFunctions cbs[NSLOT]; /* must outlive the instance */
    fmi2Type type[NSLOT];
    double t[NSLOT]; /* where the harness believes the instance is */
    double dt[NSLOT];
    fmi2FMUstate st[NSLOT][NSTATE];
    uint8_t *ser; /* last serialized state */
    size_t ser_len;
    struct timespec t_start; /* of this execution, for WORK_BUDGET_S */
} harness;

static int over_budget(const harness *h)
{
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    return (double)(now.tv_sec - h->t_start.tv_sec) + 1e-9 * (double)(now.tv_nsec - h->t_start.tv_nsec) >
           WORK_BUDGET_S;
}

static const fmi2Real k_steps[] = {1e-3, 0.01, 0.05, 0.1, 0.02, 1e-4, 0.5, 1.0};

static void check_status(fmi2Status s, const char *fn)
{
    if ((int)s < fmi2OK || (int)s > fmi2Pending)
        FAIL("%s returned status %d", fn, (int)s);
}

/* Every fmi2Error/fmi2Fatal from a live instance must come with a reason in the log. */
static fmi2Status after_call(harness *h, int slot, long logged_before, fmi2Status s, const char *fn)
{
    TRACE("slot %d %s -> %d\n", slot, fn, (int)s);
    check_status(s, fn);
    if (strncmp(fn, "fmi2Get", 7) != 0 || strcmp(fn, "fmi2GetFMUstate") == 0)
        h->env[slot].fresh_step = strcmp(fn, "fmi2DoStep") == 0 && s == fmi2OK;
    if (s >= fmi2Error)
        h->env[slot].errored = 1;
    if (CHECK_ERROR_LOGGED && (s == fmi2Error || s == fmi2Fatal) && h->env[slot].n_logged == logged_before)
        FAIL("%s returned %s without logging a reason", fn, s == fmi2Error ? "fmi2Error" : "fmi2Fatal");
    return s;
}

#define CALL(h, slot, fn, ...)                                                                     \
    (fn == NULL ? fmi2Error                                                                        \
                : after_call((h), (slot), (h)->env[slot].n_logged, fn((h)->c[slot], __VA_ARGS__), #fn))
#define CALL0(h, slot, fn)                                                                         \
    (fn == NULL ? fmi2Error : after_call((h), (slot), (h)->env[slot].n_logged, fn((h)->c[slot]), #fn))

static int pick_var(reader *r, char type)
{
    int idx[FMU_N_VARS + 1], n = 0;
    for (int i = 0; i < FMU_N_VARS; i++)
        if (type == 0 || fz_vars[i].type == type)
            idx[n++] = i;
    if (n == 0)
        return -1;
    return idx[rd_u8(r) % n];
}

/* Value references for a get/set of `type`: mostly right, sometimes of another type or unknown. */
static void pick_vrs(reader *r, char type, fmi2ValueReference *vr, double *typ, int *var_idx, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        uint8_t sel = rd_u8(r) % 16;
        int v = sel < 12 ? pick_var(r, type) : (sel < 14 ? pick_var(r, 0) : -1);
        var_idx[i] = v;
        if (v >= 0) {
            vr[i] = fz_vars[v].vr;
            typ[i] = fz_vars[v].start;
        } else {
            vr[i] = sel == 14 ? rd_u32(r) : (fmi2ValueReference)(FMU_N_VARS + rd_u8(r));
            typ[i] = 1.0;
        }
    }
}

static const char *rd_resource(reader *r, char *buf, size_t len)
{
    switch (rd_u8(r) % 12) {
    case 0: return NULL;
    case 1: return "";
    case 2: return "file:///tmp/fuzz%20fmu/resources";
    case 3: return "file:///tmp/fuzz%20fmu/resources/";
    case 4: return "file:////tmp/fuzz%20fmu/resources";
    case 5: return "file://localhost/tmp/resources";
    case 6: return "file:/tmp/resources";
    case 7: return "http://example.invalid/resources";
    case 8: return "file:///tmp/%s%s%s%s/%ZZ%2";
    case 9: { /* very long */
        size_t n = len - 1;
        memcpy(buf, "file:///", 8);
        memset(buf + 8, 'a', n - 8);
        buf[n] = 0;
        return buf;
    }
    default: { /* arbitrary bytes */
        size_t n = rd_u8(r) % 48;
        memcpy(buf, "file:///", 8);
        rd_bytes(r, buf + 8, n);
        buf[8 + n] = 0;
        return buf;
    }
    }
}

static const char *rd_name(reader *r, char *buf)
{
    switch (rd_u8(r) % 8) {
    case 0: return NULL;
    case 1: return "";
    case 2: return "inst %s%s%s%s%s";
    case 3: {
        size_t n = rd_u8(r) % 24;
        rd_bytes(r, buf, n);
        buf[n] = 0;
        return buf;
    }
    default: return "inst";
    }
}

static void set_logging_all(env_tag *e, int on)
{
    e->logging_known = 1;
    e->cat_on = on ? ~0u : 0u;
}

static fmi2Component instantiate_valid(harness *h, int slot, fmi2Type type, env_tag *env,
                                       fmi2CallbackFunctions *cbs, int logging_on)
{
    env->magic = ENV_MAGIC;
    env->slot = slot;
    env->n_logged = 0;
    env->errored = 0;
    env->fresh_step = 0;
    set_logging_all(env, logging_on);
    cbs->logger = cb_logger;
    cbs->allocateMemory = cb_alloc;
    cbs->freeMemory = cb_free;
    cbs->stepFinished = NULL;
    cbs->componentEnvironment = env;
    (void)h;
    return fmi2Instantiate("inst", type, FMU_GUID, "file:///tmp/fuzz%20fmu/resources", cbs, fmi2False,
                           logging_on ? fmi2True : fmi2False);
}

static void free_slot(harness *h, int slot)
{
    if (h->c[slot] == NULL)
        return;
    for (int k = 0; k < NSTATE; k++) {
        if (h->st[slot][k] != NULL) {
            CALL(h, slot, fmi2FreeFMUstate, &h->st[slot][k]);
            h->st[slot][k] = NULL;
        }
    }
    fmi2FreeInstance(h->c[slot]);
    h->c[slot] = NULL;
}

static void op_instantiate(harness *h, reader *r, int slot)
{
    if (fmi2Instantiate == NULL)
        return;
    free_slot(h, slot);
    char namebuf[32], resbuf[300];
    uint8_t flags = rd_u8(r);
    env_tag *env = &h->env[slot];
    fmi2CallbackFunctions *cbs = &h->cbs[slot];
    env->magic = ENV_MAGIC;
    env->slot = slot;
    env->n_logged = 0;
    env->errored = 0;
    env->fresh_step = 0;
    cbs->logger = (flags & 0x07) == 1 ? NULL : cb_logger;
    cbs->allocateMemory = (flags & 0x07) == 2 ? NULL : cb_alloc;
    cbs->freeMemory = (flags & 0x07) == 3 ? NULL : cb_free;
    cbs->stepFinished = NULL;
    cbs->componentEnvironment = env;
    int null_cbs = (flags & 0x07) == 4;
    const char *guid = FMU_GUID;
    int bad_guid = 1;
    switch ((flags >> 3) & 0x07) {
    case 1: guid = NULL; break;
    case 2: guid = ""; break;
    case 3: guid = "{00000000-0000-0000-0000-000000000000}"; break;
    case 4: guid = FMU_GUID "x"; break;
    default: bad_guid = 0; break;
    }
    const char *name = rd_name(r, namebuf);
    int t = rd_u8(r) % 8;
    fmi2Type type = t < 3 ? fmi2CoSimulation : (t < 5 ? fmi2ModelExchange : (fmi2Type)(int)(t * 3 - 20));
    const char *res = rd_resource(r, resbuf, sizeof resbuf);
    fmi2Boolean logging_on = (flags & 0x40) ? fmi2True : (flags & 0x80 ? 7 : fmi2False);
    set_logging_all(env, logging_on != fmi2False);

    int supported = (type == fmi2CoSimulation && FMU_HAS_CS) || (type == fmi2ModelExchange && FMU_HAS_ME);
    int must_fail = name == NULL || name[0] == 0 || bad_guid || null_cbs || cbs->logger == NULL ||
                    cbs->allocateMemory == NULL || cbs->freeMemory == NULL || !supported;
    long before = env->n_logged;
    fmi2Component c = fmi2Instantiate(name, type, guid, res, null_cbs ? NULL : cbs,
                                      (flags & 0x20) ? fmi2True : fmi2False, logging_on);
    if (c != NULL && must_fail)
        FAIL("fmi2Instantiate accepted name=%s guid=%s callbacks=%s logger=%s alloc=%s free=%s fmuType=%d",
             name ? (name[0] ? "set" : "\"\"") : "NULL", guid ? guid : "NULL", null_cbs ? "NULL" : "set",
             cbs->logger ? "set" : "NULL", cbs->allocateMemory ? "set" : "NULL",
             cbs->freeMemory ? "set" : "NULL", (int)type);
    if (c == NULL && CHECK_ERROR_LOGGED && !null_cbs && cbs->logger != NULL && env->n_logged == before)
        FAIL("fmi2Instantiate returned NULL without logging a reason");
    h->c[slot] = c;
    h->type[slot] = type;
    h->t[slot] = 0.0;
    h->dt[slot] = k_steps[flags % 8];
}

static void op_setup(harness *h, reader *r, int slot)
{
    uint8_t f = rd_u8(r);
    double tol = rd_real(r, 1e-6), t0 = (f & 4) ? rd_real(r, 0.0) : 0.0, tstop = rd_real(r, 10.0);
    if (f & 8)
        tstop = NAN; /* libcosim once passed NaN with stopTimeDefined false */
    if (CALL(h, slot, fmi2SetupExperiment, (f & 1) ? fmi2True : fmi2False, tol, t0,
             (f & 2) ? fmi2True : fmi2False, tstop) <= fmi2Warning)
        h->t[slot] = t0;
}

/* n elements copied into a heap block of exactly that size: ASan then sees an FMU that reads or
 * writes past the count it was given (a stack array of MAX_N would hide that). */
static void *exact(const void *src, size_t n, size_t size)
{
    void *p = malloc(n ? n * size : 1);
    if (p == NULL)
        abort();
    if (n)
        memcpy(p, src, n * size);
    return p;
}

static void op_set_real(harness *h, reader *r, int slot)
{
    size_t n = rd_u8(r) % (MAX_N + 1);
    fmi2ValueReference vr[MAX_N];
    double typ[MAX_N], val[MAX_N];
    int vi[MAX_N];
    pick_vrs(r, 'R', vr, typ, vi, n);
    for (size_t i = 0; i < n; i++) {
        val[i] = rd_real(r, typ[i]);
        TRACE("slot %d set real vr %u (%s) = %.17g\n", slot, vr[i], vi[i] >= 0 ? fz_vars[vi[i]].name : "?", val[i]);
    }
    uint8_t nul = rd_u8(r);
    fmi2ValueReference *xvr = exact(vr, n, sizeof *vr);
    double *xval = exact(val, n, sizeof *val);
    CALL(h, slot, fmi2SetReal, nul == 1 ? NULL : xvr, n, nul == 2 ? NULL : xval);
    free(xvr);
    free(xval);
}

static void op_get_real(harness *h, reader *r, int slot)
{
    size_t n = rd_u8(r) % (MAX_N + 1);
    fmi2ValueReference vr[MAX_N];
    double typ[MAX_N], val[MAX_N];
    int vi[MAX_N];
    pick_vrs(r, 'R', vr, typ, vi, n);
    uint8_t nul = rd_u8(r);
    fmi2ValueReference *xvr = exact(vr, n, sizeof *vr);
    double *xval = malloc(n ? n * sizeof *val : 1);
    fmi2Status s = CALL(h, slot, fmi2GetReal, nul == 1 ? NULL : xvr, n, nul == 2 ? NULL : xval);
    if (n)
        memcpy(val, xval, n * sizeof *val);
    free(xvr);
    free(xval);
    /* after an fmi2Error the values are only for debugging (FMI 2.0 section 2.1.3) */
    if (s == fmi2OK && CHECK_FINITE_OUTPUTS != 0 && !h->env[slot].errored && nul != 1 && nul != 2 &&
        (CHECK_FINITE_OUTPUTS == 1 || h->env[slot].fresh_step))
        for (size_t i = 0; i < n; i++)
            if (vi[i] >= 0 && fz_vars[vi[i]].type == 'R' && fz_vars[vi[i]].causality == 'o' && !isfinite(val[i]))
                FAIL("fmi2GetReal returned fmi2OK and a non-finite output %s = %g", fz_vars[vi[i]].name, val[i]);
}

static void op_set_int(harness *h, reader *r, int slot, int boolean)
{
    size_t n = rd_u8(r) % (MAX_N + 1);
    fmi2ValueReference vr[MAX_N];
    double typ[MAX_N];
    int val[MAX_N], vi[MAX_N];
    pick_vrs(r, boolean ? 'B' : 'I', vr, typ, vi, n);
    for (size_t i = 0; i < n; i++) {
        val[i] = boolean ? ((rd_u8(r) & 3) == 3 ? rd_int(r) : (rd_u8(r) & 1)) : rd_int(r);
        TRACE("slot %d set %s vr %u (%s) = %d\n", slot, boolean ? "boolean" : "integer", vr[i],
              vi[i] >= 0 ? fz_vars[vi[i]].name : "?", val[i]);
    }
    uint8_t nul = rd_u8(r);
    fmi2ValueReference *xvr = exact(vr, n, sizeof *vr);
    int *xval = exact(val, n, sizeof *val);
    if (boolean)
        CALL(h, slot, fmi2SetBoolean, nul == 1 ? NULL : xvr, n, nul == 2 ? NULL : xval);
    else
        CALL(h, slot, fmi2SetInteger, nul == 1 ? NULL : xvr, n, nul == 2 ? NULL : xval);
    free(xvr);
    free(xval);
}

static void op_get_int(harness *h, reader *r, int slot, int boolean)
{
    size_t n = rd_u8(r) % (MAX_N + 1);
    fmi2ValueReference vr[MAX_N];
    double typ[MAX_N];
    int val[MAX_N], vi[MAX_N];
    pick_vrs(r, boolean ? 'B' : 'I', vr, typ, vi, n);
    uint8_t nul = rd_u8(r);
    fmi2ValueReference *xvr = exact(vr, n, sizeof *vr);
    int *xval = malloc(n ? n * sizeof *val : 1);
    fmi2Status s = boolean ? CALL(h, slot, fmi2GetBoolean, nul == 1 ? NULL : xvr, n, nul == 2 ? NULL : xval)
                           : CALL(h, slot, fmi2GetInteger, nul == 1 ? NULL : xvr, n, nul == 2 ? NULL : xval);
    if (n)
        memcpy(val, xval, n * sizeof *val);
    free(xvr);
    free(xval);
    if (boolean && s == fmi2OK && nul != 1 && nul != 2)
        for (size_t i = 0; i < n; i++)
            if (vi[i] >= 0 && fz_vars[vi[i]].type == 'B' && val[i] != fmi2True && val[i] != fmi2False)
                FAIL("fmi2GetBoolean returned %d for %s", val[i], fz_vars[vi[i]].name);
}

static void op_string(harness *h, reader *r, int slot)
{
    size_t n = rd_u8(r) % 4;
    fmi2ValueReference vr[MAX_N];
    double typ[MAX_N];
    int vi[MAX_N];
    fmi2String val[MAX_N] = {0};
    pick_vrs(r, 'S', vr, typ, vi, n);
    uint8_t f = rd_u8(r);
    if (f & 1) {
        for (size_t i = 0; i < n; i++)
            val[i] = (f & 2) ? NULL : "%s%s";
        fmi2ValueReference *xvr = exact(vr, n, sizeof *vr);
        fmi2String *xval = exact(val, n, sizeof *val);
        CALL(h, slot, fmi2SetString, (f & 4) ? NULL : xvr, n, (f & 8) ? NULL : xval);
        free(xvr);
        free(xval);
    } else {
        fmi2ValueReference *xvr = exact(vr, n, sizeof *vr);
        fmi2String *xval = exact(val, n, sizeof *val);
        fmi2Status s = CALL(h, slot, fmi2GetString, (f & 4) ? NULL : xvr, n, (f & 8) ? NULL : xval);
        if (n)
            memcpy(val, xval, n * sizeof *val);
        free(xvr);
        free(xval);
        if (s == fmi2OK && !(f & 12))
            for (size_t i = 0; i < n; i++)
                if (val[i] != NULL)
                    (void)strlen(val[i]); /* ASan: a valid string */
    }
}

static double rd_comm_point(reader *r, const harness *h, int slot)
{
    double t = h->t[slot];
    switch (rd_u8(r) % 12) {
    case 0: return nextafter(t, INFINITY);
    case 1: return nextafter(t, -INFINITY);
    case 2: return t * (1.0 + 1e-12) + 1e-15; /* 0.1 + 0.2 kind of jitter */
    case 3: return rd_real(r, t);
    case 4: return t - h->dt[slot]; /* out of order: a step repeated */
    case 5: return t + h->dt[slot]; /* a step skipped */
    default: return t;
    }
}

static double rd_step(reader *r, const harness *h, int slot)
{
    uint8_t sel = rd_u8(r);
    if (sel < 200)
        return h->dt[slot];
    if (sel < 220)
        return k_steps[sel % 8] * (1.0 + 1e-13 * (sel & 3)); /* jittered */
    return rd_real(r, h->dt[slot]);
}

static fmi2Status do_step(harness *h, int slot, double tc, double step, fmi2Boolean no_rollback)
{
    if (FUZZ_BOUNDED_STEPS && step > 1.0 && step < 1e12)
        step = 1.0;
    if (FUZZ_BOUNDED_STEPS && over_budget(h))
        return fmi2Error; /* not called: the execution has had its second */
    TRACE("slot %d fmi2DoStep(t=%.17g, h=%.17g)\n", slot, tc, step);
    fmi2Status s = CALL(h, slot, fmi2DoStep, tc, step, no_rollback);
    if (s <= fmi2Warning)
        h->t[slot] = tc + step;
    return s;
}

static void op_step(harness *h, reader *r, int slot)
{
    double tc = rd_comm_point(r, h, slot);
    double step = rd_step(r, h, slot);
    do_step(h, slot, tc, step, rd_u8(r) & 1);
}

static void op_steps(harness *h, reader *r, int slot)
{
    int n = 1 + rd_u8(r) % 64;
    for (int i = 0; i < n; i++)
        if (do_step(h, slot, h->t[slot], h->dt[slot], fmi2True) > fmi2Warning)
            break;
}

static void op_get_state(harness *h, reader *r, int slot)
{
    int k = rd_u8(r) % NSTATE;
    /* a non-NULL *FMUstate asks for an update in place (FMI 2.0 section 2.1.8) */
    fmi2FMUstate s = h->st[slot][k];
    if (CALL(h, slot, fmi2GetFMUstate, &s) <= fmi2Warning)
        h->st[slot][k] = s;
}

static void op_set_state(harness *h, reader *r, int slot)
{
    uint8_t f = rd_u8(r);
    int from = (f & 0x80) ? (slot ^ 1) : slot, k = f % NSTATE;
    fmi2FMUstate s = (f & 0x40) ? NULL : (h->c[from] ? h->st[from][k] : NULL);
    if (CALL(h, slot, fmi2SetFMUstate, s) == fmi2OK)
        h->env[slot].errored = 0; /* FMI 2.0 section 2.1.3: the way back from fmi2Error */
}

static void op_free_state(harness *h, reader *r, int slot)
{
    int k = rd_u8(r) % NSTATE;
    if (CALL(h, slot, fmi2FreeFMUstate, &h->st[slot][k]) <= fmi2Warning)
        h->st[slot][k] = NULL;
}

static void op_serialize(harness *h, reader *r, int slot)
{
    uint8_t f = rd_u8(r);
    fmi2FMUstate s = (f & 0x40) ? NULL : h->st[slot][f % NSTATE];
    size_t size = 0;
    if (CALL(h, slot, fmi2SerializedFMUstateSize, s, (f & 0x20) ? NULL : &size) > fmi2Warning || (f & 0x20))
        return;
    if (size > (1u << 20))
        FAIL("fmi2SerializedFMUstateSize says %zu bytes", size);
    size_t give = (f & 0x10) ? (size > 0 ? size - 1 : 0) : size; /* too small a buffer */
    uint8_t *buf = malloc(give ? give : 1);
    if (CALL(h, slot, fmi2SerializeFMUstate, s, (fmi2Byte *)buf, give) <= fmi2Warning && give == size) {
        free(h->ser);
        h->ser = buf;
        h->ser_len = size;
    } else {
        free(buf);
    }
}

static void op_deserialize(harness *h, reader *r, int slot)
{
    uint8_t f = rd_u8(r);
    int k = f % NSTATE;
    size_t len = h->ser_len;
    uint8_t *buf;
    if ((f & 0x30) == 0x30 || h->ser == NULL) { /* bytes straight from the input */
        len = rd_u8(r);
        buf = malloc(len ? len : 1);
        rd_bytes(r, buf, len);
    } else {
        if ((f & 0x30) == 0x10 && len > 0)
            len = rd_u32(r) % len; /* truncated */
        else if ((f & 0x30) == 0x20)
            len += 1 + rd_u8(r) % 16; /* extended */
        buf = calloc(len ? len : 1, 1);
        memcpy(buf, h->ser, len < h->ser_len ? len : h->ser_len);
        /* bit flips anywhere, or a whole aligned word replaced: a field (an offset, an enum, an
         * index) set to a value no real state holds */
        int nmut = rd_u8(r) % 4;
        for (int i = 0; i < nmut && len >= 8; i++) {
            uint8_t kind = rd_u8(r) % 3;
            size_t at = rd_u32(r) % len;
            if (kind == 0) {
                buf[at] ^= (uint8_t)(1u << (rd_u8(r) % 8));
            } else if (kind == 1) {
                int v = rd_int(r);
                at = (at & ~(size_t)3) <= len - 4 ? (at & ~(size_t)3) : len - 4;
                memcpy(buf + at, &v, sizeof v);
            } else {
                double d = rd_real(r, 1.0);
                at = (at & ~(size_t)7) <= len - 8 ? (at & ~(size_t)7) : len - 8;
                memcpy(buf + at, &d, sizeof d);
            }
        }
    }
    if (h->st[slot][k] != NULL) {
        CALL(h, slot, fmi2FreeFMUstate, &h->st[slot][k]);
        h->st[slot][k] = NULL;
    }
    fmi2FMUstate s = NULL;
    if (CALL(h, slot, fmi2DeSerializeFMUstate, (f & 0x40) ? NULL : (const fmi2Byte *)buf, len, &s) <= fmi2Warning)
        h->st[slot][k] = s;
    free(buf);
    if ((f & 0x80) && h->st[slot][k] != NULL) /* restore it right away, as an importer would */
        CALL(h, slot, fmi2SetFMUstate, h->st[slot][k]);
}

static void op_debug_logging(harness *h, reader *r, int slot)
{
    uint8_t f = rd_u8(r);
    size_t n = (f >> 2) % 5;
    fmi2String cats[4];
    unsigned mask = 0;
    int declared_only = 1;
    for (size_t i = 0; i < n; i++) {
        uint8_t sel = rd_u8(r);
        if (FMU_N_LOG_CATEGORIES > 0 && sel % 4 != 0) {
            cats[i] = fz_log_categories[sel % FMU_N_LOG_CATEGORIES];
            /* by convention (and as our modelDescriptions say) logAll switches everything */
            mask |= strcmp(cats[i], "logAll") == 0 ? ~0u : 1u << (sel % FMU_N_LOG_CATEGORIES);
        } else {
            cats[i] = (sel & 0x10) ? NULL : "noSuchCategory%s";
            declared_only = 0;
        }
    }
    int on = f & 1;
    fmi2Status s = CALL(h, slot, fmi2SetDebugLogging, on ? fmi2True : fmi2False, n, (f & 2) ? NULL : cats);
    env_tag *e = &h->env[slot];
    if (s == fmi2OK && declared_only && !((f & 2) && n > 0)) {
        if (n == 0)
            set_logging_all(e, on);
        else if (on)
            e->cat_on |= mask;
        else
            e->cat_on &= ~mask;
    } else if (s != fmi2OK) {
        e->logging_known = 0; /* whatever the FMU did with a half-valid list, do not judge it */
    }
}

static void op_status(harness *h, reader *r, int slot)
{
    uint8_t f = rd_u8(r);
    fmi2StatusKind kind = (fmi2StatusKind)(int)(f % 5);
    int nul = (f & 0x80) != 0;
    fmi2Status vs;
    fmi2Real vr;
    fmi2Integer vi;
    fmi2Boolean vb;
    fmi2String vstr;
    switch ((f >> 3) % 5) {
    case 0: CALL(h, slot, fmi2GetStatus, kind, nul ? NULL : &vs); break;
    case 1: CALL(h, slot, fmi2GetRealStatus, kind, nul ? NULL : &vr); break;
    case 2: CALL(h, slot, fmi2GetIntegerStatus, kind, nul ? NULL : &vi); break;
    case 3: CALL(h, slot, fmi2GetBooleanStatus, kind, nul ? NULL : &vb); break;
    default: CALL(h, slot, fmi2GetStringStatus, kind, nul ? NULL : &vstr); break;
    }
}

static void op_derivatives(harness *h, reader *r, int slot)
{
    uint8_t f = rd_u8(r);
    size_t n = f % 3;
    fmi2ValueReference vr[2];
    double typ[2], val[2] = {0, 0}, seed[2] = {1, 1};
    fmi2Integer order[2] = {1, 1};
    int vi[2];
    pick_vrs(r, 'R', vr, typ, vi, n);
    switch ((f >> 2) % 4) {
    case 0: CALL(h, slot, fmi2SetRealInputDerivatives, vr, n, order, val); break;
    case 1: CALL(h, slot, fmi2GetRealOutputDerivatives, vr, n, order, val); break;
    case 2: CALL(h, slot, fmi2GetDirectionalDerivative, vr, n, vr, n, seed, val); break;
    default: CALL0(h, slot, fmi2CancelStep); break;
    }
}

static void op_model_exchange(harness *h, reader *r, int slot)
{
    uint8_t f = rd_u8(r);
    size_t n = (f & 0x80) ? FMU_N_STATES : (size_t)(rd_u8(r) % (FMU_N_STATES + 3));
    size_t ni = (f & 0x80) ? FMU_N_EVENT_INDICATORS : (size_t)(rd_u8(r) % (FMU_N_EVENT_INDICATORS + 3));
    /* exactly as long as the count passed: an FMU that ignores n and writes nx overflows */
    double *x = calloc(n ? n : 1, sizeof *x);
    double *ind = calloc(ni ? ni : 1, sizeof *ind);
    fmi2EventInfo ei;
    fmi2Boolean enter_event = 0, terminate = 0;
    for (size_t i = 0; i < n; i++)
        x[i] = rd_real(r, 0.5);
    switch ((f & 0x7f) % 10) {
    case 0: CALL(h, slot, fmi2SetTime, rd_real(r, h->t[slot])); break;
    case 1:
        if (CALL(h, slot, fmi2SetContinuousStates, (f & 0x40) ? NULL : x, n) == fmi2OK && !(f & 0x40) && n > 0) {
            /* what was set is what is read back, bit for bit */
            double *back = calloc(n, sizeof *back);
            if (CALL(h, slot, fmi2GetContinuousStates, back, n) == fmi2OK && memcmp(back, x, n * sizeof *x) != 0)
                FAIL("fmi2GetContinuousStates does not return the states just set");
            free(back);
        }
        break;
    case 2:
        if (CALL(h, slot, fmi2GetDerivatives, (f & 0x40) ? NULL : x, n) == fmi2OK && CHECK_FINITE_OUTPUTS == 1 &&
            !h->env[slot].errored && !(f & 0x40))
            for (size_t i = 0; i < n; i++)
                if (!isfinite(x[i]))
                    FAIL("fmi2GetDerivatives returned fmi2OK and a non-finite derivative #%zu = %g", i, x[i]);
        break;
    case 3: CALL(h, slot, fmi2GetEventIndicators, (f & 0x40) ? NULL : ind, ni); break;
    case 4: CALL(h, slot, fmi2GetContinuousStates, (f & 0x40) ? NULL : x, n); break;
    case 5: CALL(h, slot, fmi2GetNominalsOfContinuousStates, (f & 0x40) ? NULL : x, n); break;
    case 6: CALL0(h, slot, fmi2EnterEventMode); break;
    case 7: CALL(h, slot, fmi2NewDiscreteStates, (f & 0x40) ? NULL : &ei); break;
    case 8: CALL0(h, slot, fmi2EnterContinuousTimeMode); break;
    default:
        CALL(h, slot, fmi2CompletedIntegratorStep, rd_u8(r) & 1, (f & 0x40) ? NULL : &enter_event,
             (f & 0x40) ? NULL : &terminate);
        break;
    }
    free(x);
    free(ind);
}

/* Every function with c == NULL: an importer's bug the FMU must survive. */
static void op_null_component(reader *r)
{
    fmi2ValueReference vr = 0;
    double d = 0;
    int i = 0;
    fmi2FMUstate s = NULL;
    size_t sz = 0;
    switch (rd_u8(r) % 14) {
    case 0: if (fmi2FreeInstance) fmi2FreeInstance(NULL); break;
    case 1: if (fmi2SetupExperiment) check_status(fmi2SetupExperiment(NULL, 0, 0, 0, 0, 1), "SetupExperiment(NULL)"); break;
    case 2: if (fmi2EnterInitializationMode) check_status(fmi2EnterInitializationMode(NULL), "EnterInit(NULL)"); break;
    case 3: if (fmi2ExitInitializationMode) check_status(fmi2ExitInitializationMode(NULL), "ExitInit(NULL)"); break;
    case 4: if (fmi2Terminate) check_status(fmi2Terminate(NULL), "Terminate(NULL)"); break;
    case 5: if (fmi2Reset) check_status(fmi2Reset(NULL), "Reset(NULL)"); break;
    case 6: if (fmi2GetReal) check_status(fmi2GetReal(NULL, &vr, 1, &d), "GetReal(NULL)"); break;
    case 7: if (fmi2SetInteger) check_status(fmi2SetInteger(NULL, &vr, 1, &i), "SetInteger(NULL)"); break;
    case 8: if (fmi2DoStep) check_status(fmi2DoStep(NULL, 0, 0.1, 1), "DoStep(NULL)"); break;
    case 9: if (fmi2GetFMUstate) check_status(fmi2GetFMUstate(NULL, &s), "GetFMUstate(NULL)"); break;
    case 10: if (fmi2SerializedFMUstateSize) check_status(fmi2SerializedFMUstateSize(NULL, NULL, &sz), "SerializedSize(NULL)"); break;
    case 11: if (fmi2SetDebugLogging) check_status(fmi2SetDebugLogging(NULL, 1, 0, NULL), "SetDebugLogging(NULL)"); break;
    case 12: if (fmi2GetVersion) (void)strlen(fmi2GetVersion()); break;
    default: if (fmi2GetTypesPlatform) (void)strlen(fmi2GetTypesPlatform()); break;
    }
    if (s != NULL)
        FAIL("fmi2GetFMUstate(NULL, ...) produced a state");
}

/* All Real/Integer/Boolean values of an instance, for bit-exact comparisons. */
typedef struct {
    double re[FMU_N_VARS + 1];
    int in[FMU_N_VARS + 1];
    int n_re, n_in;
} snapshot;

static int take_snapshot(harness *h, int slot, int outputs_only, snapshot *out)
{
    fmi2ValueReference vre[FMU_N_VARS + 1], vin[FMU_N_VARS + 1], vbo[FMU_N_VARS + 1];
    int nbo = 0, bo[FMU_N_VARS + 1];
    out->n_re = out->n_in = 0;
    for (int i = 0; i < FMU_N_VARS; i++) {
        if (outputs_only && fz_vars[i].causality != 'o')
            continue;
        if (fz_vars[i].type == 'R')
            vre[out->n_re++] = fz_vars[i].vr;
        else if (fz_vars[i].type == 'I')
            vin[out->n_in++] = fz_vars[i].vr;
        else if (fz_vars[i].type == 'B')
            vbo[nbo++] = fz_vars[i].vr;
    }
    fmi2ValueReference *xre = exact(vre, (size_t)out->n_re, sizeof *vre), *xin = exact(vin, (size_t)out->n_in, sizeof *vin),
                       *xbo = exact(vbo, (size_t)nbo, sizeof *vbo);
    double *re = exact(out->re, (size_t)out->n_re, sizeof(double));
    int *in = exact(out->in, (size_t)out->n_in, sizeof(int)), *b = exact(bo, (size_t)nbo, sizeof(int));
    int ok = CALL(h, slot, fmi2GetReal, xre, (size_t)out->n_re, re) == fmi2OK &&
             CALL(h, slot, fmi2GetInteger, xin, (size_t)out->n_in, in) == fmi2OK &&
             CALL(h, slot, fmi2GetBoolean, xbo, (size_t)nbo, b) == fmi2OK;
    memcpy(out->re, re, sizeof(double) * (size_t)out->n_re);
    memcpy(out->in, in, sizeof(int) * (size_t)out->n_in);
    memcpy(bo, b, sizeof(int) * (size_t)nbo);
    free(xre), free(xin), free(xbo), free(re), free(in), free(b);
    if (!ok)
        return -1;
    for (int i = 0; i < nbo; i++)
        out->in[out->n_in++] = bo[i];
    return 0;
}

static int same_snapshot(const snapshot *a, const snapshot *b)
{
    return a->n_re == b->n_re && a->n_in == b->n_in &&
           memcmp(a->re, b->re, sizeof(double) * (size_t)a->n_re) == 0 &&
           memcmp(a->in, b->in, sizeof(int) * (size_t)a->n_in) == 0;
}

/* Get a state, step k times, restore (directly and via serialize/deserialize), step again: the
 * outputs must be the same bits each time. */
static void op_replay_check(harness *h, reader *r, int slot)
{
    if (!CHECK_REPLAY || !FMU_CAN_GET_SET_STATE || h->type[slot] != fmi2CoSimulation || fmi2GetFMUstate == NULL)
        return;
    int k = 1 + rd_u8(r) % 8;
    double t0 = h->t[slot], dt = h->dt[slot];
    fmi2FMUstate s = NULL, s2 = NULL;
    snapshot ref, again;
    if (CALL(h, slot, fmi2GetFMUstate, &s) != fmi2OK)
        return;
    int ok = 1;
    for (int i = 0; i < k && ok; i++)
        ok = CALL(h, slot, fmi2DoStep, t0 + i * dt, dt, fmi2False) == fmi2OK;
    if (ok && take_snapshot(h, slot, 1, &ref) == 0) {
        for (int pass = 0; pass < 1 + FMU_CAN_SERIALIZE; pass++) {
            fmi2FMUstate use = s;
            if (pass == 1) { /* through the byte form, as when restoring in another process */
                size_t size = 0;
                if (CALL(h, slot, fmi2SerializedFMUstateSize, s, &size) != fmi2OK)
                    break;
                uint8_t *buf = malloc(size ? size : 1);
                fmi2Status st = CALL(h, slot, fmi2SerializeFMUstate, s, (fmi2Byte *)buf, size);
                if (st == fmi2OK)
                    st = CALL(h, slot, fmi2DeSerializeFMUstate, (const fmi2Byte *)buf, size, &s2);
                free(buf);
                if (st != fmi2OK)
                    FAIL("a state that fmi2GetFMUstate made does not survive serialize/deserialize");
                use = s2;
            }
            if (CALL(h, slot, fmi2SetFMUstate, use) != fmi2OK)
                FAIL("fmi2SetFMUstate refused a state from fmi2GetFMUstate of the same instance");
            int ok2 = 1;
            for (int i = 0; i < k && ok2; i++)
                ok2 = CALL(h, slot, fmi2DoStep, t0 + i * dt, dt, fmi2False) == fmi2OK;
            if (!ok2)
                FAIL("after fmi2SetFMUstate the same %d steps from t=%.17g no longer succeed (pass %d)", k, t0, pass);
            if (take_snapshot(h, slot, 1, &again) != 0 || !same_snapshot(&ref, &again))
                FAIL("restoring an FMU state does not replay bit-identically (pass %d, %d steps from t=%.17g)",
                     pass, k, t0);
        }
        h->t[slot] = t0 + k * dt;
    }
    CALL(h, slot, fmi2FreeFMUstate, &s);
    if (s2)
        CALL(h, slot, fmi2FreeFMUstate, &s2);
}

/* fmi2Reset, then initialise it and a fresh instance the same way: every value must agree. */
static void op_reset_check(harness *h, reader *r, int slot)
{
    (void)r;
    if (!CHECK_RESET || fmi2Reset == NULL || h->type[slot] != fmi2CoSimulation)
        return;
    if (CALL0(h, slot, fmi2Reset) != fmi2OK)
        return;
    h->t[slot] = 0.0;
    h->env[slot].errored = 0;
    harness tmp;
    memset(&tmp, 0, sizeof tmp);
    fmi2Component fresh = instantiate_valid(&tmp, -1, fmi2CoSimulation, &tmp.env[0], &tmp.cbs[0], 0);
    if (fresh == NULL)
        FAIL("a valid fmi2Instantiate returned NULL");
    tmp.c[0] = fresh;
    snapshot a, b;
    int ok = CALL(h, slot, fmi2SetupExperiment, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK &&
             CALL0(h, slot, fmi2EnterInitializationMode) == fmi2OK &&
             CALL0(h, slot, fmi2ExitInitializationMode) == fmi2OK && take_snapshot(h, slot, 0, &a) == 0;
    /* a fresh instance must initialise; the reset one was allowed to refuse above */
    if (CALL(&tmp, 0, fmi2SetupExperiment, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK ||
        CALL0(&tmp, 0, fmi2EnterInitializationMode) != fmi2OK || CALL0(&tmp, 0, fmi2ExitInitializationMode) != fmi2OK ||
        take_snapshot(&tmp, 0, 0, &b) != 0)
        FAIL("a fresh instance does not initialise with its start values");
    if (ok && !same_snapshot(&a, &b)) {
        for (int i = 0; i < a.n_re; i++)
            if (memcmp(&a.re[i], &b.re[i], sizeof(double)) != 0)
                fprintf(stderr, "reset check: real #%d: %.17g after reset, %.17g fresh\n", i, a.re[i], b.re[i]);
        FAIL("fmi2Reset does not restore the values of a fresh instance");
    }
    fmi2FreeInstance(fresh);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (fmi2Instantiate == NULL || fmi2FreeInstance == NULL)
        FAIL("fmi2Instantiate/fmi2FreeInstance not exported");
    reader r = {data, size};
    harness h;
    memset(&h, 0, sizeof h);
    clock_gettime(CLOCK_MONOTONIC, &h.t_start);
    g_live_allocs = 0;
    /* Most programs start from a valid instance so that the fuzzer gets past instantiate. */
    if ((rd_u8(&r) & 3) != 0) {
        h.c[0] = instantiate_valid(&h, 0, FMU_HAS_CS ? fmi2CoSimulation : fmi2ModelExchange, &h.env[0], &h.cbs[0], 0);
        h.type[0] = FMU_HAS_CS ? fmi2CoSimulation : fmi2ModelExchange;
        h.dt[0] = 0.01;
        if (h.c[0] == NULL)
            FAIL("a valid fmi2Instantiate returned NULL");
    }
    for (int op = 0; op < MAX_OPS && r.n > 0; op++) {
        uint8_t code = rd_u8(&r);
        int slot = code >> 7;
        code &= 0x7f;
        if (code % 32 == 0) {
            op_instantiate(&h, &r, slot);
            continue;
        }
        if (code % 32 == 31) {
            op_null_component(&r);
            continue;
        }
        if (h.c[slot] == NULL)
            continue; /* the harness never calls with a freed or missing instance */
        switch (code % 32) {
        case 1: free_slot(&h, slot); break;
        case 2: op_setup(&h, &r, slot); break;
        case 3: CALL0(&h, slot, fmi2EnterInitializationMode); break;
        case 4: CALL0(&h, slot, fmi2ExitInitializationMode); break;
        case 5: CALL0(&h, slot, fmi2Terminate); break;
        case 6:
            if (CALL0(&h, slot, fmi2Reset) <= fmi2Warning) {
                h.t[slot] = 0.0;
                h.env[slot].errored = 0;
            }
            break;
        case 7: case 8: op_set_real(&h, &r, slot); break;
        case 9: case 10: op_get_real(&h, &r, slot); break;
        case 11: op_set_int(&h, &r, slot, 0); break;
        case 12: op_get_int(&h, &r, slot, 0); break;
        case 13: op_set_int(&h, &r, slot, 1); break;
        case 14: op_get_int(&h, &r, slot, 1); break;
        case 15: op_string(&h, &r, slot); break;
        case 16: case 17: op_step(&h, &r, slot); break;
        case 18: op_steps(&h, &r, slot); break;
        case 19: op_get_state(&h, &r, slot); break;
        case 20: op_set_state(&h, &r, slot); break;
        case 21: op_free_state(&h, &r, slot); break;
        case 22: op_serialize(&h, &r, slot); break;
        case 23: op_deserialize(&h, &r, slot); break;
        case 24: op_debug_logging(&h, &r, slot); break;
        case 25: op_status(&h, &r, slot); break;
        case 26: op_derivatives(&h, &r, slot); break;
        case 27: op_model_exchange(&h, &r, slot); break;
        case 28: op_replay_check(&h, &r, slot); break;
        case 29: op_reset_check(&h, &r, slot); break;
        default: /* 30: the usual importer sequence, to reach stepping quickly */
            CALL(&h, slot, fmi2SetupExperiment, fmi2False, 0.0, 0.0, fmi2False, 0.0);
            CALL0(&h, slot, fmi2EnterInitializationMode);
            CALL0(&h, slot, fmi2ExitInitializationMode);
            h.t[slot] = 0.0;
            break;
        }
    }
    /* End of the program: free without terminate (allowed), states first as an importer must. */
    for (int s = 0; s < NSLOT; s++)
        free_slot(&h, s);
    free(h.ser);
    if (g_live_allocs != 0)
        FAIL("%ld blocks from allocateMemory not given back after fmi2FreeInstance", g_live_allocs);
    return 0;
}
