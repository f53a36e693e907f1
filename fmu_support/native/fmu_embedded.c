/*
 * fmu_embedded.c: the FMI-free layer of one native model (fmu_embedded.h), compiled
 * with the model's config.h beside fmu_util.c and the model's model.c. It provides
 * what fmu_model.h says the layer provides to a model (the variable table, logging,
 * the experiment's times) and drives the model as cosimulation.c does, without the
 * FMI state machine, saved states or callbacks:
 *   - a value is set only after fmu_check_value, the FMU's check (the same words);
 *   - initialization is model_setup then model_calculate_outputs, at start time 0
 *     and no stop time (so the model warns of none);
 *   - a step is model_do_step then model_calculate_outputs at t = k h (an integer
 *     count of steps of one size h, never a running sum), refused like the layer's
 *     when an output is not finite after it;
 *   - the model's log: warnings, discards and errors are kept as the instance's
 *     message (the FMU's text, without the FMI call's name); notes (FMU_LOG_EVENTS)
 *     are not even formatted, so a decision does no printf.
 * The instance is one caller-provided block: its fixed part, then the model data.
 */
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmu_embedded.h"
#include "fmu_model.h"

#define MESSAGE_SIZE 512
#define ALIGNMENT 8u

static const FmuVariable VARIABLES[N_VARIABLES] = { FMU_VARIABLE_TABLE };

enum { INSTANTIATED = 0, READY = 1, FAILED = 2 };

/* What the model sees as its FmuInstance: the fixed part of the block. What a call
 * says comes first; from STATE_OFFSET on is the state a refused call leaves as it was. */
struct FmuInstance {
    char message[MESSAGE_SIZE];
    int warned;                 /* the model logged a warning in this call */
    /* where the model's workspace comes from (fmu_workspace): the block beyond the
     * instance, else the caller's allocator (borrowed: what it gave in this call) */
    size_t block_size;
    FmuEmbeddedAllocator allocator;
    void *borrowed;
    size_t borrowed_size;
    int state;                  /* INSTANTIATED, READY, FAILED */
    double t0;                  /* time [s] when the step size became h */
    long long steps;            /* steps of h since then */
    double h;                   /* the step size [s] (0 before the first step) */
    double v[N_VARIABLES];
};
#define STATE_OFFSET offsetof(struct FmuInstance, state)

struct FmuEmbedded { struct FmuInstance c; };

static size_t round_up(size_t n) { return (n + ALIGNMENT - 1) / ALIGNMENT * ALIGNMENT; }
static ModelData *model(FmuEmbedded *e) {
    return (ModelData *)((unsigned char *)e + round_up(sizeof(FmuEmbedded)));
}

/* ---- What the model reads (fmu_model.h) -------------------------------------------- */

const FmuVariable *fmu_variable(unsigned int vr) {
    return vr < N_VARIABLES ? &VARIABLES[vr] : NULL;
}

double fmu_start_time(const FmuInstance *fmu) { (void)fmu; return 0.0; }

void *fmu_workspace(FmuInstance *c, size_t bytes) {
    size_t own = fmu_embedded_size();
    if (!c) return NULL;
    if (c->block_size - own >= bytes) return (unsigned char *)c + own;
    if (!c->allocator.allocate) return NULL;
    if (c->borrowed && c->borrowed_size >= bytes) return c->borrowed;
    if (c->borrowed) c->allocator.release(c->allocator.context, c->borrowed);
    c->borrowed = c->allocator.allocate(c->allocator.context, bytes);
    c->borrowed_size = c->borrowed ? bytes : 0;
    return c->borrowed;
}

/* Give back what the allocator gave for the workspace during a call. */
static void give_back(FmuInstance *c) {
    if (c->borrowed) c->allocator.release(c->allocator.context, c->borrowed);
    c->borrowed = NULL;
    c->borrowed_size = 0;
}

double fmu_stop_time(const FmuInstance *fmu, int *defined) {
    (void)fmu;
    if (defined) *defined = 0;
    return 0.0;
}

void fmu_log(FmuInstance *c, FmuLogCategory category, const char *format, ...) {
    va_list args;
    if (!c || !format || category == FMU_LOG_EVENTS || category == FMU_LOG_ALL) return;
    if (category == FMU_LOG_WARNING) c->warned = 1;
    va_start(args, format);
    vsnprintf(c->message, sizeof c->message, format, args);
    va_end(args);
}

/* ---- The instance ---------------------------------------------------------------- */

size_t fmu_embedded_size(void) { return round_up(sizeof(FmuEmbedded)) + model_data_size(); }

size_t fmu_embedded_alignment(void) { return ALIGNMENT; }

size_t fmu_embedded_state_offset(void) { return STATE_OFFSET; }

FmuEmbedded *fmu_embedded_place(void *block, size_t size) {
    FmuEmbedded *e = (FmuEmbedded *)block;
    if (!block || size < fmu_embedded_size() || (uintptr_t)block % ALIGNMENT != 0) return NULL;
    memset(block, 0, fmu_embedded_size());
    e->c.block_size = size;
    for (unsigned int vr = 0; vr < N_VARIABLES; vr++)
        e->c.v[vr] = (VARIABLES[vr].causality == FMU_PARAMETER
                      || VARIABLES[vr].causality == FMU_INPUT) ? VARIABLES[vr].start : 0.0;
    model_set_start_values(model(e));
    return e;
}

void fmu_embedded_use_allocator(FmuEmbedded *e, const FmuEmbeddedAllocator *allocator) {
    if (allocator && allocator->allocate && allocator->release) e->c.allocator = *allocator;
}

int fmu_embedded_count(void) { return N_VARIABLES; }

