/*
 * Shared FMI 2.0 layer: every fmi2* function of Co-Simulation and Model Exchange, implemented once
 * for all FMUs of this repository.  The model plugs in through FMU_MODEL_SYMBOL (fmu_config.h,
 * generated), an fmu_model whose hooks are written in the model's glue file.
 *
 * Rules this file keeps (see fmus/README.md for the reasoning):
 *  - one heap block per instance, no mutable globals, nothing static but constant tables;
 *  - every entry point goes through enter(): instance sanity, call trace under logAll, and the
 *    allowed-states mask of the FMI 2.0 state machines ("illegal call sequence");
 *  - a call refused for its arguments changes nothing and leaves the state as it was; a failure of
 *    the model itself (bad parameters at initialization, a non-finite step) moves the instance to
 *    the Error state, from which fmi2Reset, fmi2SetFMUstate or fmi2FreeInstance recover;
 *  - errors are always passed to the logger; other messages only when their category is enabled;
 *  - internal code never calls an exported fmi2* function (an importer may have loaded another
 *    FMU's symbols globally, Reference-FMUs#215).
 */
#include <ctype.h>
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_config.h"
#include "fmu_layer.h"

extern const fmu_model FMU_MODEL_SYMBOL;

/* ---------------------------------------------------------------------------------------------- */
/* States of the FMI 2.0 state machines (CS: section 4.2.4, ME: section 3.2.3)                     */
/* ---------------------------------------------------------------------------------------------- */
enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT_MODE = 1 << 1,
    ST_EVENT_MODE = 1 << 2,     /* ME */
    ST_CONT_MODE = 1 << 3,      /* ME */
    ST_STEP_COMPLETE = 1 << 4,  /* CS */
    ST_STEP_FAILED = 1 << 5,    /* CS (never entered: we answer fmi2Error instead of fmi2Discard) */
    ST_TERMINATED = 1 << 6,
    ST_ERROR = 1 << 7
};

#define M_ANY (ST_INSTANTIATED | ST_INIT_MODE | ST_EVENT_MODE | ST_CONT_MODE | ST_STEP_COMPLETE | \
               ST_STEP_FAILED | ST_TERMINATED | ST_ERROR)
#define M_GET (ST_INIT_MODE | ST_EVENT_MODE | ST_CONT_MODE | ST_STEP_COMPLETE | ST_STEP_FAILED | \
               ST_TERMINATED | ST_ERROR)
#define M_SET_REAL (ST_INSTANTIATED | ST_INIT_MODE | ST_EVENT_MODE | ST_CONT_MODE | ST_STEP_COMPLETE)
#define M_SET_OTHER (ST_INSTANTIATED | ST_INIT_MODE | ST_EVENT_MODE | ST_STEP_COMPLETE)
#define M_TERMINATE (ST_EVENT_MODE | ST_CONT_MODE | ST_STEP_COMPLETE | ST_STEP_FAILED)
#define M_ME_STATES (ST_INIT_MODE | ST_EVENT_MODE | ST_CONT_MODE | ST_TERMINATED | ST_ERROR)
#define M_DERIVATIVES (ST_EVENT_MODE | ST_CONT_MODE | ST_TERMINATED | ST_ERROR)
#define M_NOMINALS (ST_INSTANTIATED | ST_EVENT_MODE | ST_CONT_MODE | ST_TERMINATED | ST_ERROR)
#define M_CS_STATUS (ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED)

/* Log categories, declared in every modelDescription.xml in this order. */
enum { LOG_EVENTS = 0, LOG_WARNING, LOG_ERROR, LOG_FATAL, LOG_ALL, LOG_N };
static const char *const log_category[LOG_N] = {"logEvents", "logStatusWarning", "logStatusError",
                                                "logStatusFatal", "logAll"};
#define LOG_MASK_ALL ((1u << LOG_N) - 1u)

#define INSTANCE_MAGIC 0x32494d46u /* "FMI2" */
#define MSG_LEN 512

/* Relative tolerance for currentCommunicationPoint against the FMU's own time: importers send
 * 0.30000000000000004 for 0.3 (t += h), which is 1.9e-16 relative; 1e-9 leaves room for 10^6
 * accumulated steps while still refusing a skipped or repeated step. */
#define COMM_POINT_RTOL 1e-9

struct fmu_instance {
    uint32_t magic;
    const fmu_model *model;
    fmi2CallbackFunctions cb;
    char *name;
    char *resource_dir;
    fmi2Type type;
    int state;
    unsigned log_mask;
    double time, start_time, stop_time, tolerance;
    int stop_defined, tol_defined;
    int initialized; /* model block built from the parameters */
    int dirty;       /* inputs/time/states changed since outputs were computed */
    void *vars;
    void *vars_backup;
    void *mdata;
};
typedef struct fmu_instance fmu_instance;

/* ---------------------------------------------------------------------------------------------- */
/* Logging                                                                                         */
/* ---------------------------------------------------------------------------------------------- */

/* The logger treats the message as a printf format and '#<type><vr>#' as a variable reference,
 * so a literal '%' or '#' (a path, an instance name) must be doubled. */
static void escape_message(const char *in, char *out, size_t out_len) {
    size_t j = 0;
    for (size_t i = 0; in[i] != '\0' && j + 2 < out_len; i++) {
        if (in[i] == '%' || in[i] == '#') out[j++] = in[i];
        out[j++] = in[i];
    }
    out[j] = '\0';
}

static void emit(const fmi2CallbackFunctions *cb, fmi2ComponentEnvironment env, const char *name,
                 unsigned mask, fmi2Status status, int category, const char *fmt, va_list ap) {
    char raw[MSG_LEN], esc[2 * MSG_LEN];
    if (cb == NULL || cb->logger == NULL) return;
    /* errors are not "debug logging": the standard wants them reported regardless */
    if (status < fmi2Error && !(mask & (1u << category))) return;
    vsnprintf(raw, sizeof raw, fmt, ap);
    escape_message(raw, esc, sizeof esc);
    cb->logger(env, name != NULL ? name : "", status, log_category[category], esc);
}

static void log_msg(const fmu_instance *c, fmi2Status status, int category, const char *fmt, ...) FMU_PRINTF_FORMAT(4, 5);
static void log_msg(const fmu_instance *c, fmi2Status status, int category, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    emit(&c->cb, c->cb.componentEnvironment, c->name, c->log_mask, status, category, fmt, ap);
    va_end(ap);
}

/* Before an instance exists (fmi2Instantiate failures). */
static void log_pre(const fmi2CallbackFunctions *cb, const char *name, const char *fmt, ...) FMU_PRINTF_FORMAT(3, 4);
static void log_pre(const fmi2CallbackFunctions *cb, const char *name, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    emit(cb, cb->componentEnvironment, name, 0u, fmi2Error, LOG_ERROR, fmt, ap);
    va_end(ap);
}

