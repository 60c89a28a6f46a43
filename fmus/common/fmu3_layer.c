/*
 * Shared FMI 3.0 layer: every fmi3* function, Co-Simulation and Model Exchange, for every FMU of
 * this repository, on the same core (fmu_core.c) and model hooks (fmu_layer.h) as the FMI 2.0
 * layer, so one variables.toml and one glue file give both generations.
 *
 * What FMI 3.0 changes and how it maps onto the core:
 *  - fmi3EnterInitializationMode carries the experiment (FMI 2.0's fmi2SetupExperiment);
 *  - StepMode is the core's StepComplete; Co-Simulation without event mode (hasEventMode="false":
 *    faults of the plant are handled inside its steps), so an importer asking eventModeUsed is
 *    refused at instantiation;
 *  - Float64 / Int32 / Boolean are the spec's Real / Integer / Boolean; every other type, clocks,
 *    configuration mode and scheduled execution are exported and refuse with fmi3Error and a log line;
 *  - fmi3UpdateDiscreteStates reports the glue's next time event (event_update hook) as
 *    nextEventTime;
 *  - the logger gets the plain message (no '%' doubling: FMI 3.0 messages are not formats); it
 *    may be NULL; memory comes from the C library (FMI 3.0 has no allocator callbacks).
 * Internal code never calls an exported fmi3* function (Reference-FMUs#215).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_config.h"
#include "fmu_core.h"

extern const fmu_model FMU_MODEL_SYMBOL;

#define M_CONFIG (ST_INSTANTIATED | ST_STEP_COMPLETE | ST_EVENT_MODE)

static void emit3(const fmu_instance *c, int status, const char *category, const char *msg) {
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)c->logger;
    if (logger != NULL) logger(c->env, (fmi3Status)status, category, msg);
}

static fmu_instance *as_instance(fmi3Instance inst) {
    fmu_instance *c = fmu_as_instance(inst, &FMU_MODEL_SYMBOL);
    return c != NULL && c->generation == 3 ? c : NULL;
}

#define ENTER(fn, mask)                                                                            \
    fmu_instance *c = as_instance(instance);                                                       \
    if (!fmu_enter(c, (mask), (fn), -1)) return fmi3Error

#define ENTER_CS(fn, mask)                                                                         \
    fmu_instance *c = as_instance(instance);                                                       \
    if (!fmu_enter(c, (mask), (fn), FMU_IF_CS)) return fmi3Error

#define ENTER_ME(fn, mask)                                                                         \
    fmu_instance *c = as_instance(instance);                                                       \
    if (!fmu_enter(c, (mask), (fn), FMU_IF_ME)) return fmi3Error

#define REQUIRE_PTR(fn, p)                                                                         \
    do {                                                                                           \
        if ((p) == NULL) {                                                                         \
            LOG_ERR(c, "%s: argument %s must not be NULL", fn, #p);                                \
            return fmi3Error;                                                                      \
        }                                                                                          \
    } while (0)

#define STATUS(x) ((x) == 0 ? fmi3OK : fmi3Error)

/* A refusal for a feature the FMU does not offer (the XML says so); the instance is unchanged. */
#define NOT_PROVIDED(fn, why)                                                                      \
    do {                                                                                           \
        LOG_ERR(c, "%s: not provided (%s)", fn, why);                                              \
        return fmi3Error;                                                                          \
    } while (0)

const char *fmi3GetVersion(void) { return fmi3Version; }

/* ---------------------------------------------------------------------------------------------- */
/* Creation and destruction                                                                        */
/* ---------------------------------------------------------------------------------------------- */

/* Reasons to refuse an instantiation, sent to the importer's logger (there is no instance yet). */
static void log_pre(fmi3InstanceEnvironment env, fmi3LogMessageCallback logger, const char *msg) {
    if (logger != NULL) logger(env, fmi3Error, fmu_log_category[LOG_ERROR], msg);
}

