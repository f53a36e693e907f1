/*
 * fmu_embedded.h: one native model (a model.c of fmu_model.h) without FMI, for a
 * program that links the model in: firmware on a microcontroller, a test host. The
 * same model.c, the same generated config.h and the same value check
 * (fmu_check_value) as the FMU; fmu_embedded.c is the layer's FMI-free twin of
 * cosimulation.c, compiled with the model's config.h in place of fmi2Functions.c and
 * cosimulation.c (the units are fmu_embedded.c, fmu_util.c and the model's model.c).
 *
 * All memory is one block of fmu_embedded_size() bytes that the caller provides (a
 * static buffer, or one allocation at start-up), and a workspace for the model's
 * initialization (the block's bytes beyond those, or the caller's allocator for the
 * duration of fmu_embedded_initialize): nothing is allocated afterwards, and nothing is
 * global. The calls mirror the FMU's: values set (each checked as fmi2Set*
 * checks it, refused values change nothing), one initialization (model_setup), then
 * steps (model_do_step) and values read. A refused call leaves everything as it was
 * and says why in fmu_embedded_message(); a message the model logs in a step (a
 * measurement out of range) is kept there with FMU_EMBEDDED_WARNING.
 *
 * C99, libm only. Not reentrant per instance; any number of instances.
 */
#ifndef FMU_EMBEDDED_H
#define FMU_EMBEDDED_H

#include <stddef.h>

typedef enum {
    FMU_EMBEDDED_OK = 0,
    FMU_EMBEDDED_WARNING = 1,   /* done; the message says what the model noted */
    FMU_EMBEDDED_REFUSED = 2,   /* nothing changed; the message says why */
} FmuEmbeddedStatus;

typedef struct FmuEmbedded FmuEmbedded;

/* Bytes of an instance, the model's data included (a compile-time constant of the build). */
size_t fmu_embedded_size(void);

/* Alignment the block must have (that of double and long long). */
size_t fmu_embedded_alignment(void);

/* Where the instance's state begins in its block: the bytes before are what the last
 * call said (its message); those from here on are what a refused call leaves as they
 * were (for a test that checks it byte for byte). */
size_t fmu_embedded_state_offset(void);

/* An instance in the caller's block (at least fmu_embedded_size() bytes, aligned to
 * fmu_embedded_alignment()), with the start values of every variable; NULL if the
 * block is too small or misaligned. The block is the whole instance: there is
 * nothing to free. */
FmuEmbedded *fmu_embedded_place(void *block, size_t size);

/* Where the model's workspace at initialization (fmu_workspace in fmu_model.h: the
 * controller's design) comes from: the bytes of the block beyond fmu_embedded_size(),
 * if enough; else allocate(context, bytes), given back through release before
 * fmu_embedded_initialize returns (set it with fmu_embedded_use_allocator). */
typedef struct {
    void *(*allocate)(void *context, size_t size);
    void (*release)(void *context, void *block);
    void *context;
} FmuEmbeddedAllocator;
void fmu_embedded_use_allocator(FmuEmbedded *e, const FmuEmbeddedAllocator *allocator);

/* fmu_embedded_set by the variable's name (refused for a name the model does not have). */
FmuEmbeddedStatus fmu_embedded_set_named(FmuEmbedded *e, const char *name, double x);

/* The value reference of a variable by its name in modelDescription.xml, or -1. */
int fmu_embedded_find(const char *name);

/* The number of variables, and a variable's name (NULL for an unknown reference). */
int fmu_embedded_count(void);
const char *fmu_embedded_name(int vr);

/* Set a parameter (before initialization) or an input (any time), checked as fmi2Set*
 * checks it (fmu_check_value: the same words). */
FmuEmbeddedStatus fmu_embedded_set(FmuEmbedded *e, int vr, double x);

/* The model's setup from the parameters set (the joint rules, the design) and its
 * outputs at the start time 0. A refusal leaves the instance uninitialized, its
 * values as they were: set other values and initialize again. */
FmuEmbeddedStatus fmu_embedded_initialize(FmuEmbedded *e);

/* One step of h [s] from the instance's time (k h after k steps of h), then the
 * outputs. Refused before initialization, or when the model refuses it (its
 * message; the model's data unchanged), or when an output is not finite after it
 * (then the instance refuses every further step, as an FMU in its error state). */
FmuEmbeddedStatus fmu_embedded_step(FmuEmbedded *e, double h);

/* The value of any variable (NaN for an unknown reference). */
double fmu_embedded_get(const FmuEmbedded *e, int vr);

/* Whether fmu_embedded_initialize has succeeded (and no step has failed since). */
int fmu_embedded_ready(const FmuEmbedded *e);

/* The text of the last call's refusal or warning ("" after a call that said nothing). */
const char *fmu_embedded_message(const FmuEmbedded *e);

#endif /* FMU_EMBEDDED_H */
