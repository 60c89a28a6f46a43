/*
 * What the FMI 2.0 layer (fmu_layer.c) and the FMI 3.0 layer (fmu3_layer.c) share, without a type
 * of either standard: the instance block, the state machine bits and the allowed-states check,
 * logging, the variable table, parameter checks and model building, the set permissions, stepping,
 * the Model Exchange bookkeeping and the FMU state (snapshot) format.  Internal to the layers: the
 * models only see fmu_layer.h.
 *
 * Statuses use the numbering both standards share (OK 0, Warning 1, Discard 2, Error 3, Fatal 4);
 * interface types that of FMI 2.0 (fmi2ModelExchange 0, fmi2CoSimulation 1), which the FMI 3.0
 * layer maps onto, so an FMI 2.0 state snapshot is byte for byte what it was before the split.
 */
#ifndef FMU_CORE_H
#define FMU_CORE_H

#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#if defined(__SSE2__)
#include <emmintrin.h> /* the outputs' sum two at a time (x86-64 always has SSE2) */
#endif

#include "fmu_layer.h"

enum { FMU_OK = 0, FMU_WARNING = 1, FMU_DISCARD = 2, FMU_ERROR = 3, FMU_FATAL = 4 };
enum { FMU_IF_ME = 0, FMU_IF_CS = 1 };

/* States of the FMI state machines (FMI 2.0 sections 3.2.3 / 4.2.4, FMI 3.0 section 3.2). */
enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT_MODE = 1 << 1,
    ST_EVENT_MODE = 1 << 2,     /* ME */
    ST_CONT_MODE = 1 << 3,      /* ME */
    ST_STEP_COMPLETE = 1 << 4,  /* CS: FMI 2.0 StepComplete, FMI 3.0 StepMode */
    ST_STEP_FAILED = 1 << 5,    /* FMI 2.0 CS (never entered: we answer fmi2Error instead of fmi2Discard) */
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
#define M_FMUSTATE (M_ANY)

/* Log categories, declared in every modelDescription.xml in this order (fmus/fmugen.py). */
enum { LOG_EVENTS = 0, LOG_WARNING, LOG_ERROR, LOG_FATAL, LOG_ALL, LOG_N };
extern const char *const fmu_log_category[LOG_N];
#define LOG_MASK_ALL ((1u << LOG_N) - 1u)

#define FMU_MSG_LEN 512

typedef struct fmu_instance fmu_instance;
/* The layer's bridge to the importer's logger: msg is the formatted message, not yet escaped. */
typedef void (*fmu_emit_fn)(const fmu_instance *c, int status, const char *category, const char *msg);
/* Element type of a value array in the importer's API (fmi2Boolean is an int, fmi3Boolean a bool). */
typedef enum { EL_DOUBLE, EL_INT, EL_BOOL } fmu_elem;

#define FMU_INSTANCE_MAGIC 0x32494d46u /* "FMI2" (kept: both layers' instances, told apart by generation) */
/* Runs of contiguous Real outputs in vars that fmu_outputs_finite sums (a model with more runs is
 * scanned element by element, as every model is when the sum is not finite). */
#define FMU_OUT_RUNS 16

