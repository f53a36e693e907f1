/*
 * fmi2Functions.c: the FMI 2.0 co-simulation entry points of the project's native FMUs.
 *
 * Each function checks, in this order, that its component is an instance of
 * this FMU, that the call is allowed in the instance's state (one allowed-state
 * mask per function, below) and its arguments (NULL pointers, sizes, the step's
 * size, communication point and stop time); then cosimulation.c does the work
 * (cosimulation.h). The split follows the Modelica Association's Reference-FMUs
 * (src/fmi2Functions.c: the API with its masks; src/cosimulation.c: the
 * instance), written anew. A refusal returns fmi2Error (fmi2Discard for a step
 * the FMU cannot take) with a message naming the call, the variable and the
 * value, and leaves the instance as it was: fmi2Fatal is never returned for
 * bad input. Model Exchange is not supported (the functions exist and refuse).
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "cosimulation.h"

/* ---- The allowed-state masks -------------------------------------------------- */

#define MASK_SetDebugLogging ST_ANY
#define MASK_SetupExperiment ST_INSTANTIATED
#define MASK_EnterInitializationMode ST_INSTANTIATED
#define MASK_ExitInitializationMode ST_INITIALIZATION
#define MASK_Terminate (ST_STEP | ST_STEP_FAILED)
#define MASK_Reset ST_ANY
#define MASK_Get (ST_INITIALIZATION | ST_STEP | ST_STEP_FAILED | ST_TERMINATED)
#define MASK_Set (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP)
#define MASK_FMUstate ST_ANY
#define MASK_DoStep ST_STEP
#define MASK_Status (ST_STEP | ST_STEP_FAILED | ST_TERMINATED)

#define BEGIN(call_name, mask) \
    static const char *const call = call_name; \
    FmuInstance *c = cs_instance_of(component); \
    if (!c) return fmi2Error; \
    if (!cs_allowed(c, (mask), call)) return fmi2Error

#define REQUIRE(ptr) \
    do { \
        if (!(ptr)) { \
            fmu_log(c, FMU_LOG_ERROR, "%s: the argument %s must not be NULL", call, #ptr); \
            return fmi2Error; \
        } \
    } while (0)

/* ---- Inquire, logging, instantiation ------------------------------------------ */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean loggingOn,
                               size_t nCategories, const fmi2String categories[]) {
    BEGIN("fmi2SetDebugLogging", MASK_SetDebugLogging);
    if (nCategories > 0) REQUIRE(categories);
    return cs_set_debug_logging(c, call, loggingOn != fmi2False, nCategories, categories);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)visible;
    if (!functions || !functions->logger) return NULL;   /* nobody to tell */
    if (!functions->allocateMemory || !functions->freeMemory) {
        cs_refuse_instantiation(functions, instanceName, "fmi2Instantiate: %s",
                                "allocateMemory and freeMemory must not be NULL");
        return NULL;
    }
    if (!instanceName) {
        cs_refuse_instantiation(functions, instanceName, "fmi2Instantiate: %s",
                                "instanceName must not be NULL");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        cs_refuse_instantiation(functions, instanceName, "fmi2Instantiate: %s",
                                MODEL_IDENTIFIER " is a co-simulation FMU only (fmuType must be "
                                "fmi2CoSimulation, not fmi2ModelExchange)");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        cs_refuse_instantiation(functions, instanceName, "fmi2Instantiate: GUID mismatch: the "
                                "host passed %s, this binary of " MODEL_IDENTIFIER " has "
                                MODEL_GUID " (modelDescription.xml and binary are from "
                                "different builds)", fmuGUID);
        return NULL;
    }
    return cs_create_instance(instanceName, fmuResourceLocation, functions,
                              loggingOn != fmi2False);
}

void fmi2FreeInstance(fmi2Component component) {
    FmuInstance *c = cs_instance_of(component);
    if (c) cs_free_instance(c);
}

