/*
 * Shared FMI 2.0 layer: every fmi2* function of Co-Simulation and Model Exchange, implemented once
 * for all FMUs of this repository.  The model plugs in through FMU_MODEL_SYMBOL (fmu_config.h,
 * generated), an fmu_model whose hooks are written in the model's glue file.  What this layer
 * shares with the FMI 3.0 one (fmu3_layer.c) is in fmu_core.c: state machine, checks, model
 * building, stepping, FMU state.  This file binds it to the fmi2 types and calling conventions.
 *
 * Internal code never calls an exported fmi2* function (an importer may have loaded another
 * FMU's symbols globally, Reference-FMUs#215).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_config.h"
#include "fmu_core.h"

extern const fmu_model FMU_MODEL_SYMBOL;

#define M_CS_STATUS (ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED)

/* ---------------------------------------------------------------------------------------------- */
/* Logging                                                                                         */
/* ---------------------------------------------------------------------------------------------- */

/* The FMI 2.0 logger treats the message as a printf format and '#<type><vr>#' as a variable
 * reference, so a literal '%' or '#' (a path, an instance name) must be doubled. */
static void escape_message(const char *in, char *out, size_t out_len) {
    size_t j = 0;
    for (size_t i = 0; in[i] != '\0' && j + 2 < out_len; i++) {
        if (in[i] == '%' || in[i] == '#') out[j++] = in[i];
        out[j++] = in[i];
    }
    out[j] = '\0';
}

static void emit2(const fmu_instance *c, int status, const char *category, const char *msg) {
    char esc[2 * FMU_MSG_LEN];
    fmi2CallbackLogger logger = (fmi2CallbackLogger)c->logger;
    escape_message(msg, esc, sizeof esc);
    logger(c->env, c->name != NULL ? c->name : "", (fmi2Status)status, category, esc);
}

/* Before an instance exists (fmi2Instantiate failures). */
static void log_pre(const fmi2CallbackFunctions *cb, const char *name, const char *fmt, ...) FMU_PRINTF_FORMAT(3, 4);
static void log_pre(const fmi2CallbackFunctions *cb, const char *name, const char *fmt, ...) {
    char raw[FMU_MSG_LEN], esc[2 * FMU_MSG_LEN];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(raw, sizeof raw, fmt, ap);
    va_end(ap);
    escape_message(raw, esc, sizeof esc);
    cb->logger(cb->componentEnvironment, name != NULL ? name : "", fmi2Error, fmu_log_category[LOG_ERROR], esc);
}

/* ---------------------------------------------------------------------------------------------- */
/* Entry guard                                                                                     */
/* ---------------------------------------------------------------------------------------------- */

/* A component from another FMU built on this layer has the same magic but another model. */
static fmu_instance *as_instance(fmi2Component comp) {
    fmu_instance *c = fmu_as_instance(comp, &FMU_MODEL_SYMBOL);
    return c != NULL && c->generation == 2 ? c : NULL;
}

#define ENTER(fn, mask)                                                                            \
    fmu_instance *c = as_instance(comp);                                                           \
    if (!fmu_enter(c, (mask), (fn), -1)) return fmi2Error

#define ENTER_CS(fn, mask)                                                                         \
    fmu_instance *c = as_instance(comp);                                                           \
    if (!fmu_enter(c, (mask), (fn), FMU_IF_CS)) return fmi2Error

#define ENTER_ME(fn, mask)                                                                         \
    fmu_instance *c = as_instance(comp);                                                           \
    if (!fmu_enter(c, (mask), (fn), FMU_IF_ME)) return fmi2Error

