/*
 * fmi3Functions.c: the FMI 3.0 co-simulation entry points of the project's native FMUs.
 *
 * The FMI 3.0 twin of fmi2Functions.c, over the same instance (cosimulation.c, unchanged)
 * and the same models (fmu_model.h, each model.c unchanged): the split of the Modelica
 * Association's Reference-FMUs, whose src/cosimulation.c serves src/fmi2Functions.c and
 * src/fmi3Functions.c alike, written anew. Each function checks, in this order, that its
 * instance is an FMI 3 instance of this FMU, that the call is allowed in the instance's
 * state (the masks below) and its arguments (NULL pointers, nValues, the value references
 * and their FMI 3 types, the step); then cosimulation.c does the work.
 *
 * What FMI 3.0 changes for this layer, and how it is bridged:
 *   - no memory callbacks: the instance is allocated with calloc and released with free
 *     (handed to cosimulation.c as its allocateMemory/freeMemory), everything freed in
 *     fmi3FreeInstance, as the Reference-FMUs do;
 *   - the logger takes a finished message (no printf format) and no instance name:
 *     cosimulation.c's messages reach `host_logger` below, which formats them, names the
 *     FMI 3 functions where the shared texts name the FMI 2 ones (NAMES) and calls the
 *     host's logMessage (which may be NULL: then nothing is logged);
 *   - the resource location is a native path (resourcePath, with a trailing separator),
 *     passed to the shared resource check as the file: URI it expects;
 *   - startTime and stopTime come with fmi3EnterInitializationMode (FMI 2:
 *     fmi2SetupExperiment);
 *   - types: Float64 (FMU_REAL), Int32 (FMU_INTEGER), Boolean, and Enumerations (an
 *     FMU_INTEGER with FMU3_ENUMERATION set in fmi3_config.h), which FMI 3 reads and
 *     writes as Int64;
 *   - arrays: a family U[1..N] of the table is one FMI 3 array at the value reference of
 *     U[1] (FMU3_DIMENSION in fmi3_config.h: N there, -1 at U[2..N], which are no value
 *     references of the FMI 3 FMU); a getter or setter reads or writes all its elements,
 *     in order, and nValues must be the number of values of all the value references (an
 *     array's N, a scalar's 1);
 *   - fmi3DoStep refuses a step it cannot take at all (step <= 0, not the expected
 *     communication point, past the stop time, off the model's grid) with fmi3Error (FMI
 *     3.0, fmi3DoStep: "the communication step could not be carried out at all"), the
 *     instance left in Step Mode and unchanged: the host may take another step (FMI 2:
 *     fmi2Discard, the same texts); it never returns early and never asks for event
 *     handling or termination.
 *   - Scheduled Execution, for a model whose slave class declares a periodic input clock
 *     (fmi3_config.h FMU3_N_CLOCKS; the controller's `decide`, every T_y): the same
 *     instance made by fmi3InstantiateScheduledExecution, its partition one step of the
 *     model over the clock's interval (the section "Scheduled Execution" below).
 * Not supported (hasEventMode, Model Exchange, Configuration Mode, derivatives,
 * intermediate update, clocks other than one periodic input clock): the functions exist
 * and return fmi3Error with a message naming the call. fmi3Fatal is never returned.
 *
 * No global or static mutable data: any number of instances per process.
 */
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cosimulation.h"
#include "fmi3Functions.h"
#include "fmi3_config.h"

/* The shared layer takes value references as fmi2ValueReference arrays. */
typedef char fmu3_vr_sizes_agree[sizeof(fmi3ValueReference) == sizeof(fmi2ValueReference)
                                 ? 1 : -1];

#define FMI3_MAGIC 0x464d5533u          /* "FMU3" */

/* ---- The FMI 3 instance: the shared instance and what FMI 3 adds ---------------------- */

typedef struct {
    unsigned int magic;
    FmuInstance *c;                     /* the shared instance (cosimulation.c) */
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message; /* may be NULL: nothing is logged */
    int in_step;                        /* fmi3DoStep runs (its refusal is logged as an error) */
    int scheduled;                      /* made by fmi3InstantiateScheduledExecution */
} Fmi3Instance;

/* The texts of cosimulation.c that name FMI 2.0 functions or arguments, and their FMI 3.0
 * names: every message passes through this table on its way to the host. */
static const char *const NAMES[][2] = {
    {"fmi2Instantiate", "fmi3InstantiateCoSimulation"},
    {"fmi2ExitInitializationMode", "fmi3ExitInitializationMode"},
    {"fmi2Terminate", "fmi3Terminate"},
    {"fmi2Reset", "fmi3Reset"},
    {"fmi2GetFMUstate", "fmi3GetFMUState"},
    {"fmi2SetFMUstate", "fmi3SetFMUState"},
    {"fmi2FreeFMUstate", "fmi3FreeFMUState"},
    {"fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"},
    {"fmi2FreeInstance", "fmi3FreeInstance"},
    {"fmi2SetupExperiment", "fmi3EnterInitializationMode"},
    {"fmuResourceLocation", "resourcePath"},
    {"of GUID", "of the instantiation token"},
};
#define N_NAMES (sizeof NAMES / sizeof NAMES[0])

/* What a Scheduled Execution instance says instead (looked up before NAMES): its
 * instantiation, its Step Mode (Clock Activation Mode) and its partition's step. */
static const char *const SCHEDULED_NAMES[][2] = {
    {"fmi2Instantiate", "fmi3InstantiateScheduledExecution"},
    {"step mode", "Clock Activation Mode"},
    {"doStep refused", "the partition is refused"},
    {"doStep failed", "the partition failed"},
};
#define N_SCHEDULED_NAMES (sizeof SCHEDULED_NAMES / sizeof SCHEDULED_NAMES[0])

/* The replacement of the name text starts with in table, or NULL; *n: its length. */
static const char *replacement(const char *const table[][2], size_t rows, const char *text,
                               size_t *n) {
    for (size_t k = 0; k < rows; k++) {
        *n = strlen(table[k][0]);
        if (strncmp(text, table[k][0], *n) == 0) return table[k][1];
    }
    return NULL;
}

/* Write text into out with the FMI 2 names of NAMES replaced by their FMI 3 names (and
 * those of SCHEDULED_NAMES first for a Scheduled Execution instance). */
