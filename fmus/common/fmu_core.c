/*
 * The FMI-type-free part of the layers (fmu_core.h says what and why).  Rules both layers keep
 * through it (fmus/README.md has the reasoning):
 *  - one heap block per instance, no mutable globals, nothing static but constant tables;
 *  - every entry point goes through fmu_enter(): instance sanity, call trace under logAll, and
 *    the allowed-states mask of the state machines ("illegal call sequence");
 *  - a call refused for its arguments changes nothing and leaves the state as it was; a failure of
 *    the model itself (bad parameters at initialization, a non-finite step) moves the instance to
 *    the Error state, from which reset, set-FMU-state or free-instance recover;
 *  - errors are always passed to the logger; other messages only when their category is enabled.
 */
#include "fmu_core.h"

#include <ctype.h>
#include <float.h>
#include <math.h>
#include <stdbool.h>
#include <stdio.h>
#include <string.h>


const char *const fmu_log_category[LOG_N] = {"logEvents", "logStatusWarning", "logStatusError", "logStatusFatal",
                                             "logAll"};

/* ---------------------------------------------------------------------------------------------- */
/* Logging                                                                                         */
/* ---------------------------------------------------------------------------------------------- */

void fmu_vlog(const fmu_instance *c, int status, int category, const char *fmt, va_list ap) {
    char raw[FMU_MSG_LEN];
    if (c == NULL || c->emit == NULL) return;
    /* errors are not "debug logging": the standard wants them reported regardless */
    if (status < FMU_ERROR && !(c->log_mask & (1u << category))) return;
    vsnprintf(raw, sizeof raw, fmt, ap);
    c->emit(c, status, fmu_log_category[category], raw);
}

void fmu_logf(const fmu_instance *c, int status, int category, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fmu_vlog(c, status, category, fmt, ap);
    va_end(ap);
}

void fmu_log_event(fmu_ctx *ctx, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fmu_vlog(ctx, FMU_OK, LOG_EVENTS, fmt, ap);
    va_end(ap);
}

void fmu_log_warning(fmu_ctx *ctx, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fmu_vlog(ctx, FMU_WARNING, LOG_WARNING, fmt, ap);
    va_end(ap);
}

const char *fmu_resource_dir(const fmu_ctx *ctx) { return ctx != NULL ? ctx->resource_dir : NULL; }

int fmu_tolerance(const fmu_ctx *ctx, double *tol) {
    if (ctx == NULL || !ctx->tol_defined) return 0;
    if (tol != NULL) *tol = ctx->tolerance;
    return 1;
}

const char *fmu_state_name(const fmu_instance *c, int state) {
    switch (state) {
    case ST_INSTANTIATED: return "Instantiated";
    case ST_INIT_MODE: return "InitializationMode";
    case ST_EVENT_MODE: return "EventMode";
    case ST_CONT_MODE: return "ContinuousTimeMode";
    case ST_STEP_COMPLETE: return c->generation == 3 ? "StepMode" : "StepComplete";
    case ST_STEP_FAILED: return "StepFailed";
    case ST_TERMINATED: return "Terminated";
    case ST_ERROR: return "Error";
    default: return "?";
    }
}

/* ---------------------------------------------------------------------------------------------- */
/* Entry guard                                                                                     */
/* ---------------------------------------------------------------------------------------------- */

/* need_type: FMU_IF_ME / FMU_IF_CS for interface-specific functions, -1 for any */
int fmu_enter_checked(fmu_instance *c, int mask, const char *fn, int need_type) {
    if (c == NULL) return 0; /* nothing to log with */
    if (c->log_mask & (1u << LOG_ALL)) fmu_logf(c, FMU_OK, LOG_ALL, "%s", fn);
    if (need_type >= 0 && (int)c->type != need_type) {
        LOG_ERR(c, "%s: not available for a %s instance", fn,
                c->type == FMU_IF_CS ? "Co-Simulation" : "Model Exchange");
        return 0;
    }
    if (!(c->state & mask)) {
        LOG_ERR(c, "%s: illegal call sequence (instance is in state %s)", fn, fmu_state_name(c, c->state));
        return 0;
    }
    return 1;
}

void *fmu_alloc(const fmu_instance *c, size_t n) {
    return n == 0 ? NULL : c->alloc(1, n); /* calloc semantics: zeroed */
}

