/*
 * fmi2Functions.c: the one FMI 2.0 co-simulation layer of the project's native FMUs.
 *
 * Everything about the FMI call sequence lives here (with the pure helpers of
 * fmu_util.c); a model (model.c) only provides the functions of fmu_model.h. Design (after the Modelica
 * Association's Reference-FMUs, written anew):
 *   - one allowed-state mask per function, checked before anything else;
 *   - every pointer argument checked; a refusal returns fmi2Error (fmi2Discard
 *     for a step the model refuses) with a message naming the call, the
 *     variable and the value, and leaves the instance as it was: fmi2Fatal is
 *     never returned for bad input;
 *   - all memory through the host's callbacks, all of it freed in
 *     fmi2FreeInstance; no global or static mutable data;
 *   - a saved FMU state is a byte copy of the plain part of the instance and
 *     of the model data; serialization adds a checked header.
 */
#include <float.h>
#include <stddef.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmu_model.h"
#include "fmi2Functions.h"

/* ---- States and their masks ------------------------------------------------ */

enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INITIALIZATION = 1 << 1,
    ST_STEP = 1 << 2,
    ST_STEP_FAILED = 1 << 3,
    ST_TERMINATED = 1 << 4
};
#define ST_ANY (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP | ST_STEP_FAILED | ST_TERMINATED)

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

#define INSTANCE_MAGIC 0x464d5531u      /* "FMU1" */
#define STATE_MAGIC 0x53544154u         /* "STAT" */
#define SERIAL_MAGIC "NFMUSTAT"
#define SERIAL_VERSION 1u
#define WHY_SIZE 512
#define MESSAGE_SIZE 1024

static const char *const CATEGORY_NAMES[] = {
    "logEvents", "logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal",
    "logAll"
};
#define N_CATEGORIES 6
static const fmi2Status CATEGORY_STATUS[] = {fmi2OK, fmi2Warning, fmi2Discard, fmi2Error,
                                             fmi2Fatal, fmi2OK};

static const FmuVariable VARIABLES[N_VARIABLES] = { FMU_VARIABLE_TABLE };

/* The plain part of an instance: what a saved state holds besides the model data. */
typedef struct {
    int state;
    int stop_defined;
    int dirty;                  /* a parameter changed since the last setup */
    int core_ready;             /* model_setup has succeeded with the current values */
    double start_time;          /* s */
    double stop_time;           /* s */
    double time;                /* s: the current communication point */
    double v[N_VARIABLES];      /* every variable by value reference */
} Plain;

struct FmuInstance {
    unsigned int magic;
    fmi2CallbackFunctions cb;   /* a copy: the host's struct may go away */
    char *name;
    int logging_on;
    unsigned int selected;      /* bit per category; 0: all */
    Plain p;
    ModelData *m;
    ModelData *scratch;         /* checks a saved state before it is taken */
    char why[WHY_SIZE];         /* scratch for refusal texts (no state) */
    int warned;                 /* a warning was logged during the current call */
};

typedef struct {
    unsigned int magic;
    uint64_t tag;               /* of the GUID: a state of another model is refused */
    Plain p;
    unsigned char data[];       /* model_data_size() bytes */
} SavedState;

typedef struct {
    char magic[8];
    uint32_t version;
    uint32_t reserved;
    char identifier[64];
    char guid[48];
    uint64_t payload_size;
    uint64_t checksum;
} SerialHeader;

const FmuVariable *fmu_variable(unsigned int vr) {
    return vr < N_VARIABLES ? &VARIABLES[vr] : NULL;
}

double fmu_start_time(const FmuInstance *fmu) {
    return fmu ? fmu->p.start_time : 0.0;
}

double fmu_stop_time(const FmuInstance *fmu, int *defined) {
    int known = fmu != NULL && fmu->p.stop_defined;
    if (defined) *defined = known;
    return known ? fmu->p.stop_time : 0.0;
}

/* ---- Logging ------------------------------------------------------------------ */

