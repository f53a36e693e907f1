/*
 * cosimulation.c: the instance of the native FMI layer and all that it does, for
 * the entry points of fmi2Functions.c (which check the state and the arguments
 * of each call first; cosimulation.h is the interface between the two files,
 * after the split of the Modelica Association's Reference-FMUs):
 *   - the variable table (generated into config.h) and the experiment's times,
 *     read by the models (fmu_model.h);
 *   - logging: categories, selection, '%' escaped for the host's logger;
 *   - the instance: the resource-location check, allocation through the host's
 *     callbacks, the start values;
 *   - the one check of a value set to a variable (fmi2Set*, and every value of a
 *     saved state in fmi2SetFMUstate): finite, the physical bound, and the
 *     variable's generated check, refused in the Python build's words;
 *   - values, the lazy setup of the model in Initialization Mode, the step (an empty
 *     one, shorter than the time tolerance, for every model alike);
 *   - saved states: a byte copy of the plain part of the instance and of the
 *     model data; serialization with a checked header. Each instance keeps the
 *     list of the states it handed out and has not freed, and takes a pointer
 *     from the host only if it is on that list (compared by address, never read
 *     otherwise): a state freed before, one of another instance or FMU, or any
 *     other pointer is refused (fmi2Error) instead of being read or freed again;
 *     fmi2FreeInstance frees the states still on it.
 * No global or static mutable data; every allocation through the host's callbacks.
 */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "cosimulation.h"

#ifndef FMU_CONST_EMPTY_STEP_NOTE_LENGTH
#error "config.h must define FMU_CONST_EMPTY_STEP_NOTE (fmu_support.fmi_states.LAYER_CONSTANTS)"
#endif

#define INSTANCE_MAGIC 0x464d5531u      /* "FMU1" */
#define SERIAL_MAGIC "NFMUSTAT"
#define SERIAL_VERSION 1u

static const char *const CATEGORY_NAMES[] = {
    "logEvents", "logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal",
    "logAll"
};
#define N_CATEGORIES 6
static const fmi2Status CATEGORY_STATUS[] = {fmi2OK, fmi2Warning, fmi2Discard, fmi2Error,
                                             fmi2Fatal, fmi2OK};

static const FmuVariable VARIABLES[N_VARIABLES] = { FMU_VARIABLE_TABLE };

/* Known by its address alone (FmuInstance.states): nothing in it is read to tell
 * whether it is a state of the instance. */
struct SavedState {
    Plain p;
    unsigned char data[];       /* model_data_size() bytes */
};

typedef struct {
    char magic[8];
    uint32_t version;
    uint32_t reserved;
    char identifier[64];
    char guid[48];
    uint64_t payload_size;
    uint64_t checksum;
} SerialHeader;

/* ---- What the models read (fmu_model.h) ---------------------------------------- */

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

/* ---- States, types, memory -------------------------------------------------------- */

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

FmuInstance *cs_instance_of(fmi2Component component) {
    FmuInstance *inst = (FmuInstance *)component;
    return (inst && inst->magic == INSTANCE_MAGIC) ? inst : NULL;
}

int cs_allowed(FmuInstance *c, int mask, const char *call) {
    char names[160];
    if (c->p.state & mask) return 1;
    mask_names(mask, names, sizeof names);
    fmu_log(c, FMU_LOG_ERROR, "%s is not allowed in %s (allowed in: %s)", call,
            state_name(c->p.state), names);
    return 0;
}

const char *cs_type_name(FmuType t) {
    return t == FMU_REAL ? "Real" : t == FMU_INTEGER ? "Integer" : "Boolean";
}

static const char *causality_name(FmuCausality c) {
    static const char *const names[] = {"parameter", "input", "output", "local"};
    return (unsigned)c < 4 ? names[c] : "variable";
}

static void *allocate(FmuInstance *c, size_t size) {
    return c->cb.allocateMemory(size, 1);
}

void *fmu_workspace(FmuInstance *c, size_t bytes) {
    /* Kept for the next setup (a saved state's check designs anew), grown when a design
     * needs more; calloc-like allocateMemory gives memory aligned for any type. */
    if (!c) return NULL;
    if (bytes > c->work_size) {
        void *grown = c->cb.allocateMemory(bytes, 1);
        if (!grown) return NULL;
        if (c->work) c->cb.freeMemory(c->work);
        c->work = grown;
        c->work_size = bytes;
    }
    return c->work;
}

static uint64_t fnv1a(const unsigned char *data, size_t n, uint64_t h) {
    for (size_t i = 0; i < n; i++) {
        h ^= data[i];
        h *= 1099511628211ull;
    }
    return h;
}