#define LOG_ERR(c, ...) log_msg((c), fmi2Error, LOG_ERROR, __VA_ARGS__)

void fmu_log_event(fmu_ctx *ctx, const char *fmt, ...) {
    va_list ap;
    if (ctx == NULL) return;
    va_start(ap, fmt);
    emit(&ctx->cb, ctx->cb.componentEnvironment, ctx->name, ctx->log_mask, fmi2OK, LOG_EVENTS, fmt, ap);
    va_end(ap);
}

void fmu_log_warning(fmu_ctx *ctx, const char *fmt, ...) {
    va_list ap;
    if (ctx == NULL) return;
    va_start(ap, fmt);
    emit(&ctx->cb, ctx->cb.componentEnvironment, ctx->name, ctx->log_mask, fmi2Warning, LOG_WARNING, fmt,
         ap);
    va_end(ap);
}

const char *fmu_resource_dir(const fmu_ctx *ctx) { return ctx != NULL ? ctx->resource_dir : NULL; }

int fmu_tolerance(const fmu_ctx *ctx, double *tol) {
    if (ctx == NULL || !ctx->tol_defined) return 0;
    if (tol != NULL) *tol = ctx->tolerance;
    return 1;
}

static const char *state_name(int state) {
    switch (state) {
    case ST_INSTANTIATED: return "Instantiated";
    case ST_INIT_MODE: return "InitializationMode";
    case ST_EVENT_MODE: return "EventMode";
    case ST_CONT_MODE: return "ContinuousTimeMode";
    case ST_STEP_COMPLETE: return "StepComplete";
    case ST_STEP_FAILED: return "StepFailed";
    case ST_TERMINATED: return "Terminated";
    case ST_ERROR: return "Error";
    default: return "?";
    }
}

/* ---------------------------------------------------------------------------------------------- */
/* Entry guard                                                                                     */
/* ---------------------------------------------------------------------------------------------- */

/* A component from another FMU built on this layer has the same magic but another model. */
static fmu_instance *as_instance(fmi2Component comp) {
    fmu_instance *c = (fmu_instance *)comp;
    if (c == NULL || c->magic != INSTANCE_MAGIC || c->model != &FMU_MODEL_SYMBOL) return NULL;
    return c;
}

/* need_type: fmi2ModelExchange / fmi2CoSimulation for interface-specific functions, -1 for any */
static int enter(fmu_instance *c, int mask, const char *fn, int need_type) {
    if (c == NULL) return 0; /* nothing to log with */
    if (c->log_mask & (1u << LOG_ALL)) log_msg(c, fmi2OK, LOG_ALL, "%s", fn);
    if (need_type >= 0 && (int)c->type != need_type) {
        LOG_ERR(c, "%s: not available for a %s instance", fn,
                c->type == fmi2CoSimulation ? "Co-Simulation" : "Model Exchange");
        return 0;
    }
    if (!(c->state & mask)) {
        LOG_ERR(c, "%s: illegal call sequence (instance is in state %s)", fn, state_name(c->state));
        return 0;
    }
    return 1;
}

#define ENTER(fn, mask)                                                                            \
    fmu_instance *c = as_instance(comp);                                                           \
    if (!enter(c, (mask), (fn), -1)) return fmi2Error

#define ENTER_CS(fn, mask)                                                                         \
    fmu_instance *c = as_instance(comp);                                                           \
    if (!enter(c, (mask), (fn), (int)fmi2CoSimulation)) return fmi2Error

#define ENTER_ME(fn, mask)                                                                         \
    fmu_instance *c = as_instance(comp);                                                           \
    if (!enter(c, (mask), (fn), (int)fmi2ModelExchange)) return fmi2Error

#define REQUIRE_PTR(fn, p)                                                                         \
    do {                                                                                           \
        if ((p) == NULL) {                                                                         \
            LOG_ERR(c, "%s: argument %s must not be NULL", fn, #p);                                \
            return fmi2Error;                                                                      \
        }                                                                                          \
    } while (0)

/* ---------------------------------------------------------------------------------------------- */
/* Helpers                                                                                         */
/* ---------------------------------------------------------------------------------------------- */

static void *mem_alloc(const fmi2CallbackFunctions *cb, size_t n) {
    return n == 0 ? NULL : cb->allocateMemory(1, n); /* calloc semantics: zeroed */
}

static void mem_free(const fmi2CallbackFunctions *cb, void *p) {
    if (p != NULL) cb->freeMemory(p);
}

static char *str_dup(const fmi2CallbackFunctions *cb, const char *s) {
    size_t n = strlen(s) + 1;
    char *d = (char *)mem_alloc(cb, n);
    if (d != NULL) memcpy(d, s, n);
    return d;
}

static const fmu_var_info *find_var(const fmu_model_desc *d, unsigned int vr) {
    size_t lo = 0, hi = d->n_vars;
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        if (d->vars[mid].vr == vr) return &d->vars[mid];
        if (d->vars[mid].vr < vr) lo = mid + 1;
        else hi = mid;
    }
    return NULL;
}

static const char *type_name(int t) {
    return t == FMU_REAL ? "Real" : t == FMU_INTEGER ? "Integer" : t == FMU_BOOLEAN ? "Boolean" : "String";
}

static double *real_at(void *vars, const fmu_var_info *v) { return (double *)((char *)vars + v->offset); }
static int *int_at(void *vars, const fmu_var_info *v) { return (int *)((char *)vars + v->offset); }