static void deliver(FmuInstance *c, FmuLogCategory category, const char *text) {
    char escaped[2 * MESSAGE_SIZE];
    size_t j = 0;
    const char *name;
    fmi2Status status;
    if (!c->cb.logger || (unsigned)category >= N_CATEGORIES) return;
    status = CATEGORY_STATUS[category];
    if (status < fmi2Error) {        /* errors are always delivered: no silent refusal */
        if (!c->logging_on) return;
        if (c->selected && !(c->selected & (1u << FMU_LOG_ALL)) && !(c->selected & (1u << category)))
            return;
    }
    name = CATEGORY_NAMES[(c->selected & (1u << FMU_LOG_ALL)) ? FMU_LOG_ALL : category];
    /* The host's logger takes a printf format: '%' must reach it doubled. */
    for (size_t i = 0; text[i] && j + 2 < sizeof escaped; i++) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    c->cb.logger(c->cb.componentEnvironment, c->name ? c->name : "", status, name, escaped);
}

void fmu_log(FmuInstance *c, FmuLogCategory category, const char *format, ...) {
    char text[MESSAGE_SIZE];
    va_list args;
    if (!c || !format) return;
    if (category == FMU_LOG_WARNING) c->warned = 1;   /* doStep then returns fmi2Warning */
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    deliver(c, category, text);
}

/* ---- Helpers ------------------------------------------------------------------- */

static const char *state_name(int state) {
    switch (state) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INITIALIZATION: return "initialization mode";
    case ST_STEP: return "step mode";
    case ST_STEP_FAILED: return "step failed";
    case ST_TERMINATED: return "terminated";
    default: return "an unknown state";
    }
}

static void mask_names(int mask, char *out, size_t size) {
    static const int states[] = {ST_INSTANTIATED, ST_INITIALIZATION, ST_STEP, ST_STEP_FAILED,
                                 ST_TERMINATED};
    size_t used = 0;
    out[0] = '\0';
    for (size_t i = 0; i < sizeof states / sizeof states[0]; i++) {
        if (mask & states[i]) {
            int n = snprintf(out + used, size - used, "%s%s", used ? ", " : "",
                             state_name(states[i]));
            if (n < 0 || (size_t)n >= size - used) return;
            used += (size_t)n;
        }
    }
}

static FmuInstance *instance_of(fmi2Component c) {
    FmuInstance *inst = (FmuInstance *)c;
    return (inst && inst->magic == INSTANCE_MAGIC) ? inst : NULL;
}

static int allowed(FmuInstance *c, int mask, const char *call) {
    char names[160];
    if (c->p.state & mask) return 1;
    mask_names(mask, names, sizeof names);
    fmu_log(c, FMU_LOG_ERROR, "%s is not allowed in %s (allowed in: %s)", call,
            state_name(c->p.state), names);
    return 0;
}

#define BEGIN(call_name, mask) \
    static const char *const call = call_name; \
    FmuInstance *c = instance_of(component); \
    if (!c) return fmi2Error; \
    if (!allowed(c, (mask), call)) return fmi2Error