struct fmu_instance {
    uint32_t magic;
    int generation;                 /* 2 or 3: names states and types in messages, snapshot magic */
    const fmu_model *model;
    void *env;                      /* componentEnvironment / instanceEnvironment */
    void (*logger)(void);           /* the importer's logger; only the layer's emit calls it */
    fmu_emit_fn emit;
    void *(*alloc)(size_t, size_t); /* calloc semantics */
    void (*dealloc)(void *);
    char *name;
    char *resource_dir;
    int type;                       /* FMU_IF_ME / FMU_IF_CS */
    int state;
    unsigned log_mask;
    double time, start_time, stop_time, tolerance;
    int stop_defined, tol_defined;
    int initialized; /* model block built from the parameters */
    int dirty;       /* inputs/time/states changed since outputs were computed */
    void *vars;
    void *vars_backup;
    void *mdata;
    /* The model's Real outputs as runs (byte offset in vars, count) of adjacent doubles, from the
     * variable table at instantiation; n_out_runs > FMU_OUT_RUNS: too many, scan them one by one. */
    size_t n_out_runs;
    size_t out_run[FMU_OUT_RUNS][2];
    const double *out_p; /* the first run: vars + out_run[0][0], out_run[0][1] (NULL, 0: no output) */
    size_t out_n;
    /* Direct value-reference table of the getters' and setters' common case, built at
     * instantiation and indexed by the vr itself: slot[vr] (vr < n_slot) is FMU_SLOT_NONE or
     *   byte offset in vars << FMU_SLOT_OFFSET_SHIFT | run << 3 | FMU_SLOT_PLAIN_INPUT | fmu_type,
     * run = how many variables from this vr on have consecutive vrs, these same flags and
     * adjacent values (at most 255; a setter's run of plain inputs is checked and copied at once).
     * n_slot = 0 for a numbering too sparse for a table (then only the general path). */
    size_t n_slot;
    uint32_t *slot;
};
#define FMU_SLOT_NONE 0xffffffffu      /* type bits 3: no type matches */
#define FMU_SLOT_TYPE 3u
#define FMU_SLOT_PLAIN_INPUT 4u        /* a Real input without declared range: only finiteness to check */
#define FMU_SLOT_RUN(e) ((e) >> 3 & 0xffu)
#define FMU_SLOT_OFFSET_SHIFT 11       /* offsets of 21 bits; a larger one gets FMU_SLOT_NONE */
#define FMU_SLOT_OFFSET_MAX 0x1fffffu

/* Logging */
void fmu_vlog(const fmu_instance *c, int status, int category, const char *fmt, va_list ap);
void fmu_logf(const fmu_instance *c, int status, int category, const char *fmt, ...) FMU_PRINTF_FORMAT(4, 5);
#define LOG_ERR(c, ...) fmu_logf((c), FMU_ERROR, LOG_ERROR, __VA_ARGS__)
const char *fmu_state_name(const fmu_instance *c, int state);

/* Instances */
/* A component from another FMU built on this layer has the same magic but another model.  Inline,
 * as fmu_enter: they run on every call of every entry point. */
static inline fmu_instance *fmu_as_instance(void *comp, const fmu_model *model) {
    fmu_instance *c = (fmu_instance *)comp;
    if (c == NULL || c->magic != FMU_INSTANCE_MAGIC || c->model != model) return NULL;
    return c;
}
/* The common case of fmu_enter: allowed, and no call trace to log (logAll off). */
static inline int fmu_enter_allowed(const fmu_instance *c, int mask, int need_type) {
    return !(c->log_mask & (1u << LOG_ALL)) && (need_type < 0 || c->type == need_type) && (c->state & mask);
}
/* fmu_enter's checks with the trace and the reasons logged: 0 if refused. */
int fmu_enter_checked(fmu_instance *c, int mask, const char *fn, int need_type);
/* The allowed-states mask and (need_type >= 0) the interface type; 0 (logged) if refused.  The
 * common case (allowed, logAll off) is decided here; anything else goes through the logged path. */
static inline int fmu_enter(fmu_instance *c, int mask, const char *fn, int need_type) {
    if (c != NULL && fmu_enter_allowed(c, mask, need_type)) return 1;
    return fmu_enter_checked(c, mask, fn, need_type);
}
/* A new instance in state Instantiated, or NULL (out of memory). */
fmu_instance *fmu_new_instance(const fmu_model *M, int generation, void *(*alloc)(size_t, size_t),
                               void (*dealloc)(void *), const char *name, int type, int logging_on, void *env,
                               void (*logger)(void), fmu_emit_fn emit);
void fmu_free_instance(fmu_instance *c);
void fmu_reset_instance(fmu_instance *c);
void *fmu_alloc(const fmu_instance *c, size_t n);
void fmu_free(const fmu_instance *c, void *p);
/* fmuResourceLocation URI (FMI 2.0) -> local path, or NULL with the reason in *why (NULL if none given). */
char *fmu_resource_path(void *(*alloc)(size_t, size_t), void (*dealloc)(void *), const char *uri, const char **why);
int fmu_set_debug_logging(fmu_instance *c, const char *fn, int logging_on, size_t n, const char *const categories[]);