static void translate(const char *text, char *out, size_t size, int scheduled) {
    size_t j = 0;
    while (*text && j + 1 < size) {
        size_t n = 0;
        const char *r = scheduled ? replacement(SCHEDULED_NAMES, N_SCHEDULED_NAMES, text, &n)
                                  : NULL;
        if (!r) r = replacement(NAMES, N_NAMES, text, &n);
        if (r) {
            while (*r && j + 1 < size) out[j++] = *r++;
            text += n;
        } else {
            out[j++] = *text++;
        }
    }
    out[j] = '\0';
}

/* The logger cosimulation.c calls (an fmi2CallbackLogger: a printf format whose '%' the
 * layer doubled, no arguments): formatted, translated, sent to the FMI 3 host. */
static void host_logger(fmi2ComponentEnvironment environment, fmi2String instanceName,
                        fmi2Status status, fmi2String category, fmi2String message, ...) {
    Fmi3Instance *w = (Fmi3Instance *)environment;
    char text[2 * MESSAGE_SIZE], out[2 * MESSAGE_SIZE + 256];
    va_list args;
    (void)instanceName;                 /* FMI 3 messages carry no instance name */
    if (!w || !w->log_message || !message) return;
    /* fmi3DoStep logs its refusal itself, as the error FMI 3 makes of it. */
    if (w->in_step && status == fmi2Discard) return;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    translate(text, out, sizeof out, w->scheduled);
    w->log_message(w->environment, (fmi3Status)status, category ? category : "", out);
}

/* Log through the shared instance (categories, selection, escaping as for FMI 2). */
#define LOG_ERROR(...) fmu_log(w->c, FMU_LOG_ERROR, __VA_ARGS__)

static Fmi3Instance *instance_of(fmi3Instance instance) {
    Fmi3Instance *w = (Fmi3Instance *)instance;
    return (w && w->magic == FMI3_MAGIC && w->c) ? w : NULL;
}

/* ---- The allowed-state masks (the FMI 3.0 co-simulation state machine without Event
 * Mode; ST_STEP_FAILED: a step left a non-finite output) ---------------------------- */

#define MASK_SetDebugLogging ST_ANY
#define MASK_EnterInitializationMode ST_INSTANTIATED
#define MASK_ExitInitializationMode ST_INITIALIZATION
#define MASK_Terminate (ST_STEP | ST_STEP_FAILED)
#define MASK_Reset ST_ANY
#define MASK_Get (ST_INITIALIZATION | ST_STEP | ST_STEP_FAILED | ST_TERMINATED)
#define MASK_Set (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP)
#define MASK_FMUState ST_ANY
#define MASK_DoStep ST_STEP

#define BEGIN(call_name, mask) \
    static const char *const call = call_name; \
    Fmi3Instance *w = instance_of(instance); \
    FmuInstance *c; \
    if (!w) return fmi3Error; \
    c = w->c; \
    if (!cs_allowed(c, (mask), call)) return fmi3Error