static fmi3Instance instantiate(const char *fn, int type, fmi3String instanceName, fmi3String token,
                                fmi3String resourcePath, fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                fmi3LogMessageCallback logMessage) {
    const fmu_model *M = &FMU_MODEL_SYMBOL;
    const fmu_model_desc *d = M->desc;
    fmu_instance *c;
    char msg[FMU_MSG_LEN];
    if (instanceName == NULL || instanceName[0] == '\0') {
        snprintf(msg, sizeof msg, "%s: instanceName must be a non-empty string", fn);
        log_pre(env, logMessage, msg);
        return NULL;
    }
    if (token == NULL || strcmp(token, d->guid) != 0) {
        snprintf(msg, sizeof msg,
                 "%s: instantiationToken %s does not match %s of this %s binary (modelDescription.xml and "
                 "binary from different builds?)",
                 fn, token != NULL ? token : "(NULL)", d->guid, d->model_identifier);
        log_pre(env, logMessage, msg);
        return NULL;
    }
    if (!(type == FMU_IF_CS ? d->has_cs : d->has_me)) {
        snprintf(msg, sizeof msg, "%s: %s does not offer %s", fn, d->model_identifier,
                 type == FMU_IF_CS ? "Co-Simulation" : "Model Exchange");
        log_pre(env, logMessage, msg);
        return NULL;
    }
    c = fmu_new_instance(M, 3, calloc, free, instanceName, type, loggingOn, env, (void (*)(void))logMessage, emit3);
    if (c == NULL) {
        snprintf(msg, sizeof msg, "%s: out of memory", fn);
        log_pre(env, logMessage, msg);
        return NULL;
    }
    if (resourcePath != NULL && resourcePath[0] != '\0') {
        size_t n = strlen(resourcePath) + 1;
        c->resource_dir = (char *)fmu_alloc(c, n);
        if (c->resource_dir == NULL) {
            fmu_free_instance(c);
            snprintf(msg, sizeof msg, "%s: out of memory", fn);
            log_pre(env, logMessage, msg);
            return NULL;
        }
        memcpy(c->resource_dir, resourcePath, n);
        fmu_logf(c, FMU_OK, LOG_EVENTS, "%s: resources at '%s'", fn, c->resource_dir);
    }
    fmu_logf(c, FMU_OK, LOG_EVENTS, "%s: %s %s instance '%s'", fn, d->model_identifier,
             type == FMU_IF_CS ? "Co-Simulation" : "Model Exchange", instanceName);
    return c;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)visible; /* no user interface */
    return instantiate("fmi3InstantiateModelExchange", FMU_IF_ME, instanceName, instantiationToken, resourcePath,
                       loggingOn, instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)visible, (void)earlyReturnAllowed, (void)intermediateUpdate; /* steps never return early */
    if (eventModeUsed) {
        log_pre(instanceEnvironment, logMessage,
                "fmi3InstantiateCoSimulation: eventModeUsed = true, but the FMU has no event mode in "
                "Co-Simulation (hasEventMode=\"false\": events are handled inside fmi3DoStep)");
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0 && requiredIntermediateVariables == NULL) {
        log_pre(instanceEnvironment, logMessage,
                "fmi3InstantiateCoSimulation: requiredIntermediateVariables must not be NULL when "
                "nRequiredIntermediateVariables > 0");
        return NULL;
    }
    return instantiate("fmi3InstantiateCoSimulation", FMU_IF_CS, instanceName, instantiationToken, resourcePath,
                       loggingOn, instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    log_pre(instanceEnvironment, logMessage,
            "fmi3InstantiateScheduledExecution: the FMU offers Model Exchange and/or Co-Simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    fmu_instance *c = as_instance(instance);
    if (c == NULL) return; /* NULL, foreign or already freed */
    if (c->log_mask & (1u << LOG_ALL)) fmu_logf(c, FMU_OK, LOG_ALL, "fmi3FreeInstance");
    fmu_free_instance(c);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    ENTER("fmi3SetDebugLogging", M_ANY);
    return STATUS(fmu_set_debug_logging(c, "fmi3SetDebugLogging", loggingOn, nCategories, categories));
}

/* ---------------------------------------------------------------------------------------------- */
/* Initialization, termination, reset                                                              */
/* ---------------------------------------------------------------------------------------------- */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    ENTER("fmi3EnterInitializationMode", ST_INSTANTIATED);
    if (fmu_setup(c, "fmi3EnterInitializationMode", toleranceDefined, tolerance, startTime, stopTimeDefined,
                  stopTime) != 0)
        return fmi3Error;
    c->initialized = 0;
    c->state = ST_INIT_MODE;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENTER("fmi3ExitInitializationMode", ST_INIT_MODE);
    return STATUS(fmu_exit_init(c, "fmi3ExitInitializationMode"));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ENTER("fmi3EnterEventMode", ST_CONT_MODE | ST_STEP_COMPLETE);
    if (c->type == FMU_IF_CS) NOT_PROVIDED("fmi3EnterEventMode", "hasEventMode=\"false\"");
    c->state = ST_EVENT_MODE;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ENTER("fmi3Terminate", M_TERMINATE);
    fmu_refresh(c, "fmi3Terminate"); /* final values stay readable */
    c->state = ST_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ENTER("fmi3Reset", M_ANY);
    fmu_reset_instance(c);
    return fmi3OK;
}