/* Variables */
const fmu_var_info *fmu_find_var(const fmu_model_desc *d, unsigned int vr);
const char *fmu_type_name(const fmu_instance *c, int type);
/* The variable vr of the given type (-1: none of ours, e.g. String), or NULL, logged. */
const fmu_var_info *fmu_typed_var(const fmu_instance *c, const char *fn, int type, unsigned int vr);
/* 0 if the values may be read (outputs made current), -1 logged. */
int fmu_get_prologue(fmu_instance *c, const char *fn, int type, const unsigned int vr[], size_t nvr, const void *value);
void fmu_get_values(const fmu_instance *c, const unsigned int vr[], size_t nvr, void *value, fmu_elem el);
/* fmu_get_prologue, then fmu_get_values: FMU_OK, or FMU_ERROR logged (value[] then untouched).  The
 * hot entry points return what these three return (a status of both standards: a tail call). */
int fmu_get(fmu_instance *c, const char *fn, int type, const unsigned int vr[], size_t nvr, void *value, fmu_elem el);
/* Everything validated before anything changes: 0, or -1 logged with nothing changed. */
int fmu_set_values(fmu_instance *c, const char *fn, int type, const unsigned int vr[], size_t nvr, const void *values,
                   fmu_elem el);
/* fmu_set_values as a status: FMU_OK or FMU_ERROR. */
int fmu_set(fmu_instance *c, const char *fn, int type, const unsigned int vr[], size_t nvr, const void *values,
            fmu_elem el);

/* Lifecycle */
int fmu_setup(fmu_instance *c, const char *fn, int tol_defined, double tol, double start, int stop_defined, double stop);
int fmu_exit_init(fmu_instance *c, const char *fn);
int fmu_refresh(fmu_instance *c, const char *fn);
int fmu_outputs_finite(fmu_instance *c, const char *fn);
/* Co-Simulation step from tc (checked against the FMU time) by h; 0 or -1 logged. */
int fmu_do_step(fmu_instance *c, const char *fn, double tc, double h);

/* The general path of the three calls of every co-simulation step, the entry check included (c
 * may be NULL): fmu_enter with M_GET / M_SET_REAL / (ST_STEP_COMPLETE, Co-Simulation), then
 * fmu_get / fmu_set / fmu_do_step; FMU_OK or FMU_ERROR (logged).  The layers call them when the
 * inline path below does not decide. */
int fmu_api_get_real(fmu_instance *c, const char *fn, const unsigned int vr[], size_t nvr, double value[]);
int fmu_api_set_real(fmu_instance *c, const char *fn, const unsigned int vr[], size_t nvr, const double value[]);
int fmu_api_do_step(fmu_instance *c, const char *fn, double tc, double h);

/* Model Exchange */
/* 1 if arr may be used, 0 if n = 0 (nothing to do), -1 (logged) if n is not the model's count or arr NULL. */
int fmu_me_array(const fmu_instance *c, const char *fn, const char *arr_name, const void *arr, const char *n_name,
                 size_t n, size_t expected, const char *noun);
/* Event iteration at the current time: 0 (*has_next, *t_next set) or -1 logged (state Error). */
int fmu_event_update(fmu_instance *c, const char *fn, int *has_next, double *t_next);
int fmu_set_time(fmu_instance *c, const char *fn, double t);
int fmu_set_states(fmu_instance *c, const char *fn, const double x[], size_t nx);
int fmu_get_derivatives(fmu_instance *c, const char *fn, double dx[], size_t nx);
int fmu_get_states(fmu_instance *c, const char *fn, double x[], size_t nx);
int fmu_get_nominals(fmu_instance *c, const char *fn, double x[], size_t nx);

/* FMU state: one contiguous pointer-free block, so serialisation is a copy */
size_t fmu_snap_size(const fmu_instance *c);
/* Get into *blk (NULL: allocate one; else validated first and overwritten): 0 or -1 logged. */
int fmu_snap_get(fmu_instance *c, const char *fn, void **blk);
int fmu_snap_set(fmu_instance *c, const char *fn, const void *blk);
/* A state to be used, from `what` (e.g. "the state", "the bytes"): 1 if valid, 0 logged. */
int fmu_snap_valid_arg(const fmu_instance *c, const char *fn, const char *what, const void *blk, size_t size);


/* ---------------------------------------------------------------------------------------------- */
/* The hot path                                                                                    */
/* ---------------------------------------------------------------------------------------------- */