#define REQUIRE(ptr) \
    do { \
        if (!(ptr)) { \
            fmu_log(c, FMU_LOG_ERROR, "%s: the argument %s must not be NULL", call, #ptr); \
            return fmi2Error; \
        } \
    } while (0)

static const char *type_name(FmuType t) {
    return t == FMU_REAL ? "Real" : t == FMU_INTEGER ? "Integer" : "Boolean";
}

static const char *causality_name(FmuCausality c) {
    static const char *const names[] = {"parameter", "input", "output", "local"};
    return (unsigned)c < 4 ? names[c] : "variable";
}

static void *allocate(FmuInstance *c, size_t size) {
    return c->cb.allocateMemory(size, 1);
}

static uint64_t fnv1a(const unsigned char *data, size_t n, uint64_t h) {
    for (size_t i = 0; i < n; i++) {
        h ^= data[i];
        h *= 1099511628211ull;
    }
    return h;
}

static uint64_t guid_tag(void) {
    return fnv1a((const unsigned char *)MODEL_GUID, sizeof MODEL_GUID - 1, 14695981039346656037ull);
}

/* " unit" for messages, empty for dimensionless (and for Integers and Booleans). */
static const char *unit_suffix(const FmuVariable *var, char *buf, size_t size) {
    if (!var->unit || strcmp(var->unit, "1") == 0) return "";
    snprintf(buf, size, " %s", var->unit);
    return buf;
}

/* The variable's generated check (fmu_support.variables.Check.__call__): NULL if x
 * passes it, else its text. */
static const char *check_problem(const FmuVariable *var, double x) {
    const FmuCheck *k = &var->check;
    int ok = 1;
    switch (k->kind) {
    case FMU_CHECK_NONE:
        return NULL;
    case FMU_CHECK_FINITE:
        ok = isfinite(x);
        break;
    case FMU_CHECK_RANGE:
        ok = isfinite(x) && (k->lo_open ? x > k->lo : x >= k->lo)
             && (k->hi_open ? x < k->hi : x <= k->hi);
        break;
    case FMU_CHECK_ONE_OF:
        ok = 0;
        if (var->type != FMU_BOOLEAN)           /* Python: a bool is never one of them */
            for (int i = 0; i < k->n_values && i < FMU_CHECK_MAX_VALUES; i++)
                if (x == k->values[i]) ok = 1;
        break;
    default:
        ok = 0;
        break;
    }
    return ok ? NULL : (k->text ? k->text : "is refused");
}

/* Check one value for variable vr as fmi2Set* would (not the state or causality):
 * Variable.coerce of fmu_support/variables.py, the same order and the same words.
 * Returns 0, or 1 with c->why = "NAME = VALUE ... problem". */
static int check_value(FmuInstance *c, unsigned int vr, double x) {
    const FmuVariable *var = &VARIABLES[vr];
    char unit[40], repr[40];
    const char *u = unit_suffix(var, unit, sizeof unit);
    const char *problem;
    if (var->type == FMU_REAL) {
        int lenient = var->allow_nonfinite && var->causality == FMU_INPUT;
        fmu_repr(x, repr, sizeof repr);
        if (!lenient && !isfinite(x)) {
            snprintf(c->why, WHY_SIZE, "%s = %s is not finite", var->name, repr);
            return 1;
        }
        if (!lenient && var->bound > 0 && fabs(x) > var->bound) {
            snprintf(c->why, WHY_SIZE, "%s = %s%s is beyond its physical bound |%s| <= %g%s",
                     var->name, repr, u, var->name, var->bound, u);
            return 1;
        }
    } else if (var->type == FMU_INTEGER) {
        snprintf(repr, sizeof repr, "%.0f", x);
    } else {
        snprintf(repr, sizeof repr, "%s", x != 0 ? "True" : "False");
    }
    problem = check_problem(var, x);
    if (problem) {
        snprintf(c->why, WHY_SIZE, "%s = %s%s %s", var->name, repr, u, problem);
        return 1;
    }
    return 0;
}

static void set_start_values(FmuInstance *c) {
    Plain *p = &c->p;
    memset(p, 0, sizeof *p);
    p->state = ST_INSTANTIATED;
    p->dirty = 1;
    for (unsigned int vr = 0; vr < N_VARIABLES; vr++)
        p->v[vr] = (VARIABLES[vr].causality == FMU_PARAMETER
                    || VARIABLES[vr].causality == FMU_INPUT) ? VARIABLES[vr].start : 0.0;
    memset(c->m, 0, model_data_size());
    model_set_start_values(c->m);
}

static int first_nonfinite_output(const double *v) {
    for (unsigned int vr = 0; vr < N_VARIABLES; vr++)
        if (VARIABLES[vr].type == FMU_REAL && VARIABLES[vr].causality == FMU_OUTPUT
            && !isfinite(v[vr]))
            return (int)vr;
    return -1;
}

/* model_setup + the initial outputs; on failure no core (and the reason logged). */
static int build_core(FmuInstance *c, const char *call) {
    int bad;
    c->why[0] = '\0';
    if (model_setup(c, c->m, c->p.v, c->p.start_time, c->why, WHY_SIZE) != 0) {
        c->p.core_ready = 0;
        c->p.dirty = 1;
        fmu_log(c, FMU_LOG_ERROR, "%s: %s", call, c->why[0] ? c->why : "the setup failed");
        return 0;
    }
    model_calculate_outputs(c, c->m, c->p.v);
    bad = first_nonfinite_output(c->p.v);
    if (bad >= 0) {
        c->p.core_ready = 0;
        c->p.dirty = 1;
        fmu_log(c, FMU_LOG_ERROR, "%s: the initial value of %s is %g: the parameters are too "
                "large for a finite result", call, VARIABLES[bad].name, c->p.v[bad]);
        return 0;
    }
    c->p.core_ready = 1;
    c->p.dirty = 0;
    return 1;
}

/* ---- Inquire, logging, instantiation ------------------------------------------ */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean loggingOn,
                               size_t nCategories, const fmi2String categories[]) {
    unsigned int selected = 0;
    BEGIN("fmi2SetDebugLogging", MASK_SetDebugLogging);
    if (nCategories > 0) REQUIRE(categories);
    for (size_t i = 0; i < nCategories; i++) {
        int found = -1;
        if (!categories[i]) {
            fmu_log(c, FMU_LOG_ERROR, "%s: categories[%lu] is NULL", call, (unsigned long)i);
            return fmi2Error;
        }
        for (int k = 0; k < N_CATEGORIES; k++)
            if (strcmp(categories[i], CATEGORY_NAMES[k]) == 0) found = k;
        if (found < 0) {
            fmu_log(c, FMU_LOG_ERROR, "%s: unknown log category '%s' (this FMU has: logEvents, "
                    "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal, logAll)",
                    call, categories[i]);
            return fmi2Error;
        }
        selected |= 1u << found;
    }
    c->logging_on = loggingOn != fmi2False;
    c->selected = selected;
    return fmi2OK;
}

