/*
 * A minimal FMI 2.0 importer for memory checking (valgrind / sanitizers): loads an FMU binary with
 * dlopen and drives it through the standard API only, for any FMU of this repository.
 * tests/test_fmi_memcheck.py writes driver_config.h from modelDescription.xml (GUID, Real input and
 * output value references, whether Model Exchange is offered, the parameters to set) and compiles
 * this file.
 *
 *   fmi2_driver <binary.so> <resource-uri> cycles <n>      n instantiate/use/free cycles, incl.
 *                                                           error paths and FMU state round trips
 *   fmi2_driver <binary.so> <resource-uri> run <t_end> <h> one Co-Simulation run, inputs RUN_INPUTS
 *
 * Exit status 0 if every call returned what the standard and our contract say, 2 otherwise.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "driver_config.h"
#include "fmi2FunctionTypes.h"

typedef struct {
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2ResetTYPE *Reset;
    fmi2SetRealTYPE *SetReal;
    fmi2GetRealTYPE *GetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2DoStepTYPE *DoStep;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2SetDebugLoggingTYPE *SetDebugLogging;
    fmi2EnterContinuousTimeModeTYPE *EnterContinuousTimeMode;
    fmi2NewDiscreteStatesTYPE *NewDiscreteStates;
    fmi2SetTimeTYPE *SetTime;
    fmi2SetContinuousStatesTYPE *SetContinuousStates;
    fmi2GetDerivativesTYPE *GetDerivatives;
    fmi2GetContinuousStatesTYPE *GetContinuousStates;
} api;

static int failures = 0;

#define EXPECT(cond, what)                                                                         \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            fprintf(stderr, "driver: unexpected result: %s (line %d)\n", what, __LINE__);           \
            failures++;                                                                            \
        }                                                                                          \
    } while (0)

typedef struct {
    long messages, errors;
} log_counts;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    char buf[2048];
    va_list ap;
    log_counts *n = (log_counts *)env;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap); /* the FMU's message is a format string */
    va_end(ap);
    n->messages++;
    if (status >= fmi2Error) n->errors++;
    if (name == NULL || category == NULL) {
        fprintf(stderr, "driver: logger called with NULL name or category: %s\n", buf);
        failures++;
    }
}

static void *load(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (f == NULL) {
        fprintf(stderr, "driver: %s not exported\n", name);
        exit(2);
    }
    return f;
}

static void load_api(void *lib, api *a) {
#define L(x) a->x = (fmi2##x##TYPE *)load(lib, "fmi2" #x)
    L(Instantiate); L(FreeInstance); L(SetupExperiment); L(EnterInitializationMode);
    L(ExitInitializationMode); L(Terminate); L(Reset); L(SetReal); L(GetReal); L(SetInteger);
    L(GetBoolean); L(DoStep); L(GetFMUstate); L(SetFMUstate); L(FreeFMUstate); L(SerializedFMUstateSize);
    L(SerializeFMUstate); L(DeSerializeFMUstate); L(SetDebugLogging); L(EnterContinuousTimeMode);
    L(NewDiscreteStates); L(SetTime); L(SetContinuousStates); L(GetDerivatives); L(GetContinuousStates);
#undef L
}

static const fmi2ValueReference vr_in[N_IN] = IN_VRS;
static const double run_inputs[N_IN] = RUN_INPUTS;
static const fmi2ValueReference vr_out[N_OUT] = OUT_VRS;

/* Parameters of the configuration (e.g. a fault to inject); `variant` selects one of two sets
 * (the full run uses set A, the cycles alternate). */
static void set_params(const api *a, fmi2Component c, int variant) {
    static const fmi2ValueReference vi[N_PAR_INT + 1] = PAR_INT_VRS;
    static const fmi2Integer iv[2][N_PAR_INT + 1] = {PAR_INT_A, PAR_INT_B};
    static const fmi2ValueReference vr[N_PAR_REAL + 1] = PAR_REAL_VRS;
    static const fmi2Real rv[2][N_PAR_REAL + 1] = {PAR_REAL_A, PAR_REAL_B};
    EXPECT(a->SetInteger(c, vi, N_PAR_INT, iv[variant & 1]) == fmi2OK, "SetInteger parameters");
    EXPECT(a->SetReal(c, vr, N_PAR_REAL, rv[variant & 1]) == fmi2OK, "SetReal parameters");
}