/* ---------------------------------------------------------------------------------------------- */
/* Getters and setters                                                                             */
/* ---------------------------------------------------------------------------------------------- */

/* FMI 3.0 passes the length of values[] too; for scalar variables it equals nValueReferences. */
static int n_values_ok(const fmu_instance *c, const char *fn, size_t nvr, size_t n_values) {
    if (n_values == nvr) return 1;
    LOG_ERR(c, "%s: nValues = %zu, but the %zu variables are scalars (nValues must be %zu)", fn, n_values, nvr, nvr);
    return 0;
}

#define GETTER(NAME, CTYPE, KIND, EL)                                                              \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, CTYPE values[], \
                             size_t nValues) {                                                     \
        ENTER("fmi3Get" #NAME, M_GET);                                                             \
        if (!n_values_ok(c, "fmi3Get" #NAME, nvr, nValues)) return fmi3Error;                      \
        return (fmi3Status)fmu_get(c, "fmi3Get" #NAME, KIND, vr, nvr, values, EL);                 \
    }

#define SETTER(NAME, CTYPE, KIND, EL, MASK)                                                        \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,    \
                             const CTYPE values[], size_t nValues) {                               \
        ENTER("fmi3Set" #NAME, MASK);                                                              \
        if (!n_values_ok(c, "fmi3Set" #NAME, nvr, nValues)) return fmi3Error;                      \
        return STATUS(fmu_set_values(c, "fmi3Set" #NAME, KIND, vr, nvr, values, EL));              \
    }

/* Float64 also has the independent variable time (FMU_TIME_VR), which is not in the variable table. */
fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    ENTER("fmi3GetFloat64", M_GET);
    if (!n_values_ok(c, "fmi3GetFloat64", nvr, nValues)) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    if (vr == NULL || values == NULL) {
        LOG_ERR(c, "fmi3GetFloat64: vr[] and value[] must not be NULL when nvr = %zu", nvr);
        return fmi3Error;
    }
    {
        size_t i = 0;
        while (i < nvr && vr[i] != FMU_TIME_VR) i++;
        if (i == nvr) /* no time among them: the getters' common path */
            return (fmi3Status)fmu_get(c, "fmi3GetFloat64", FMU_REAL, vr, nvr, values, EL_DOUBLE);
    }
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] != FMU_TIME_VR && fmu_typed_var(c, "fmi3GetFloat64", FMU_REAL, vr[i]) == NULL) return fmi3Error;
    if (fmu_refresh(c, "fmi3GetFloat64") != 0) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == FMU_TIME_VR) values[i] = c->time;
        else fmu_get_values(c, &vr[i], 1, &values[i], EL_DOUBLE);
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 values[],
                          size_t nValues) {
    ENTER("fmi3SetFloat64", M_SET_REAL);
    if (!n_values_ok(c, "fmi3SetFloat64", nvr, nValues)) return fmi3Error;
    for (size_t i = 0; vr != NULL && i < nvr; i++) {
        if (vr[i] == FMU_TIME_VR) {
            LOG_ERR(c, "fmi3SetFloat64: time (vr %u) is the independent variable: it advances by fmi3DoStep or "
                       "fmi3SetTime",
                    (unsigned)vr[i]);
            return fmi3Error;
        }
    }
    return (fmi3Status)fmu_set(c, "fmi3SetFloat64", FMU_REAL, vr, nvr, values, EL_DOUBLE);
}

GETTER(Int32, fmi3Int32, FMU_INTEGER, EL_INT)
GETTER(Boolean, fmi3Boolean, FMU_BOOLEAN, EL_BOOL)
SETTER(Int32, fmi3Int32, FMU_INTEGER, EL_INT, M_SET_OTHER)
SETTER(Boolean, fmi3Boolean, FMU_BOOLEAN, EL_BOOL, M_SET_OTHER)

/* A type the model has no variable of: every vr is refused by name (or as unknown). */
static fmi3Status none_of_type(fmu_instance *c, const char *fn, const char *type, const fmi3ValueReference vr[],
                               size_t nvr) {
    if (nvr == 0) return fmi3OK;
    if (vr == NULL) {
        LOG_ERR(c, "%s: valueReferences must not be NULL when nValueReferences = %zu", fn, nvr);
        return fmi3Error;
    }
    for (size_t i = 0; i < nvr; i++) {
        const fmu_var_info *v = fmu_find_var(c->model->desc, vr[i]);
        if (v == NULL) LOG_ERR(c, "%s: unknown value reference %u", fn, (unsigned)vr[i]);
        else LOG_ERR(c, "%s: %s (vr %u) is a %s variable, not %s", fn, v->name, (unsigned)vr[i],
                     fmu_type_name(c, v->type), type);
        return fmi3Error;
    }
    return fmi3Error;
}

#define NO_GETTER(NAME, CTYPE)                                                                     \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, CTYPE values[], \
                             size_t nValues) {                                                     \
        (void)values;                                                                              \
        ENTER("fmi3Get" #NAME, M_GET);                                                             \
        if (!n_values_ok(c, "fmi3Get" #NAME, nvr, nValues)) return fmi3Error;                      \
        return none_of_type(c, "fmi3Get" #NAME, #NAME, vr, nvr);                                   \
    }

#define NO_SETTER(NAME, CTYPE)                                                                     \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,    \
                             const CTYPE values[], size_t nValues) {                               \
        (void)values;                                                                              \
        ENTER("fmi3Set" #NAME, M_SET_OTHER);                                                       \
        if (!n_values_ok(c, "fmi3Set" #NAME, nvr, nValues)) return fmi3Error;                      \
        return none_of_type(c, "fmi3Set" #NAME, #NAME, vr, nvr);                                   \
    }

NO_GETTER(Float32, fmi3Float32)
NO_GETTER(Int8, fmi3Int8)
NO_GETTER(UInt8, fmi3UInt8)
NO_GETTER(Int16, fmi3Int16)
NO_GETTER(UInt16, fmi3UInt16)
NO_GETTER(UInt32, fmi3UInt32)
NO_GETTER(Int64, fmi3Int64)
NO_GETTER(UInt64, fmi3UInt64)
NO_GETTER(String, fmi3String)
NO_SETTER(Float32, fmi3Float32)
NO_SETTER(Int8, fmi3Int8)
NO_SETTER(UInt8, fmi3UInt8)
NO_SETTER(Int16, fmi3Int16)
NO_SETTER(UInt16, fmi3UInt16)
NO_SETTER(UInt32, fmi3UInt32)
NO_SETTER(Int64, fmi3Int64)
NO_SETTER(UInt64, fmi3UInt64)
NO_SETTER(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    (void)valueSizes, (void)values;
    ENTER("fmi3GetBinary", M_GET);
    if (!n_values_ok(c, "fmi3GetBinary", nvr, nValues)) return fmi3Error;
    return none_of_type(c, "fmi3GetBinary", "Binary", vr, nvr);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueSizes, (void)values;
    ENTER("fmi3SetBinary", M_SET_OTHER);
    if (!n_values_ok(c, "fmi3SetBinary", nvr, nValues)) return fmi3Error;
    return none_of_type(c, "fmi3SetBinary", "Binary", vr, nvr);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    (void)values;
    ENTER("fmi3GetClock", M_GET);
    return none_of_type(c, "fmi3GetClock", "Clock", vr, nvr);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    (void)values;
    ENTER("fmi3SetClock", M_SET_OTHER);
    return none_of_type(c, "fmi3SetClock", "Clock", vr, nvr);
}

/* ---------------------------------------------------------------------------------------------- */
/* Dependencies, derivatives, configuration, clocks: not offered                                   */
/* ---------------------------------------------------------------------------------------------- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference, (void)nDependencies;
    ENTER("fmi3GetNumberOfVariableDependencies", M_GET);
    NOT_PROVIDED("fmi3GetNumberOfVariableDependencies",
                 "providesPerElementDependencies=\"false\"; the dependencies are in modelDescription.xml");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    ENTER("fmi3GetVariableDependencies", M_GET);
    NOT_PROVIDED("fmi3GetVariableDependencies",
                 "providesPerElementDependencies=\"false\"; the dependencies are in modelDescription.xml");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    ENTER("fmi3GetDirectionalDerivative", M_GET);
    NOT_PROVIDED("fmi3GetDirectionalDerivative", "providesDirectionalDerivatives=\"false\"");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    ENTER("fmi3GetAdjointDerivative", M_GET);
    NOT_PROVIDED("fmi3GetAdjointDerivative", "providesAdjointDerivatives=\"false\"");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    ENTER("fmi3EnterConfigurationMode", M_CONFIG);
    NOT_PROVIDED("fmi3EnterConfigurationMode", "the model has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    ENTER("fmi3ExitConfigurationMode", M_ANY);
    NOT_PROVIDED("fmi3ExitConfigurationMode", "the model has no structural parameters");
}

#define NO_CLOCKS(fn) NOT_PROVIDED(fn, "the model has no clocks")

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr, (void)nvr, (void)intervals, (void)qualifiers;
    ENTER("fmi3GetIntervalDecimal", M_ANY);
    NO_CLOCKS("fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions, (void)qualifiers;
    ENTER("fmi3GetIntervalFraction", M_ANY);
    NO_CLOCKS("fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    (void)vr, (void)nvr, (void)shifts;
    ENTER("fmi3GetShiftDecimal", M_ANY);
    NO_CLOCKS("fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    ENTER("fmi3GetShiftFraction", M_ANY);
    NO_CLOCKS("fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    (void)vr, (void)nvr, (void)intervals;
    ENTER("fmi3SetIntervalDecimal", M_ANY);
    NO_CLOCKS("fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    ENTER("fmi3SetIntervalFraction", M_ANY);
    NO_CLOCKS("fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)vr, (void)nvr, (void)shifts;
    ENTER("fmi3SetShiftDecimal", M_ANY);
    NO_CLOCKS("fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    ENTER("fmi3SetShiftFraction", M_ANY);
    NO_CLOCKS("fmi3SetShiftFraction");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference, (void)activationTime;
    ENTER("fmi3ActivateModelPartition", M_ANY);
    NOT_PROVIDED("fmi3ActivateModelPartition", "no Scheduled Execution interface");
}

/* ---------------------------------------------------------------------------------------------- */
/* FMU state                                                                                       */
/* ---------------------------------------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ENTER("fmi3GetFMUState", M_FMUSTATE);
    REQUIRE_PTR("fmi3GetFMUState", FMUState);
    return STATUS(fmu_snap_get(c, "fmi3GetFMUState", FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    ENTER("fmi3SetFMUState", M_FMUSTATE);
    REQUIRE_PTR("fmi3SetFMUState", FMUState);
    return STATUS(fmu_snap_set(c, "fmi3SetFMUState", FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ENTER("fmi3FreeFMUState", M_FMUSTATE);
    if (FMUState == NULL || *FMUState == NULL) return fmi3OK;
    fmu_free(c, *FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    ENTER("fmi3SerializedFMUStateSize", M_FMUSTATE);
    REQUIRE_PTR("fmi3SerializedFMUStateSize", FMUState);
    REQUIRE_PTR("fmi3SerializedFMUStateSize", size);
    if (!fmu_snap_valid_arg(c, "fmi3SerializedFMUStateSize", "the state", FMUState, fmu_snap_size(c))) return fmi3Error;
    *size = fmu_snap_size(c);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    ENTER("fmi3SerializeFMUState", M_FMUSTATE);
    REQUIRE_PTR("fmi3SerializeFMUState", FMUState);
    REQUIRE_PTR("fmi3SerializeFMUState", serializedState);
    if (!fmu_snap_valid_arg(c, "fmi3SerializeFMUState", "the state", FMUState, fmu_snap_size(c))) return fmi3Error;
    if (size < fmu_snap_size(c)) {
        LOG_ERR(c, "fmi3SerializeFMUState: size = %zu, need %zu (fmi3SerializedFMUStateSize)", size, fmu_snap_size(c));
        return fmi3Error;
    }
    memcpy(serializedState, FMUState, fmu_snap_size(c));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    void *blk;
    ENTER("fmi3DeserializeFMUState", M_FMUSTATE);
    REQUIRE_PTR("fmi3DeserializeFMUState", serializedState);
    REQUIRE_PTR("fmi3DeserializeFMUState", FMUState);
    if (!fmu_snap_valid_arg(c, "fmi3DeserializeFMUState", "the bytes", serializedState, size)) return fmi3Error;
    blk = fmu_alloc(c, fmu_snap_size(c));
    if (blk == NULL) {
        LOG_ERR(c, "fmi3DeserializeFMUState: out of memory");
        return fmi3Error;
    }
    memcpy(blk, serializedState, fmu_snap_size(c));
    *FMUState = blk; /* always a new state: the argument is an output */
    return fmi3OK;
}

/* ---------------------------------------------------------------------------------------------- */
/* Co-Simulation                                                                                   */
/* ---------------------------------------------------------------------------------------------- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    ENTER_CS("fmi3EnterStepMode", M_ANY);
    NOT_PROVIDED("fmi3EnterStepMode", "hasEventMode=\"false\": the instance is in step mode after initialization");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr, (void)orders, (void)values, (void)nValues;
    ENTER_CS("fmi3GetOutputDerivatives", ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR);
    if (nvr == 0) return fmi3OK;
    NOT_PROVIDED("fmi3GetOutputDerivatives", "maxOutputDerivativeOrder=\"0\"");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    int rc;
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER_CS("fmi3DoStep", ST_STEP_COMPLETE);
    REQUIRE_PTR("fmi3DoStep", eventHandlingNeeded);
    REQUIRE_PTR("fmi3DoStep", terminateSimulation);
    REQUIRE_PTR("fmi3DoStep", earlyReturn);
    REQUIRE_PTR("fmi3DoStep", lastSuccessfulTime);
    rc = fmu_do_step(c, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    *eventHandlingNeeded = fmi3False; /* no event mode: a fault is latched inside the step */
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = c->time;
    return STATUS(rc);
}

/* ---------------------------------------------------------------------------------------------- */
/* Model Exchange                                                                                  */
/* ---------------------------------------------------------------------------------------------- */

#define ME_ARRAY(fn, arr, n, expected, noun)                                                       \
    do {                                                                                           \
        const int ok_ = fmu_me_array(c, (fn), #arr, (arr), #n, (n), (expected), (noun));           \
        if (ok_ <= 0) return ok_ == 0 ? fmi3OK : fmi3Error;                                        \
    } while (0)

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    ENTER_ME("fmi3EvaluateDiscreteStates", ST_EVENT_MODE | ST_CONT_MODE);
    return fmi3OK; /* discrete states change only at the time events of fmi3UpdateDiscreteStates */
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    double t_next;
    int has_next;
    ENTER_ME("fmi3UpdateDiscreteStates", ST_EVENT_MODE);
    REQUIRE_PTR("fmi3UpdateDiscreteStates", discreteStatesNeedUpdate);
    REQUIRE_PTR("fmi3UpdateDiscreteStates", terminateSimulation);
    REQUIRE_PTR("fmi3UpdateDiscreteStates", nominalsOfContinuousStatesChanged);
    REQUIRE_PTR("fmi3UpdateDiscreteStates", valuesOfContinuousStatesChanged);
    REQUIRE_PTR("fmi3UpdateDiscreteStates", nextEventTimeDefined);
    REQUIRE_PTR("fmi3UpdateDiscreteStates", nextEventTime);
    if (fmu_event_update(c, "fmi3UpdateDiscreteStates", &has_next, &t_next) != 0) return fmi3Error;
    *discreteStatesNeedUpdate = fmi3False;
    *terminateSimulation = fmi3False;
    *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = fmi3False;
    *nextEventTimeDefined = has_next ? fmi3True : fmi3False;
    *nextEventTime = t_next;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    ENTER_ME("fmi3EnterContinuousTimeMode", ST_EVENT_MODE);
    c->state = ST_CONT_MODE;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER_ME("fmi3CompletedIntegratorStep", ST_CONT_MODE);
    REQUIRE_PTR("fmi3CompletedIntegratorStep", enterEventMode);
    REQUIRE_PTR("fmi3CompletedIntegratorStep", terminateSimulation);
    *enterEventMode = fmi3False; /* no step events: faults are time events */
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    ENTER_ME("fmi3SetTime", ST_EVENT_MODE | ST_CONT_MODE);
    return STATUS(fmu_set_time(c, "fmi3SetTime", time));
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    ENTER_ME("fmi3SetContinuousStates", ST_CONT_MODE);
    ME_ARRAY("fmi3SetContinuousStates", continuousStates, nContinuousStates, c->model->desc->n_states, "states");
    return STATUS(fmu_set_states(c, "fmi3SetContinuousStates", continuousStates, nContinuousStates));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    ENTER_ME("fmi3GetContinuousStateDerivatives", M_DERIVATIVES);
    ME_ARRAY("fmi3GetContinuousStateDerivatives", derivatives, nContinuousStates, c->model->desc->n_states,
             "states");
    return STATUS(fmu_get_derivatives(c, "fmi3GetContinuousStateDerivatives", derivatives, nContinuousStates));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    ENTER_ME("fmi3GetEventIndicators", M_ME_STATES);
    ME_ARRAY("fmi3GetEventIndicators", eventIndicators, nEventIndicators, c->model->desc->n_event_indicators,
             "event indicators");
    /* the fmu_model hooks have no event-indicator function: a spec declaring some cannot be served */
    LOG_ERR(c, "fmi3GetEventIndicators: the layer has no event-indicator hook for %zu indicators", nEventIndicators);
    return fmi3Error;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    ENTER_ME("fmi3GetContinuousStates", M_ME_STATES);
    ME_ARRAY("fmi3GetContinuousStates", continuousStates, nContinuousStates, c->model->desc->n_states, "states");
    return STATUS(fmu_get_states(c, "fmi3GetContinuousStates", continuousStates, nContinuousStates));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    ENTER_ME("fmi3GetNominalsOfContinuousStates", M_NOMINALS);
    ME_ARRAY("fmi3GetNominalsOfContinuousStates", nominals, nContinuousStates, c->model->desc->n_states, "states");
    return STATUS(fmu_get_nominals(c, "fmi3GetNominalsOfContinuousStates", nominals, nContinuousStates));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    ENTER_ME("fmi3GetNumberOfEventIndicators", M_ANY);
    REQUIRE_PTR("fmi3GetNumberOfEventIndicators", nEventIndicators);
    *nEventIndicators = c->model->desc->n_event_indicators;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    ENTER_ME("fmi3GetNumberOfContinuousStates", M_ANY);
    REQUIRE_PTR("fmi3GetNumberOfContinuousStates", nContinuousStates);
    *nContinuousStates = c->model->desc->n_states;
    return fmi3OK;
}