#define REQUIRE(ptr) \
    do { \
        if (!(ptr)) { \
            LOG_ERROR("%s: the argument %s must not be NULL", call, #ptr); \
            return fmi3Error; \
        } \
    } while (0)

/* ---- Types: the FMI 3 type of each variable ----------------------------------------- */

typedef enum { T_FLOAT64, T_INT32, T_INT64, T_BOOLEAN } Fmi3Kind;

static const unsigned char IS_ENUMERATION[N_VARIABLES] = { FMU3_ENUMERATION };

/* The independent variable (FMI 3.0 requires one): the instance's time, read-only, at
 * the value reference after the table's. */
#define VR_TIME ((unsigned int)N_VARIABLES)
#if FMU3_VR_TIME != N_VARIABLES
#error "fmi3_config.h: FMU3_VR_TIME must be N_VARIABLES (the value reference after the table)"
#endif

/* Per value reference of the table: 0 a scalar, N the first element of an array of N,
 * -1 another element of an array (not a value reference of the FMI 3 FMU). */
static const int DIMENSION[N_VARIABLES] = { FMU3_DIMENSION };

static int known_vr(unsigned int vr) {
    return vr == VR_TIME || (vr < VR_TIME && DIMENSION[vr] >= 0);
}

/* The number of values of a known value reference: an array's elements, else 1. */
static size_t n_elements(unsigned int vr) {
    return vr == VR_TIME || DIMENSION[vr] == 0 ? 1 : (size_t)DIMENSION[vr];
}

static const char *variable_name(unsigned int vr) {
    return vr == VR_TIME ? "time" : fmu_variable(vr)->name;
}

/* The length of a known variable's FMI 3 name: an array's is its first element's name
 * without the index ("U" of "U[1]"). */
static int name_length(unsigned int vr) {
    const char *name = variable_name(vr);
    return (int)(vr != VR_TIME && DIMENSION[vr] > 0 ? strcspn(name, "[") : strlen(name));
}

static Fmi3Kind kind_of(unsigned int vr) {
    const FmuVariable *var;
    if (vr == VR_TIME) return T_FLOAT64;
    var = fmu_variable(vr);
    if (var->type == FMU_REAL) return T_FLOAT64;
    if (var->type == FMU_BOOLEAN) return T_BOOLEAN;
    return IS_ENUMERATION[vr] ? T_INT64 : T_INT32;
}

/* The FMI 3 type name of a kind, and of each variable ("Enumeration" is read as Int64). */
static const char *kind_name(Fmi3Kind k) {
    static const char *const names[] = {"Float64", "Int32", "Int64", "Boolean"};
    return names[k];
}

static const char *variable_type_name(unsigned int vr) {
    Fmi3Kind k = kind_of(vr);
    return k == T_INT64 ? "Enumeration (read and written as Int64)" : kind_name(k);
}

/* The arguments of a getter or setter: the pointers, each value reference known and of
 * the function's type (`want`: a name for the types no variable has), and nValues, the
 * number of their values (an array's elements, a scalar's one). Returns 1 if the call may
 * go on. */
static int check_arguments(Fmi3Instance *w, const char *call, const fmi3ValueReference vr[],
                           size_t nvr, const void *values, size_t nValues, int kind,
                           const char *want) {
    size_t need = 0;
    if (nvr == 0) {
        if (nValues == 0) return 1;
        LOG_ERROR("%s: nValues = %lu, but there are no value references: nValues must be 0",
                  call, (unsigned long)nValues);
        return 0;
    }
    if (!vr || !values) {
        LOG_ERROR("%s: the argument %s must not be NULL", call, vr ? "values" : "valueReferences");
        return 0;
    }
    for (size_t i = 0; i < nvr; i++) {
        if (!known_vr(vr[i])) {
            if (vr[i] < VR_TIME)
                LOG_ERROR("%s: no variable with valueReference %u (%s is an element of an "
                          "array: address the array by its value reference)", call,
                          (unsigned)vr[i], variable_name(vr[i]));
            else
                LOG_ERROR("%s: no variable with valueReference %u", call, (unsigned)vr[i]);
            return 0;
        }
        if (kind < 0 || (int)kind_of(vr[i]) != kind) {
            LOG_ERROR("%s: valueReference %u is %.*s, of type %s, not %s", call, (unsigned)vr[i],
                      name_length(vr[i]), variable_name(vr[i]), variable_type_name(vr[i]), want);
            return 0;
        }
        need += n_elements(vr[i]);
    }
    if (nValues != need) {
        char arrays[256] = "";
        size_t used = 0;
        for (size_t i = 0; i < nvr && used + 1 < sizeof arrays; i++) {
            int n;
            if (vr[i] == VR_TIME || DIMENSION[vr[i]] == 0) continue;     /* a scalar */
            n = snprintf(arrays + used, sizeof arrays - used, "%s%.*s: an array of %lu",
                         used ? ", " : "", name_length(vr[i]), variable_name(vr[i]),
                         (unsigned long)n_elements(vr[i]));
            if (n < 0) break;
            used += (size_t)n;
        }
        if (!arrays[0])
            LOG_ERROR("%s: nValues = %lu, but the %lu value references are of scalars: nValues "
                      "must be %lu", call, (unsigned long)nValues, (unsigned long)nvr,
                      (unsigned long)need);
        else
            LOG_ERROR("%s: nValues = %lu, but the %lu value references have %lu values (%s; "
                      "a scalar has 1): nValues must be %lu", call, (unsigned long)nValues,
                      (unsigned long)nvr, (unsigned long)need, arrays, (unsigned long)need);
        return 0;
    }
    return 1;
}

/* Most values of one call of a setter with an array among its value references (the
 * value reference of each value is listed on the stack; no allocation). */
#define MAX_VALUES 1024

/* The table's value reference of each of the nValues values of a call checked by
 * check_arguments: an array's elements in turn. 0 (logged) if there are more than
 * MAX_VALUES. */
static int element_vrs(Fmi3Instance *w, const char *call, const fmi3ValueReference vr[],
                       size_t nvr, size_t nValues, fmi2ValueReference out[MAX_VALUES]) {
    size_t j = 0;
    if (nValues > MAX_VALUES) {
        LOG_ERROR("%s: at most %d values per call with an array (got nValues = %lu)", call,
                  MAX_VALUES, (unsigned long)nValues);
        return 0;
    }
    for (size_t i = 0; i < nvr; i++)
        for (size_t k = 0; k < n_elements(vr[i]); k++)
            out[j++] = (fmi2ValueReference)(vr[i] + k);
    return 1;
}

/* ---- Inquire, logging, instantiation ------------------------------------------------ */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    BEGIN("fmi3SetDebugLogging", MASK_SetDebugLogging);
    if (nCategories > 0) REQUIRE(categories);
    return (fmi3Status)cs_set_debug_logging(c, call, loggingOn, nCategories, categories);
}

/* Before there is an instance: the host's logger, if it gave one. */
static void refuse(fmi3InstanceEnvironment environment, fmi3LogMessageCallback log_message,
                   const char *text) {
    if (log_message) log_message(environment, fmi3Error, "logStatusError", text);
}

/* The file: URI of a native path (what the shared resource check reads): '\' as '/', a
 * drive letter after "file:///", '%' and non-ASCII bytes percent-encoded. 0 if it does
 * not fit. */
static int path_uri(const char *path, char *uri, size_t size) {
    size_t j;
    int n = snprintf(uri, size, "file://%s", path[0] == '/' ? "" : "/");
    if (n < 0 || (size_t)n >= size) return 0;
    j = (size_t)n;
    for (const unsigned char *s = (const unsigned char *)path; *s; s++) {
        if (j + 4 >= size) return 0;
        if (*s == '\\') {
            uri[j++] = '/';
        } else if (*s == '%' || *s < 32 || *s >= 127) {
            snprintf(uri + j, 4, "%%%02X", (unsigned)*s);
            j += 3;
        } else {
            uri[j++] = (char)*s;
        }
    }
    uri[j] = '\0';
    return 1;
}

/* The instantiation both interfaces share: the instance name, the token and the resource
 * path checked (refused through the host's logger, naming `call`), then the instance;
 * NULL on failure. */
