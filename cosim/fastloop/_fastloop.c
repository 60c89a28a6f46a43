/*
 * Compiled stepping loop for the co-simulation master.
 *
 * The FMUs stay loaded and instantiated by fmpy; Python hands over their fmi2 function pointers
 * and fmi2Component handles and this loop makes exactly the calls the Python master loop makes, in
 * the same order and with the same values, so the two give bit-identical trajectories.  It exists
 * because the Python loop's cost is the interpreter and ctypes marshalling, not the FMUs (see
 * benchmarks/bench.py).
 *
 * Data flow: every output the master reads lands in one value vector `val` (Reals as they are,
 * Integers and Booleans converted to double, which is exact).  Inputs are gathered from `val`,
 * recorded columns are gathered from `val`.  Time is t0 + n*h from the integer counter n.
 *
 * Built with -ffp-contract=off: the only arithmetic here is t0 + n*h and it must round exactly as
 * Python's float arithmetic does.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

/* The fmi2 signatures (fmi2FunctionTypes.h), spelled with plain C types so that this file needs no
 * FMI header: fmi2Component = void*, fmi2ValueReference = unsigned int, fmi2Real = double,
 * fmi2Integer = fmi2Boolean = int, fmi2Status = int (an enum in the header). */
typedef int (*fl_do_step_fn)(void *c, double t, double h, int no_set_prior);
typedef int (*fl_get_real_fn)(void *c, const unsigned int vr[], size_t nvr, double value[]);
typedef int (*fl_set_real_fn)(void *c, const unsigned int vr[], size_t nvr, const double value[]);
typedef int (*fl_get_int_fn)(void *c, const unsigned int vr[], size_t nvr, int value[]);

enum { FL_OK = 0, FL_WARNING = 1 };

/* Where a failure happened: which FMU, which call, at which step. */
enum fl_call { FL_CALL_NONE = 0, FL_CALL_SET_REAL = 1, FL_CALL_DO_STEP = 2, FL_CALL_GET_REAL = 3,
               FL_CALL_GET_INTEGER = 4, FL_CALL_GET_BOOLEAN = 5, FL_CALL_NO_MEMORY = 6 };

typedef struct {
    void *component;
    void *do_step, *get_real, *set_real, *get_integer, *get_boolean;
    /* outputs read after this FMU's step, stored at val[*_off + k] */
    size_t n_out_real;
    const unsigned int *out_real_vr;
    size_t out_real_off;
    size_t n_out_int;
    const unsigned int *out_int_vr;
    size_t out_int_off;
    size_t n_out_bool;
    const unsigned int *out_bool_vr;
    size_t out_bool_off;
    /* Real inputs set before this FMU's step: input k := val[in_src[k]] */
    size_t n_in;
    const unsigned int *in_vr;
    const size_t *in_src;
} fl_fmu;

typedef struct {
    size_t n_fmu;
    const fl_fmu *fmus;
    const size_t *order; /* stepping order (indices into fmus); Gauss-Seidel follows it */
    int jacobi;          /* 1: set all inputs, step all, then read all outputs */
    double *val;         /* value vector, holds the latest outputs between calls */
    size_t n_rec;
    const size_t *rec_src; /* recorded column j := val[rec_src[j]] */
    size_t rec_every;      /* record after step n+1 when (n+1) % rec_every == 0 */
    double t0, h;
    int no_set_prior; /* noSetFMUStatePriorToCurrentPoint passed to fmi2DoStep */
} fl_system;

typedef struct {
    int64_t steps_done; /* completed co-simulation steps in this call */
    int64_t rows;       /* recorded rows written to buf */
    int64_t fmu;        /* failing FMU index, -1 if none */
    int64_t call;       /* enum fl_call */
    int64_t status;     /* fmi2Status of the failing call */
} fl_result;

static int fl_failed(int status) { return status != FL_OK && status != FL_WARNING; }

static void fl_fail(fl_result *r, size_t fmu, int call, int status)
{
    r->fmu = (int64_t)fmu;
    r->call = call;
    r->status = status;
}

static int fl_set_inputs(const fl_system *s, size_t k, double *scratch, fl_result *r)
{
    const fl_fmu *f = &s->fmus[k];
    if (f->n_in == 0) return 0;
    for (size_t i = 0; i < f->n_in; i++) scratch[i] = s->val[f->in_src[i]];
    int st = ((fl_set_real_fn)f->set_real)(f->component, f->in_vr, f->n_in, scratch);
    if (fl_failed(st)) { fl_fail(r, k, FL_CALL_SET_REAL, st); return -1; }
    return 0;
}