/* ---- Initialization, termination, reset --------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    BEGIN("fmi2SetupExperiment", MASK_SetupExperiment);
    (void)toleranceDefined;
    (void)tolerance;                    /* exact integration: no tolerance to use */
    if (!isfinite(startTime)) {
        fmu_log(c, FMU_LOG_ERROR, "%s: startTime = %g s is not finite", call, startTime);
        return fmi2Error;
    }
    if (stopTimeDefined && !(stopTime >= startTime && isfinite(stopTime))) {
        fmu_log(c, FMU_LOG_ERROR, "%s: stopTime = %.17g s is before startTime = %.17g s (or not "
                "finite)", call, stopTime, startTime);
        return fmi2Error;
    }
    c->p.start_time = startTime;
    c->p.stop_defined = stopTimeDefined != fmi2False;
    c->p.stop_time = c->p.stop_defined ? stopTime : 0.0;
    c->p.time = startTime;
    c->p.dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component component) {
    BEGIN("fmi2EnterInitializationMode", MASK_EnterInitializationMode);
    c->p.state = ST_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component component) {
    BEGIN("fmi2ExitInitializationMode", MASK_ExitInitializationMode);
    c->p.time = c->p.start_time;
    if ((c->p.dirty || !c->p.core_ready) && !cs_build_core(c, call)) return fmi2Error;
    c->p.state = ST_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component component) {
    BEGIN("fmi2Terminate", MASK_Terminate);
    c->p.state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component component) {
    BEGIN("fmi2Reset", MASK_Reset);
    cs_set_start_values(c);
    return fmi2OK;
}

/* ---- Getters and setters ------------------------------------------------------------ */

/* The pointers of a get (checked only if there are values); then cosimulation.c. */
#define GET_ARGUMENTS(type) \
    do { \
        if (nvr == 0) return fmi2OK; \
        if (!vr || !value) { \
            fmu_log(c, FMU_LOG_ERROR, "%s: the argument %s must not be NULL", call, \
                    vr ? "value" : "vr"); \
            return fmi2Error; \
        } \
        if (!cs_prepare_get(c, call, vr, nvr, (type))) return fmi2Error; \
    } while (0)

fmi2Status fmi2GetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    BEGIN("fmi2GetReal", MASK_Get);
    GET_ARGUMENTS(FMU_REAL);
    for (size_t i = 0; i < nvr; i++) value[i] = c->p.v[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    BEGIN("fmi2GetInteger", MASK_Get);
    GET_ARGUMENTS(FMU_INTEGER);
    for (size_t i = 0; i < nvr; i++) value[i] = (fmi2Integer)c->p.v[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    BEGIN("fmi2GetBoolean", MASK_Get);
    GET_ARGUMENTS(FMU_BOOLEAN);
    for (size_t i = 0; i < nvr; i++) value[i] = c->p.v[vr[i]] != 0.0 ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    BEGIN("fmi2GetString", MASK_Get);
    (void)value;
    if (nvr > 0) {
        fmu_log(c, FMU_LOG_ERROR, "%s: this model has no String variables (valueReference %u)",
                call, vr ? vr[0] : 0u);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    BEGIN("fmi2SetReal", MASK_Set);
    if (nvr == 0) return fmi2OK;
    REQUIRE(vr);
    REQUIRE(value);
    return cs_set_values(c, call, vr, nvr, value, FMU_REAL);
}

#define SET_CHUNK 64

/* Integers and Booleans: converted to doubles in chunks (no allocation), all checked
 * before any is stored. */
static fmi2Status set_whole(FmuInstance *c, const char *call, const fmi2ValueReference vr[],
                            size_t nvr, const int *value, FmuType type) {
    double x[SET_CHUNK];
    if (nvr > SET_CHUNK) {
        fmu_log(c, FMU_LOG_ERROR, "%s: at most %d values per call (got %lu)", call, SET_CHUNK,
                (unsigned long)nvr);
        return fmi2Error;
    }
    for (size_t i = 0; i < nvr; i++)
        x[i] = type == FMU_BOOLEAN ? (value[i] != fmi2False ? 1.0 : 0.0) : (double)value[i];
    return cs_set_values(c, call, vr, nvr, x, type);
}

fmi2Status fmi2SetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    BEGIN("fmi2SetInteger", MASK_Set);
    if (nvr == 0) return fmi2OK;
    REQUIRE(vr);
    REQUIRE(value);
    return set_whole(c, call, vr, nvr, value, FMU_INTEGER);
}

fmi2Status fmi2SetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    BEGIN("fmi2SetBoolean", MASK_Set);
    if (nvr == 0) return fmi2OK;
    REQUIRE(vr);
    REQUIRE(value);
    return set_whole(c, call, vr, nvr, value, FMU_BOOLEAN);
}