static int hex_val(int ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* Case-insensitive prefix test (URI schemes and host names are case-insensitive, RFC 3986). */
static int iprefix(const char *s, const char *prefix, size_t n) {
    for (size_t i = 0; i < n; i++)
        if (s[i] == '\0' || tolower((unsigned char)s[i]) != tolower((unsigned char)prefix[i])) return 0;
    return 1;
}

/* fmuResourceLocation -> local path.  Importers send file:///p, file:/p, file://localhost/p and
 * file:////p (seen in the wild); the path is percent-decoded exactly once.  Returns NULL (with the
 * reason in why) for what cannot be a local directory. */
static char *resource_path(const fmi2CallbackFunctions *cb, const char *uri, const char **why) {
    const char *p;
    char *out;
    size_t j = 0;
    *why = NULL;
    if (uri == NULL || uri[0] == '\0') return NULL;
    if (!iprefix(uri, "file:", 5)) {
        *why = "not a file: URI";
        return NULL;
    }
    p = uri + 5;
    if (p[0] == '/' && p[1] == '/') {
        const char *auth = p + 2;
        const char *slash = strchr(auth, '/');
        size_t alen = slash != NULL ? (size_t)(slash - auth) : strlen(auth);
        if (alen == 9 && iprefix(auth, "localhost", 9)) {
            p = auth + alen;
        } else if (alen == 0) {
            p = auth;
        } else {
            *why = "the URI names a remote host";
            return NULL;
        }
    }
    if (p[0] != '/') {
        *why = "the URI has no absolute path";
        return NULL;
    }
    while (p[0] == '/' && p[1] == '/') p++; /* file:////p: POSIX treats leading // as / here */
    out = (char *)mem_alloc(cb, strlen(p) + 1);
    if (out == NULL) {
        *why = "out of memory";
        return NULL;
    }
    for (size_t i = 0; p[i] != '\0'; i++) {
        int hi, lo;
        if (p[i] == '%' && (hi = hex_val((unsigned char)p[i + 1])) >= 0 &&
            (lo = hex_val((unsigned char)p[i + 2])) >= 0) {
            char ch = (char)(hi * 16 + lo);
            if (ch == '\0') {
                mem_free(cb, out);
                *why = "the URI encodes a NUL character";
                return NULL;
            }
            out[j++] = ch;
            i += 2;
        } else {
            out[j++] = p[i];
        }
    }
    out[j] = '\0';
    return out;
}

/* Build the model block from the parameters (check, then init). -1 with the reason logged. */
static int build_model(fmu_instance *c, const char *fn) {
    char msg[MSG_LEN] = "";
    const fmu_model *M = c->model;
    if (M->check != NULL && M->check(c->vars, msg, sizeof msg) != 0) {
        LOG_ERR(c, "%s: invalid parameters: %s", fn, msg[0] ? msg : "(no reason given)");
        return -1;
    }
    memset(c->mdata, 0, M->model_size);
    if (M->init(c, c->mdata, c->vars, c->time, msg, sizeof msg) != 0) {
        LOG_ERR(c, "%s: initialization failed: %s", fn, msg[0] ? msg : "(no reason given)");
        return -1;
    }
    c->initialized = 1;
    c->dirty = 1;
    return 0;
}

/* Outputs the importer reads must be finite: OMSimulator aborts on NaN, and a NaN fed to the next
 * FMU spreads silently.  0 (logged, outputs marked stale so every read reports it) if one is not. */
static int outputs_finite(fmu_instance *c, const char *fn) {
    const fmu_model_desc *d = c->model->desc;
    for (size_t i = 0; i < d->n_vars; i++) {
        const fmu_var_info *v = &d->vars[i];
        if (v->type == FMU_REAL && v->causality == FMU_CAUS_OUTPUT && !isfinite(*real_at(c->vars, v))) {
            LOG_ERR(c, "%s: output %s = %g is not finite at t = %.17g (an input or parameter far outside "
                       "the model's range?)",
                    fn, v->name, *real_at(c->vars, v), c->time);
            c->dirty = 1;
            return 0;
        }
    }
    return 1;
}

/* Make vars' outputs current: build the model lazily in initialization mode, push inputs, pull
 * outputs. */
static int refresh(fmu_instance *c, const char *fn) {
    if (c->state == ST_INIT_MODE && !c->initialized && build_model(c, fn) != 0) return -1;
    if (c->initialized && c->dirty) {
        c->model->inputs(c->mdata, c->vars);
        c->model->outputs(c->mdata, c->vars, c->time);
        c->dirty = 0;
        if (!outputs_finite(c, fn)) return -1;
    }
    return 0;
}

static void free_instance(fmu_instance *c) {
    fmi2CallbackFunctions cb = c->cb;
    mem_free(&cb, c->vars);
    mem_free(&cb, c->vars_backup);
    mem_free(&cb, c->mdata);
    mem_free(&cb, c->name);
    mem_free(&cb, c->resource_dir);
    c->magic = 0; /* a later call with this dangling pointer is refused if the memory survives */
    mem_free(&cb, c);
}

static void reset_instance(fmu_instance *c) {
    const fmu_model *M = c->model;
    M->desc->set_start(c->vars);
    memset(c->mdata, 0, M->model_size);
    c->time = c->start_time = 0.0;
    c->stop_time = 0.0;
    c->tolerance = 0.0;
    c->stop_defined = c->tol_defined = 0;
    c->initialized = 0;
    c->dirty = 1;
    c->state = ST_INSTANTIATED;
}

/* ---------------------------------------------------------------------------------------------- */
/* Instance-independent functions                                                                  */
/* ---------------------------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

/* ---------------------------------------------------------------------------------------------- */
/* Creation and destruction                                                                        */
/* ---------------------------------------------------------------------------------------------- */

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    const fmu_model *M = &FMU_MODEL_SYMBOL;
    const fmu_model_desc *d = M->desc;
    fmu_instance *c;
    const char *why = NULL;
    (void)visible; /* no user interface */

    if (functions == NULL || functions->logger == NULL) return NULL; /* nobody to tell */
    if (functions->allocateMemory == NULL || functions->freeMemory == NULL) {
        log_pre(functions, instanceName, "fmi2Instantiate: allocateMemory and freeMemory must not be NULL");
        return NULL;
    }
    if (instanceName == NULL || instanceName[0] == '\0') {
        log_pre(functions, instanceName, "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, d->guid) != 0) {
        log_pre(functions, instanceName,
                "fmi2Instantiate: GUID %s does not match %s of this %s binary (modelDescription.xml "
                "and binary from different builds?)",
                fmuGUID != NULL ? fmuGUID : "(NULL)", d->guid, d->model_identifier);
        return NULL;
    }
    if (!((fmuType == fmi2CoSimulation && d->has_cs) || (fmuType == fmi2ModelExchange && d->has_me))) {
        log_pre(functions, instanceName, "fmi2Instantiate: fmuType %d is not supported by %s (%s%s%s)",
                (int)fmuType, d->model_identifier, d->has_me ? "ModelExchange" : "",
                d->has_me && d->has_cs ? ", " : "", d->has_cs ? "CoSimulation" : "");
        return NULL;
    }

    c = (fmu_instance *)mem_alloc(functions, sizeof *c);
    if (c == NULL) {
        log_pre(functions, instanceName, "fmi2Instantiate: out of memory");
        return NULL;
    }
    c->magic = INSTANCE_MAGIC;
    c->model = M;
    c->cb = *functions; /* the importer's struct need not outlive this call */
    c->type = fmuType;
    c->log_mask = loggingOn ? LOG_MASK_ALL : 0u;
    c->name = str_dup(functions, instanceName);
    c->vars = mem_alloc(functions, d->vars_size);
    c->vars_backup = mem_alloc(functions, d->vars_size);
    c->mdata = mem_alloc(functions, M->model_size > 0 ? M->model_size : 1);
    if (c->name == NULL || c->vars == NULL || c->vars_backup == NULL || c->mdata == NULL) {
        log_pre(functions, instanceName, "fmi2Instantiate: out of memory");
        free_instance(c);
        return NULL;
    }
    c->resource_dir = resource_path(functions, fmuResourceLocation, &why);
    if (why != NULL)
        log_msg(c, fmi2Warning, LOG_WARNING, "fmi2Instantiate: ignoring fmuResourceLocation '%s': %s",
                fmuResourceLocation, why);
    else if (c->resource_dir != NULL)
        log_msg(c, fmi2OK, LOG_EVENTS, "fmi2Instantiate: resources at '%s'", c->resource_dir);
    reset_instance(c);
    log_msg(c, fmi2OK, LOG_EVENTS, "fmi2Instantiate: %s %s instance '%s'", d->model_identifier,
            fmuType == fmi2CoSimulation ? "Co-Simulation" : "Model Exchange", instanceName);
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    fmu_instance *c = as_instance(comp);
    if (c == NULL) return; /* NULL, foreign or already freed */
    if (c->log_mask & (1u << LOG_ALL)) log_msg(c, fmi2OK, LOG_ALL, "fmi2FreeInstance");
    free_instance(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    unsigned listed = 0u;
    ENTER("fmi2SetDebugLogging", M_ANY);
    if (nCategories > 0 && categories == NULL) {
        LOG_ERR(c, "fmi2SetDebugLogging: categories must not be NULL when nCategories = %zu", nCategories);
        return fmi2Error;
    }
    for (size_t i = 0; i < nCategories; i++) {
        int k;
        for (k = 0; k < LOG_N; k++)
            if (categories[i] != NULL && strcmp(categories[i], log_category[k]) == 0) break;
        if (k == LOG_N) {
            LOG_ERR(c, "fmi2SetDebugLogging: unknown log category '%s' (declared: logEvents, "
                       "logStatusWarning, logStatusError, logStatusFatal, logAll)",
                    categories[i] != NULL ? categories[i] : "(NULL)");
            return fmi2Error;
        }
        listed |= (k == LOG_ALL) ? LOG_MASK_ALL : (1u << k);
    }
    if (nCategories == 0) c->log_mask = loggingOn ? LOG_MASK_ALL : 0u;
    else if (loggingOn) c->log_mask = listed; /* "only the listed categories" */
    else c->log_mask &= ~listed;
    return fmi2OK;
}

/* ---------------------------------------------------------------------------------------------- */
/* Initialization, termination, reset                                                              */
/* ---------------------------------------------------------------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ENTER("fmi2SetupExperiment", ST_INSTANTIATED);
    if (!isfinite(startTime)) {
        LOG_ERR(c, "fmi2SetupExperiment: startTime = %g is not finite", startTime);
        return fmi2Error;
    }
    if (toleranceDefined && !(isfinite(tolerance) && tolerance > 0.0)) {
        /* some importers pass toleranceDefined with 0 when they have none: harmless, so not refused */
        log_msg(c, fmi2Warning, LOG_WARNING, "fmi2SetupExperiment: ignoring tolerance = %g (not finite and > 0)",
                tolerance);
        toleranceDefined = fmi2False;
    }
    /* stopTime is garbage (libcosim once sent NaN) unless stopTimeDefined */
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime)) {
        LOG_ERR(c, "fmi2SetupExperiment: stopTime = %g must be finite and >= startTime = %g", stopTime,
                startTime);
        return fmi2Error;
    }
    c->tol_defined = toleranceDefined ? 1 : 0;
    c->tolerance = toleranceDefined ? tolerance : 0.0;
    c->start_time = c->time = startTime;
    c->stop_defined = stopTimeDefined ? 1 : 0;
    c->stop_time = stopTimeDefined ? stopTime : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    ENTER("fmi2EnterInitializationMode", ST_INSTANTIATED);
    c->time = c->start_time;
    c->initialized = 0;
    c->state = ST_INIT_MODE;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    ENTER("fmi2ExitInitializationMode", ST_INIT_MODE);
    if (!c->initialized && build_model(c, "fmi2ExitInitializationMode") != 0) {
        c->state = ST_ERROR;
        return fmi2Error;
    }
    c->dirty = 1;
    if (refresh(c, "fmi2ExitInitializationMode") != 0) {
        c->state = ST_ERROR;
        return fmi2Error;
    }
    c->state = c->type == fmi2CoSimulation ? ST_STEP_COMPLETE : ST_EVENT_MODE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    ENTER("fmi2Terminate", M_TERMINATE);
    refresh(c, "fmi2Terminate"); /* final values stay readable */
    c->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    ENTER("fmi2Reset", M_ANY);
    reset_instance(c);
    return fmi2OK;
}