/* The three calls of a co-simulation step (get Real outputs, set Real inputs, do a step) have
 * their common case here, always inlined into the layers' exported functions, so that it runs
 * without a further call; whatever it does not decide goes to the general functions of
 * fmu_core.c (fmu_api_*), which do every check and say why they refuse.  The layer's functions
 * carry the fmu_ prefix, which is how benchmarks/instructions.py tells the layer's cost from the
 * model's. */
#if defined(__GNUC__)
#define FMU_HOT static inline __attribute__((always_inline))
#else
#define FMU_HOT static inline
#endif

/* Relative tolerance for currentCommunicationPoint against the FMU's own time: importers send
 * 0.30000000000000004 for 0.3 (t += h), which is 1.9e-16 relative; 1e-9 leaves room for 10^6
 * accumulated steps while still refusing a skipped or repeated step. */
#define COMM_POINT_RTOL 1e-9

/* The sum of the Real outputs (runs of adjacent doubles, fmu_new_instance): finite if every output
 * is, so one test covers them all; an overflow of the sum (outputs near DBL_MAX) only sends the
 * check to the element-wise scan, which decides.  Unrolled: this runs after every step. */
FMU_HOT double fmu_outputs_sum_run(const double *p, size_t n) {
    double acc = 0.0;
#if defined(__SSE2__)
    if (((uintptr_t)(const void *)p & 15u) == 0) { /* two at a time (calloc's block: outputs first) */
        __m128d s2 = _mm_setzero_pd();
        for (size_t k = n >> 3; k > 0; k--, p += 8)
            s2 = _mm_add_pd(_mm_add_pd(_mm_add_pd(_mm_add_pd(s2, _mm_load_pd(p)), _mm_load_pd(p + 2)),
                                       _mm_load_pd(p + 4)),
                            _mm_load_pd(p + 6));
        if (n & 4) s2 = _mm_add_pd(_mm_add_pd(s2, _mm_load_pd(p)), _mm_load_pd(p + 2)), p += 4;
        if (n & 2) s2 = _mm_add_pd(s2, _mm_load_pd(p)), p += 2;
        acc = _mm_cvtsd_f64(s2) + _mm_cvtsd_f64(_mm_unpackhi_pd(s2, s2));
        n &= 1;
    }
#endif
    for (; n >= 4; n -= 4, p += 4) acc += p[0] + p[1] + p[2] + p[3];
    for (; n > 0; n--, p++) acc += *p;
    return acc;
}

FMU_HOT double fmu_outputs_sum(const fmu_instance *c) {
    /* the first run through its pointer (ours have one run: the generator puts the outputs first) */
    double acc = fmu_outputs_sum_run(c->out_p, c->out_n);
    for (size_t r = 1; r < c->n_out_runs; r++)
        acc += fmu_outputs_sum_run((const double *)(const void *)((const char *)c->vars + c->out_run[r][0]),
                                   c->out_run[r][1]);
    return acc;
}

/* The common case of fmu_outputs_finite: the sum test alone (0: the outputs must be scanned). */
FMU_HOT int fmu_outputs_sum_finite(const fmu_instance *c) {
    return c->n_out_runs <= FMU_OUT_RUNS && isfinite(fmu_outputs_sum(c));
}

/* Outputs current (the state after a step): each vr looked up, checked and copied in one pass.
 * 1 if done; 0 at the first vr the direct table does not hold with this type, value[] then partly
 * written (FMI leaves it undefined after an error), and the general path refuses it by name. */
FMU_HOT int fmu_get_current(const fmu_instance *c, int type, const unsigned int vr[], size_t nvr, void *value,
                            fmu_elem el) {
    const uint32_t *slot = c->slot;
    const size_t n = c->n_slot;
    const char *vars = (const char *)c->vars;
    for (size_t i = 0; i < nvr; i++) {
        uint32_t e;
        if (vr[i] >= n) return 0;
        e = slot[vr[i]];
        if ((e & FMU_SLOT_TYPE) != (uint32_t)type) return 0;
        e >>= FMU_SLOT_OFFSET_SHIFT;
        if (el == EL_DOUBLE) ((double *)value)[i] = *(const double *)(const void *)(vars + e);
        else if (el == EL_INT) ((int *)value)[i] = *(const int *)(const void *)(vars + e);
        else ((bool *)value)[i] = *(const int *)(const void *)(vars + e) != 0;
    }
    return 1;
}

