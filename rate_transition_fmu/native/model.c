/*
 * model.c of the native RateTransition FMU (the C twin of rate_transition_fmu/slave.py):
 * latch U[1..n] at the start of each controller period T_y and output, after each
 * of its own steps, the element for that step as u. The step size is fixed by
 * the first step and must divide T_y.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmu_model.h"

#define N_IN FMU_OPTION_N_INPUTS

struct ModelData {
    double latched[N_IN];       /* kg/s */
    long long steps;            /* own steps since the start */
    int has_step_size;
    double step_size;           /* s, fixed by the first step */
};

size_t model_data_size(void) { return sizeof(ModelData); }

void model_set_start_values(ModelData *m) { (void)m; }

int model_setup(FmuInstance *fmu, ModelData *m, const double *v, double start_time,
                char *why, size_t why_size) {
    (void)fmu; (void)v; (void)start_time; (void)why; (void)why_size;
    memset(m, 0, sizeof *m);
    return 0;
}

void model_calculate_outputs(FmuInstance *fmu, ModelData *m, double *v) {
    (void)fmu;
    if (m->steps == 0) {
        v[VR_u] = 0.0;
    } else {
        long long per = llround(v[VR_T_y] / m->step_size);
        long long phase = (m->steps - 1) % per;
        v[VR_u] = m->latched[phase * N_IN / per];
    }
}

/* 1 if h divides T_y: T_y = k h for a whole k >= 1 (table_model.timegrid.whole_multiple,
 * as the Python slave decides it). */
static int divides(double T_y, double h) {
    long long k;
    return fmu_whole_multiple(T_y, h, &k) && k >= 1;
}

FmuStepResult model_do_step(FmuInstance *fmu, ModelData *m, const double *v, double t, double h,
                            char *why, size_t why_size) {
    double T_y = v[VR_T_y];
    long long per;
    char hs[32], ks[32];          /* the numbers as the Python build writes them (repr) */
    (void)fmu;
    (void)t;
    if (!m->has_step_size) {
        if (!divides(T_y, h)) {
            fmu_repr(h, hs, sizeof hs);
            fmu_repr(T_y, ks, sizeof ks);
            snprintf(why, why_size, "communicationStepSize = %s s must divide T_y = %s s", hs,
                     ks);
            return FMU_STEP_DISCARD;
        }
        m->step_size = h;
        m->has_step_size = 1;
    } else if (fabs(h - m->step_size) > fmu_time_tolerance(m->step_size)) {
        fmu_repr(h, hs, sizeof hs);
        fmu_repr(m->step_size, ks, sizeof ks);
        snprintf(why, why_size, "communicationStepSize = %s s must stay %s s (the first step's "
                 "size)", hs, ks);
        return FMU_STEP_DISCARD;
    }
    per = llround(T_y / m->step_size);
    if (m->steps % per == 0)                /* a new controller period: a new decision */
        for (int j = 0; j < N_IN; j++) m->latched[j] = v[VR_U_1_ + j];
    m->steps++;
    return FMU_STEP_OK;
}

void model_parameter_changed(ModelData *m, const double *v, unsigned int vr) {
    (void)m; (void)v; (void)vr;     /* no tunable parameter */
}

int model_check_data(FmuInstance *fmu, ModelData *m, const double *v, int core_ready, char *why,
                     size_t why_size) {
    (void)fmu;
    (void)core_ready;
    for (int j = 0; j < N_IN; j++)
        if (!(fabs(m->latched[j]) <= 1.0)) {
            snprintf(why, why_size, "core.latched: %g kg/s is beyond the bound of U, 1 kg/s",
                     m->latched[j]);
            return 1;
        }
    if (m->steps < 0 || (m->has_step_size & ~1)) {
        snprintf(why, why_size, "core.steps = %lld is not an integer >= 0", m->steps);
        return 1;
    }
    if (m->has_step_size && !(isfinite(m->step_size) && divides(v[VR_T_y], m->step_size))) {
        snprintf(why, why_size, "core.step_size = %g s does not divide T_y = %g s", m->step_size,
                 v[VR_T_y]);
        return 1;
    }
    if (!m->has_step_size && m->steps != 0) {
        snprintf(why, why_size, "core.steps = %lld without a step size", m->steps);
        return 1;
    }
    return 0;
}