static Fmi3Instance *create(const char *call, int scheduled, fmi3String instanceName,
                            fmi3String instantiationToken, fmi3String resourcePath,
                            fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                            fmi3LogMessageCallback logMessage) {
    char text[MESSAGE_SIZE], uri[4200];
    fmi2CallbackFunctions functions;
    Fmi3Instance *w;
    if (!instanceName) {
        snprintf(text, sizeof text, "%s: instanceName must not be NULL", call);
        refuse(instanceEnvironment, logMessage, text);
        return NULL;
    }
    if (!instantiationToken || strcmp(instantiationToken, MODEL_GUID) != 0) {
        snprintf(text, sizeof text, "%s: instantiationToken mismatch: the host passed %.100s, "
                 "this binary of " MODEL_IDENTIFIER " has " MODEL_GUID " (modelDescription.xml "
                 "and binary are from different builds)", call,
                 instantiationToken ? instantiationToken : "(NULL)");
        refuse(instanceEnvironment, logMessage, text);
        return NULL;
    }
    if (!resourcePath || !resourcePath[0]) {
        snprintf(text, sizeof text, "%s: resourcePath is %s: pass the path of this FMU's "
                 "resources folder", call, resourcePath ? "empty" : "NULL");
        refuse(instanceEnvironment, logMessage, text);
        return NULL;
    }
    if (!path_uri(resourcePath, uri, sizeof uri)) {
        snprintf(text, sizeof text, "%s: resourcePath is too long", call);
        refuse(instanceEnvironment, logMessage, text);
        return NULL;
    }
    w = (Fmi3Instance *)calloc(1, sizeof *w);
    if (!w) {
        snprintf(text, sizeof text, "%s: out of memory", call);
        refuse(instanceEnvironment, logMessage, text);
        return NULL;
    }
    w->environment = instanceEnvironment;
    w->log_message = logMessage;
    w->scheduled = scheduled;           /* before any message: it names the interface */
    memset(&functions, 0, sizeof functions);
    functions.logger = host_logger;
    functions.allocateMemory = calloc;  /* FMI 3 has no memory callbacks */
    functions.freeMemory = free;
    functions.componentEnvironment = w;
    w->c = cs_create_instance(instanceName, uri, &functions, loggingOn);
    if (!w->c) {                        /* logged by cosimulation.c */
        free(w);
        return NULL;
    }
    w->magic = FMI3_MAGIC;
    return w;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    static const char *const call = "fmi3InstantiateCoSimulation";
    char text[MESSAGE_SIZE];
    (void)visible;
    (void)earlyReturnAllowed;           /* allowed or not, a step never returns early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;           /* never called: providesIntermediateUpdate="false" */
    if (instanceName && eventModeUsed) {
        snprintf(text, sizeof text, "%s: eventModeUsed = true, but " MODEL_IDENTIFIER " has no "
                 "Event Mode (hasEventMode=\"false\")", call);
        refuse(instanceEnvironment, logMessage, text);
        return NULL;
    }
    if (instanceName && nRequiredIntermediateVariables > 0) {
        snprintf(text, sizeof text, "%s: nRequiredIntermediateVariables = %lu, but "
                 MODEL_IDENTIFIER " has no intermediate update (providesIntermediateUpdate="
                 "\"false\")", call, (unsigned long)nRequiredIntermediateVariables);
        refuse(instanceEnvironment, logMessage, text);
        return NULL;
    }
    return create(call, 0, instanceName, instantiationToken, resourcePath, loggingOn,
                  instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn;
    refuse(instanceEnvironment, logMessage, "fmi3InstantiateModelExchange: " MODEL_IDENTIFIER
           " is a co-simulation FMU only (no ModelExchange element)");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)visible;
    (void)clockUpdate;                  /* never called: the FMU has no output clocks */
    (void)lockPreemption;               /* one partition: nothing it could preempt */
    (void)unlockPreemption;
#if FMU3_N_CLOCKS > 0
    return create("fmi3InstantiateScheduledExecution", 1, instanceName, instantiationToken,
                  resourcePath, loggingOn, instanceEnvironment, logMessage);
#else
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)loggingOn;
    refuse(instanceEnvironment, logMessage, "fmi3InstantiateScheduledExecution: "
           MODEL_IDENTIFIER " is a co-simulation FMU only (no ScheduledExecution element)");
    return NULL;
#endif
}

void fmi3FreeInstance(fmi3Instance instance) {
    Fmi3Instance *w = instance_of(instance);
    if (!w) return;
    w->magic = 0;                       /* a second free is refused, not repeated */
    cs_free_instance(w->c);
    w->c = NULL;
    free(w);
}

/* ---- Scheduled Execution: the clock and its partition --------------------------------
 *
 * A model whose slave class declares a periodic input clock (fmi3_config.h: FMU3_N_CLOCKS
 * 1; the controller's `decide`, every T_y) offers Scheduled Execution beside
 * co-simulation. Its instance is the co-simulation instance, made by
 * fmi3InstantiateScheduledExecution; after fmi3ExitInitializationMode it is in Clock
 * Activation Mode (the shared Step Mode), where fmi3ActivateModelPartition(clock, t) runs
 * the partition: one step of the model over the clock's interval from t, the code
 * fmi3DoStep runs for a step of that length (so one decision of the controller), at each
 * tick startTime + k interval in order. The interval is the parameter FMU3_CLOCK_INTERVAL_VR
 * (fixed after initialization: intervalVariability="fixed"). */

#if FMU3_N_CLOCKS > 0
static double clock_interval(const FmuInstance *c) { return c->p.v[FMU3_CLOCK_INTERVAL_VR]; }

/* 1 if vr is the clock; else 0, logged (an unknown reference, or a variable's). */
static int is_the_clock(Fmi3Instance *w, const char *call, fmi3ValueReference vr) {
    if (vr == FMU3_CLOCK_VR) return 1;
    if (known_vr(vr))
        LOG_ERROR("%s: valueReference %u is %.*s, of type %s, not a Clock (the clock is "
                  FMU3_CLOCK_NAME ", valueReference %u)", call, (unsigned)vr, name_length(vr),
                  variable_name(vr), variable_type_name(vr), (unsigned)FMU3_CLOCK_VR);
    else
        LOG_ERROR("%s: no clock with valueReference %u (the clock is " FMU3_CLOCK_NAME
                  ", valueReference %u)", call, (unsigned)vr, (unsigned)FMU3_CLOCK_VR);
    return 0;
}
#endif

/* fmi3ExitInitializationMode of a Scheduled Execution instance: the parameter that must
 * be 0 is (a partition is one step of the whole interval). */
static int scheduled_exit_allowed(Fmi3Instance *w, const char *call) {
#if FMU3_N_CLOCKS > 0 && FMU3_CLOCK_ZERO_VR >= 0
    double x = w->c->p.v[FMU3_CLOCK_ZERO_VR];
    if (x != 0.0) {
        char xs[32];
        fmu_repr(x, xs, sizeof xs);
        LOG_ERROR("%s: %s = %s s, but a Scheduled Execution instance makes one step of %s per "
                  "activation of " FMU3_CLOCK_NAME ": %s must be 0", call,
                  fmu_variable(FMU3_CLOCK_ZERO_VR)->name, xs,
                  fmu_variable(FMU3_CLOCK_INTERVAL_VR)->name,
                  fmu_variable(FMU3_CLOCK_ZERO_VR)->name);
        return 0;
    }
#else
    (void)w; (void)call;
#endif
    return 1;
}

#if FMU3_N_CLOCKS > 0
static const char *scheduled_state_name(int state) {
    switch (state) {
    case ST_INSTANTIATED: return "Instantiated";
    case ST_INITIALIZATION: return "Initialization Mode";
    case ST_STEP_FAILED: return "the error state of a failed partition";
    case ST_TERMINATED: return "Terminated";
    default: return "Clock Activation Mode";
    }
}