void fmu_free(const fmu_instance *c, void *p) {
    if (p != NULL) c->dealloc(p);
}

static char *str_dup(void *(*alloc)(size_t, size_t), const char *s) {
    size_t n = strlen(s) + 1;
    char *d = (char *)alloc(1, n);
    if (d != NULL) memcpy(d, s, n);
    return d;
}

/* The table is sorted by vr, and ours number their variables 1..N without gaps: the row is then
 * at vr - vars[0].vr, checked, before the binary search of any other numbering. */
static inline const fmu_var_info *fmu_var_at(const fmu_model_desc *d, unsigned int vr) {
    if (d->n_vars > 0) {
        const size_t i = (size_t)(vr - d->vars[0].vr); /* wraps for vr < vars[0].vr: i >= n_vars */
        if (i < d->n_vars && d->vars[i].vr == vr) return &d->vars[i];
    }
    return fmu_find_var(d, vr);
}

const fmu_var_info *fmu_find_var(const fmu_model_desc *d, unsigned int vr) {
    size_t lo = 0, hi = d->n_vars;
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        if (d->vars[mid].vr == vr) return &d->vars[mid];
        if (d->vars[mid].vr < vr) lo = mid + 1;
        else hi = mid;
    }
    return NULL;
}

const char *fmu_type_name(const fmu_instance *c, int t) {
    if (c->generation == 3)
        return t == FMU_REAL ? "Float64" : t == FMU_INTEGER ? "Int32" : t == FMU_BOOLEAN ? "Boolean" : "other";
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
char *fmu_resource_path(void *(*alloc)(size_t, size_t), void (*dealloc)(void *), const char *uri, const char **why) {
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
    out = (char *)alloc(1, strlen(p) + 1);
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
                dealloc(out);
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
    char msg[FMU_MSG_LEN] = "";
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
int fmu_outputs_finite(fmu_instance *c, const char *fn) {
    const fmu_model_desc *d = c->model->desc;
    if (fmu_outputs_sum_finite(c)) return 1;
    /* element by element, to name the output (or to find them all finite after an overflow) */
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
int fmu_refresh(fmu_instance *c, const char *fn) {
    if (c->state == ST_INIT_MODE && !c->initialized && build_model(c, fn) != 0) return -1;
    if (c->initialized && c->dirty) {
        c->model->inputs(c->mdata, c->vars);
        c->model->outputs(c->mdata, c->vars, c->time);
        c->dirty = 0;
        if (!fmu_outputs_finite(c, fn)) return -1;
    }
    return 0;
}

void fmu_free_instance(fmu_instance *c) {
    fmu_free(c, c->vars);
    fmu_free(c, c->vars_backup);
    fmu_free(c, c->mdata);
    fmu_free(c, c->slot);
    fmu_free(c, c->name);
    fmu_free(c, c->resource_dir);
    c->magic = 0; /* a later call with this dangling pointer is refused if the memory survives */
    c->dealloc(c);
}

void fmu_reset_instance(fmu_instance *c) {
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

/* The variable vr of the given type (-1: String, of which there are none), or NULL, logged. */
const fmu_var_info *fmu_typed_var(const fmu_instance *c, const char *fn, int type, unsigned int vr) {
    const fmu_var_info *v = fmu_var_at(c->model->desc, vr);
    if (v == NULL) {
        LOG_ERR(c, "%s: unknown value reference %u", fn, vr);
        return NULL;
    }
    if (v->type != type) {
        LOG_ERR(c, "%s: %s (vr %u) is a %s variable, not %s", fn, v->name, vr, fmu_type_name(c, v->type),
                fmu_type_name(c, type));
        return NULL;
    }
    return v;
}

/* Common checks of the getters: 0 if the values may be read. */
int fmu_get_prologue(fmu_instance *c, const char *fn, int type, const unsigned int vr[], size_t nvr,
                        const void *value) {
    if (nvr == 0) return 0;
    if (vr == NULL || value == NULL) {
        LOG_ERR(c, "%s: vr[] and value[] must not be NULL when nvr = %zu", fn, nvr);
        return -1;
    }
    for (size_t i = 0; i < nvr; i++)
        if (fmu_typed_var(c, fn, type, vr[i]) == NULL) return -1;
    return fmu_refresh(c, fn);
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
/* Element i of an importer's value array (an int32 and a 0/1 are exact in a double). */
static double elem_at(const void *values, size_t i, fmu_elem el) {
    switch (el) {
    case EL_DOUBLE: return ((const double *)values)[i];
    case EL_INT: return (double)((const int *)values)[i];
    default: return ((const bool *)values)[i] ? 1.0 : 0.0;
    }
}

void fmu_get_values(const fmu_instance *c, const unsigned int vr[], size_t nvr, void *value, fmu_elem el) {
    for (size_t i = 0; i < nvr; i++) {
        const fmu_var_info *v = fmu_var_at(c->model->desc, vr[i]);
        if (el == EL_DOUBLE) ((double *)value)[i] = *real_at(c->vars, v);
        else if (el == EL_INT) ((int *)value)[i] = *int_at(c->vars, v);
        else ((bool *)value)[i] = *int_at(c->vars, v) != 0;
    }
}

/* Up to this many value references a getter or setter keeps the offsets its check found, rather
 * than looking every vr up a second time for the copy. */
#define FAST_N 16


/* 1 if every vr[i] is in the direct table with (entry & mask) == want, their offsets in off[];
 * 0 if one is not (the caller then takes the general path, which knows why). */
FMU_HOT int fmu_slots_match(const fmu_instance *c, const unsigned int vr[], size_t nvr, uint32_t mask, uint32_t want,
                            size_t off[]) {
    const uint32_t *slot = c->slot;
    const size_t n = c->n_slot;
    for (size_t i = 0; i < nvr; i++) {
        uint32_t e;
        if (vr[i] >= n) return 0;
        e = slot[vr[i]];
        if ((e & mask) != want) return 0;
        off[i] = e >> FMU_SLOT_OFFSET_SHIFT;
    }
    return 1;
}

int fmu_get(fmu_instance *c, const char *fn, int type, const unsigned int vr[], size_t nvr, void *value,
            fmu_elem el) {
    size_t off[FAST_N];
    if (nvr == 0) return FMU_OK;
    if (vr != NULL && value != NULL && type >= 0) {
        if (!fmu_outputs_stale(c) && fmu_get_current(c, type, vr, nvr, value, el)) return FMU_OK;
        if (fmu_outputs_stale(c) && nvr <= FAST_N && fmu_slots_match(c, vr, nvr, FMU_SLOT_TYPE, (uint32_t)type, off)) {
            if (fmu_refresh(c, fn) != 0) return FMU_ERROR;
            for (size_t i = 0; i < nvr; i++) {
                const char *p = (const char *)c->vars + off[i];
                if (el == EL_DOUBLE) ((double *)value)[i] = *(const double *)(const void *)p;
                else if (el == EL_INT) ((int *)value)[i] = *(const int *)(const void *)p;
                else ((bool *)value)[i] = *(const int *)(const void *)p != 0;
            }
            return FMU_OK;
        }
    }
    /* anything else, and every refusal with its reason */
    if (fmu_get_prologue(c, fn, type, vr, nvr, value) != 0) return FMU_ERROR;
    fmu_get_values(c, vr, nvr, value, el);
    return FMU_OK;
}

int fmu_api_get_real(fmu_instance *c, const char *fn, const unsigned int vr[], size_t nvr, double value[]) {
    if (!fmu_enter(c, M_GET, fn, -1)) return FMU_ERROR;
    return fmu_get(c, fn, FMU_REAL, vr, nvr, value, EL_DOUBLE);
}

FMU_HOT int fmu_set_plain_inputs(fmu_instance *c, const unsigned int vr[], size_t nvr, const double x[]) {
    size_t off[FAST_N];
    double acc = 0.0;
    if (fmu_set_plain_run(c, vr, nvr, x)) return 1;
    if (nvr > FAST_N || !fmu_slots_match(c, vr, nvr, FMU_SLOT_TYPE | FMU_SLOT_PLAIN_INPUT,
                                         FMU_REAL | FMU_SLOT_PLAIN_INPUT, off))
        return 0;
    for (size_t i = 0; i < nvr; i++) acc += x[i] * 0.0;
    if (acc != 0.0) return 0;
    for (size_t i = 0; i < nvr; i++) *(double *)(void *)((char *)c->vars + off[i]) = x[i];
    c->dirty = 1;
    return 1;
}

int fmu_api_set_real(fmu_instance *c, const char *fn, const unsigned int vr[], size_t nvr, const double value[]) {
    if (!fmu_enter(c, M_SET_REAL, fn, -1)) return FMU_ERROR;
    return fmu_set(c, fn, FMU_REAL, vr, nvr, value, EL_DOUBLE);
}

int fmu_set_values(fmu_instance *c, const char *fn, int type, const unsigned int vr[], size_t nvr, const void *values,
                   fmu_elem el) {
    const fmu_model *M = c->model;
    int tunable = 0;
    if (nvr == 0) return 0;
    if (vr == NULL || values == NULL) {
        LOG_ERR(c, "%s: vr[] and value[] must not be NULL when nvr = %zu", fn, nvr);
        return -1;
    }
    if (type == FMU_REAL && el == EL_DOUBLE && c->state != ST_CONT_MODE &&
        fmu_set_plain_inputs(c, vr, nvr, (const double *)values))
        return 0;
    for (size_t i = 0; i < nvr; i++) {
        const fmu_var_info *v = fmu_typed_var(c, fn, type, vr[i]);
        const char *why;
        double x = 0.0;
        if (v == NULL) return -1;
        if ((why = not_settable(c, v)) != NULL) {
            LOG_ERR(c, "%s: %s %s (state %s)", fn, v->name, why, fmu_state_name(c, c->state));
            return -1;
        }
        if (type == FMU_REAL) {
            x = elem_at(values, i, el);
            if (!isfinite(x)) {
                LOG_ERR(c, "%s: refusing non-finite value %g for %s", fn, x, v->name);
                return -1;
            }
        } else if (type == FMU_INTEGER) {
            x = elem_at(values, i, el);
        }
        if (type != FMU_BOOLEAN && ((v->has_min && x < v->min) || (v->has_max && x > v->max))) {
            LOG_ERR(c, "%s: %s = %.17g is outside its declared range [%g, %g]", fn, v->name, x,
                    v->has_min ? v->min : -HUGE_VAL, v->has_max ? v->max : HUGE_VAL);
            return -1;
        }
        if (v->causality == FMU_CAUS_PARAMETER && !(c->state == ST_INSTANTIATED || c->state == ST_INIT_MODE))
            tunable = 1;
    }
    if (tunable) memcpy(c->vars_backup, c->vars, M->desc->vars_size);
    for (size_t i = 0; i < nvr; i++) {
        const fmu_var_info *v = fmu_var_at(M->desc, vr[i]);
        if (type == FMU_REAL) *real_at(c->vars, v) = elem_at(values, i, el);
        else if (type == FMU_INTEGER) *int_at(c->vars, v) = (int)elem_at(values, i, el);
        else *int_at(c->vars, v) = elem_at(values, i, el) != 0.0 ? 1 : 0;
        if (v->causality != FMU_CAUS_INPUT && c->state == ST_INIT_MODE) c->initialized = 0;
    }
    if (tunable && M->check != NULL) {
        char msg[FMU_MSG_LEN] = "";
        if (M->check(c->vars, msg, sizeof msg) != 0) {
            memcpy(c->vars, c->vars_backup, M->desc->vars_size);
            LOG_ERR(c, "%s: refused, the parameters would be invalid: %s", fn, msg);
            return -1;
        }
    }
    c->dirty = 1;
    return 0;
}

int fmu_set(fmu_instance *c, const char *fn, int type, const unsigned int vr[], size_t nvr, const void *values,
            fmu_elem el) {
    return fmu_set_values(c, fn, type, vr, nvr, values, el) == 0 ? FMU_OK : FMU_ERROR;
}

/* ---------------------------------------------------------------------------------------------- */
/* FMU state: one contiguous, pointer-free block, so serialisation is a copy                       */
/* ---------------------------------------------------------------------------------------------- */

/* The generation is in the magic: a state of the other layer is refused as foreign. */
static const char *snap_magic(const fmu_instance *c) { return c->generation == 3 ? "FMU3SNAP" : "FMU2SNAP"; }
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
    const uint32_t own = type == (int32_t)FMU_IF_CS ? (ST_STEP_COMPLETE | ST_STEP_FAILED)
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
    if (memcmp(h.magic, snap_magic(c), 8) != 0) *why = "not an FMU state of this layer (bad magic)";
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
            void *tmp = fmu_alloc(c, M->model_size > 0 ? M->model_size : 1);
            int bad;
            char reason[FMU_MSG_LEN / 2] = ""; /* a one-line reason; leaves msg room for the prefix */
            if (tmp == NULL) {
                *why = "out of memory";
                return 0;
            }
            memcpy(tmp, b + snap_model_offset(M), M->model_size);
            bad = M->desc->check_state(tmp, reason, sizeof reason) != 0;
            fmu_free(c, tmp);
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
    memcpy(h.magic, snap_magic(c), 8);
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
int fmu_snap_valid_arg(const fmu_instance *c, const char *fn, const char *what, const void *blk, size_t size) {
    const char *why = "";
    char msg[FMU_MSG_LEN];
    if (snap_valid(c, blk, size, &why, msg, sizeof msg)) return 1;
    LOG_ERR(c, "%s: %s %s", fn, what, why);
    return 0;
}


int fmu_set_debug_logging(fmu_instance *c, const char *fn, int logging_on, size_t n, const char *const categories[]) {
    unsigned listed = 0u;
    if (n > 0 && categories == NULL) {
        LOG_ERR(c, "%s: categories must not be NULL when nCategories = %zu", fn, n);
        return -1;
    }
    for (size_t i = 0; i < n; i++) {
        int k;
        for (k = 0; k < LOG_N; k++)
            if (categories[i] != NULL && strcmp(categories[i], fmu_log_category[k]) == 0) break;
        if (k == LOG_N) {
            LOG_ERR(c, "%s: unknown log category '%s' (declared: logEvents, logStatusWarning, logStatusError, "
                       "logStatusFatal, logAll)",
                    fn, categories[i] != NULL ? categories[i] : "(NULL)");
            return -1;
        }
        listed |= (k == LOG_ALL) ? LOG_MASK_ALL : (1u << k);
    }
    if (n == 0) c->log_mask = logging_on ? LOG_MASK_ALL : 0u;
    else if (logging_on) c->log_mask = listed; /* "only the listed categories" */
    else c->log_mask &= ~listed;
    return 0;
}

fmu_instance *fmu_new_instance(const fmu_model *M, int generation, void *(*alloc)(size_t, size_t),
                               void (*dealloc)(void *), const char *name, int type, int logging_on, void *env,
                               void (*logger)(void), fmu_emit_fn emit) {
    const fmu_model_desc *d = M->desc;
    fmu_instance *c = (fmu_instance *)alloc(1, sizeof *c);
    if (c == NULL) return NULL;
    c->magic = FMU_INSTANCE_MAGIC;
    c->generation = generation;
    c->model = M;
    c->env = env;
    c->logger = logger;
    c->emit = emit;
    c->alloc = alloc;
    c->dealloc = dealloc;
    c->type = type;
    c->log_mask = logging_on ? LOG_MASK_ALL : 0u;
    c->name = str_dup(alloc, name);
    c->vars = fmu_alloc(c, d->vars_size);
    c->vars_backup = fmu_alloc(c, d->vars_size);
    c->mdata = fmu_alloc(c, M->model_size > 0 ? M->model_size : 1);
    /* a table of max vr + 1 entries, if that is not much more than the variables */
    c->n_slot = d->n_vars > 0 && d->vars[d->n_vars - 1].vr < 4 * d->n_vars + 64 ? d->vars[d->n_vars - 1].vr + 1u : 0u;
    c->slot = (uint32_t *)fmu_alloc(c, (c->n_slot > 0 ? c->n_slot : 1) * sizeof(uint32_t));
    if (c->name == NULL || c->vars == NULL || c->vars_backup == NULL || c->mdata == NULL || c->slot == NULL) {
        fmu_free_instance(c);
        return NULL;
    }
    /* the direct value-reference table, indexed by vr (our vrs are 1..N; a sparse numbering gets
     * none), and the runs of consecutive vrs with the same flags and adjacent values */
    for (size_t k = 0; k < c->n_slot; k++) c->slot[k] = FMU_SLOT_NONE;
    for (size_t i = 0; i < d->n_vars; i++) {
        const fmu_var_info *v = &d->vars[i];
        const int plain = v->type == FMU_REAL && v->causality == FMU_CAUS_INPUT &&
                          v->variability != FMU_VAR_CONSTANT && !v->has_min && !v->has_max;
        if (v->vr < c->n_slot && v->type <= FMU_BOOLEAN && v->offset <= FMU_SLOT_OFFSET_MAX)
            c->slot[v->vr] = (uint32_t)v->offset << FMU_SLOT_OFFSET_SHIFT | 1u << 3 | v->type |
                             (plain ? FMU_SLOT_PLAIN_INPUT : 0u);
    }
    for (size_t k = c->n_slot; k-- > 1;) {
        const uint32_t e = c->slot[k - 1], next = c->slot[k];
        const size_t size = (e & FMU_SLOT_TYPE) == FMU_REAL ? sizeof(double) : sizeof(int);
        if (e != FMU_SLOT_NONE && next != FMU_SLOT_NONE && (e & 7u) == (next & 7u) &&
            (next >> FMU_SLOT_OFFSET_SHIFT) == (e >> FMU_SLOT_OFFSET_SHIFT) + size && FMU_SLOT_RUN(next) < 255u)
            c->slot[k - 1] = (e & ~(0xffu << 3)) | (FMU_SLOT_RUN(next) + 1u) << 3;
    }
    /* the Real outputs as runs of adjacent doubles, for the summed finiteness check */
    c->n_out_runs = 0;
    for (size_t i = 0; i < d->n_vars && c->n_out_runs <= FMU_OUT_RUNS; i++) {
        const fmu_var_info *v = &d->vars[i];
        size_t *last = c->n_out_runs > 0 ? c->out_run[c->n_out_runs - 1] : NULL;
        if (v->type != FMU_REAL || v->causality != FMU_CAUS_OUTPUT) continue;
        if (last != NULL && v->offset == last[0] + last[1] * sizeof(double)) {
            last[1]++;
        } else if (c->n_out_runs++ < FMU_OUT_RUNS) {
            c->out_run[c->n_out_runs - 1][0] = v->offset;
            c->out_run[c->n_out_runs - 1][1] = 1;
        }
    }
    if (c->n_out_runs > 0 && c->n_out_runs <= FMU_OUT_RUNS) {
        c->out_p = (const double *)(const void *)((const char *)c->vars + c->out_run[0][0]);
        c->out_n = c->out_run[0][1];
    }
    fmu_reset_instance(c);
    return c;
}

/* ---------------------------------------------------------------------------------------------- */
/* Initialization and stepping                                                                     */
/* ---------------------------------------------------------------------------------------------- */

int fmu_setup(fmu_instance *c, const char *fn, int tol_defined, double tol, double start, int stop_defined,
              double stop) {
    if (!isfinite(start)) {
        LOG_ERR(c, "%s: startTime = %g is not finite", fn, start);
        return -1;
    }
    if (tol_defined && !(isfinite(tol) && tol > 0.0)) {
        /* some importers pass toleranceDefined with 0 when they have none: harmless, so not refused */
        fmu_logf(c, FMU_WARNING, LOG_WARNING, "%s: ignoring tolerance = %g (not finite and > 0)", fn, tol);
        tol_defined = 0;
    }
    /* stopTime is garbage (libcosim once sent NaN) unless stopTimeDefined */
    if (stop_defined && !(isfinite(stop) && stop >= start)) {
        LOG_ERR(c, "%s: stopTime = %g must be finite and >= startTime = %g", fn, stop, start);
        return -1;
    }
    c->tol_defined = tol_defined ? 1 : 0;
    c->tolerance = tol_defined ? tol : 0.0;
    c->start_time = c->time = start;
    c->stop_defined = stop_defined ? 1 : 0;
    c->stop_time = stop_defined ? stop : 0.0;
    return 0;
}

int fmu_exit_init(fmu_instance *c, const char *fn) {
    if (!c->initialized && build_model(c, fn) != 0) {
        c->state = ST_ERROR;
        return -1;
    }
    c->dirty = 1;
    if (fmu_refresh(c, fn) != 0) {
        c->state = ST_ERROR;
        return -1;
    }
    c->state = c->type == FMU_IF_CS ? ST_STEP_COMPLETE : ST_EVENT_MODE;
    return 0;
}

int fmu_do_step(fmu_instance *c, const char *fn, double tc, double h) { return fmu_do_step_common(c, fn, tc, h); }

int fmu_api_do_step(fmu_instance *c, const char *fn, double tc, double h) {
    if (!fmu_enter(c, ST_STEP_COMPLETE, fn, FMU_IF_CS)) return FMU_ERROR;
    return fmu_do_step(c, fn, tc, h) == 0 ? FMU_OK : FMU_ERROR;
}

/* ---------------------------------------------------------------------------------------------- */
/* Model Exchange                                                                                  */
/* ---------------------------------------------------------------------------------------------- */

int fmu_me_array(const fmu_instance *c, const char *fn, const char *arr_name, const void *arr, const char *n_name,
                 size_t n, size_t expected, const char *noun) {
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

int fmu_event_update(fmu_instance *c, const char *fn, int *has_next, double *t_next) {
    *has_next = 0;
    *t_next = 0.0;
    if (c->dirty) c->model->inputs(c->mdata, c->vars);
    if (c->model->event_update != NULL) *has_next = c->model->event_update(c, c->mdata, c->time, t_next);
    c->model->outputs(c->mdata, c->vars, c->time);
    c->dirty = 0;
    if (!fmu_outputs_finite(c, fn)) {
        c->state = ST_ERROR;
        return -1;
    }
    if (!*has_next) *t_next = 0.0;
    return 0;
}

int fmu_set_time(fmu_instance *c, const char *fn, double t) {
    if (!isfinite(t)) {
        LOG_ERR(c, "%s: time = %g is not finite", fn, t);
        return -1;
    }
    c->time = t;
    c->dirty = 1;
    return 0;
}

int fmu_set_states(fmu_instance *c, const char *fn, const double x[], size_t nx) {
    for (size_t i = 0; i < nx; i++) {
        if (!isfinite(x[i])) {
            LOG_ERR(c, "%s: refusing non-finite value %g for state %zu", fn, x[i], i);
            return -1;
        }
    }
    c->model->set_states(c->mdata, x);
    c->dirty = 1;
    return 0;
}

int fmu_get_derivatives(fmu_instance *c, const char *fn, double dx[], size_t nx) {
    char msg[FMU_MSG_LEN] = "";
    (void)nx;
    if (fmu_refresh(c, fn) != 0) return -1;
    if (c->model->derivatives(c->mdata, c->time, dx, msg, sizeof msg) != 0) {
        LOG_ERR(c, "%s: at t = %.17g: %s", fn, c->time, msg);
        return -1;
    }
    return 0;
}

int fmu_get_states(fmu_instance *c, const char *fn, double x[], size_t nx) {
    (void)nx;
    if (fmu_refresh(c, fn) != 0) return -1;
    c->model->get_states(c->mdata, x);
    return 0;
}

int fmu_get_nominals(fmu_instance *c, const char *fn, double x[], size_t nx) {
    (void)fn;
    if (c->model->nominals != NULL) {
        c->model->nominals(c->mdata, x);
    } else {
        for (size_t i = 0; i < nx; i++) x[i] = 1.0;
    }
    return 0;
}

/* ---------------------------------------------------------------------------------------------- */
/* FMU state API                                                                                   */
/* ---------------------------------------------------------------------------------------------- */

size_t fmu_snap_size(const fmu_instance *c) { return snap_size(c->model); }

int fmu_snap_get(fmu_instance *c, const char *fn, void **state) {
    unsigned char *blk = (unsigned char *)(*state);
    if (blk != NULL) { /* the standard lets the importer pass a state to be overwritten */
        if (!fmu_snap_valid_arg(c, fn, "*FMUstate is not NULL and", blk, snap_size(c->model))) return -1;
    } else {
        blk = (unsigned char *)fmu_alloc(c, snap_size(c->model));
        if (blk == NULL) {
            LOG_ERR(c, "%s: out of memory", fn);
            return -1;
        }
    }
    snap_fill(c, blk);
    *state = blk;
    return 0;
}

int fmu_snap_set(fmu_instance *c, const char *fn, const void *blk) {
    if (!fmu_snap_valid_arg(c, fn, "the state", blk, snap_size(c->model))) return -1;
    snap_restore(c, (const unsigned char *)blk);
    return 0;
}