/* ---------------------------------------------------------------------------------------------- */
/* Getters and setters                                                                             */
/* ---------------------------------------------------------------------------------------------- */

/* The variable vr of the given type (-1: String, of which there are none), or NULL, logged. */
static const fmu_var_info *typed_var(const fmu_instance *c, const char *fn, int type, unsigned int vr) {
    const fmu_var_info *v = find_var(c->model->desc, vr);
    if (v == NULL) {
        LOG_ERR(c, "%s: unknown value reference %u", fn, vr);
        return NULL;
    }
    if (v->type != type) {
        LOG_ERR(c, "%s: %s (vr %u) is a %s variable, not %s", fn, v->name, vr, type_name(v->type),
                type_name(type));
        return NULL;
    }
    return v;
}

/* Common checks of fmi2Get*: 0 if the values may be read. */
static int get_prologue(fmu_instance *c, const char *fn, int type, const fmi2ValueReference vr[], size_t nvr,
                        const void *value) {
    if (nvr == 0) return 0;
    if (vr == NULL || value == NULL) {
        LOG_ERR(c, "%s: vr[] and value[] must not be NULL when nvr = %zu", fn, nvr);
        return -1;
    }
    for (size_t i = 0; i < nvr; i++)
        if (typed_var(c, fn, type, vr[i]) == NULL) return -1;
    return refresh(c, fn);
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ENTER("fmi2GetReal", M_GET);
    if (get_prologue(c, "fmi2GetReal", FMU_REAL, vr, nvr, value) != 0) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) value[i] = *real_at(c->vars, find_var(c->model->desc, vr[i]));
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    ENTER("fmi2GetInteger", M_GET);
    if (get_prologue(c, "fmi2GetInteger", FMU_INTEGER, vr, nvr, value) != 0) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) value[i] = *int_at(c->vars, find_var(c->model->desc, vr[i]));
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    ENTER("fmi2GetBoolean", M_GET);
    if (get_prologue(c, "fmi2GetBoolean", FMU_BOOLEAN, vr, nvr, value) != 0) return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        value[i] = *int_at(c->vars, find_var(c->model->desc, vr[i])) ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    ENTER("fmi2GetString", M_GET);
    /* no String variables: any vr is unknown */
    if (get_prologue(c, "fmi2GetString", -1, vr, nvr, value) != 0) return fmi2Error;
    return fmi2OK;
}

