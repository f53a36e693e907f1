/*
 * model.c of a bare native FMU with the plant's interface (PneumaticIsolationTable's
 * variable table: input u, the nine outputs, every parameter) that computes nothing:
 * its outputs stay 0. scripts/bench_cosim.py builds it with the native FMI layer
 * (fmu_support/native/: fmi2Functions.c, cosimulation.c, fmu_util.c) and drives it through the same master as the
 * native plant: what it costs per tick is the floor of the layer, ctypes and the master.
 */
#include <stddef.h>

#include "fmu_model.h"

struct ModelData {
    int unused;                 /* C99 needs a member */
};

size_t model_data_size(void) { return sizeof(ModelData); }

void model_set_start_values(ModelData *m) { (void)m; }

int model_setup(FmuInstance *fmu, ModelData *m, const double *v, double start_time,
                char *why, size_t why_size) {
    (void)fmu; (void)m; (void)v; (void)start_time; (void)why; (void)why_size;
    return 0;
}

void model_calculate_outputs(FmuInstance *fmu, ModelData *m, double *v) {
    (void)fmu; (void)m; (void)v;
}

FmuStepResult model_do_step(FmuInstance *fmu, ModelData *m, const double *v, double t, double h,
                            char *why, size_t why_size) {
    (void)fmu; (void)m; (void)v; (void)t; (void)h; (void)why; (void)why_size;
    return FMU_STEP_OK;
}

void model_parameter_changed(ModelData *m, const double *v, unsigned int vr) {
    (void)m; (void)v; (void)vr;
}

int model_check_data(FmuInstance *fmu, ModelData *m, const double *v, int core_ready, char *why,
                     size_t why_size) {
    (void)fmu;
    (void)m; (void)v; (void)core_ready; (void)why; (void)why_size;
    return 0;
}