/* ---- The check of a value ------------------------------------------------------------ */

/* Check one value for variable vr as fmi2Set* would (not the state or causality):
 * fmu_check_value (fmu_util.c, shared with the FMI-free embedded layer). Returns 0, or
 * 1 with c->why = "NAME = VALUE ... problem". */
static int check_value(FmuInstance *c, unsigned int vr, double x) {
    return fmu_check_value(&VARIABLES[vr], x, c->why, WHY_SIZE);
}

/* ---- The instance -------------------------------------------------------------------- */

void cs_set_start_values(FmuInstance *c) {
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

void cs_refuse_instantiation(const fmi2CallbackFunctions *f, fmi2String name,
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
        unsigned int hi, lo;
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

FmuInstance *cs_create_instance(fmi2String instanceName, fmi2String fmuResourceLocation,
                                const fmi2CallbackFunctions *functions, int logging_on) {
    FmuInstance *c;
    size_t n;
    char why[WHY_SIZE];
    if (resource_problem(fmuResourceLocation, why, sizeof why)) {
        cs_refuse_instantiation(functions, instanceName, "fmi2Instantiate: %s", why);
        return NULL;
    }
    c = (FmuInstance *)functions->allocateMemory(1, sizeof(FmuInstance));
    if (!c) {
        cs_refuse_instantiation(functions, instanceName, "fmi2Instantiate: %s",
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
        cs_refuse_instantiation(functions, instanceName, "fmi2Instantiate: %s",
                                "out of memory (allocateMemory returned NULL)");
        if (c->name) functions->freeMemory(c->name);
        if (c->m) functions->freeMemory(c->m);
        if (c->scratch) functions->freeMemory(c->scratch);
        functions->freeMemory(c);
        return NULL;
    }
    memcpy(c->name, instanceName, n);
    c->logging_on = logging_on;
    c->magic = INSTANCE_MAGIC;
    cs_set_start_values(c);
    return c;
}

void cs_free_instance(FmuInstance *c) {
    fmi2CallbackFreeMemory release = c->cb.freeMemory;
    c->magic = 0;                       /* a second free is refused, not repeated */
    /* FMI 2.0 (2.1.5): fmi2FreeInstance frees all memory the FMU's functions allocated,
     * so the saved states the host did not free (it need not) go with the instance. */
    for (size_t i = 0; i < c->n_states; i++) release(c->states[i]);
    release(c->states);
    release(c->name);
    release(c->m);
    release(c->scratch);
    if (c->work) release(c->work);
    release(c);
}

fmi2Status cs_set_debug_logging(FmuInstance *c, const char *call, int logging_on, size_t n,
                                const fmi2String categories[]) {
    unsigned int selected = 0;
    for (size_t i = 0; i < n; i++) {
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
    c->logging_on = logging_on;
    c->selected = selected;
    return fmi2OK;
}

/* ---- Setup, values, the step ------------------------------------------------------- */

static int first_nonfinite_output(const double *v) {
    for (unsigned int vr = 0; vr < N_VARIABLES; vr++)
        if (VARIABLES[vr].type == FMU_REAL && VARIABLES[vr].causality == FMU_OUTPUT
            && !isfinite(v[vr]))
            return (int)vr;
    return -1;
}

int cs_build_core(FmuInstance *c, const char *call) {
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

int cs_prepare_get(FmuInstance *c, const char *call, const fmi2ValueReference vr[], size_t nvr,
                   FmuType type) {
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= N_VARIABLES) {
            fmu_log(c, FMU_LOG_ERROR, "%s: no variable with valueReference %u", call, vr[i]);
            return 0;
        }
        if (VARIABLES[vr[i]].type != type) {
            fmu_log(c, FMU_LOG_ERROR, "%s: valueReference %u is %s, of type %s, not %s", call,
                    vr[i], VARIABLES[vr[i]].name, cs_type_name(VARIABLES[vr[i]].type),
                    cs_type_name(type));
            return 0;
        }
    }
    if (c->p.state == ST_INITIALIZATION && (c->p.dirty || !c->p.core_ready))
        return cs_build_core(c, call);   /* the InitialUnknowns, from the values set so far */
    return 1;
}

fmi2Status cs_set_values(FmuInstance *c, const char *call, const fmi2ValueReference vr[],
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
                    vr[i], var->name, cs_type_name(var->type), cs_type_name(type));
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

fmi2Status cs_do_step(FmuInstance *c, double t, double h) {
    double end = t + h;
    int bad;
    c->why[0] = '\0';
    c->warned = 0;
    /* The rounding remainder of a host that sums its step sizes (t += h: 250 steps of
     * 20 ms end 1.9e-14 s short of 5 s): the one rule of both builds for every FMU
     * (fmu_support/fmi_states.py empty_step), before any model. */
    if (fmu_empty_step(c->p.time, end)) {
        char hs[32], ts[32], tol[32], now[32], note[MESSAGE_SIZE];
        fmu_repr(h, hs, sizeof hs);
        fmu_repr(t, ts, sizeof ts);
        snprintf(tol, sizeof tol, "%.3g", fmu_time_tolerance(c->p.time));
        fmu_repr(c->p.time, now, sizeof now);
        /* the generated text has four %s and no other conversion (tests check it) */
        snprintf(note, sizeof note, FMU_CONST_EMPTY_STEP_NOTE[0], hs, ts, tol, now);
        fmu_log(c, FMU_LOG_EVENTS, "%s", note);
        return fmi2OK;
    }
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

/* ---- Saved states ----------------------------------------------------------------- */

static size_t state_size(void) {
    return sizeof(SavedState) + model_data_size();
}

/* The index of s among the instance's live states, or -1. Addresses are compared as
 * numbers: s may be freed or foreign memory, which must not be read. */
static long live_index(const FmuInstance *c, fmi2FMUstate s) {
    uintptr_t a = (uintptr_t)s;
    for (size_t i = 0; i < c->n_states; i++)
        if ((uintptr_t)c->states[i] == a) return (long)i;
    return -1;
}

static int was_freed(const FmuInstance *c, fmi2FMUstate s) {
    uintptr_t a = (uintptr_t)s;
    size_t n = c->n_freed < N_FREED ? c->n_freed : N_FREED;
    for (size_t i = 0; i < n; i++)
        if (c->freed[i] == a) return 1;
    return 0;
}

SavedState *cs_state_of(FmuInstance *c, const char *call, fmi2FMUstate s) {
    long i;
    if (!s) {
        fmu_log(c, FMU_LOG_ERROR, "%s: the FMU state must not be NULL", call);
        return NULL;
    }
    i = live_index(c, s);
    if (i >= 0) return c->states[i];
    /* The same words first for every such pointer; then why, as far as the instance knows
     * without reading it (a freed address may hold another instance's state by now). */
    fmu_log(c, FMU_LOG_ERROR, "%s: the FMU state %p is not a state of this instance ('%s' of "
            MODEL_IDENTIFIER "): %s", call, s, c->name, was_freed(c, s)
            ? "it was already freed (fmi2FreeFMUstate)"
            : "only the states its fmi2GetFMUstate or fmi2DeSerializeFMUstate returned and "
              "fmi2FreeFMUstate did not free are");
    return NULL;
}

/* A new state on the instance's list (the list grown first: a failure changes nothing);
 * NULL (logged) if the host's allocateMemory fails. */
static SavedState *new_state(FmuInstance *c, const char *call) {
    SavedState *st;
    if (c->n_states == c->cap_states) {
        size_t cap = c->cap_states ? 2 * c->cap_states : 4;
        SavedState **grown = (SavedState **)c->cb.allocateMemory(cap, sizeof *grown);
        if (!grown) {
            fmu_log(c, FMU_LOG_ERROR, "%s: out of memory (allocateMemory returned NULL)", call);
            return NULL;
        }
        if (c->n_states) memcpy(grown, c->states, c->n_states * sizeof *grown);
        c->cb.freeMemory(c->states);
        c->states = grown;
        c->cap_states = cap;
    }
    st = (SavedState *)allocate(c, state_size());
    if (!st) {
        fmu_log(c, FMU_LOG_ERROR, "%s: out of memory (allocateMemory returned NULL)", call);
        return NULL;
    }
    /* The allocator may hand out a freed address again: it is live now, not freed. */
    for (size_t i = 0; i < N_FREED; i++)
        if (c->freed[i] == (uintptr_t)st) c->freed[i] = 0;
    c->states[c->n_states++] = st;
    return st;
}

/* *FMUstate if it is a live state of the instance (reused), a new one if it is NULL;
 * NULL (logged) for any other pointer. */
static SavedState *state_for(FmuInstance *c, const char *call, fmi2FMUstate *FMUstate) {
    if (*FMUstate) return cs_state_of(c, call, *FMUstate);
    return new_state(c, call);
}

fmi2Status cs_get_state(FmuInstance *c, const char *call, fmi2FMUstate *FMUstate) {
    SavedState *st = state_for(c, call, FMUstate);   /* reuse the state the host gives back */
    if (!st) return fmi2Error;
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
                     var->type == FMU_INTEGER ? "an" : "a", cs_type_name(var->type));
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

fmi2Status cs_set_state(FmuInstance *c, const char *call, fmi2FMUstate FMUstate) {
    SavedState *st = cs_state_of(c, call, FMUstate);
    if (!st) return fmi2Error;
    c->why[0] = '\0';
    memcpy(c->scratch, st->data, model_data_size());
    if (check_plain(c, &st->p)
        || model_check_data(c, c->scratch, st->p.v, st->p.core_ready, c->why, WHY_SIZE)) {
        fmu_log(c, FMU_LOG_ERROR, "%s: %s", call, c->why[0] ? c->why : "the state is invalid");
        return fmi2Error;
    }
    c->p = st->p;
    memcpy(c->m, c->scratch, model_data_size());
    return fmi2OK;
}

fmi2Status cs_free_state(FmuInstance *c, const char *call, fmi2FMUstate *FMUstate) {
    SavedState *st;
    long i;
    if (!*FMUstate) return fmi2OK;      /* nothing to free */
    st = cs_state_of(c, call, *FMUstate);
    if (!st) return fmi2Error;
    i = live_index(c, st);
    c->states[i] = c->states[--c->n_states];
    c->freed[c->n_freed++ % N_FREED] = (uintptr_t)st;
    c->cb.freeMemory(st);
    *FMUstate = NULL;
    return fmi2OK;
}

static size_t payload_size(void) {
    return sizeof(Plain) + model_data_size();
}

static size_t serialized_size(void) {
    return sizeof(SerialHeader) + payload_size();
}

fmi2Status cs_state_size(FmuInstance *c, const char *call, fmi2FMUstate s, size_t *size) {
    if (!cs_state_of(c, call, s)) return fmi2Error;
    *size = serialized_size();
    return fmi2OK;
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

fmi2Status cs_serialize(FmuInstance *c, const char *call, fmi2FMUstate s, fmi2Byte out[],
                        size_t size, const char *size_call) {
    SerialHeader h;
    size_t need = serialized_size();
    const SavedState *st = cs_state_of(c, call, s);
    if (!st) return fmi2Error;
    if (size < need) {
        fmu_log(c, FMU_LOG_ERROR, "%s: size = %lu bytes is too small for the state (%lu bytes: "
                "ask %s)", call, (unsigned long)size, (unsigned long)need, size_call);
        return fmi2Error;
    }
    make_header(&h);
    h.checksum = fnv1a(st->data, model_data_size(),
                       fnv1a((const unsigned char *)&st->p, sizeof(Plain), header_sum(&h)));
    memcpy(out, &h, sizeof h);
    memcpy(out + sizeof h, &st->p, sizeof(Plain));
    memcpy(out + sizeof h + sizeof(Plain), st->data, model_data_size());
    return fmi2OK;
}

fmi2Status cs_deserialize(FmuInstance *c, const char *call, const fmi2Byte bytes[],
                          size_t size, fmi2FMUstate *FMUstate) {
    SerialHeader h, expected;
    SavedState *st;
    const unsigned char *payload;
    uint64_t sum;
    if (size != serialized_size()) {
        fmu_log(c, FMU_LOG_ERROR, "%s: size = %lu bytes, but a serialized state of this FMU has "
                "%lu bytes", call, (unsigned long)size, (unsigned long)serialized_size());
        return fmi2Error;
    }
    if (*FMUstate && !cs_state_of(c, call, *FMUstate)) return fmi2Error;   /* before any work */
    memcpy(&h, bytes, sizeof h);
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
    memcpy(&h, bytes, sizeof h);                  /* as given, padding included */
    make_header(&expected);
    payload = (const unsigned char *)bytes + sizeof h;
    sum = fnv1a(payload, payload_size(), header_sum(&h));
    if (memcmp(&h, &expected, offsetof(SerialHeader, checksum)) != 0 || sum != h.checksum) {
        fmu_log(c, FMU_LOG_ERROR, "%s: the serialized state is corrupt (size or checksum "
                "does not match)", call);
        return fmi2Error;
    }
    st = state_for(c, call, FMUstate);
    if (!st) return fmi2Error;
    memcpy(&st->p, payload, sizeof(Plain));
    memcpy(st->data, payload + sizeof(Plain), model_data_size());
    *FMUstate = st;
    return fmi2OK;
}