/* Why v cannot be set now, or NULL if it can (FMI 2.0 section 3.2.3 / 4.2.4 tables). */
static const char *not_settable(const fmu_instance *c, const fmu_var_info *v) {
    int before_init = c->state == ST_INSTANTIATED || c->state == ST_INIT_MODE;
    if (v->variability == FMU_VAR_CONSTANT) return "is a constant";
    if (v->causality == FMU_CAUS_INPUT) {
        if (c->state == ST_CONT_MODE && v->variability != FMU_VAR_CONTINUOUS)
            return "is a discrete input and can only be set in event mode";
        return NULL;
    }
    if (before_init) {
        if (v->initial == FMU_INIT_EXACT || v->initial == FMU_INIT_APPROX) return NULL;
        return v->causality == FMU_CAUS_OUTPUT ? "is an output" : "is calculated by the model";
    }
    if (v->causality == FMU_CAUS_PARAMETER) {
        if (v->variability == FMU_VAR_TUNABLE && c->state != ST_CONT_MODE) return NULL;
        return v->variability == FMU_VAR_TUNABLE
                   ? "is a tunable parameter and can only be changed in event mode"
                   : "is a fixed parameter and cannot be changed after initialization";
    }
    return v->causality == FMU_CAUS_OUTPUT ? "is an output" : "is calculated by the model";
}