fmi2Status fmi2SetString(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    BEGIN("fmi2SetString", MASK_Set);
    (void)value;
    if (nvr > 0) {
        fmu_log(c, FMU_LOG_ERROR, "%s: this model has no String variables (valueReference %u)",
                call, vr ? vr[0] : 0u);
        return fmi2Error;
    }
    return fmi2OK;
}

/* ---- Saved states ----------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *FMUstate) {
    BEGIN("fmi2GetFMUstate", MASK_FMUstate);
    REQUIRE(FMUstate);
    return cs_get_state(c, call, FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate FMUstate) {
    BEGIN("fmi2SetFMUstate", MASK_FMUstate);
    return cs_set_state(c, call, FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *FMUstate) {
    BEGIN("fmi2FreeFMUstate", MASK_FMUstate);
    REQUIRE(FMUstate);
    return cs_free_state(c, call, FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate FMUstate,
                                      size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", MASK_FMUstate);
    REQUIRE(size);
    return cs_state_size(c, call, FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    BEGIN("fmi2SerializeFMUstate", MASK_FMUstate);
    REQUIRE(serializedState);
    return cs_serialize(c, call, FMUstate, serializedState, size, "fmi2SerializedFMUstateSize");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    BEGIN("fmi2DeSerializeFMUstate", MASK_FMUstate);
    REQUIRE(serializedState);
    REQUIRE(FMUstate);
    return cs_deserialize(c, call, serializedState, size, FMUstate);
}

/* ---- Stepping ---------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component component, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    double t = currentCommunicationPoint, h = communicationStepSize, end, now;
    BEGIN("fmi2DoStep", MASK_DoStep);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!(h > 0 && isfinite(h))) {
        fmu_log(c, FMU_LOG_DISCARD, "doStep refused: communicationStepSize = %.17g s must be "
                "> 0", h);
        return fmi2Discard;
    }
    now = c->p.time;
    if (!(fabs(t - now) <= fmu_time_tolerance(now))) {
        fmu_log(c, FMU_LOG_DISCARD, "doStep refused: currentCommunicationPoint = %.17g s, "
                "expected %.17g s (the end of the last step)", t, now);
        return fmi2Discard;
    }
    end = t + h;
    if (c->p.stop_defined && end > c->p.stop_time + fmu_time_tolerance(c->p.stop_time)) {
        fmu_log(c, FMU_LOG_ERROR, "%s: the step to %.17g s goes past stopTime = %.17g s", call,
                end, c->p.stop_time);
        return fmi2Error;
    }
    return cs_do_step(c, t, h);
}

fmi2Status fmi2CancelStep(fmi2Component component) {
    BEGIN("fmi2CancelStep", ST_ANY);
    fmu_log(c, FMU_LOG_ERROR, "%s: doStep never runs asynchronously here: nothing to cancel", call);
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component component, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    BEGIN("fmi2SetRealInputDerivatives", ST_ANY);
    (void)vr; (void)nvr; (void)order; (void)value;
    fmu_log(c, FMU_LOG_ERROR, "%s: not supported (canInterpolateInputs=\"false\")", call);
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component component, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[]) {
    BEGIN("fmi2GetRealOutputDerivatives", ST_ANY);
    (void)vr; (void)nvr; (void)order; (void)value;
    fmu_log(c, FMU_LOG_ERROR, "%s: not supported (maxOutputDerivativeOrder=\"0\")", call);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component component,
                                        const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    BEGIN("fmi2GetDirectionalDerivative", ST_ANY);
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    fmu_log(c, FMU_LOG_ERROR, "%s: not supported (providesDirectionalDerivative=\"false\")", call);
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component component, const fmi2StatusKind s, fmi2Status *value) {
    BEGIN("fmi2GetStatus", MASK_Status);
    (void)s; (void)value;
    fmu_log(c, FMU_LOG_ERROR, "%s: no asynchronous step is ever pending", call);
    return fmi2Error;
}

fmi2Status fmi2GetRealStatus(fmi2Component component, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN("fmi2GetRealStatus", MASK_Status);
    REQUIRE(value);
    if (s != fmi2LastSuccessfulTime) {
        fmu_log(c, FMU_LOG_ERROR, "%s: only fmi2LastSuccessfulTime is a Real status", call);
        return fmi2Error;
    }
    *value = c->p.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component component, const fmi2StatusKind s,
                                fmi2Integer *value) {
    BEGIN("fmi2GetIntegerStatus", MASK_Status);
    (void)s; (void)value;
    fmu_log(c, FMU_LOG_ERROR, "%s: there is no Integer status", call);
    return fmi2Error;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component component, const fmi2StatusKind s,
                                fmi2Boolean *value) {
    BEGIN("fmi2GetBooleanStatus", MASK_Status);
    REQUIRE(value);
    if (s != fmi2Terminated) {
        fmu_log(c, FMU_LOG_ERROR, "%s: only fmi2Terminated is a Boolean status", call);
        return fmi2Error;
    }
    *value = fmi2False;                 /* the FMU never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component component, const fmi2StatusKind s,
                               fmi2String *value) {
    BEGIN("fmi2GetStringStatus", MASK_Status);
    (void)s; (void)value;
    fmu_log(c, FMU_LOG_ERROR, "%s: no asynchronous step is ever pending", call);
    return fmi2Error;
}

/* ---- Model Exchange: not supported (exported so that every host finds the symbols) ---- */