static void refuse_instantiation(const fmi2CallbackFunctions *f, fmi2String name,
                                 const char *format, const char *detail) {
    char text[MESSAGE_SIZE];
    snprintf(text, sizeof text, format, detail ? detail : "(NULL)");
    for (char *s = text; *s; s++)
        if (*s == '%') *s = '?';            /* the logger takes a format */
    f->logger(f->componentEnvironment, name ? name : "", fmi2Error, "logStatusError", text);
}

/* Whether fmuResourceLocation is this FMU's resources folder: a file: URI of a
 * folder holding model_guid.txt with MODEL_GUID (written by the build). The
 * models read no resources, but a missing or wrong location means the host
 * unpacked or pointed at something else, and is refused like a wrong GUID.
 * Returns 0, or 1 with the reason in why. */
static int resource_problem(const char *uri, char *why, size_t size) {
    char path[4096], text[64];
    size_t j = 0, n;
    const char *s;
    FILE *file;
    if (!uri || !uri[0]) {
        snprintf(why, size, "fmuResourceLocation is %s: pass the URI of this FMU's resources "
                 "folder (file:///.../resources)", uri ? "empty" : "NULL");
        return 1;
    }
    if (strncmp(uri, "file:", 5) != 0) {
        snprintf(why, size, "fmuResourceLocation = '%.200s' is not a file: URI", uri);
        return 1;
    }
    s = uri + 5;
    if (s[0] == '/' && s[1] == '/') {              /* file://authority/path */
        s += 2;
        while (*s && *s != '/') s++;
    }
    if (s[0] == '/' && s[1] && s[2] == ':') s++;   /* file:///C:/... on Windows */
    for (; *s && j + 1 < sizeof path - sizeof "/model_guid.txt"; s++) {
        int hi, lo;
        if (*s == '%' && s[1] && s[2] && sscanf(s + 1, "%1x%1x", &hi, &lo) == 2) {
            path[j++] = (char)(16 * hi + lo);
            s += 2;
        } else {
            path[j++] = *s;
        }
    }
    while (j > 1 && path[j - 1] == '/') j--;
    memcpy(path + j, "/model_guid.txt", sizeof "/model_guid.txt");
    file = fopen(path, "rb");
    if (!file) {
        snprintf(why, size, "fmuResourceLocation = '%.200s' is not this FMU's resources folder "
                 "(no readable %.200s)", uri, path);
        return 1;
    }
    n = fread(text, 1, sizeof text - 1, file);
    fclose(file);
    while (n > 0 && (text[n - 1] == '\n' || text[n - 1] == '\r' || text[n - 1] == ' ')) n--;
    text[n] = '\0';
    if (strcmp(text, MODEL_GUID) != 0) {
        snprintf(why, size, "fmuResourceLocation = '%.200s' holds the resources of GUID %.60s, "
                 "not of this binary's " MODEL_GUID, uri, text);
        return 1;
    }
    return 0;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    FmuInstance *c;
    size_t n;
    (void)visible;
    char why[WHY_SIZE];
    if (!functions || !functions->logger) return NULL;   /* nobody to tell */
    if (!functions->allocateMemory || !functions->freeMemory) {
        refuse_instantiation(functions, instanceName, "fmi2Instantiate: %s",
                             "allocateMemory and freeMemory must not be NULL");
        return NULL;
    }
    if (!instanceName) {
        refuse_instantiation(functions, instanceName, "fmi2Instantiate: %s",
                             "instanceName must not be NULL");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        refuse_instantiation(functions, instanceName, "fmi2Instantiate: %s",
                             MODEL_IDENTIFIER " is a co-simulation FMU only (fmuType must be "
                             "fmi2CoSimulation, not fmi2ModelExchange)");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        refuse_instantiation(functions, instanceName, "fmi2Instantiate: GUID mismatch: the host "
                             "passed %s, this binary of " MODEL_IDENTIFIER " has " MODEL_GUID
                             " (modelDescription.xml and binary are from different builds)",
                             fmuGUID);
        return NULL;
    }
    if (resource_problem(fmuResourceLocation, why, sizeof why)) {
        refuse_instantiation(functions, instanceName, "fmi2Instantiate: %s", why);
        return NULL;
    }
    c = (FmuInstance *)functions->allocateMemory(1, sizeof(FmuInstance));
    if (!c) {
        refuse_instantiation(functions, instanceName, "fmi2Instantiate: %s",
                             "out of memory (allocateMemory returned NULL)");
        return NULL;
    }
    memset(c, 0, sizeof *c);
    c->cb = *functions;
    n = strlen(instanceName) + 1;
    c->name = (char *)allocate(c, n);
    c->m = (ModelData *)allocate(c, model_data_size());
    c->scratch = (ModelData *)allocate(c, model_data_size());
    if (!c->name || !c->m || !c->scratch) {
        refuse_instantiation(functions, instanceName, "fmi2Instantiate: %s",
                             "out of memory (allocateMemory returned NULL)");
        if (c->name) functions->freeMemory(c->name);
        if (c->m) functions->freeMemory(c->m);
        if (c->scratch) functions->freeMemory(c->scratch);
        functions->freeMemory(c);
        return NULL;
    }
    memcpy(c->name, instanceName, n);
    c->logging_on = loggingOn != fmi2False;
    c->magic = INSTANCE_MAGIC;
    set_start_values(c);
    return c;
}