/* fmu_refresh does nothing unless outputs are stale or the model is still to be built. */
FMU_HOT int fmu_outputs_stale(const fmu_instance *c) {
    return c->dirty || (c->state == ST_INIT_MODE && !c->initialized);
}

/* The common case of a setter, a step's inputs: Real inputs without a declared range (settable in
 * every state but ContinuousTimeMode, where the caller does not come here).  Of fmu_set_values'
 * checks only finiteness applies to them, and x * 0.0 is 0 for a finite x and NaN otherwise, so
 * one test of the sum covers all values.  1 if set; 0 if not (another variable, a non-finite
 * value): then nothing changed and the general path refuses or sets them, by name.  A run of
 * consecutive vrs onto adjacent doubles (the slot's run) is checked and copied as one block. */
FMU_HOT int fmu_set_plain_run(fmu_instance *c, const unsigned int vr[], size_t nvr, const double x[]) {
    const unsigned int v0 = vr[0];
    double acc = 0.0;
    double *dst;
    uint32_t e;
    size_t i;
    if (v0 >= c->n_slot) return 0;
    e = c->slot[v0];
    if ((e & (FMU_SLOT_TYPE | FMU_SLOT_PLAIN_INPUT)) != (FMU_REAL | FMU_SLOT_PLAIN_INPUT) || FMU_SLOT_RUN(e) < nvr)
        return 0;
    for (i = 0; i < nvr; i++) {
        if (vr[i] != v0 + i) return 0;
        acc += x[i] * 0.0;
    }
    if (acc != 0.0) return 0;
    dst = (double *)(void *)((char *)c->vars + (e >> FMU_SLOT_OFFSET_SHIFT));
    for (i = 0; i < nvr; i++) dst[i] = x[i];
    c->dirty = 1;
    return 1;
}

/* fmu_do_step, inline: 0, or -1 logged. */
FMU_HOT int fmu_do_step_common(fmu_instance *c, const char *fn, double tc, double h) {
    char msg[FMU_MSG_LEN]; /* the model's reason: a string, so one NUL initialises it (not 512 zeros) */
    /* tol = max(|tc|, |time|, h) * COMM_POINT_RTOL; with h > 0 and that max finite, tc and h are
     * finite (and NaN fails both comparisons): the three finiteness tests in two */
    double tol = fabs(tc);
    msg[0] = '\0';
    if (fabs(c->time) > tol) tol = fabs(c->time);
    if (h > tol) tol = h;
    if (!(h > 0.0 && tol <= DBL_MAX)) {
        LOG_ERR(c, "%s: need a finite currentCommunicationPoint and communicationStepSize > 0, got t = %g, h = %g", fn,
                tc, h);
        return -1;
    }
    tol *= COMM_POINT_RTOL;
    if (fabs(tc - c->time) > tol) {
        LOG_ERR(c, "%s: currentCommunicationPoint = %.17g does not match the FMU time %.17g "
                   "(relative tolerance %g): a skipped or repeated step?",
                fn, tc, c->time, COMM_POINT_RTOL);
        return -1;
    }
    if (c->stop_defined && tc + h > c->stop_time + COMM_POINT_RTOL * (fabs(c->stop_time) > h ? fabs(c->stop_time) : h)) {
        LOG_ERR(c, "%s: step to t = %.17g goes beyond the stopTime %.17g of %s", fn, tc + h, c->stop_time,
                c->generation == 3 ? "fmi3EnterInitializationMode" : "fmi2SetupExperiment");
        return -1;
    }
    if (c->dirty) c->model->inputs(c->mdata, c->vars);
    if (c->model->do_step(c, c->mdata, tc, h, msg, sizeof msg) != 0) {
        LOG_ERR(c, "%s: step from t = %.17g with h = %g failed: %s", fn, tc, h, msg);
        c->state = ST_ERROR;
        return -1;
    }
    c->time = tc + h;
    c->model->outputs(c->mdata, c->vars, c->time);
    c->dirty = 0;
    /* fmu_outputs_finite's sum, inline: its call only when the sum is not finite */
    if (!fmu_outputs_sum_finite(c) && !fmu_outputs_finite(c, fn)) {
        c->state = ST_ERROR;
        return -1;
    }
    return 0;
}

#endif