static void one_cycle(const api *a, const fmi2CallbackFunctions *cb, const char *uri, long k) {
    const int me = HAS_ME && (k % 4) == 3;
    fmi2Component c = a->Instantiate("cycle", me ? fmi2ModelExchange : fmi2CoSimulation, FMU_GUID, uri, cb,
                                     fmi2False, (k % 2) ? fmi2True : fmi2False);
    double u[N_IN], y[N_OUT];
    fmi2FMUstate s = NULL, s2 = NULL;
    size_t n = 0;
    fmi2Byte *bytes;
    EXPECT(c != NULL, "Instantiate");
    if (c == NULL) return;
    if (k % 10 == 5) { /* free straight after instantiation */
        a->FreeInstance(c);
        return;
    }
    EXPECT(a->SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, NAN) == fmi2OK, "SetupExperiment");
    EXPECT(a->EnterInitializationMode(c) == fmi2OK, "EnterInitializationMode");
    set_params(a, c, (int)k);
    EXPECT(a->ExitInitializationMode(c) == fmi2OK, "ExitInitializationMode");
    for (int i = 0; i < N_IN; i++) u[i] = run_inputs[i] * (1.0 + 1e-3 * (double)(k % 7));
    EXPECT(a->SetReal(c, vr_in, N_IN, u) == fmi2OK, "SetReal inputs");
    if (me) {
        fmi2EventInfo ev;
        double x[N_STATES + 1], dx[N_STATES + 1];
        EXPECT(a->NewDiscreteStates(c, &ev) == fmi2OK, "NewDiscreteStates");
        EXPECT(a->EnterContinuousTimeMode(c) == fmi2OK, "EnterContinuousTimeMode");
        EXPECT(a->GetContinuousStates(c, x, N_STATES) == fmi2OK, "GetContinuousStates");
        EXPECT(a->GetDerivatives(c, dx, N_STATES) == fmi2OK, "GetDerivatives");
        for (int i = 0; i < N_STATES; i++) x[i] += 0.01 * dx[i];
        EXPECT(a->SetTime(c, 0.01) == fmi2OK, "SetTime");
        EXPECT(a->SetContinuousStates(c, x, N_STATES) == fmi2OK, "SetContinuousStates");
    } else {
        for (int i = 0; i < 3; i++) EXPECT(a->DoStep(c, 0.01 * i, 0.01, fmi2True) == fmi2OK, "DoStep");
        EXPECT(a->DoStep(c, 7.0, 0.01, fmi2True) == fmi2Error, "DoStep at a wrong time is refused");
        EXPECT(a->DoStep(c, 0.03, -1.0, fmi2True) == fmi2Error, "DoStep with h < 0 is refused");
    }
    u[N_IN - 1] = NAN;
    EXPECT(a->SetReal(c, vr_in, N_IN, u) == fmi2Error, "NaN input is refused");
    EXPECT(a->GetReal(c, vr_out, N_OUT, y) == fmi2OK, "GetReal outputs");
    /* FMU state: get, serialize, deserialize, set, free both */
    EXPECT(a->GetFMUstate(c, &s) == fmi2OK, "GetFMUstate");
    EXPECT(a->SerializedFMUstateSize(c, s, &n) == fmi2OK && n > 0, "SerializedFMUstateSize");
    bytes = (fmi2Byte *)malloc(n);
    EXPECT(a->SerializeFMUstate(c, s, bytes, n) == fmi2OK, "SerializeFMUstate");
    EXPECT(a->DeSerializeFMUstate(c, bytes, n, &s2) == fmi2OK, "DeSerializeFMUstate");
    EXPECT(a->DeSerializeFMUstate(c, bytes, n / 2, &s2) == fmi2Error, "truncated state is refused");
    EXPECT(a->SetFMUstate(c, s2) == fmi2OK, "SetFMUstate");
    free(bytes);
    EXPECT(a->FreeFMUstate(c, &s) == fmi2OK && s == NULL, "FreeFMUstate");
    EXPECT(a->FreeFMUstate(c, &s2) == fmi2OK && s2 == NULL, "FreeFMUstate 2");
    if (k % 3 == 0) {
        EXPECT(a->Reset(c) == fmi2OK, "Reset");
    } else if (k % 3 == 1) {
        EXPECT(a->Terminate(c) == fmi2OK, "Terminate");
        EXPECT(a->Terminate(c) == fmi2Error, "second Terminate is refused");
    } /* else: free without terminate */
    a->FreeInstance(c);
}