void fmi2FreeInstance(fmi2Component component) {
    FmuInstance *c = instance_of(component);
    fmi2CallbackFreeMemory release;
    if (!c) return;
    release = c->cb.freeMemory;
    c->magic = 0;                       /* a second free is refused, not repeated */
    release(c->name);
    release(c->m);
    release(c->scratch);
    release(c);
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
    if ((c->p.dirty || !c->p.core_ready) && !build_core(c, call)) return fmi2Error;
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
    set_start_values(c);
    return fmi2OK;
}

/* ---- Getters and setters ------------------------------------------------------------ */

/* State, pointers and (in Initialization Mode) the initial outputs; then each vr. */
static int prepare_get(FmuInstance *c, const char *call, const fmi2ValueReference vr[],
                       size_t nvr, const void *value, FmuType type) {
    if (nvr == 0) return 1;
    if (!vr || !value) {
        fmu_log(c, FMU_LOG_ERROR, "%s: the argument %s must not be NULL", call,
                vr ? "value" : "vr");
        return 0;
    }
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= N_VARIABLES) {
            fmu_log(c, FMU_LOG_ERROR, "%s: no variable with valueReference %u", call, vr[i]);
            return 0;
        }
        if (VARIABLES[vr[i]].type != type) {
            fmu_log(c, FMU_LOG_ERROR, "%s: valueReference %u is %s, of type %s, not %s", call,
                    vr[i], VARIABLES[vr[i]].name, type_name(VARIABLES[vr[i]].type),
                    type_name(type));
            return 0;
        }
    }
    if (c->p.state == ST_INITIALIZATION && (c->p.dirty || !c->p.core_ready))
        return build_core(c, call);      /* the InitialUnknowns, from the values set so far */
    return 1;
}