static int fl_get_outputs(const fl_system *s, size_t k, int *iscratch, fl_result *r)
{
    const fl_fmu *f = &s->fmus[k];
    int st;
    if (f->n_out_real) {
        st = ((fl_get_real_fn)f->get_real)(f->component, f->out_real_vr, f->n_out_real,
                                           s->val + f->out_real_off);
        if (fl_failed(st)) { fl_fail(r, k, FL_CALL_GET_REAL, st); return -1; }
    }
    if (f->n_out_int) {
        st = ((fl_get_int_fn)f->get_integer)(f->component, f->out_int_vr, f->n_out_int, iscratch);
        if (fl_failed(st)) { fl_fail(r, k, FL_CALL_GET_INTEGER, st); return -1; }
        for (size_t i = 0; i < f->n_out_int; i++) s->val[f->out_int_off + i] = (double)iscratch[i];
    }
    if (f->n_out_bool) {
        st = ((fl_get_int_fn)f->get_boolean)(f->component, f->out_bool_vr, f->n_out_bool, iscratch);
        if (fl_failed(st)) { fl_fail(r, k, FL_CALL_GET_BOOLEAN, st); return -1; }
        for (size_t i = 0; i < f->n_out_bool; i++)
            s->val[f->out_bool_off + i] = iscratch[i] ? 1.0 : 0.0;
    }
    return 0;
}

static int fl_do_step(const fl_system *s, size_t k, double t, fl_result *r)
{
    const fl_fmu *f = &s->fmus[k];
    int st = ((fl_do_step_fn)f->do_step)(f->component, t, s->h, s->no_set_prior);
    if (fl_failed(st)) { fl_fail(r, k, FL_CALL_DO_STEP, st); return -1; }
    return 0;
}

/* Reads every FMU's outputs into val (after initialisation, before the first fl_run). */
int fl_read_outputs(const fl_system *s, fl_result *r)
{
    size_t n_scratch = 1;
    for (size_t k = 0; k < s->n_fmu; k++) {
        const fl_fmu *f = &s->fmus[k];
        if (f->n_out_int > n_scratch) n_scratch = f->n_out_int;
        if (f->n_out_bool > n_scratch) n_scratch = f->n_out_bool;
    }
    int *iscratch = malloc(n_scratch * sizeof *iscratch);
    r->steps_done = r->rows = 0;
    r->fmu = -1;
    r->call = FL_CALL_NONE;
    r->status = 0;
    if (!iscratch) { r->call = FL_CALL_NO_MEMORY; return -1; }
    int rc = 0;
    for (size_t k = 0; k < s->n_fmu && rc == 0; k++) rc = fl_get_outputs(s, k, iscratch, r);
    free(iscratch);
    return rc;
}

/*
 * Steps n0 .. n0+n_steps-1: step n advances every FMU from t0 + n*h to t0 + (n+1)*h.  Recorded rows
 * go to buf (row-major, n_rec columns) for every step n+1 that is a multiple of rec_every.
 * buf must hold at least n_steps / rec_every + 1 rows.  Returns 0, or -1 with r saying where it
 * stopped; what was recorded up to then is in buf (r->rows rows).
 */
int fl_run(const fl_system *s, int64_t n0, int64_t n_steps, double *buf, fl_result *r)
{
    size_t n_scratch = 1, n_iscratch = 1;
    for (size_t k = 0; k < s->n_fmu; k++) {
        const fl_fmu *f = &s->fmus[k];
        if (f->n_in > n_scratch) n_scratch = f->n_in;
        if (f->n_out_int > n_iscratch) n_iscratch = f->n_out_int;
        if (f->n_out_bool > n_iscratch) n_iscratch = f->n_out_bool;
    }
    double *scratch = malloc(n_scratch * sizeof *scratch);
    int *iscratch = malloc(n_iscratch * sizeof *iscratch);
    r->steps_done = r->rows = 0;
    r->fmu = -1;
    r->call = FL_CALL_NONE;
    r->status = 0;
    if (!scratch || !iscratch) {
        free(scratch);
        free(iscratch);
        r->call = FL_CALL_NO_MEMORY;
        return -1;
    }
    const size_t every = s->rec_every ? s->rec_every : 1;
    double *row = buf;
    int rc = 0;
    for (int64_t n = n0; n < n0 + n_steps; n++) {
        const double t = s->t0 + (double)n * s->h;
        if (s->jacobi) {
            for (size_t i = 0; i < s->n_fmu && rc == 0; i++)
                rc = fl_set_inputs(s, s->order[i], scratch, r);
            for (size_t i = 0; i < s->n_fmu && rc == 0; i++)
                rc = fl_do_step(s, s->order[i], t, r);
            for (size_t i = 0; i < s->n_fmu && rc == 0; i++)
                rc = fl_get_outputs(s, s->order[i], iscratch, r);
        } else {
            for (size_t i = 0; i < s->n_fmu && rc == 0; i++) {
                const size_t k = s->order[i];
                rc = fl_set_inputs(s, k, scratch, r);
                if (rc == 0) rc = fl_do_step(s, k, t, r);
                if (rc == 0) rc = fl_get_outputs(s, k, iscratch, r);
            }
        }
        if (rc != 0) break;
        r->steps_done++;
        if ((uint64_t)(n + 1) % every == 0) {
            for (size_t j = 0; j < s->n_rec; j++) row[j] = s->val[s->rec_src[j]];
            row += s->n_rec;
            r->rows++;
        }
    }
    free(scratch);
    free(iscratch);
    return rc;
}