#define REQUIRE_PTR(fn, p)                                                                         \
    do {                                                                                           \
        if ((p) == NULL) {                                                                         \
            LOG_ERR(c, "%s: argument %s must not be NULL", fn, #p);                                \
            return fmi2Error;                                                                      \
        }                                                                                          \
    } while (0)

#define STATUS(x) ((x) == 0 ? fmi2OK : fmi2Error)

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
    /* fmi2ModelExchange = FMU_IF_ME, fmi2CoSimulation = FMU_IF_CS */
    c = fmu_new_instance(M, 2, functions->allocateMemory, functions->freeMemory, instanceName, (int)fmuType,
                         loggingOn, functions->componentEnvironment, (void (*)(void))functions->logger, emit2);
    if (c == NULL) {
        log_pre(functions, instanceName, "fmi2Instantiate: out of memory");
        return NULL;
    }
    c->resource_dir = fmu_resource_path(c->alloc, c->dealloc, fmuResourceLocation, &why);
    if (why != NULL)
        fmu_logf(c, FMU_WARNING, LOG_WARNING, "fmi2Instantiate: ignoring fmuResourceLocation '%s': %s",
                 fmuResourceLocation, why);
    else if (c->resource_dir != NULL)
        fmu_logf(c, FMU_OK, LOG_EVENTS, "fmi2Instantiate: resources at '%s'", c->resource_dir);
    fmu_logf(c, FMU_OK, LOG_EVENTS, "fmi2Instantiate: %s %s instance '%s'", d->model_identifier,
             fmuType == fmi2CoSimulation ? "Co-Simulation" : "Model Exchange", instanceName);
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    fmu_instance *c = as_instance(comp);
    if (c == NULL) return; /* NULL, foreign or already freed */
    if (c->log_mask & (1u << LOG_ALL)) fmu_logf(c, FMU_OK, LOG_ALL, "fmi2FreeInstance");
    fmu_free_instance(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ENTER("fmi2SetDebugLogging", M_ANY);
    return STATUS(fmu_set_debug_logging(c, "fmi2SetDebugLogging", loggingOn, nCategories, categories));
}

/* ---------------------------------------------------------------------------------------------- */
/* Initialization, termination, reset                                                              */
/* ---------------------------------------------------------------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ENTER("fmi2SetupExperiment", ST_INSTANTIATED);
    return STATUS(fmu_setup(c, "fmi2SetupExperiment", toleranceDefined, tolerance, startTime, stopTimeDefined,
                            stopTime));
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
    return STATUS(fmu_exit_init(c, "fmi2ExitInitializationMode"));
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    ENTER("fmi2Terminate", M_TERMINATE);
    fmu_refresh(c, "fmi2Terminate"); /* final values stay readable */
    c->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    ENTER("fmi2Reset", M_ANY);
    fmu_reset_instance(c);
    return fmi2OK;
}

