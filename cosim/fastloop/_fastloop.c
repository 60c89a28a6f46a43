/*
 * Compiled stepping backend of the co-simulation master (cosim/master.py, StepPlan).
 *
 * The master plans a macro step as a flat list of operations: write a component's inputs from the
 * record buffer, step it, read its outputs into the record buffer.  The Python backend executes the
 * list through ctypes; this file executes the same list in C.  The FMUs stay loaded and
 * instantiated by fmpy: each operation carries the FMU's own fmi2 function pointer, its
 * fmi2Component and value references, and the buffer position, so the calls, their order and the
 * values passed are the Python backend's - the trajectories are bit-identical, only the
 * interpreter and the ctypes marshalling (the cost of a Python loop) are gone.
 *
 * Buffers (numpy, C-contiguous): R rows of float64, I rows of int32 (fmi2Integer/fmi2Boolean), a
 * window on the run whose row 0 is step n0.  Step n writes inputs from row n - n0 (op.row 0) or
 * n - n0 + 1 (op.row 1, a Gauss-Seidel source that already stepped) and reads outputs into row
 * n - n0 + 1.  Time is t0 + n*h from the absolute integer counter.
 *
 * Compiled with -ffp-contract=off: t0 + n*h must round exactly as Python's float arithmetic does.
 */
#include <stddef.h>
#include <stdint.h>

/* The fmi2 signatures of fmi2FunctionTypes.h with plain C types (fmi2Component = void *,
 * fmi2ValueReference = unsigned int, fmi2Real = double, fmi2Integer = fmi2Boolean = int,
 * fmi2Status = int), so that this file needs no FMI header. */
typedef int (*fl_do_step_fn)(void *c, double t, double h, int no_set_prior);
typedef int (*fl_set_real_fn)(void *c, const unsigned int vr[], size_t nvr, const double value[]);
typedef int (*fl_get_real_fn)(void *c, const unsigned int vr[], size_t nvr, double value[]);
typedef int (*fl_get_int_fn)(void *c, const unsigned int vr[], size_t nvr, int value[]);

enum fl_action { FL_WRITE_REAL = 0, FL_READ_REAL = 1, FL_READ_INT = 2, FL_STEP = 3 };

typedef struct {
    int64_t action;   /* enum fl_action; FL_READ_INT serves fmi2GetInteger and fmi2GetBoolean */
    int64_t row;      /* 0: row n, 1: row n+1 */
    int64_t offset;   /* first column */
    int64_t count;    /* number of values */
    void *fn;         /* the FMU's fmi2 function */
    void *component;  /* fmi2Component */
    const unsigned int *vrs;
} fl_op;

/* Status above fmi2Warning (Discard, Error, Fatal, Pending) stops the loop. */
#define FL_FAILED(st) ((st) > 1)

/*
 * Runs steps n0 .. n1-1 (the caller's window holds n1 - n0 + 1 rows).  Returns the number of the first step not completed (n1 on success), also
 * stored in *n_next (the caller may lose the return value to a signal); on a failed call
 * *failed_op is its index in ops and *status its fmi2Status, else -1 and 0.
 */
int64_t fl_advance(const fl_op *ops, int64_t n_ops, double t0, double h, char *bR, int64_t sR,
                   char *bI, int64_t sI, int64_t n0, int64_t n1, int64_t *failed_op, int64_t *status,
                   int64_t *n_next)
{
    *failed_op = -1;
    *status = 0;
    *n_next = n0;
    if (!ops || n_ops < 0 || !bR || !bI || sR <= 0 || sI <= 0 || !(h > 0)) {
        *status = -1; /* bad arguments: reported as a failure of op -1 */
        return n0;
    }
    for (int64_t n = n0; n < n1; n++) {
        *n_next = n;
        const double t = t0 + (double)n * h;
        for (int64_t k = 0; k < n_ops; k++) {
            const fl_op *op = &ops[k];
            int st;
            switch (op->action) {
            case FL_WRITE_REAL: {
                const double *src = (const double *)(bR + (n - n0 + op->row) * sR) + op->offset;
                st = ((fl_set_real_fn)op->fn)(op->component, op->vrs, (size_t)op->count, src);
                break;
            }
            case FL_READ_REAL: {
                double *dst = (double *)(bR + (n - n0 + op->row) * sR) + op->offset;
                st = ((fl_get_real_fn)op->fn)(op->component, op->vrs, (size_t)op->count, dst);
                break;
            }
            case FL_READ_INT: {
                int *dst = (int *)(bI + (n - n0 + op->row) * sI) + op->offset;
                st = ((fl_get_int_fn)op->fn)(op->component, op->vrs, (size_t)op->count, dst);
                break;
            }
            case FL_STEP:
                st = ((fl_do_step_fn)op->fn)(op->component, t, h, 1);
                break;
            default:
                st = -1;
                break;
            }
            if (FL_FAILED(st) || st < 0) {
                *failed_op = k;
                *status = st;
                return n;
            }
        }
    }
    *n_next = n1;
    return n1;
}