fmi2Status fmi2GetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    BEGIN("fmi2GetReal", MASK_Get);
    if (!prepare_get(c, call, vr, nvr, value, FMU_REAL)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) value[i] = c->p.v[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    BEGIN("fmi2GetInteger", MASK_Get);
    if (!prepare_get(c, call, vr, nvr, value, FMU_INTEGER)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) value[i] = (fmi2Integer)c->p.v[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    BEGIN("fmi2GetBoolean", MASK_Get);
    if (!prepare_get(c, call, vr, nvr, value, FMU_BOOLEAN)) return fmi2Error;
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

/* Check and store nvr values (given as doubles in x); nothing is stored if one is refused. */
static fmi2Status set_values(FmuInstance *c, const char *call, const fmi2ValueReference vr[],
                             size_t nvr, const double *x, FmuType type) {
    for (size_t i = 0; i < nvr; i++) {
        const FmuVariable *var;
        if (vr[i] >= N_VARIABLES) {
            fmu_log(c, FMU_LOG_ERROR, "%s: no variable with valueReference %u", call, vr[i]);
            return fmi2Error;
        }
        var = &VARIABLES[vr[i]];
        if (var->type != type) {
            fmu_log(c, FMU_LOG_ERROR, "%s: valueReference %u is %s, of type %s, not %s", call,
                    vr[i], var->name, type_name(var->type), type_name(type));
            return fmi2Error;
        }
        if (var->causality != FMU_PARAMETER && var->causality != FMU_INPUT) {
            fmu_log(c, FMU_LOG_ERROR, "%s: %s is an %s and cannot be set", call, var->name,
                    causality_name(var->causality));
            return fmi2Error;
        }
        if (c->p.state == ST_STEP && var->causality == FMU_PARAMETER
            && var->variability != FMU_TUNABLE) {
            fmu_log(c, FMU_LOG_ERROR, "%s: %s is a fixed parameter; set it before "
                    "fmi2ExitInitializationMode", call, var->name);
            return fmi2Error;
        }
        if (check_value(c, vr[i], x[i])) {
            fmu_log(c, FMU_LOG_ERROR, "%s: %s", call, c->why);
            return fmi2Error;
        }
    }
    for (size_t i = 0; i < nvr; i++) c->p.v[vr[i]] = x[i];
    if (c->p.state != ST_STEP) {
        c->p.dirty = 1;
    } else {
        for (size_t i = 0; i < nvr; i++)
            if (VARIABLES[vr[i]].causality == FMU_PARAMETER)
                model_parameter_changed(c->m, c->p.v, vr[i]);
    }
    return fmi2OK;
}

#define SET_CHUNK 64

fmi2Status fmi2SetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    BEGIN("fmi2SetReal", MASK_Set);
    if (nvr == 0) return fmi2OK;
    REQUIRE(vr);
    REQUIRE(value);
    return set_values(c, call, vr, nvr, value, FMU_REAL);
}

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
    return set_values(c, call, vr, nvr, x, type);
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

static size_t state_size(void) {
    return sizeof(SavedState) + model_data_size();
}

static SavedState *state_of(FmuInstance *c, const char *call, fmi2FMUstate s) {
    SavedState *st = (SavedState *)s;
    if (!st) {
        fmu_log(c, FMU_LOG_ERROR, "%s: the FMU state must not be NULL", call);
        return NULL;
    }
    if (st->magic != STATE_MAGIC || st->tag != guid_tag()) {
        fmu_log(c, FMU_LOG_ERROR, "%s: the FMU state is not a state of this FMU (" MODEL_IDENTIFIER
                " " MODEL_GUID ")", call);
        return NULL;
    }
    return st;
}

fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *FMUstate) {
    SavedState *st;
    BEGIN("fmi2GetFMUstate", MASK_FMUstate);
    REQUIRE(FMUstate);
    if (*FMUstate) {                    /* reuse the state the host gives back */
        st = state_of(c, call, *FMUstate);
        if (!st) return fmi2Error;
    } else {
        st = (SavedState *)allocate(c, state_size());
        if (!st) {
            fmu_log(c, FMU_LOG_ERROR, "%s: out of memory (allocateMemory returned NULL)", call);
            return fmi2Error;
        }
        st->magic = STATE_MAGIC;
        st->tag = guid_tag();
    }
    st->p = c->p;
    memcpy(st->data, c->m, model_data_size());
    *FMUstate = st;
    return fmi2OK;
}