#define NOT_ME(call_name) \
    FmuInstance *c = cs_instance_of(component); \
    if (c) fmu_log(c, FMU_LOG_ERROR, "%s: this is a co-simulation FMU only", call_name); \
    return fmi2Error

fmi2Status fmi2EnterEventMode(fmi2Component component) { NOT_ME("fmi2EnterEventMode"); }

fmi2Status fmi2NewDiscreteStates(fmi2Component component, fmi2EventInfo *info) {
    (void)info;
    NOT_ME("fmi2NewDiscreteStates");
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component component) {
    NOT_ME("fmi2EnterContinuousTimeMode");
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component component, fmi2Boolean noSet,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminate) {
    (void)noSet; (void)enterEventMode; (void)terminate;
    NOT_ME("fmi2CompletedIntegratorStep");
}

fmi2Status fmi2SetTime(fmi2Component component, fmi2Real time) {
    (void)time;
    NOT_ME("fmi2SetTime");
}

fmi2Status fmi2SetContinuousStates(fmi2Component component, const fmi2Real x[], size_t nx) {
    (void)x; (void)nx;
    NOT_ME("fmi2SetContinuousStates");
}

fmi2Status fmi2GetDerivatives(fmi2Component component, fmi2Real derivatives[], size_t nx) {
    (void)derivatives; (void)nx;
    NOT_ME("fmi2GetDerivatives");
}

fmi2Status fmi2GetEventIndicators(fmi2Component component, fmi2Real eventIndicators[],
                                  size_t ni) {
    (void)eventIndicators; (void)ni;
    NOT_ME("fmi2GetEventIndicators");
}

fmi2Status fmi2GetContinuousStates(fmi2Component component, fmi2Real x[], size_t nx) {
    (void)x; (void)nx;
    NOT_ME("fmi2GetContinuousStates");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component component, fmi2Real x_nominal[],
                                             size_t nx) {
    (void)x_nominal; (void)nx;
    NOT_ME("fmi2GetNominalsOfContinuousStates");
}