/* Validates everything before changing anything: a refused call leaves the instance as it was. */
static fmi2Status set_values(fmu_instance *c, const char *fn, int type, const fmi2ValueReference vr[],
                             size_t nvr, const void *values) {
    const fmu_model *M = c->model;
    int tunable = 0;
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || values == NULL) {
        LOG_ERR(c, "%s: vr[] and value[] must not be NULL when nvr = %zu", fn, nvr);
        return fmi2Error;
    }
    for (size_t i = 0; i < nvr; i++) {
        const fmu_var_info *v = typed_var(c, fn, type, vr[i]);
        const char *why;
        double x = 0.0;
        if (v == NULL) return fmi2Error;
        if ((why = not_settable(c, v)) != NULL) {
            LOG_ERR(c, "%s: %s %s (state %s)", fn, v->name, why, state_name(c->state));
            return fmi2Error;
        }
        if (type == FMU_REAL) {
            x = ((const fmi2Real *)values)[i];
            if (!isfinite(x)) {
                LOG_ERR(c, "%s: refusing non-finite value %g for %s", fn, x, v->name);
                return fmi2Error;
            }
        } else if (type == FMU_INTEGER) {
            x = (double)((const fmi2Integer *)values)[i];
        }
        if (type != FMU_BOOLEAN && ((v->has_min && x < v->min) || (v->has_max && x > v->max))) {
            LOG_ERR(c, "%s: %s = %.17g is outside its declared range [%g, %g]", fn, v->name, x,
                    v->has_min ? v->min : -HUGE_VAL, v->has_max ? v->max : HUGE_VAL);
            return fmi2Error;
        }
        if (v->causality == FMU_CAUS_PARAMETER && !(c->state == ST_INSTANTIATED || c->state == ST_INIT_MODE))
            tunable = 1;
    }
    if (tunable) memcpy(c->vars_backup, c->vars, M->desc->vars_size);
    for (size_t i = 0; i < nvr; i++) {
        const fmu_var_info *v = find_var(M->desc, vr[i]);
        if (type == FMU_REAL) *real_at(c->vars, v) = ((const fmi2Real *)values)[i];
        else if (type == FMU_INTEGER) *int_at(c->vars, v) = ((const fmi2Integer *)values)[i];
        else *int_at(c->vars, v) = ((const fmi2Boolean *)values)[i] ? 1 : 0;
        if (v->causality != FMU_CAUS_INPUT && c->state == ST_INIT_MODE) c->initialized = 0;
    }
    if (tunable && M->check != NULL) {
        char msg[MSG_LEN] = "";
        if (M->check(c->vars, msg, sizeof msg) != 0) {
            memcpy(c->vars, c->vars_backup, M->desc->vars_size);
            LOG_ERR(c, "%s: refused, the parameters would be invalid: %s", fn, msg);
            return fmi2Error;
        }
    }
    c->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ENTER("fmi2SetReal", M_SET_REAL);
    return set_values(c, "fmi2SetReal", FMU_REAL, vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    ENTER("fmi2SetInteger", M_SET_OTHER);
    return set_values(c, "fmi2SetInteger", FMU_INTEGER, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    ENTER("fmi2SetBoolean", M_SET_OTHER);
    return set_values(c, "fmi2SetBoolean", FMU_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    ENTER("fmi2SetString", M_SET_OTHER);
    return set_values(c, "fmi2SetString", -1, vr, nvr, value);
}

/* ---------------------------------------------------------------------------------------------- */
/* FMU state: one contiguous, pointer-free block, so serialisation is a copy                       */
/* ---------------------------------------------------------------------------------------------- */

#define SNAP_MAGIC "FMU2SNAP"
#define SNAP_LAYOUT 2u
#define SNAP_BYTE_ORDER 0x01020304u

typedef struct {
    char magic[8];
    uint32_t byte_order;   /* reads differently on a machine of the other endianness */
    uint32_t layout;       /* SNAP_LAYOUT */
    uint64_t total_size;   /* whole block, header included */
    uint64_t vars_offset, vars_size;
    uint64_t model_offset, model_size;
    uint64_t checksum;     /* FNV-1a over vars and model: catches truncated, padded, flipped bytes */
    char guid[64];         /* the model's GUID, NUL-padded */
    char model_identifier[64];
    int32_t fmu_type, fsm_state, initialized, dirty, stop_defined, tol_defined;
    double time, start_time, stop_time, tolerance;
} snap_header;

static size_t align16(size_t n) { return (n + 15u) & ~(size_t)15u; }

static size_t snap_vars_offset(void) { return align16(sizeof(snap_header)); }
static size_t snap_model_offset(const fmu_model *M) { return align16(snap_vars_offset() + M->desc->vars_size); }
static size_t snap_size(const fmu_model *M) { return snap_model_offset(M) + align16(M->model_size); }

static uint64_t fnv1a(uint64_t h, const unsigned char *p, size_t n) {
    for (size_t i = 0; i < n; i++) {
        h ^= p[i];
        h *= 1099511628211u;
    }
    return h;
}

static uint64_t snap_checksum(const fmu_model *M, const unsigned char *blk) {
    uint64_t h = 14695981039346656037u;
    h = fnv1a(h, blk + snap_vars_offset(), M->desc->vars_size);
    return fnv1a(h, blk + snap_model_offset(M), M->model_size);
}

/* The stored state is one legal bit of this interface type, and a state past initialization has
 * a built model block (only those are checked by the model's check_state, and stepping or
 * reading an unbuilt block would run the model on zeros).  The bit test is done in unsigned
 * arithmetic: the word comes from a file, and st - 1 overflows for INT32_MIN (finding H4). */
static int valid_fsm_state(int32_t st, int32_t type, int32_t initialized) {
    const uint32_t u = (uint32_t)st;
    const uint32_t common = ST_INSTANTIATED | ST_INIT_MODE | ST_TERMINATED | ST_ERROR;
    const uint32_t own = type == (int32_t)fmi2CoSimulation ? (ST_STEP_COMPLETE | ST_STEP_FAILED)
                                                           : (ST_EVENT_MODE | ST_CONT_MODE);
    const uint32_t built = ST_EVENT_MODE | ST_CONT_MODE | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED;
    if (u == 0u || (u & (u - 1u)) != 0u || (u & (common | own)) == 0u) return 0; /* one legal bit */
    return !(u & built) || initialized == 1;
}

/* Check that a block is a state of this model and interface type, fully: every header field, the
 * checksum, the values of the variables, and the model's own check of its block.  Bytes may come
 * from a file or another process, so nothing in them is trusted before this passed. */
static int snap_valid(const fmu_instance *c, const void *blk, size_t size, const char **why, char *msg,
                      size_t msg_len) {
    snap_header h;
    const fmu_model *M = c->model;
    const unsigned char *b = (const unsigned char *)blk;
    if (size < sizeof h) {
        *why = "too short to be an FMU state";
        return 0;
    }
    memcpy(&h, blk, sizeof h); /* the byte array need not be aligned */
    if (memcmp(h.magic, SNAP_MAGIC, 8) != 0) *why = "not an FMU state of this layer (bad magic)";
    else if (h.byte_order != SNAP_BYTE_ORDER) *why = "written on a machine of other byte order";
    else if (h.layout != SNAP_LAYOUT) *why = "written by another layout version";
    else if (memchr(h.guid, '\0', sizeof h.guid) == NULL || strcmp(h.guid, M->desc->guid) != 0)
        *why = "belongs to another model or GUID";
    else if (h.total_size != snap_size(M) || size < snap_size(M) || h.vars_size != M->desc->vars_size ||
             h.model_size != M->model_size || h.vars_offset != snap_vars_offset() ||
             h.model_offset != snap_model_offset(M))
        *why = "its sizes or offsets do not match this model";
    else if (h.fmu_type != (int32_t)c->type) *why = "was taken from an instance of the other fmuType";
    else if (!valid_fsm_state(h.fsm_state, h.fmu_type, h.initialized) || (h.initialized & ~1) || (h.dirty & ~1) ||
             (h.stop_defined & ~1) || (h.tol_defined & ~1) || !isfinite(h.time) || !isfinite(h.start_time) ||
             !isfinite(h.stop_time) || !isfinite(h.tolerance))
        *why = "its header holds impossible values";
    else if (snap_checksum(M, b) != h.checksum) *why = "its content is damaged (checksum mismatch)";
    else {
        /* the variables must be values fmi2Set* would have accepted */
        const fmu_model_desc *d = M->desc;
        const unsigned char *vars = b + snap_vars_offset();
        for (size_t i = 0; i < d->n_vars; i++) {
            const fmu_var_info *v = &d->vars[i];
            double x;
            if (v->type == FMU_REAL) {
                memcpy(&x, vars + v->offset, sizeof x);
                if (!isfinite(x) && (v->causality == FMU_CAUS_INPUT || v->causality == FMU_CAUS_PARAMETER)) {
                    snprintf(msg, msg_len, "%s is not finite", v->name);
                    *why = msg;
                    return 0;
                }
            } else {
                int k;
                memcpy(&k, vars + v->offset, sizeof k);
                x = (double)k;
            }
            if (v->type != FMU_BOOLEAN && ((v->has_min && x < v->min) || (v->has_max && x > v->max))) {
                snprintf(msg, msg_len, "%s = %g is outside its declared range", v->name, x);
                *why = msg;
                return 0;
            }
        }
        if (h.initialized && M->desc->check_state != NULL) {
            /* a copy: the block may be unaligned (serialized bytes) */
            void *tmp = mem_alloc(&c->cb, M->model_size > 0 ? M->model_size : 1);
            int bad;
            char reason[MSG_LEN / 2] = ""; /* a one-line reason; leaves msg room for the prefix */
            if (tmp == NULL) {
                *why = "out of memory";
                return 0;
            }
            memcpy(tmp, b + snap_model_offset(M), M->model_size);
            bad = M->desc->check_state(tmp, reason, sizeof reason) != 0;
            mem_free(&c->cb, tmp);
            if (bad) {
                snprintf(msg, msg_len, "holds an impossible model state: %s", reason);
                *why = msg;
                return 0;
            }
        }
        return 1;
    }
    return 0;
}

static void snap_fill(const fmu_instance *c, unsigned char *blk) {
    snap_header h;
    const fmu_model *M = c->model;
    memset(&h, 0, sizeof h);
    memcpy(h.magic, SNAP_MAGIC, 8);
    h.byte_order = SNAP_BYTE_ORDER;
    h.layout = SNAP_LAYOUT;
    h.total_size = snap_size(M);
    h.vars_offset = snap_vars_offset();
    h.vars_size = M->desc->vars_size;
    h.model_offset = snap_model_offset(M);
    h.model_size = M->model_size;
    strncpy(h.guid, M->desc->guid, sizeof h.guid - 1);
    strncpy(h.model_identifier, M->desc->model_identifier, sizeof h.model_identifier - 1);
    h.fmu_type = (int32_t)c->type;
    h.fsm_state = c->state;
    h.initialized = c->initialized;
    h.dirty = c->dirty;
    h.stop_defined = c->stop_defined;
    h.tol_defined = c->tol_defined;
    h.time = c->time;
    h.start_time = c->start_time;
    h.stop_time = c->stop_time;
    h.tolerance = c->tolerance;
    memset(blk, 0, snap_size(M)); /* padding included: same state, same bytes */
    memcpy(blk + h.vars_offset, c->vars, h.vars_size);
    memcpy(blk + h.model_offset, c->mdata, h.model_size);
    h.checksum = snap_checksum(M, blk);
    memcpy(blk, &h, sizeof h);
}

/* Only after snap_valid: offsets and sizes are this model's, not the stored ones. */
static void snap_restore(fmu_instance *c, const unsigned char *blk) {
    snap_header h;
    const fmu_model *M = c->model;
    memcpy(&h, blk, sizeof h);
    memcpy(c->vars, blk + snap_vars_offset(), M->desc->vars_size);
    memcpy(c->mdata, blk + snap_model_offset(M), M->model_size);
    c->state = h.fsm_state;
    c->initialized = h.initialized;
    c->dirty = h.dirty;
    c->stop_defined = h.stop_defined;
    c->tol_defined = h.tol_defined;
    c->time = h.time;
    c->start_time = h.start_time;
    c->stop_time = h.stop_time;
    c->tolerance = h.tolerance;
}

/* snap_valid, with the reason logged as "<fn>: <what> <reason>". */
static int state_arg_valid(const fmu_instance *c, const char *fn, const char *what, const void *blk, size_t size) {
    const char *why = "";
    char msg[MSG_LEN];
    if (snap_valid(c, blk, size, &why, msg, sizeof msg)) return 1;
    LOG_ERR(c, "%s: %s %s", fn, what, why);
    return 0;
}

#define M_FMUSTATE (M_ANY)

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    unsigned char *blk;
    ENTER("fmi2GetFMUstate", M_FMUSTATE);
    REQUIRE_PTR("fmi2GetFMUstate", FMUstate);
    blk = (unsigned char *)(*FMUstate);
    if (blk != NULL) { /* the standard lets the importer pass a state to be overwritten */
        if (!state_arg_valid(c, "fmi2GetFMUstate", "*FMUstate is not NULL and", blk, snap_size(c->model)))
            return fmi2Error;
    } else {
        blk = (unsigned char *)mem_alloc(&c->cb, snap_size(c->model));
        if (blk == NULL) {
            LOG_ERR(c, "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
    }
    snap_fill(c, blk);
    *FMUstate = blk;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate) {
    ENTER("fmi2SetFMUstate", M_FMUSTATE);
    REQUIRE_PTR("fmi2SetFMUstate", FMUstate);
    if (!state_arg_valid(c, "fmi2SetFMUstate", "the state", FMUstate, snap_size(c->model))) return fmi2Error;
    snap_restore(c, (const unsigned char *)FMUstate);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    ENTER("fmi2FreeFMUstate", M_FMUSTATE);
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    mem_free(&c->cb, *FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size) {
    ENTER("fmi2SerializedFMUstateSize", M_FMUSTATE);
    REQUIRE_PTR("fmi2SerializedFMUstateSize", FMUstate);
    REQUIRE_PTR("fmi2SerializedFMUstateSize", size);
    if (!state_arg_valid(c, "fmi2SerializedFMUstateSize", "the state", FMUstate, snap_size(c->model))) return fmi2Error;
    *size = snap_size(c->model);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size) {
    ENTER("fmi2SerializeFMUstate", M_FMUSTATE);
    REQUIRE_PTR("fmi2SerializeFMUstate", FMUstate);
    REQUIRE_PTR("fmi2SerializeFMUstate", serializedState);
    if (!state_arg_valid(c, "fmi2SerializeFMUstate", "the state", FMUstate, snap_size(c->model))) return fmi2Error;
    if (size < snap_size(c->model)) {
        LOG_ERR(c, "fmi2SerializeFMUstate: size = %zu, need %zu (fmi2SerializedFMUstateSize)", size,
                snap_size(c->model));
        return fmi2Error;
    }
    memcpy(serializedState, FMUstate, snap_size(c->model));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    void *blk;
    ENTER("fmi2DeSerializeFMUstate", M_FMUSTATE);
    REQUIRE_PTR("fmi2DeSerializeFMUstate", serializedState);
    REQUIRE_PTR("fmi2DeSerializeFMUstate", FMUstate);
    if (!state_arg_valid(c, "fmi2DeSerializeFMUstate", "the bytes", serializedState, size)) return fmi2Error;
    blk = mem_alloc(&c->cb, snap_size(c->model));
    if (blk == NULL) {
        LOG_ERR(c, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    memcpy(blk, serializedState, snap_size(c->model));
    *FMUstate = blk; /* always a new state: the argument is an output */
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    ENTER("fmi2GetDirectionalDerivative", M_GET);
    LOG_ERR(c, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative=\"false\")");
    return fmi2Error;
}

/* ---------------------------------------------------------------------------------------------- */
/* Co-Simulation                                                                                   */
/* ---------------------------------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)order, (void)value;
    ENTER_CS("fmi2SetRealInputDerivatives", ST_INSTANTIATED | ST_INIT_MODE | ST_STEP_COMPLETE);
    if (nvr == 0) return fmi2OK;
    LOG_ERR(c, "fmi2SetRealInputDerivatives: inputs are held over a step (canInterpolateInputs=\"false\")");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)order, (void)value;
    ENTER_CS("fmi2GetRealOutputDerivatives", ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED | ST_ERROR);
    if (nvr == 0) return fmi2OK;
    LOG_ERR(c, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=\"0\")");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    const double tc = currentCommunicationPoint, h = communicationStepSize;
    char msg[MSG_LEN] = "";
    double tol;
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER_CS("fmi2DoStep", ST_STEP_COMPLETE);
    if (!isfinite(tc) || !isfinite(h) || h <= 0.0) {
        LOG_ERR(c, "fmi2DoStep: need a finite currentCommunicationPoint and communicationStepSize > 0, got "
                   "t = %g, h = %g",
                tc, h);
        return fmi2Error;
    }
    tol = COMM_POINT_RTOL * fmax(fmax(fabs(tc), fabs(c->time)), h);
    if (fabs(tc - c->time) > tol) {
        LOG_ERR(c, "fmi2DoStep: currentCommunicationPoint = %.17g does not match the FMU time %.17g "
                   "(relative tolerance %g): a skipped or repeated step?",
                tc, c->time, COMM_POINT_RTOL);
        return fmi2Error;
    }
    if (c->stop_defined && tc + h > c->stop_time + COMM_POINT_RTOL * fmax(fabs(c->stop_time), h)) {
        LOG_ERR(c, "fmi2DoStep: step to t = %.17g goes beyond the stopTime %.17g of fmi2SetupExperiment", tc + h,
                c->stop_time);
        return fmi2Error;
    }
    if (c->dirty) c->model->inputs(c->mdata, c->vars);
    if (c->model->do_step(c, c->mdata, tc, h, msg, sizeof msg) != 0) {
        LOG_ERR(c, "fmi2DoStep: step from t = %.17g with h = %g failed: %s", tc, h, msg);
        c->state = ST_ERROR;
        return fmi2Error;
    }
    c->time = tc + h;
    c->model->outputs(c->mdata, c->vars, c->time);
    c->dirty = 0;
    if (!outputs_finite(c, "fmi2DoStep")) {
        c->state = ST_ERROR;
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
    ENTER_CS("fmi2CancelStep", ST_STEP_COMPLETE | ST_STEP_FAILED);
    LOG_ERR(c, "fmi2CancelStep: fmi2DoStep always completes synchronously (canRunAsynchronuously=\"false\")");
    return fmi2Error;
}

/* A status kind the FMU does not provide: fmi2Discard, as the standard asks. */
static fmi2Status status_unavailable(const fmu_instance *c, const char *fn, fmi2StatusKind s) {
    log_msg(c, fmi2Discard, LOG_WARNING, "%s: status kind %d is not available", fn, (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    ENTER_CS("fmi2GetStatus", M_CS_STATUS);
    REQUIRE_PTR("fmi2GetStatus", value);
    if (s == fmi2DoStepStatus) { /* steps never pend: the last one completed */
        *value = fmi2OK;
        return fmi2OK;
    }
    return status_unavailable(c, "fmi2GetStatus", s);
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    ENTER_CS("fmi2GetRealStatus", M_CS_STATUS);
    REQUIRE_PTR("fmi2GetRealStatus", value);
    if (s == fmi2LastSuccessfulTime) {
        *value = c->time;
        return fmi2OK;
    }
    return status_unavailable(c, "fmi2GetRealStatus", s);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value) {
    (void)value;
    ENTER_CS("fmi2GetIntegerStatus", M_CS_STATUS);
    return status_unavailable(c, "fmi2GetIntegerStatus", s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    ENTER_CS("fmi2GetBooleanStatus", M_CS_STATUS);
    REQUIRE_PTR("fmi2GetBooleanStatus", value);
    if (s == fmi2Terminated) { /* the model never asks to end the simulation */
        *value = fmi2False;
        return fmi2OK;
    }
    return status_unavailable(c, "fmi2GetBooleanStatus", s);
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    (void)value;
    ENTER_CS("fmi2GetStringStatus", M_CS_STATUS);
    return status_unavailable(c, "fmi2GetStringStatus", s);
}

/* ---------------------------------------------------------------------------------------------- */
/* Model Exchange                                                                                  */
/* ---------------------------------------------------------------------------------------------- */

/* Checks of an ME array argument `arr` of n entries (the count argument `n_name`, `noun` what the
 * model has `expected` of): 1 if arr may be used, 0 if n = 0 (nothing to do), -1 (logged) if n is
 * not the model's count or arr is NULL. */
static int me_array(const fmu_instance *c, const char *fn, const char *arr_name, const void *arr,
                    const char *n_name, size_t n, size_t expected, const char *noun) {
    if (n != expected) {
        LOG_ERR(c, "%s: %s = %zu, the model has %zu %s", fn, n_name, n, expected, noun);
        return -1;
    }
    if (n == 0) return 0;
    if (arr == NULL) {
        LOG_ERR(c, "%s: argument %s must not be NULL", fn, arr_name);
        return -1;
    }
    return 1;
}

/* In an entry point: return fmi2OK for an empty array, fmi2Error for a bad one. */
#define ME_ARRAY(fn, arr, n, expected, noun)                                                       \
    do {                                                                                           \
        const int ok_ = me_array(c, (fn), #arr, (arr), #n, (n), (expected), (noun));               \
        if (ok_ <= 0) return ok_ == 0 ? fmi2OK : fmi2Error;                                        \
    } while (0)

fmi2Status fmi2EnterEventMode(fmi2Component comp) {
    ENTER_ME("fmi2EnterEventMode", ST_EVENT_MODE | ST_CONT_MODE);
    c->state = ST_EVENT_MODE;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *eventInfo) {
    double t_next = 0.0;
    int has_next = 0;
    ENTER_ME("fmi2NewDiscreteStates", ST_EVENT_MODE);
    REQUIRE_PTR("fmi2NewDiscreteStates", eventInfo);
    if (c->dirty) c->model->inputs(c->mdata, c->vars);
    if (c->model->event_update != NULL)
        has_next = c->model->event_update(c, c->mdata, c->time, &t_next);
    c->model->outputs(c->mdata, c->vars, c->time);
    c->dirty = 0;
    if (!outputs_finite(c, "fmi2NewDiscreteStates")) {
        c->state = ST_ERROR;
        return fmi2Error;
    }
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = has_next ? fmi2True : fmi2False;
    eventInfo->nextEventTime = has_next ? t_next : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp) {
    ENTER_ME("fmi2EnterContinuousTimeMode", ST_EVENT_MODE);
    c->state = ST_CONT_MODE;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER_ME("fmi2CompletedIntegratorStep", ST_CONT_MODE);
    REQUIRE_PTR("fmi2CompletedIntegratorStep", enterEventMode);
    REQUIRE_PTR("fmi2CompletedIntegratorStep", terminateSimulation);
    *enterEventMode = fmi2False; /* no step events: faults are time events */
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time) {
    ENTER_ME("fmi2SetTime", ST_EVENT_MODE | ST_CONT_MODE);
    if (!isfinite(time)) {
        LOG_ERR(c, "fmi2SetTime: time = %g is not finite", time);
        return fmi2Error;
    }
    c->time = time;
    c->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t nx) {
    const fmu_model *M;
    ENTER_ME("fmi2SetContinuousStates", ST_CONT_MODE);
    M = c->model;
    ME_ARRAY("fmi2SetContinuousStates", x, nx, M->desc->n_states, "states");
    for (size_t i = 0; i < nx; i++) {
        if (!isfinite(x[i])) {
            LOG_ERR(c, "fmi2SetContinuousStates: refusing non-finite value %g for state %zu", x[i], i);
            return fmi2Error;
        }
    }
    M->set_states(c->mdata, x);
    c->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real derivatives[], size_t nx) {
    const fmu_model *M;
    char msg[MSG_LEN] = "";
    ENTER_ME("fmi2GetDerivatives", M_DERIVATIVES);
    M = c->model;
    ME_ARRAY("fmi2GetDerivatives", derivatives, nx, M->desc->n_states, "states");
    if (refresh(c, "fmi2GetDerivatives") != 0) return fmi2Error;
    if (M->derivatives(c->mdata, c->time, derivatives, msg, sizeof msg) != 0) {
        LOG_ERR(c, "fmi2GetDerivatives: at t = %.17g: %s", c->time, msg);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real eventIndicators[], size_t ni) {
    ENTER_ME("fmi2GetEventIndicators", M_ME_STATES);
    ME_ARRAY("fmi2GetEventIndicators", eventIndicators, ni, c->model->desc->n_event_indicators,
             "event indicators");
    /* the fmu_model hooks have no event-indicator function: a spec declaring some cannot be served */
    LOG_ERR(c, "fmi2GetEventIndicators: the layer has no event-indicator hook for %zu indicators", ni);
    return fmi2Error;
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx) {
    const fmu_model *M;
    ENTER_ME("fmi2GetContinuousStates", M_ME_STATES);
    M = c->model;
    ME_ARRAY("fmi2GetContinuousStates", x, nx, M->desc->n_states, "states");
    if (refresh(c, "fmi2GetContinuousStates") != 0) return fmi2Error;
    M->get_states(c->mdata, x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real x_nominal[], size_t nx) {
    const fmu_model *M;
    ENTER_ME("fmi2GetNominalsOfContinuousStates", M_NOMINALS);
    M = c->model;
    ME_ARRAY("fmi2GetNominalsOfContinuousStates", x_nominal, nx, M->desc->n_states, "states");
    if (M->nominals != NULL) {
        M->nominals(c->mdata, x_nominal);
    } else {
        for (size_t i = 0; i < nx; i++) x_nominal[i] = 1.0;
    }
    return fmi2OK;
}