/* Check the plain part of a state as fmi2Set* and fmi2SetupExperiment would. */
static int check_plain(FmuInstance *c, const Plain *p) {
    int needs_core;
    if (p->state != ST_INSTANTIATED && p->state != ST_INITIALIZATION && p->state != ST_STEP
        && p->state != ST_STEP_FAILED && p->state != ST_TERMINATED) {
        snprintf(c->why, WHY_SIZE, "fmi_state = %d is not a state of the FMI state machine",
                 p->state);
        return 1;
    }
    if ((p->stop_defined | p->dirty | p->core_ready) & ~1) {
        snprintf(c->why, WHY_SIZE, "a flag of the state is neither 0 nor 1");
        return 1;
    }
    if (!isfinite(p->start_time) || !isfinite(p->time) || !isfinite(p->stop_time)) {
        snprintf(c->why, WHY_SIZE, "start_time, stop_time and time must be finite");
        return 1;
    }
    if (p->stop_defined && p->stop_time < p->start_time) {
        snprintf(c->why, WHY_SIZE, "stop_time = %.17g s is before start_time = %.17g s",
                 p->stop_time, p->start_time);
        return 1;
    }
    if (p->time < p->start_time - fmu_time_tolerance(p->start_time)
        || (p->stop_defined && p->time > p->stop_time + fmu_time_tolerance(p->stop_time))) {
        snprintf(c->why, WHY_SIZE, "time = %.17g s is outside [start_time, stop_time]", p->time);
        return 1;
    }
    needs_core = p->state & (ST_STEP | ST_STEP_FAILED | ST_TERMINATED);
    if (needs_core && !p->core_ready) {
        snprintf(c->why, WHY_SIZE, "a state in %s needs its core", state_name(p->state));
        return 1;
    }
    for (unsigned int vr = 0; vr < N_VARIABLES; vr++) {
        const FmuVariable *var = &VARIABLES[vr];
        double x = p->v[vr];
        if (var->type != FMU_REAL && !(x == floor(x) && fabs(x) <= 2147483647.0
                                       && (var->type != FMU_BOOLEAN || x == 0 || x == 1))) {
            snprintf(c->why, WHY_SIZE, "%s = %g is not %s %s", var->name, x,
                     var->type == FMU_INTEGER ? "an" : "a", type_name(var->type));
            return 1;
        }
        if (var->causality == FMU_PARAMETER || var->causality == FMU_INPUT) {
            if (check_value(c, vr, x)) return 1;
        } else if (var->type == FMU_REAL && p->state != ST_STEP_FAILED && !isfinite(x)) {
            snprintf(c->why, WHY_SIZE, "%s = %g is not finite", var->name, x);
            return 1;
        }
    }
    return 0;
}

fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate FMUstate) {
    SavedState *st;
    BEGIN("fmi2SetFMUstate", MASK_FMUstate);
    st = state_of(c, call, FMUstate);
    if (!st) return fmi2Error;
    c->why[0] = '\0';
    memcpy(c->scratch, st->data, model_data_size());
    if (check_plain(c, &st->p)
        || model_check_data(c->scratch, st->p.v, st->p.core_ready, c->why, WHY_SIZE)) {
        fmu_log(c, FMU_LOG_ERROR, "%s: %s", call, c->why[0] ? c->why : "the state is invalid");
        return fmi2Error;
    }
    c->p = st->p;
    memcpy(c->m, c->scratch, model_data_size());
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *FMUstate) {
    SavedState *st;
    BEGIN("fmi2FreeFMUstate", MASK_FMUstate);
    REQUIRE(FMUstate);
    if (!*FMUstate) return fmi2OK;      /* nothing to free */
    st = state_of(c, call, *FMUstate);
    if (!st) return fmi2Error;
    st->magic = 0;
    c->cb.freeMemory(st);
    *FMUstate = NULL;
    return fmi2OK;
}

static size_t payload_size(void) {
    return sizeof(Plain) + model_data_size();
}

/* The header of this model's serialized states, checksum 0. */
static void make_header(SerialHeader *h) {
    memset(h, 0, sizeof *h);
    memcpy(h->magic, SERIAL_MAGIC, 8);
    h->version = SERIAL_VERSION;
    strncpy(h->identifier, MODEL_IDENTIFIER, sizeof h->identifier - 1);
    strncpy(h->guid, MODEL_GUID, sizeof h->guid - 1);
    h->payload_size = payload_size();
}