/* fmi3ActivateModelPartition: every check before the partition runs, so that a refused
 * activation changes nothing. */
static fmi3Status activate_partition(Fmi3Instance *w, fmi3ValueReference clockReference,
                                     double t) {
    static const char *const call = "fmi3ActivateModelPartition";
    FmuInstance *c = w->c;
    double T, now, start;
    char ts[32], Ts[32], ns[32], ss[32];
    fmi2Status status;
    if (!w->scheduled) {
        LOG_ERROR("%s: this instance was made by fmi3InstantiateCoSimulation: it has no model "
                  "partitions (step it with fmi3DoStep, or instantiate with "
                  "fmi3InstantiateScheduledExecution)", call);
        return fmi3Error;
    }
    if (c->p.state != ST_STEP) {
        LOG_ERROR("%s: not in Clock Activation Mode: the instance is in %s (partitions are "
                  "activated after fmi3ExitInitializationMode, until fmi3Terminate)", call,
                  scheduled_state_name(c->p.state));
        return fmi3Error;
    }
    if (!is_the_clock(w, call, clockReference)) return fmi3Error;
    T = clock_interval(c);
    now = c->p.time;
    start = c->p.start_time;
    fmu_repr(t, ts, sizeof ts);
    fmu_repr(T, Ts, sizeof Ts);
    fmu_repr(now, ns, sizeof ns);
    fmu_repr(start, ss, sizeof ss);
    if (!isfinite(t) || !fmu_whole_multiple(t - start, T, NULL)) {
        LOG_ERROR("%s: activationTime = %s s is not a tick of " FMU3_CLOCK_NAME " (startTime "
                  "+ k %s, k = 0, 1, 2, ...: startTime = %s s, %s = %s s)", call, ts,
                  fmu_variable(FMU3_CLOCK_INTERVAL_VR)->name, ss,
                  fmu_variable(FMU3_CLOCK_INTERVAL_VR)->name, Ts);
        return fmi3Error;
    }
    if (!(fabs(t - now) <= fmu_time_tolerance(now))) {
        LOG_ERROR("%s: activationTime = %s s is a tick of " FMU3_CLOCK_NAME ", but the next "
                  "one is %s s (each tick is activated once, in order)", call, ts, ns);
        return fmi3Error;
    }
    if (c->p.stop_defined && t + T > c->p.stop_time + fmu_time_tolerance(c->p.stop_time)) {
        char stop[32];
        fmu_repr(c->p.stop_time, stop, sizeof stop);
        LOG_ERROR("%s: the partition from %s s over %s = %s s goes past stopTime = %s s", call,
                  ts, fmu_variable(FMU3_CLOCK_INTERVAL_VR)->name, Ts, stop);
        return fmi3Error;
    }
    w->in_step = 1;
    status = cs_do_step(c, t, T);
    w->in_step = 0;
    if (status == fmi2Discard) {        /* the model refused: nothing changed */
        LOG_ERROR("%s: the partition at %s s is refused: %s", call, ts,
                  c->why[0] ? c->why : "(no reason)");
        return fmi3Error;
    }
    return (fmi3Status)status;
}

/* The allowed states of the interval and shift getters (FMI 3.0: a fixed clock's interval
 * is known from Initialization Mode on). */
#define MASK_Interval (ST_INITIALIZATION | ST_STEP | ST_STEP_FAILED | ST_TERMINATED)

static fmi3Status clock_intervals(Fmi3Instance *w, const char *call,
                                  const fmi3ValueReference vr[], size_t n, fmi3Float64 values[],
                                  fmi3IntervalQualifier qualifiers[]) {
    FmuInstance *c = w->c;
    if (!cs_allowed(c, MASK_Interval, call)) return fmi3Error;
    if (n == 0) return fmi3OK;
    if (!vr || !values || (!qualifiers && strcmp(call, "fmi3GetIntervalDecimal") == 0)) {
        LOG_ERROR("%s: the arguments valueReferences, %s and qualifiers must not be NULL",
                  call, strcmp(call, "fmi3GetIntervalDecimal") == 0 ? "intervals" : "shifts");
        return fmi3Error;
    }
    for (size_t i = 0; i < n; i++)
        if (!is_the_clock(w, call, vr[i])) return fmi3Error;
    for (size_t i = 0; i < n; i++) {
        values[i] = qualifiers ? clock_interval(c) : 0.0;      /* shiftDecimal = 0 */
        /* set (and changeable) in Initialization Mode, unchanged after it */
        if (qualifiers)
            qualifiers[i] = c->p.state == ST_INITIALIZATION ? fmi3IntervalChanged
                                                             : fmi3IntervalUnchanged;
    }
    return fmi3OK;
}

/* The setters of intervals and shifts, and the fractions (`fraction`): refused with the
 * reason. */
static fmi3Status clock_refused(Fmi3Instance *w, const char *call,
                                const fmi3ValueReference vr[], size_t n, int fraction) {
    const char *T = fmu_variable(FMU3_CLOCK_INTERVAL_VR)->name;
    for (size_t i = 0; i < n && vr; i++)
        if (!is_the_clock(w, call, vr[i])) return fmi3Error;
    if (fraction)
        LOG_ERROR("%s: not supported: supportsFraction=\"false\": the interval and the shift "
                  "of " FMU3_CLOCK_NAME " are decimal (fmi3GetIntervalDecimal, "
                  "fmi3GetShiftDecimal)", call);
    else
        LOG_ERROR("%s: not supported: the interval of " FMU3_CLOCK_NAME " is the parameter %s "
                  "(intervalVariability=\"fixed\"): set %s before fmi3ExitInitializationMode; "
                  "the shift is 0", call, T, T);
    return fmi3Error;
}
#endif

/* In the interval and shift functions: with a clock, the call is the clock's (expr, with
 * the instance w); without, what follows (not supported). */
#if FMU3_N_CLOCKS > 0
#define CLOCK_CALL(expr) \
    do { \
        Fmi3Instance *w = instance_of(instance); \
        return w ? (expr) : fmi3Error; \
    } while (0)
#else
#define CLOCK_CALL(expr) ((void)0)
#endif

/* fmi3GetClock and fmi3SetClock name the clock when they are given it: Scheduled
 * Execution activates it (FMI 3.0 uses these functions in Event Mode, which the FMU has
 * not). 1 if the call was refused so. */
