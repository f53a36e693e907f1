/*
 * mpc_embedded.c: mpc_embedded.h over the FMI-free layer (fmu_embedded.h) and the
 * controller FMU's model.c, compiled with the controller's config.h. A decision is
 * what a master's T_y does to the FMU: the four inputs set, then the FMU's steps
 * over one period (one step of T_y, or T_y / T_step steps of T_step when T_step is
 * set: the first decides), then U[1..N] read.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "design.h"
#include "fmu_embedded.h"
#include "fmu_model.h"
#include "mpc_embedded.h"

#ifndef FMU_OPTION_N_BUILT
#error "config.h must define FMU_OPTION_N_BUILT (controller_fmu/build_options.py)"
#endif

/* The measurements in the order of y, by the FMU's value references. */
static const int MEASUREMENT_VR[MPC_MEASUREMENTS] = {VR_z_meas, VR_dz_meas, VR_p_a_meas,
                                                     VR_p_b_meas};

/* struct MpcController is never defined: a controller is the layer's instance. */

static FmuEmbedded *layer(MpcController *c) { return (FmuEmbedded *)(void *)c; }
static const FmuEmbedded *layer_c(const MpcController *c) {
    return (const FmuEmbedded *)(const void *)c;
}

size_t mpc_size(void) { return fmu_embedded_size(); }

size_t mpc_alignment(void) { return fmu_embedded_alignment(); }

size_t mpc_state_offset(void) { return fmu_embedded_state_offset(); }

MpcController *mpc_place(void *block, size_t size) {
    return (MpcController *)(void *)fmu_embedded_place(block, size);
}

size_t mpc_workspace_size(const MpcController *c) {
    const FmuEmbedded *e = layer_c(c);
    double T_u = fmu_embedded_get(e, VR_T_u), T_y = fmu_embedded_get(e, VR_T_y);
    long long d_plant = 0, d_extra = 0, n = 0;
    /* the counts of model.c's setup; the joint rules refuse other values there */
    if (!fmu_whole_multiple(fmu_embedded_get(e, VR_L), T_u, &d_plant)
        || !fmu_whole_multiple(fmu_embedded_get(e, VR_extra_delay), T_u, &d_extra)
        || !fmu_whole_multiple(T_y, T_u, &n) || d_plant + d_extra > CTL_DMAX || n > CTL_NMAX)
        return 0;
    return ctl_model_workspace((int)(d_plant + d_extra), (int)n);
}

MpcController *mpc_create(const MpcAllocator *a) {
    void *block;
    FmuEmbeddedAllocator layer_allocator;
    FmuEmbedded *e;
    if (!a || !a->allocate) return NULL;
    block = a->allocate(a->context, mpc_size());
    e = block ? fmu_embedded_place(block, mpc_size()) : NULL;
    if (!e) return NULL;
    layer_allocator.allocate = a->allocate;
    layer_allocator.release = a->release;
    layer_allocator.context = a->context;
    fmu_embedded_use_allocator(e, &layer_allocator);
    return (MpcController *)(void *)e;
}

void mpc_destroy(MpcController *c, const MpcAllocator *a) {
    if (c && a && a->release) a->release(a->context, c);
}

int mpc_commands(void) { return FMU_OPTION_N_BUILT; }

MpcStatus mpc_set(MpcController *c, const char *name, double value) {
    return (MpcStatus)fmu_embedded_set_named(layer(c), name, value);
}

MpcStatus mpc_initialize(MpcController *c) {
    return (MpcStatus)fmu_embedded_initialize(layer(c));
}

MpcStatus mpc_decide(MpcController *c, const double y[MPC_MEASUREMENTS], double *U) {
    FmuEmbedded *e = layer(c);
    double T_y = fmu_embedded_get(e, VR_T_y), T_step = fmu_embedded_get(e, VR_T_step);
    double h = T_step != 0.0 ? T_step : T_y;
    long long steps = 1;
    FmuEmbeddedStatus status = FMU_EMBEDDED_OK;
    if (!fmu_embedded_ready(e))         /* refused before any input is touched */
        return (MpcStatus)fmu_embedded_step(e, h);
    for (int i = 0; i < MPC_MEASUREMENTS; i++) {
        FmuEmbeddedStatus s = fmu_embedded_set(e, MEASUREMENT_VR[i], y[i]);
        if (s != FMU_EMBEDDED_OK) return (MpcStatus)s;
    }
    /* the setup's joint rules made T_y a whole multiple of T_step */
    if (T_step != 0.0) fmu_whole_multiple(T_y, T_step, &steps);
    for (long long k = 0; k < steps; k++) {
        FmuEmbeddedStatus s = fmu_embedded_step(e, h);
        if (s == FMU_EMBEDDED_REFUSED) return MPC_REFUSED;
        if (k == 0) status = s;         /* the decision's note; later steps are silent */
    }
    for (int j = 0; j < FMU_OPTION_N_BUILT; j++) U[j] = fmu_embedded_get(e, VR_U_1_ + j);
    return (MpcStatus)status;
}

double mpc_get(const MpcController *c, const char *name) {
    return fmu_embedded_get(layer_c(c), fmu_embedded_find(name));
}

const char *mpc_message(const MpcController *c) { return fmu_embedded_message(layer_c(c)); }
