/*
 * cosimulation.h: the internal interface of the native FMI layer, between the
 * entry points (fmi2Functions.c for FMI 2.0, fmi3Functions.c for FMI 3.0: the
 * allowed-state mask and the argument checks of each call) and cosimulation.c (the
 * instance and all that it does: creation, logging, the variable checks, values,
 * initialization, the step, saved states), which speaks FMI 2.0's types for both:
 * fmi3Functions.c converts at its calls. The split follows the Modelica Association's
 * Reference-FMUs (src/fmi2Functions.c, src/fmi3Functions.c, src/cosimulation.c).
 * Models do not include this file: their interface is fmu_model.h.
 */
#ifndef FMU_COSIMULATION_H
#define FMU_COSIMULATION_H

#include <stddef.h>
#include <stdint.h>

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

#define WHY_SIZE 512
#define MESSAGE_SIZE 1024

/* ---- The instance ----------------------------------------------------------- */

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

/* How many freed state addresses an instance remembers, to say "already freed". */
#define N_FREED 16

typedef struct SavedState SavedState;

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
    void *work;                 /* the model's workspace (fmu_workspace), work_size bytes */
    size_t work_size;
    int warned;                 /* a warning was logged during the current call */
    /* The saved states this instance handed out and has not freed: a pointer the host
     * passes is compared with these addresses, never read, unless it is one of them. */
    SavedState **states;        /* n_states used of cap_states, through the host's callbacks */
    size_t n_states, cap_states;
    uintptr_t freed[N_FREED];   /* the last addresses fmi2FreeFMUstate freed (a ring) */
    size_t n_freed;             /* how many were freed in all (next slot: n_freed % N_FREED) */
};

/* ---- What cosimulation.c provides to fmi2Functions.c ------------------------ */

/* The instance behind a component, or NULL if it is none (or freed). */
FmuInstance *cs_instance_of(fmi2Component component);

/* 1 if the instance's state is in mask; else 0, logged with the call's name. */
int cs_allowed(FmuInstance *c, int mask, const char *call);

/* "Real", "Integer" or "Boolean". */
const char *cs_type_name(FmuType type);

/* fmi2Instantiate: log a refusal through the host's logger (no instance yet). */
void cs_refuse_instantiation(const fmi2CallbackFunctions *functions, fmi2String name,
                             const char *format, const char *detail);

/* fmi2Instantiate after its argument checks: check the resource location,
 * allocate and start an instance; NULL (logged) on failure. */
FmuInstance *cs_create_instance(fmi2String name, fmi2String resource_location,
                                const fmi2CallbackFunctions *functions, int logging_on);
void cs_free_instance(FmuInstance *c);

/* The start values of every variable and the model (instantiation, fmi2Reset). */
void cs_set_start_values(FmuInstance *c);

/* fmi2SetDebugLogging with non-NULL category names: select them, or refuse an
 * unknown one. */
fmi2Status cs_set_debug_logging(FmuInstance *c, const char *call, int logging_on,
                                size_t n, const fmi2String categories[]);

/* model_setup and the initial outputs; on failure no core (and the reason logged).
 * Returns 1 on success. */
int cs_build_core(FmuInstance *c, const char *call);

/* Getters: check every value reference and its type, and (in Initialization
 * Mode) build the core if a parameter changed. vr is not NULL. Returns 1 if
 * the values may be read from c->p.v. */
int cs_prepare_get(FmuInstance *c, const char *call, const fmi2ValueReference vr[], size_t nvr,
                   FmuType type);

/* Setters: check and store nvr values (as doubles in x); nothing is stored if one
 * is refused. vr and x are not NULL. */
fmi2Status cs_set_values(FmuInstance *c, const char *call, const fmi2ValueReference vr[],
                         size_t nvr, const double *x, FmuType type);

/* Saved states. cs_state_of returns s if it is one of the instance's live states (handed
 * out by its fmi2GetFMUstate or fmi2DeSerializeFMUstate and not freed since), else NULL,
 * logged with the call's name and why (NULL, already freed, not a state of this
 * instance); s is compared with the live states' addresses, never dereferenced. */
SavedState *cs_state_of(FmuInstance *c, const char *call, fmi2FMUstate s);
/* *FMUstate: NULL (a new live state) or a live state (reused). */
fmi2Status cs_get_state(FmuInstance *c, const char *call, fmi2FMUstate *FMUstate);
fmi2Status cs_set_state(FmuInstance *c, const char *call, fmi2FMUstate FMUstate);
/* The saved-state calls of both FMI versions after their NULL-argument checks, with
 * the same rules and messages (`call`: the FMI function's name). cs_free_state frees a
 * live state and sets *FMUstate to NULL (NULL: nothing to free); cs_state_size gives a
 * live state's serialized size; cs_serialize writes it into out[size] (too small:
 * refused, naming `size_call`, the function that tells the size); cs_deserialize checks
 * size and bytes and copies them into *FMUstate (NULL: a new live state; a live state:
 * reused). */
fmi2Status cs_free_state(FmuInstance *c, const char *call, fmi2FMUstate *FMUstate);
fmi2Status cs_state_size(FmuInstance *c, const char *call, fmi2FMUstate s, size_t *size);
fmi2Status cs_serialize(FmuInstance *c, const char *call, fmi2FMUstate s, fmi2Byte out[],
                        size_t size, const char *size_call);
fmi2Status cs_deserialize(FmuInstance *c, const char *call, const fmi2Byte bytes[],
                          size_t size, fmi2FMUstate *FMUstate);

/* fmi2DoStep after its argument checks (step size, communication point, stop
 * time): the model's step, the outputs, the check that they are finite. */
fmi2Status cs_do_step(FmuInstance *c, double t, double h);

#endif /* FMU_COSIMULATION_H */