static int clock_access_refused(fmi3Instance instance, const char *call,
                                const fmi3ValueReference vr[], size_t n) {
#if FMU3_N_CLOCKS > 0
    Fmi3Instance *w = instance_of(instance);
    if (!w || !vr) return 0;
    for (size_t i = 0; i < n; i++)
        if (vr[i] == FMU3_CLOCK_VR) {
            LOG_ERROR("%s: valueReference %u is the input clock " FMU3_CLOCK_NAME ": Scheduled "
                      "Execution activates it with fmi3ActivateModelPartition (%s is for Event "
                      "Mode, which the FMU has not: hasEventMode=\"false\")", call,
                      (unsigned)vr[i], call);
            return 1;
        }
#else
    (void)instance; (void)call; (void)vr; (void)n;
#endif
    return 0;
}

/* ---- Initialization, termination, reset --------------------------------------------- */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    BEGIN("fmi3EnterInitializationMode", MASK_EnterInitializationMode);
    (void)toleranceDefined;
    (void)tolerance;                    /* exact integration: no tolerance to use */
    if (!isfinite(startTime)) {
        LOG_ERROR("%s: startTime = %g s is not finite", call, startTime);
        return fmi3Error;
    }
    if (stopTimeDefined && !(stopTime >= startTime && isfinite(stopTime))) {
        LOG_ERROR("%s: stopTime = %.17g s is before startTime = %.17g s (or not finite)", call,
                  stopTime, startTime);
        return fmi3Error;
    }
    c->p.start_time = startTime;
    c->p.stop_defined = stopTimeDefined != fmi3False;
    c->p.stop_time = c->p.stop_defined ? stopTime : 0.0;
    c->p.time = startTime;
    c->p.dirty = 1;
    c->p.state = ST_INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    BEGIN("fmi3ExitInitializationMode", MASK_ExitInitializationMode);
    if (w->scheduled && !scheduled_exit_allowed(w, call)) return fmi3Error;
    c->p.time = c->p.start_time;
    if ((c->p.dirty || !c->p.core_ready) && !cs_build_core(c, call)) return fmi3Error;
    c->p.state = ST_STEP;               /* eventModeUsed = false: straight into Step Mode
                                         * (Scheduled Execution: Clock Activation Mode) */
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    BEGIN("fmi3Terminate", MASK_Terminate);
    c->p.state = ST_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    BEGIN("fmi3Reset", MASK_Reset);
    cs_set_start_values(c);
    return fmi3OK;
}

/* ---- Getters and setters ------------------------------------------------------------ */

#define VRS ((const fmi2ValueReference *)valueReferences)

/* The checks of a getter of kind k; then the values may be read from c->p.v. */
#define GET_ARGUMENTS(k) \
    do { \
        if (!check_arguments(w, call, valueReferences, nValueReferences, values, nValues, \
                             (k), kind_name(k))) \
            return fmi3Error; \
        if (nValueReferences > 0 \
            && !cs_prepare_get(c, call, VRS, nValueReferences, fmu_variable(VRS[0])->type)) \
            return fmi3Error; \
    } while (0)

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    size_t j = 0;
    BEGIN("fmi3GetFloat64", MASK_Get);
    if (!check_arguments(w, call, valueReferences, nValueReferences, values, nValues, T_FLOAT64,
                         "Float64"))
        return fmi3Error;
    for (size_t i = 0; i < nValueReferences; i++)      /* the time is no variable of the table */
        if (valueReferences[i] != VR_TIME && !cs_prepare_get(c, call, VRS + i, 1, FMU_REAL))
            return fmi3Error;
    for (size_t i = 0; i < nValueReferences; i++) {
        unsigned int vr = valueReferences[i];
        if (vr == VR_TIME) {
            values[j++] = c->p.time;
            continue;
        }
        for (size_t k = 0; k < n_elements(vr); k++) values[j++] = c->p.v[vr + k];
    }
    return fmi3OK;
}

/* Each value of a getter of whole numbers, an array's elements in turn, as `type`. */
#define GET_WHOLE(type, expression) \
    do { \
        size_t j = 0; \
        for (size_t i = 0; i < nValueReferences; i++) \
            for (size_t k = 0; k < n_elements(valueReferences[i]); k++) { \
                double x = c->p.v[valueReferences[i] + k]; \
                values[j++] = (type)(expression); \
            } \
    } while (0)

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    BEGIN("fmi3GetInt32", MASK_Get);
    GET_ARGUMENTS(T_INT32);
    GET_WHOLE(fmi3Int32, x);
    return fmi3OK;
}

fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int64 values[], size_t nValues) {
    BEGIN("fmi3GetInt64", MASK_Get);
    GET_ARGUMENTS(T_INT64);
    GET_WHOLE(fmi3Int64, x);
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    BEGIN("fmi3GetBoolean", MASK_Get);
    GET_ARGUMENTS(T_BOOLEAN);
    GET_WHOLE(fmi3Boolean, x != 0.0);
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    fmi2ValueReference vrs[MAX_VALUES];
    BEGIN("fmi3SetFloat64", MASK_Set);
    if (!check_arguments(w, call, valueReferences, nValueReferences, values, nValues, T_FLOAT64,
                         "Float64"))
        return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    for (size_t i = 0; i < nValueReferences; i++)
        if (valueReferences[i] == VR_TIME) {
            LOG_ERROR("%s: time (valueReference %u) is the independent variable and cannot be "
                      "set", call, VR_TIME);
            return fmi3Error;
        }
    if (nValues == nValueReferences)    /* scalars only: the value references as they are */
        return (fmi3Status)cs_set_values(c, call, VRS, nValueReferences, values, FMU_REAL);
    if (!element_vrs(w, call, valueReferences, nValueReferences, nValues, vrs))
        return fmi3Error;
    return (fmi3Status)cs_set_values(c, call, vrs, nValues, values, FMU_REAL);
}

#define SET_CHUNK 64

/* Int32, Int64 and Boolean values, converted to doubles (no allocation: at most SET_CHUNK
 * per call) and all checked before any is stored. A whole number beyond the Int32 range
 * is refused here: no variable takes one, and a double could not name it exactly. */