static int cycles(const api *a, const char *uri, long n) {
    log_counts counts = {0, 0};
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, &counts};
    for (long k = 0; k < n; k++) {
        one_cycle(a, &cb, uri, k);
        if (k % 50 == 0) { /* refused instantiations must not leak either */
            EXPECT(a->Instantiate("bad", fmi2CoSimulation, "{wrong}", uri, &cb, fmi2False, fmi2False) == NULL,
                   "wrong GUID gives NULL");
            EXPECT(a->Instantiate("", fmi2CoSimulation, FMU_GUID, uri, &cb, fmi2False, fmi2False) == NULL,
                   "empty name gives NULL");
        }
    }
    printf("cycles %ld messages %ld errors %ld failures %d\n", n, counts.messages, counts.errors, failures);
    return failures == 0 ? 0 : 2;
}

/* One long Co-Simulation run with the inputs held at RUN_INPUTS. */
static int full_run(const api *a, const char *uri, double t_end, double h) {
    log_counts counts = {0, 0};
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, &counts};
    fmi2Component c = a->Instantiate("run", fmi2CoSimulation, FMU_GUID, uri, &cb, fmi2False, fmi2False);
    const long n = (long)floor(t_end / h + 0.5);
    double y[N_OUT];
    EXPECT(c != NULL, "Instantiate");
    if (c == NULL) return 2;
    EXPECT(a->SetupExperiment(c, fmi2True, 1e-6, 0.0, fmi2True, t_end) == fmi2OK, "SetupExperiment");
    EXPECT(a->EnterInitializationMode(c) == fmi2OK, "EnterInitializationMode");
    set_params(a, c, 0);
    EXPECT(a->ExitInitializationMode(c) == fmi2OK, "ExitInitializationMode");
    for (long k = 0; k < n; k++) {
        EXPECT(a->SetReal(c, vr_in, N_IN, run_inputs) == fmi2OK, "SetReal");
        if (a->DoStep(c, k * h, h, fmi2True) != fmi2OK) {
            fprintf(stderr, "driver: DoStep failed at step %ld\n", k);
            failures++;
            break;
        }
    }
    EXPECT(a->GetReal(c, vr_out, N_OUT, y) == fmi2OK, "GetReal");
    for (int i = 0; i < N_OUT; i++) EXPECT(isfinite(y[i]), "finite outputs");
    EXPECT(a->Terminate(c) == fmi2OK, "Terminate");
    a->FreeInstance(c);
    printf("run steps %ld first output %.17g errors %ld failures %d\n", n, y[0], counts.errors, failures);
    return failures == 0 ? 0 : 2;
}

int main(int argc, char **argv) {
    void *lib;
    api a;
    int rc;
    if (argc < 5) {
        fprintf(stderr, "usage: %s <binary.so> <resource-uri> cycles <n> | run <t_end> <h>\n", argv[0]);
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "driver: %s\n", dlerror());
        return 2;
    }
    load_api(lib, &a);
    if (strcmp(argv[3], "cycles") == 0) rc = cycles(&a, argv[2], atol(argv[4]));
    else if (strcmp(argv[3], "run") == 0 && argc >= 6) rc = full_run(&a, argv[2], atof(argv[4]), atof(argv[5]));
    else rc = 2;
    dlclose(lib);
    return rc;
}