/* ---------------------------------------------------------------------------------------------- */
/* Getters and setters                                                                             */
/* ---------------------------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    /* hot: the common case inline (fmu_core.h), anything else ENTER and fmu_get in fmu_api_get_real */
    fmu_instance *c = as_instance(comp);
    if (c != NULL && fmu_enter_allowed(c, M_GET, -1) && vr != NULL && value != NULL && !fmu_outputs_stale(c) &&
        fmu_get_current(c, FMU_REAL, vr, nvr, value, EL_DOUBLE))
        return fmi2OK;
    return (fmi2Status)fmu_api_get_real(c, "fmi2GetReal", vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    ENTER("fmi2GetInteger", M_GET);
    return (fmi2Status)fmu_get(c, "fmi2GetInteger", FMU_INTEGER, vr, nvr, value, EL_INT);
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    ENTER("fmi2GetBoolean", M_GET);
    /* fmi2Boolean is an int: 0 or 1 */
    return (fmi2Status)fmu_get(c, "fmi2GetBoolean", FMU_BOOLEAN, vr, nvr, value, EL_INT);
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    ENTER("fmi2GetString", M_GET);
    /* no String variables: any vr is unknown */
    if (fmu_get_prologue(c, "fmi2GetString", -1, vr, nvr, value) != 0) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    /* hot: the common case inline (fmu_core.h), anything else ENTER and fmu_set in fmu_api_set_real */
    fmu_instance *c = as_instance(comp);
    /* (not in ContinuousTimeMode, where only continuous inputs may be set: the general path) */
    if (c != NULL && fmu_enter_allowed(c, M_SET_REAL & ~ST_CONT_MODE, -1) && nvr > 0 && vr != NULL &&
        value != NULL && fmu_set_plain_run(c, vr, nvr, value))
        return fmi2OK;
    return (fmi2Status)fmu_api_set_real(c, "fmi2SetReal", vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    ENTER("fmi2SetInteger", M_SET_OTHER);
    return STATUS(fmu_set_values(c, "fmi2SetInteger", FMU_INTEGER, vr, nvr, value, EL_INT));
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    ENTER("fmi2SetBoolean", M_SET_OTHER);
    return STATUS(fmu_set_values(c, "fmi2SetBoolean", FMU_BOOLEAN, vr, nvr, value, EL_INT));
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    ENTER("fmi2SetString", M_SET_OTHER);
    return STATUS(fmu_set_values(c, "fmi2SetString", -1, vr, nvr, value, EL_INT));
}

/* ---------------------------------------------------------------------------------------------- */
/* FMU state                                                                                       */
/* ---------------------------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    ENTER("fmi2GetFMUstate", M_FMUSTATE);
    REQUIRE_PTR("fmi2GetFMUstate", FMUstate);
    return STATUS(fmu_snap_get(c, "fmi2GetFMUstate", FMUstate));
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate) {
    ENTER("fmi2SetFMUstate", M_FMUSTATE);
    REQUIRE_PTR("fmi2SetFMUstate", FMUstate);
    return STATUS(fmu_snap_set(c, "fmi2SetFMUstate", FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    ENTER("fmi2FreeFMUstate", M_FMUSTATE);
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    fmu_free(c, *FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size) {
    ENTER("fmi2SerializedFMUstateSize", M_FMUSTATE);
    REQUIRE_PTR("fmi2SerializedFMUstateSize", FMUstate);
    REQUIRE_PTR("fmi2SerializedFMUstateSize", size);
    if (!fmu_snap_valid_arg(c, "fmi2SerializedFMUstateSize", "the state", FMUstate, fmu_snap_size(c))) return fmi2Error;
    *size = fmu_snap_size(c);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size) {
    ENTER("fmi2SerializeFMUstate", M_FMUSTATE);
    REQUIRE_PTR("fmi2SerializeFMUstate", FMUstate);
    REQUIRE_PTR("fmi2SerializeFMUstate", serializedState);
    if (!fmu_snap_valid_arg(c, "fmi2SerializeFMUstate", "the state", FMUstate, fmu_snap_size(c))) return fmi2Error;
    if (size < fmu_snap_size(c)) {
        LOG_ERR(c, "fmi2SerializeFMUstate: size = %zu, need %zu (fmi2SerializedFMUstateSize)", size, fmu_snap_size(c));
        return fmi2Error;
    }
    memcpy(serializedState, FMUstate, fmu_snap_size(c));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    void *blk;
    ENTER("fmi2DeSerializeFMUstate", M_FMUSTATE);
    REQUIRE_PTR("fmi2DeSerializeFMUstate", serializedState);
    REQUIRE_PTR("fmi2DeSerializeFMUstate", FMUstate);
    if (!fmu_snap_valid_arg(c, "fmi2DeSerializeFMUstate", "the bytes", serializedState, size)) return fmi2Error;
    blk = fmu_alloc(c, fmu_snap_size(c));
    if (blk == NULL) {
        LOG_ERR(c, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    memcpy(blk, serializedState, fmu_snap_size(c));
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
    (void)noSetFMUStatePriorToCurrentPoint;
    /* hot: the step inline (fmu_core.h) once the entry check passes, else ENTER_CS in fmu_api_do_step */
    fmu_instance *c = as_instance(comp);
    if (c == NULL || !fmu_enter_allowed(c, ST_STEP_COMPLETE, FMU_IF_CS))
        return (fmi2Status)fmu_api_do_step(c, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
    return fmu_do_step_common(c, "fmi2DoStep", currentCommunicationPoint, communicationStepSize) == 0 ? fmi2OK
                                                                                                      : fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
    ENTER_CS("fmi2CancelStep", ST_STEP_COMPLETE | ST_STEP_FAILED);
    LOG_ERR(c, "fmi2CancelStep: fmi2DoStep always completes synchronously (canRunAsynchronuously=\"false\")");
    return fmi2Error;
}

/* A status kind the FMU does not provide: fmi2Discard, as the standard asks. */
static fmi2Status status_unavailable(const fmu_instance *c, const char *fn, fmi2StatusKind s) {
    fmu_logf(c, FMU_DISCARD, LOG_WARNING, "%s: status kind %d is not available", fn, (int)s);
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

/* In an entry point: return fmi2OK for an empty array, fmi2Error for a bad one. */
#define ME_ARRAY(fn, arr, n, expected, noun)                                                       \
    do {                                                                                           \
        const int ok_ = fmu_me_array(c, (fn), #arr, (arr), #n, (n), (expected), (noun));           \
        if (ok_ <= 0) return ok_ == 0 ? fmi2OK : fmi2Error;                                        \
    } while (0)

fmi2Status fmi2EnterEventMode(fmi2Component comp) {
    ENTER_ME("fmi2EnterEventMode", ST_EVENT_MODE | ST_CONT_MODE);
    c->state = ST_EVENT_MODE;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *eventInfo) {
    double t_next;
    int has_next;
    ENTER_ME("fmi2NewDiscreteStates", ST_EVENT_MODE);
    REQUIRE_PTR("fmi2NewDiscreteStates", eventInfo);
    if (fmu_event_update(c, "fmi2NewDiscreteStates", &has_next, &t_next) != 0) return fmi2Error;
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = has_next ? fmi2True : fmi2False;
    eventInfo->nextEventTime = t_next;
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
    return STATUS(fmu_set_time(c, "fmi2SetTime", time));
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t nx) {
    ENTER_ME("fmi2SetContinuousStates", ST_CONT_MODE);
    ME_ARRAY("fmi2SetContinuousStates", x, nx, c->model->desc->n_states, "states");
    return STATUS(fmu_set_states(c, "fmi2SetContinuousStates", x, nx));
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real derivatives[], size_t nx) {
    ENTER_ME("fmi2GetDerivatives", M_DERIVATIVES);
    ME_ARRAY("fmi2GetDerivatives", derivatives, nx, c->model->desc->n_states, "states");
    return STATUS(fmu_get_derivatives(c, "fmi2GetDerivatives", derivatives, nx));
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real eventIndicators[], size_t ni) {
    ENTER_ME("fmi2GetEventIndicators", M_ME_STATES);
    ME_ARRAY("fmi2GetEventIndicators", eventIndicators, ni, c->model->desc->n_event_indicators, "event indicators");
    /* the fmu_model hooks have no event-indicator function: a spec declaring some cannot be served */
    LOG_ERR(c, "fmi2GetEventIndicators: the layer has no event-indicator hook for %zu indicators", ni);
    return fmi2Error;
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx) {
    ENTER_ME("fmi2GetContinuousStates", M_ME_STATES);
    ME_ARRAY("fmi2GetContinuousStates", x, nx, c->model->desc->n_states, "states");
    return STATUS(fmu_get_states(c, "fmi2GetContinuousStates", x, nx));
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real x_nominal[], size_t nx) {
    ENTER_ME("fmi2GetNominalsOfContinuousStates", M_NOMINALS);
    ME_ARRAY("fmi2GetNominalsOfContinuousStates", x_nominal, nx, c->model->desc->n_states, "states");
    return STATUS(fmu_get_nominals(c, "fmi2GetNominalsOfContinuousStates", x_nominal, nx));
}