static fmi3Status set_whole(Fmi3Instance *w, const char *call,
                            const fmi3ValueReference valueReferences[], size_t nvr,
                            size_t nValues, const fmi3Int64 *x64, const fmi3Int32 *x32,
                            const fmi3Boolean *xb) {
    double x[SET_CHUNK];
    fmi2ValueReference vrs[MAX_VALUES];
    if (nValues > SET_CHUNK) {
        LOG_ERROR("%s: at most %d values per call (got %lu)", call, SET_CHUNK,
                  (unsigned long)nValues);
        return fmi3Error;
    }
    if (!element_vrs(w, call, valueReferences, nvr, nValues, vrs)) return fmi3Error;
    for (size_t i = 0; i < nValues; i++) {
        if (x64 && (x64[i] > 2147483647LL || x64[i] < -2147483647LL - 1)) {
            LOG_ERROR("%s: %s = %lld is beyond the range of its values", call,
                      fmu_variable(vrs[i])->name, (long long)x64[i]);
            return fmi3Error;
        }
        x[i] = x64 ? (double)x64[i] : x32 ? (double)x32[i] : (xb[i] ? 1.0 : 0.0);
    }
    return (fmi3Status)cs_set_values(w->c, call, vrs, nValues, x,
                                     xb ? FMU_BOOLEAN : FMU_INTEGER);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues) {
    BEGIN("fmi3SetInt32", MASK_Set);
    if (!check_arguments(w, call, valueReferences, nValueReferences, values, nValues, T_INT32,
                         "Int32"))
        return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    return set_whole(w, call, valueReferences, nValueReferences, nValues, NULL, values, NULL);
}

fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int64 values[], size_t nValues) {
    BEGIN("fmi3SetInt64", MASK_Set);
    if (!check_arguments(w, call, valueReferences, nValueReferences, values, nValues, T_INT64,
                         "Int64"))
        return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    return set_whole(w, call, valueReferences, nValueReferences, nValues, values, NULL, NULL);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    BEGIN("fmi3SetBoolean", MASK_Set);
    if (!check_arguments(w, call, valueReferences, nValueReferences, values, nValues, T_BOOLEAN,
                         "Boolean"))
        return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    return set_whole(w, call, valueReferences, nValueReferences, nValues, NULL, NULL, values);
}

/* The types no variable of these FMUs has: any value reference is refused by name. */
#define NO_SUCH_TYPE(call_name, mask, type_name) \
    BEGIN(call_name, mask); \
    (void)c; \
    if (!check_arguments(w, call, valueReferences, nValueReferences, values, nValues, -1, \
                         type_name)) \
        return fmi3Error; \
    return fmi3OK

#define GETTER(name, type, type_name) \
    fmi3Status fmi3Get##name(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, type values[], size_t nValues) { \
        NO_SUCH_TYPE("fmi3Get" #name, MASK_Get, type_name); \
    }
#define SETTER(name, type, type_name) \
    fmi3Status fmi3Set##name(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, const type values[], size_t nValues) { \
        NO_SUCH_TYPE("fmi3Set" #name, MASK_Set, type_name); \
    }

GETTER(Float32, fmi3Float32, "Float32")
GETTER(Int8, fmi3Int8, "Int8")
GETTER(UInt8, fmi3UInt8, "UInt8")
GETTER(Int16, fmi3Int16, "Int16")
GETTER(UInt16, fmi3UInt16, "UInt16")
GETTER(UInt32, fmi3UInt32, "UInt32")
GETTER(UInt64, fmi3UInt64, "UInt64")
GETTER(String, fmi3String, "String")
SETTER(Float32, fmi3Float32, "Float32")
SETTER(Int8, fmi3Int8, "Int8")
SETTER(UInt8, fmi3UInt8, "UInt8")
SETTER(Int16, fmi3Int16, "Int16")
SETTER(UInt16, fmi3UInt16, "UInt16")
SETTER(UInt32, fmi3UInt32, "UInt32")
SETTER(UInt64, fmi3UInt64, "UInt64")
SETTER(String, fmi3String, "String")

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    (void)valueSizes;
    NO_SUCH_TYPE("fmi3GetBinary", MASK_Get, "Binary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueSizes;
    NO_SUCH_TYPE("fmi3SetBinary", MASK_Set, "Binary");
}

/* Clocks take no nValues (a clock is never an array). */
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    size_t nValues = nValueReferences;
    if (clock_access_refused(instance, "fmi3GetClock", valueReferences, nValueReferences))
        return fmi3Error;
    NO_SUCH_TYPE("fmi3GetClock", ST_ANY, "Clock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    size_t nValues = nValueReferences;
    if (clock_access_refused(instance, "fmi3SetClock", valueReferences, nValueReferences))
        return fmi3Error;
    NO_SUCH_TYPE("fmi3SetClock", ST_ANY, "Clock");
}

