/*
 * Shared FMI 2.0 layer: the model-facing interface.
 *
 * fmu_layer.c implements every fmi2* function (Co-Simulation and Model Exchange) once, for every
 * FMU of this repository.  A model plugs in through two structs:
 *   - fmu_model_desc, GENERATED from fmus/<Model>/variables.toml (value-reference table, start
 *     values, GUID, sizes), and
 *   - fmu_model, written by hand in the model's glue file (fmus/<Model>/<glue>.c): the hooks below.
 * Neither the glue nor the model sees an fmi2 type.  How to add a model: fmus/README.md.
 *
 * Data ownership: the layer owns one heap block per instance holding
 *   - `vars`: the generated <Model>_vars struct, one member per FMI variable (doubles for Real,
 *     ints for Integer and Boolean), and
 *   - `model`: model_size bytes of plain data (no pointers!) the model keeps its state in.
 * FMU states and their serialisation are byte copies of these two blocks, which is why the model
 * block must be pointer-free.
 */
#ifndef FMU_LAYER_H
#define FMU_LAYER_H

#include <stddef.h>

typedef enum { FMU_REAL = 0, FMU_INTEGER = 1, FMU_BOOLEAN = 2 } fmu_type;

typedef enum {
    FMU_CAUS_PARAMETER = 0,
    FMU_CAUS_CALCULATED_PARAMETER,
    FMU_CAUS_INPUT,
    FMU_CAUS_OUTPUT,
    FMU_CAUS_LOCAL
} fmu_causality;

typedef enum {
    FMU_VAR_CONSTANT = 0,
    FMU_VAR_FIXED,
    FMU_VAR_TUNABLE,
    FMU_VAR_DISCRETE,
    FMU_VAR_CONTINUOUS
} fmu_variability;

typedef enum { FMU_INIT_NONE = 0, FMU_INIT_EXACT, FMU_INIT_APPROX, FMU_INIT_CALCULATED } fmu_initial;

/* One row of the generated value-reference table (sorted by vr). */
typedef struct {
    unsigned int vr;
    const char *name;
    unsigned char type;        /* fmu_type */
    unsigned char causality;   /* fmu_causality */
    unsigned char variability; /* fmu_variability */
    unsigned char initial;     /* fmu_initial */
    size_t offset;             /* offsetof(<Model>_vars, member) */
    int has_min, has_max;
    double min, max;           /* declared range, enforced by fmi2Set* */
} fmu_var_info;

/* Generated per model in <Model>_vars.c. */
typedef struct {
    const char *model_identifier;
    const char *guid;
    const fmu_var_info *vars; /* sorted by vr */
    size_t n_vars;
    size_t vars_size;         /* sizeof(<Model>_vars) */
    void (*set_start)(void *vars);
    int has_cs, has_me;
    size_t n_states;          /* Model Exchange continuous states */
    size_t n_event_indicators;
    /* Optional (NULL unless the spec names it: [model] check_state = "<Model>_check_state"):
     * checks a model block restored from an FMU state (bytes that may come from a file) before it
     * is used: indices in range, numbers finite.  0 if usable, else -1 and the reason in msg. */
    int (*check_state)(const void *model, char *msg, size_t msg_len);
} fmu_model_desc;

/* The instance, as the model sees it: only for logging and for the resource directory. */
typedef struct fmu_instance fmu_ctx;

/* printf-format checking; mingw-w64 builds use its C99 printf (__USE_MINGW_ANSI_STDIO), whose
 * format language is gnu_printf, not the "printf" (= msvcrt) one gcc assumes on Windows. */
#if defined(__MINGW32__)
#define FMU_PRINTF_FORMAT(f, a) __attribute__((format(gnu_printf, f, a)))
#elif defined(__GNUC__)
#define FMU_PRINTF_FORMAT(f, a) __attribute__((format(printf, f, a)))
#else
#define FMU_PRINTF_FORMAT(f, a)
#endif

/* Message under category logEvents (shown only when debug logging enables it). */
void fmu_log_event(fmu_ctx *ctx, const char *fmt, ...) FMU_PRINTF_FORMAT(2, 3);
/* Message under logStatusWarning. */
void fmu_log_warning(fmu_ctx *ctx, const char *fmt, ...) FMU_PRINTF_FORMAT(2, 3);
/* Local path of the FMU's resources/ folder (decoded from the resource URI), or NULL if the
 * importer gave none.  Read-only: the folder may be shared between instances and processes. */
const char *fmu_resource_dir(const fmu_ctx *ctx);
/* Relative tolerance of fmi2SetupExperiment; returns 0 if the importer defined none. */
int fmu_tolerance(const fmu_ctx *ctx, double *tol);

/*
 * Hooks.  All return 0 on success; on failure -1 and a one-line reason in msg (naming the
 * variable or parameter), which the layer logs and answers with fmi2Error.
 * `vars` is the model's generated struct, `model` its plain-data block (zeroed at instantiation).
 */
typedef struct {
    const fmu_model_desc *desc;
    size_t model_size;

    /* Parameter check, at fmi2ExitInitializationMode and after a tunable parameter is set. */
    int (*check)(const void *vars, char *msg, size_t msg_len);
    /* Build the model from the parameters in vars at start time t0 (after a successful check). */
    int (*init)(fmu_ctx *ctx, void *model, const void *vars, double t0, char *msg, size_t msg_len);
    /* Copy inputs and tunable parameters from vars into the model (called before it is used,
     * whenever an input or tunable parameter was set). */
    void (*inputs)(void *model, const void *vars);
    /* Write outputs (and readable locals) into vars for time t. */
    void (*outputs)(const void *model, void *vars, double t);
    /* Co-Simulation: advance from t to t + h (t is the importer's communication point). */
    int (*do_step)(fmu_ctx *ctx, void *model, double t, double h, char *msg, size_t msg_len);

    /* Model Exchange (may be NULL if desc->has_me == 0). */
    void (*get_states)(const void *model, double *x);
    void (*set_states)(void *model, const double *x);
    void (*nominals)(const void *model, double *x_nominal);
    int (*derivatives)(const void *model, double t, double *dx, char *msg, size_t msg_len);
    /* Event mode at time t: update discrete state (e.g. latch a fault).  Reports the next time
     * event: returns 1 and sets *t_next if there is one, 0 otherwise. */
    int (*event_update)(fmu_ctx *ctx, void *model, double t, double *t_next);
} fmu_model;

#endif