const char *fmu_embedded_name(int vr) {
    return vr >= 0 && vr < N_VARIABLES ? VARIABLES[vr].name : NULL;
}

int fmu_embedded_find(const char *name) {
    for (int vr = 0; name && vr < N_VARIABLES; vr++)
        if (strcmp(VARIABLES[vr].name, name) == 0) return vr;
    return -1;
}

static FmuEmbeddedStatus refuse(FmuEmbedded *e, const char *text) {
    snprintf(e->c.message, sizeof e->c.message, "%s", text);
    return FMU_EMBEDDED_REFUSED;
}

FmuEmbeddedStatus fmu_embedded_set(FmuEmbedded *e, int vr, double x) {
    const FmuVariable *var;
    char why[MESSAGE_SIZE];
    e->c.message[0] = '\0';
    if (vr < 0 || vr >= N_VARIABLES) return refuse(e, "no variable with this value reference");
    var = &VARIABLES[vr];
    if (var->causality != FMU_PARAMETER && var->causality != FMU_INPUT) {
        snprintf(why, sizeof why, "%s is not a parameter or an input and cannot be set",
                 var->name);
        return refuse(e, why);
    }
    if (var->causality == FMU_PARAMETER && var->variability != FMU_TUNABLE
        && e->c.state != INSTANTIATED) {
        snprintf(why, sizeof why, "%s is a fixed parameter; set it before initialization",
                 var->name);
        return refuse(e, why);
    }
    if (fmu_check_value(var, x, why, sizeof why)) return refuse(e, why);
    e->c.v[vr] = x;
    if (e->c.state == READY && var->causality == FMU_PARAMETER)
        model_parameter_changed(model(e), e->c.v, (unsigned int)vr);
    return FMU_EMBEDDED_OK;
}

FmuEmbeddedStatus fmu_embedded_set_named(FmuEmbedded *e, const char *name, double x) {
    int vr = fmu_embedded_find(name);
    if (vr < 0) {
        snprintf(e->c.message, sizeof e->c.message, "no variable named %s",
                 name ? name : "(null)");
        return FMU_EMBEDDED_REFUSED;
    }
    return fmu_embedded_set(e, vr, x);
}

/* The first Real output that is not finite, or -1 (cosimulation.c's rule). */
static int first_nonfinite_output(const double *v) {
    for (int vr = 0; vr < N_VARIABLES; vr++)
        if (VARIABLES[vr].causality == FMU_OUTPUT && VARIABLES[vr].type == FMU_REAL
            && !isfinite(v[vr]))
            return vr;
    return -1;
}

FmuEmbeddedStatus fmu_embedded_initialize(FmuEmbedded *e) {
    char why[MESSAGE_SIZE];
    int bad;
    e->c.message[0] = '\0';
    e->c.warned = 0;
    if (e->c.state != INSTANTIATED) return refuse(e, "the instance is initialized already");
    why[0] = '\0';
    /* the model's log at setup is notes only (the design); a warning would be kept */
    int failed = model_setup(&e->c, model(e), e->c.v, 0.0, why, sizeof why);
    give_back(&e->c);
    if (failed) {
        model_set_start_values(model(e));
        return refuse(e, why[0] ? why : "(no reason)");
    }
    model_calculate_outputs(&e->c, model(e), e->c.v);
    bad = first_nonfinite_output(e->c.v);
    if (bad >= 0) {
        snprintf(why, sizeof why, "%s = %g after initialization", VARIABLES[bad].name,
                 e->c.v[bad]);
        model_set_start_values(model(e));
        return refuse(e, why);
    }
    e->c.state = READY;
    e->c.t0 = 0.0;
    e->c.steps = 0;
    e->c.h = 0.0;
    return e->c.warned ? FMU_EMBEDDED_WARNING : FMU_EMBEDDED_OK;
}

FmuEmbeddedStatus fmu_embedded_step(FmuEmbedded *e, double h) {
    char why[MESSAGE_SIZE];
    double t;
    int bad;
    e->c.message[0] = '\0';
    e->c.warned = 0;
    if (e->c.state == INSTANTIATED)
        return refuse(e, "a step is not allowed before the initialization has succeeded");
    if (e->c.state == FAILED)
        return refuse(e, "a step is not allowed after a failed step (place the instance anew)");
    if (!(h > 0.0) || !isfinite(h)) return refuse(e, "the step size must be positive and finite");
    if (h != e->c.h) {              /* a new step size: count from the time reached */
        e->c.t0 += (double)e->c.steps * e->c.h;
        e->c.steps = 0;
        e->c.h = h;
    }
    t = e->c.t0 + (double)e->c.steps * h;
    why[0] = '\0';
    if (model_do_step(&e->c, model(e), e->c.v, t, h, why, sizeof why) != FMU_STEP_OK)
        return refuse(e, why[0] ? why : "(no reason)");
    model_calculate_outputs(&e->c, model(e), e->c.v);
    e->c.steps++;
    bad = first_nonfinite_output(e->c.v);
    if (bad >= 0) {
        e->c.state = FAILED;
        snprintf(why, sizeof why, "%s = %g after the step to t = %.17g s; the instance is now "
                 "in the error state", VARIABLES[bad].name, e->c.v[bad], t + h);
        return refuse(e, why);
    }
    return e->c.warned ? FMU_EMBEDDED_WARNING : FMU_EMBEDDED_OK;
}

double fmu_embedded_get(const FmuEmbedded *e, int vr) {
    return vr >= 0 && vr < N_VARIABLES ? e->c.v[vr] : NAN;
}

int fmu_embedded_ready(const FmuEmbedded *e) { return e->c.state == READY; }

const char *fmu_embedded_message(const FmuEmbedded *e) { return e->c.message; }