/* ---- Saved states (cosimulation.c: a byte copy; each instance's list of live states) ---- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN("fmi3GetFMUState", MASK_FMUState);
    REQUIRE(FMUState);
    return (fmi3Status)cs_get_state(c, call, FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    BEGIN("fmi3SetFMUState", MASK_FMUState);
    return (fmi3Status)cs_set_state(c, call, FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN("fmi3FreeFMUState", MASK_FMUState);
    REQUIRE(FMUState);
    return (fmi3Status)cs_free_state(c, call, FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size) {
    BEGIN("fmi3SerializedFMUStateSize", MASK_FMUState);
    REQUIRE(size);
    return (fmi3Status)cs_state_size(c, call, FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    BEGIN("fmi3SerializeFMUState", MASK_FMUState);
    REQUIRE(serializedState);
    return (fmi3Status)cs_serialize(c, call, FMUState, (fmi2Byte *)serializedState, size,
                                    "fmi3SerializedFMUStateSize");
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    BEGIN("fmi3DeserializeFMUState", MASK_FMUState);
    REQUIRE(serializedState);
    REQUIRE(FMUState);
    return (fmi3Status)cs_deserialize(c, call, (const fmi2Byte *)serializedState, size,
                                      FMUState);
}

/* ---- Stepping --------------------------------------------------------------------------- */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    double t = currentCommunicationPoint, h = communicationStepSize, end, now;
    fmi2Status status;
    BEGIN("fmi3DoStep", MASK_DoStep);
    if (w->scheduled) {
        LOG_ERROR("%s: this instance was made by fmi3InstantiateScheduledExecution: it takes "
                  "no communication steps (activate its partition with "
                  "fmi3ActivateModelPartition, or instantiate with fmi3InstantiateCoSimulation)",
                  call);
        return fmi3Error;
    }
    (void)noSetFMUStatePriorToCurrentPoint;
    REQUIRE(eventHandlingNeeded);
    REQUIRE(terminateSimulation);
    REQUIRE(earlyReturn);
    REQUIRE(lastSuccessfulTime);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    now = c->p.time;
    *lastSuccessfulTime = now;
    if (!(h > 0 && isfinite(h))) {
        LOG_ERROR("%s: communicationStepSize = %.17g s must be > 0", call, h);
        return fmi3Error;
    }
    if (!(fabs(t - now) <= fmu_time_tolerance(now))) {
        LOG_ERROR("%s: currentCommunicationPoint = %.17g s, expected %.17g s (the end of the "
                  "last step)", call, t, now);
        return fmi3Error;
    }
    end = t + h;
    if (c->p.stop_defined && end > c->p.stop_time + fmu_time_tolerance(c->p.stop_time)) {
        LOG_ERROR("%s: the step to %.17g s goes past stopTime = %.17g s", call, end,
                  c->p.stop_time);
        return fmi3Error;
    }
    w->in_step = 1;
    status = cs_do_step(c, t, h);
    w->in_step = 0;
    *lastSuccessfulTime = c->p.time;
    if (status == fmi2Discard) {        /* the model refused the step: nothing changed */
        char ts[32], hs[32];
        fmu_repr(t, ts, sizeof ts);
        fmu_repr(h, hs, sizeof hs);
        LOG_ERROR("%s: the step from %s s by %s s is refused: %s", call, ts, hs,
                  c->why[0] ? c->why : "(no reason)");
        return fmi3Error;
    }
    return (fmi3Status)status;
}

/* ---- What these FMUs do not support: fmi3Error with the reason ----------------------- */

#define UNSUPPORTED(call_name, why) \
    do { \
        Fmi3Instance *w = instance_of(instance); \
        if (w) LOG_ERROR("%s: not supported: %s", call_name, why); \
        return fmi3Error; \
    } while (0)

#define NO_EVENT_MODE "the FMU has no Event Mode (hasEventMode=\"false\")"
#define NO_CLOCKS "the FMU has no clocks"
#define CS_ONLY "the FMU is a co-simulation FMU only (no ModelExchange element)"

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterEventMode", NO_EVENT_MODE);
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterStepMode", NO_EVENT_MODE " (Step Mode follows "
                "fmi3ExitInitializationMode)");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    UNSUPPORTED("fmi3EvaluateDiscreteStates", NO_EVENT_MODE);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined; (void)nextEventTime;
    UNSUPPORTED("fmi3UpdateDiscreteStates", NO_EVENT_MODE);
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    UNSUPPORTED("fmi3GetNumberOfVariableDependencies", "the dependencies are those of "
                "ModelStructure in modelDescription.xml");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    UNSUPPORTED("fmi3GetVariableDependencies", "the dependencies are those of ModelStructure "
                "in modelDescription.xml");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance,
                                        const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    UNSUPPORTED("fmi3GetDirectionalDerivative", "providesDirectionalDerivatives=\"false\"");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    UNSUPPORTED("fmi3GetAdjointDerivative", "providesAdjointDerivatives=\"false\"");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterConfigurationMode", "the FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3ExitConfigurationMode", "the FMU has no structural parameters");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers;
    CLOCK_CALL(clock_intervals(w, "fmi3GetIntervalDecimal", valueReferences,
                               nValueReferences, intervals, qualifiers));
    UNSUPPORTED("fmi3GetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    (void)qualifiers;
    CLOCK_CALL(clock_refused(w, "fmi3GetIntervalFraction", valueReferences,
                             nValueReferences, 1));
    UNSUPPORTED("fmi3GetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    CLOCK_CALL(clock_intervals(w, "fmi3GetShiftDecimal", valueReferences,
                               nValueReferences, shifts, NULL));
    UNSUPPORTED("fmi3GetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    CLOCK_CALL(clock_refused(w, "fmi3GetShiftFraction", valueReferences,
                             nValueReferences, 1));
    UNSUPPORTED("fmi3GetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals;
    CLOCK_CALL(clock_refused(w, "fmi3SetIntervalDecimal", valueReferences,
                             nValueReferences, 0));
    UNSUPPORTED("fmi3SetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    CLOCK_CALL(clock_refused(w, "fmi3SetIntervalFraction", valueReferences,
                             nValueReferences, 1));
    UNSUPPORTED("fmi3SetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    CLOCK_CALL(clock_refused(w, "fmi3SetShiftDecimal", valueReferences,
                             nValueReferences, 0));
    UNSUPPORTED("fmi3SetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    CLOCK_CALL(clock_refused(w, "fmi3SetShiftFraction", valueReferences,
                             nValueReferences, 1));
    UNSUPPORTED("fmi3SetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    CLOCK_CALL(activate_partition(w, clockReference, activationTime));
    (void)clockReference; (void)activationTime;
    UNSUPPORTED("fmi3ActivateModelPartition", "the FMU has no ScheduledExecution interface");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    UNSUPPORTED("fmi3GetOutputDerivatives", "maxOutputDerivativeOrder=\"0\"");
}

/* ---- Model Exchange (exported so that every host finds the symbols) ------------------ */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterContinuousTimeMode", CS_ONLY);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    UNSUPPORTED("fmi3CompletedIntegratorStep", CS_ONLY);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    UNSUPPORTED("fmi3SetTime", CS_ONLY);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    UNSUPPORTED("fmi3SetContinuousStates", CS_ONLY);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives; (void)nContinuousStates;
    UNSUPPORTED("fmi3GetContinuousStateDerivatives", CS_ONLY);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    (void)eventIndicators; (void)nEventIndicators;
    UNSUPPORTED("fmi3GetEventIndicators", CS_ONLY);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    UNSUPPORTED("fmi3GetContinuousStates", CS_ONLY);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals; (void)nContinuousStates;
    UNSUPPORTED("fmi3GetNominalsOfContinuousStates", CS_ONLY);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    UNSUPPORTED("fmi3GetNumberOfEventIndicators", CS_ONLY);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    UNSUPPORTED("fmi3GetNumberOfContinuousStates", CS_ONLY);
}