/* The checksum covers the header (all but the checksum itself) and the payload. */
static uint64_t header_sum(const SerialHeader *h) {
    return fnv1a((const unsigned char *)h, offsetof(SerialHeader, checksum),
                 14695981039346656037ull);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate FMUstate,
                                      size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", MASK_FMUstate);
    REQUIRE(size);
    if (!state_of(c, call, FMUstate)) return fmi2Error;
    *size = sizeof(SerialHeader) + payload_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    SavedState *st;
    SerialHeader h;
    size_t need = sizeof(SerialHeader) + payload_size();
    BEGIN("fmi2SerializeFMUstate", MASK_FMUstate);
    REQUIRE(serializedState);
    st = state_of(c, call, FMUstate);
    if (!st) return fmi2Error;
    if (size < need) {
        fmu_log(c, FMU_LOG_ERROR, "%s: size = %lu bytes is too small for the state (%lu bytes: "
                "ask fmi2SerializedFMUstateSize)", call, (unsigned long)size, (unsigned long)need);
        return fmi2Error;
    }
    make_header(&h);
    h.checksum = fnv1a(st->data, model_data_size(),
                       fnv1a((const unsigned char *)&st->p, sizeof(Plain), header_sum(&h)));
    memcpy(serializedState, &h, sizeof h);
    memcpy(serializedState + sizeof h, &st->p, sizeof(Plain));
    memcpy(serializedState + sizeof h + sizeof(Plain), st->data, model_data_size());
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    SerialHeader h, expected;
    SavedState *st;
    const unsigned char *payload;
    uint64_t sum;
    size_t need = sizeof(SerialHeader) + payload_size();
    BEGIN("fmi2DeSerializeFMUstate", MASK_FMUstate);
    REQUIRE(serializedState);
    REQUIRE(FMUstate);
    if (size != need) {
        fmu_log(c, FMU_LOG_ERROR, "%s: size = %lu bytes, but a serialized state of this FMU has "
                "%lu bytes", call, (unsigned long)size, (unsigned long)need);
        return fmi2Error;
    }
    memcpy(&h, serializedState, sizeof h);
    if (memcmp(h.magic, SERIAL_MAGIC, 8) != 0 || h.version != SERIAL_VERSION) {
        fmu_log(c, FMU_LOG_ERROR, "%s: the bytes are not a serialized state of a native FMU of "
                "this project (format %u)", call, (unsigned)SERIAL_VERSION);
        return fmi2Error;
    }
    h.identifier[sizeof h.identifier - 1] = '\0';
    h.guid[sizeof h.guid - 1] = '\0';
    if (strcmp(h.identifier, MODEL_IDENTIFIER) != 0 || strcmp(h.guid, MODEL_GUID) != 0) {
        fmu_log(c, FMU_LOG_ERROR, "%s: a state of %s %s, not of " MODEL_IDENTIFIER " " MODEL_GUID,
                call, h.identifier, h.guid);
        return fmi2Error;
    }
    memcpy(&h, serializedState, sizeof h);        /* as given, padding included */
    make_header(&expected);
    payload = (const unsigned char *)serializedState + sizeof h;
    sum = fnv1a(payload, payload_size(), header_sum(&h));
    if (memcmp(&h, &expected, offsetof(SerialHeader, checksum)) != 0 || sum != h.checksum) {
        fmu_log(c, FMU_LOG_ERROR, "%s: the serialized state is corrupt (size or checksum "
                "does not match)", call);
        return fmi2Error;
    }
    if (*FMUstate) {
        st = state_of(c, call, *FMUstate);
        if (!st) return fmi2Error;
    } else {
        st = (SavedState *)allocate(c, state_size());
        if (!st) {
            fmu_log(c, FMU_LOG_ERROR, "%s: out of memory (allocateMemory returned NULL)", call);
            return fmi2Error;
        }
        st->magic = STATE_MAGIC;
        st->tag = guid_tag();
    }
    memcpy(&st->p, payload, sizeof(Plain));
    memcpy(st->data, payload + sizeof(Plain), model_data_size());
    *FMUstate = st;
    return fmi2OK;
}

/* ---- Stepping ---------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component component, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    double t = currentCommunicationPoint, h = communicationStepSize, end, now;
    int bad;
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
    c->why[0] = '\0';
    c->warned = 0;
    if (model_do_step(c, c->m, c->p.v, t, h, c->why, WHY_SIZE) != FMU_STEP_OK) {
        fmu_log(c, FMU_LOG_DISCARD, "doStep refused: %s", c->why[0] ? c->why : "(no reason)");
        return fmi2Discard;
    }
    model_calculate_outputs(c, c->m, c->p.v);
    c->p.time = end;
    bad = first_nonfinite_output(c->p.v);
    if (bad >= 0) {
        c->p.state = ST_STEP_FAILED;
        fmu_log(c, FMU_LOG_ERROR, "doStep failed: %s = %g after the step to t = %.17g s; the "
                "instance is now in the error state (allowed: getters, fmi2Terminate, "
                "fmi2Reset, fmi2SetFMUstate, fmi2FreeInstance)", VARIABLES[bad].name,
                c->p.v[bad], end);
        return fmi2Error;
    }
    /* A step that logged a warning (e.g. a NaN measurement: valves closed) says so. */
    return c->warned ? fmi2Warning : fmi2OK;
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
    FmuInstance *c = instance_of(component); \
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
