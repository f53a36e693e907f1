/*
 * model.c of the native PneumaticIsolationTable FMU: the table of Eq. 1 with the
 * delayed, zero-order-held air flow, integrated exactly (the C twin of
 * plant_fmu/simulator.py, table_model/discretization.py and plant_fmu/sensors.py;
 * the FMI side is the layer in fmu_support/native/; every single-value check,
 * m >= 0.001 kg and the seed's range included, is generated into config.h from
 * plant_fmu/variables.py and applied there).
 *
 * A step is split wherever the delayed flow u(t - L) changes or the impulse
 * acts; each piece uses the exact ZOH transition of its length,
 * expm([[A, B, E], [0, 0, 0]] tau), cached by length. The exponential is the
 * balanced one of table_model/native/dense.c (shared with the controller), the
 * same algorithm as table_model/discretization.py, so both builds agree to
 * round-off. dense.c is compiled into this file (its functions static), so the
 * model is one compilation unit beside the layer's.
 * Sensor noise: the generator specified in plant_fmu/noise.py. The noise generator and
 * the delay line (sensor_noise.c, delay_line.c) are shared with the nonlinear plant and
 * compiled into this file like dense.c.
 */
#if defined(__GNUC__)
#define LA_API static __attribute__((unused))
#else
#define LA_API static
#endif

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmu_model.h"

#include "dense.c"
#include "sensor_noise.c"   /* the noise generator (plant_fmu/noise.py) */

#define NX 4
/* plant_fmu/simulator.py's, generated into config.h */
#define TIME_TOLERANCE FMU_CONST_TIME_TOLERANCE /* s: event times this close are one */
#define MAX_PIECE FMU_CONST_MAX_PIECE   /* s: longest piece per matrix exponential */
#define MAX_STEP FMU_CONST_MAX_STEP     /* s: longest step accepted */
#define DELAY_CAPACITY 8192         /* changes of u held within one delay L */
#define CACHE_SIZE 16               /* cached transitions (by piece length) */

#include "delay_line.c"     /* the input's delay L (plant_fmu/simulator.py) */

typedef struct {
    double tau;                     /* s; 0: unused slot */
    double Phi[NX][NX];
    double Gu[NX];
    double Gf[NX];
} Transition;

struct ModelData {
    /* From the parameters (model_setup) */
    double A[NX][NX], Bu[NX], Ef[NX];
    double L, mass, impulse, impulse_time;
    /* Dynamic state */
    double t;                       /* s */
    double x[NX];                   /* m, m/s, Pa, Pa */
    int impulse_applied;
    DelayLine dl;                   /* the input's changes over the last delay L */
    uint64_t s[4];                  /* noise generator (xoshiro256**) */
    /* Cache (recomputed exactly when dropped) */
    int cache_next;
    Transition cache[CACHE_SIZE];
};

size_t model_data_size(void) { return sizeof(ModelData); }

void model_set_start_values(ModelData *m) {
    dl_reset(&m->dl);
    m->s[0] = 1;                    /* replaced at setup; never all zero */
}

/* ---- Transitions ----------------------------------------------------------------- */

/* The exact ZOH transition over tau [s], from the cache or computed (and cached). */
static const Transition *transition(ModelData *m, double tau, int *failed) {
    /* the temporaries of la_zoh for these dimensions only (dense.h) */
    double work[LA_WORK_ZOH(NX, 2)], As[NX * NX], Gs[NX * 2], Phis[NX * NX], Gammas[NX * 2];
    la_view A = {As, NX}, G = {Gs, 2}, Phi = {Phis, NX}, Gamma = {Gammas, 2};
    la_work w;
    Transition *slot;
    for (int i = 0; i < CACHE_SIZE; i++)
        if (m->cache[i].tau == tau) return &m->cache[i];
    la_work_init(&w, work, sizeof work / sizeof *work);
    for (int i = 0; i < NX; i++) {
        for (int j = 0; j < NX; j++) LA_AT(A, i, j) = m->A[i][j];
        LA_AT(G, i, 0) = m->Bu[i];
        LA_AT(G, i, 1) = m->Ef[i];
    }
    if (la_zoh(NX, 2, A, G, tau, Phi, Gamma, &w)) {
        *failed = 1;
        return NULL;
    }
    slot = &m->cache[m->cache_next];
    m->cache_next = (m->cache_next + 1) % CACHE_SIZE;
    slot->tau = tau;
    for (int i = 0; i < NX; i++) {
        for (int j = 0; j < NX; j++) slot->Phi[i][j] = LA_AT(Phi, i, j);
        slot->Gu[i] = LA_AT(Gamma, i, 0);
        slot->Gf[i] = LA_AT(Gamma, i, 1);
    }
    return slot;
}

/* ---- Setup, outputs, step -------------------------------------------------------------- */

static void set_matrices(ModelData *m, const double *v) {
    memset(m->A, 0, sizeof m->A);
    m->A[0][1] = 1.0;
    m->A[1][0] = -v[VR_k_m];
    m->A[1][1] = -v[VR_c_m];
    m->A[1][2] = v[VR_Ae_m];
    m->A[2][1] = -v[VR_k_pz];
    m->A[2][2] = -v[VR_g_a];
    m->A[2][3] = v[VR_g_a];
    m->A[3][2] = v[VR_g_b];
    m->A[3][3] = -v[VR_g_b];
    memset(m->Bu, 0, sizeof m->Bu);
    m->Bu[2] = v[VR_b_u];
    memset(m->Ef, 0, sizeof m->Ef);
    m->Ef[1] = 1.0 / v[VR_m];
    m->L = v[VR_L];
    m->mass = v[VR_m];
    m->impulse = v[VR_impulse];
    m->impulse_time = v[VR_impulse_time];
}

int model_setup(FmuInstance *fmu, ModelData *m, const double *v, double start_time,
                char *why, size_t why_size) {
    (void)fmu;
    (void)why;
    (void)why_size;                  /* every parameter was checked when it was set */
    memset(m, 0, sizeof *m);
    model_set_start_values(m);
    set_matrices(m, v);
    m->t = start_time;
    m->x[0] = v[VR_z0];
    m->x[1] = v[VR_dz0];
    m->x[2] = v[VR_p_a0];
    m->x[3] = v[VR_p_b0];
    m->impulse_applied = m->impulse == 0.0 || m->impulse_time < start_time - TIME_TOLERANCE;
    if (!m->impulse_applied && fabs(m->impulse_time - start_time) <= TIME_TOLERANCE) {
        m->x[1] -= m->impulse / m->mass;
        m->impulse_applied = 1;
    }
    seed_noise(m->s, (uint64_t)v[VR_seed]);
    return 0;
}

void model_calculate_outputs(FmuInstance *fmu, ModelData *m, double *v) {
    static const int vr_true[NX] = {VR_z, VR_dz, VR_p_a, VR_p_b};
    static const int vr_meas[NX] = {VR_z_meas, VR_dz_meas, VR_p_a_meas, VR_p_b_meas};
    static const int vr_sigma[NX] = {VR_sigma_z, VR_sigma_dz, VR_sigma_p_a, VR_sigma_p_b};
    (void)fmu;
    for (int i = 0; i < NX; i++) v[vr_true[i]] = m->x[i];
    if (v[VR_sensor_noise] != 0.0) {
        double n[NX];
        normal_pair(m->s, &n[0], &n[1]);
        normal_pair(m->s, &n[2], &n[3]);
        for (int i = 0; i < NX; i++) v[vr_meas[i]] = m->x[i] + v[vr_sigma[i]] * n[i];
    } else {
        for (int i = 0; i < NX; i++) v[vr_meas[i]] = m->x[i];
    }
    v[VR_u_act] = dl_value(&m->dl, m->L, m->t);
}

FmuStepResult model_do_step(FmuInstance *fmu, ModelData *m, const double *v, double t, double h,
                            char *why, size_t why_size) {
    double u = v[VR_u], f = v[VR_f_d], t_end = t + h, t_start = m->t, x[NX], seg_start;
    DelayLineMark mark;
    double lo, hi, te, impulse_event = 0.0;
    int applied, impulse_here, impulse_pending, k = 0, failed = 0;
    (void)fmu;
    if (!(isfinite(u) && isfinite(f))) {
        snprintf(why, why_size, "inputs must be finite, got u = %g kg/s, f_d = %g N", u, f);
        return FMU_STEP_DISCARD;
    }
    if (!(isfinite(t_end) && t_end > m->t)) {
        snprintf(why, why_size, "t_end = %.17g s must be after the current time %.17g s", t_end,
                 m->t);
        return FMU_STEP_DISCARD;
    }
    if (t_end - m->t > MAX_STEP) {
        snprintf(why, why_size, "a step of %.17g s is longer than the %g s the plant integrates "
                 "exactly in one step; take shorter steps", t_end - m->t, MAX_STEP);
        return FMU_STEP_DISCARD;
    }
    dl_mark(&m->dl, &mark);         /* to undo the hold of a refused step */
    if (dl_hold(&m->dl, t_start, u)) {
        snprintf(why, why_size, "u changed more than %d times within one delay L = %g s (the "
                 "delay line is full); take longer steps or a shorter L", DELAY_CAPACITY, m->L);
        return FMU_STEP_DISCARD;
    }
    impulse_here = !m->impulse_applied && m->impulse_time <= t_end + TIME_TOLERANCE;
    impulse_pending = impulse_here && m->impulse_time < t_end - TIME_TOLERANCE;
    if (impulse_pending) impulse_event = fmax(m->impulse_time, t_start);

    for (int i = 0; i < NX; i++) x[i] = m->x[i];
    applied = m->impulse_applied;
    seg_start = t_start;
    lo = t_start + TIME_TOLERANCE;
    hi = t_end - TIME_TOLERANCE;
    te = dl_next_change(&m->dl, m->L, &k, lo, hi);
    for (;;) {
        double seg_end, tau;
        /* The next point: the earlier of the next delayed change and the impulse. */
        if (impulse_pending && impulse_event <= te) {
            seg_end = impulse_event;
            impulse_pending = 0;
        } else if (te < hi) {
            seg_end = te;
            te = dl_next_change(&m->dl, m->L, &k, lo, hi);
        } else {
            seg_end = t_end;
        }
        tau = seg_end - seg_start;
        if (tau > 0.0) {
            int pieces = tau <= MAX_PIECE ? 1 : (int)ceil(tau / MAX_PIECE);
            const Transition *T = transition(m, tau / pieces, &failed);
            double u_seg = dl_value(&m->dl, m->L, seg_start);
            if (failed) break;
            for (int p = 0; p < pieces; p++) {
                double y[NX];
                for (int i = 0; i < NX; i++) {
                    double sum = 0.0;
                    for (int j = 0; j < NX; j++) sum += T->Phi[i][j] * x[j];
                    y[i] = sum;
                }
                if (u_seg != 0.0)
                    for (int i = 0; i < NX; i++) y[i] = y[i] + T->Gu[i] * u_seg;
                if (f != 0.0)
                    for (int i = 0; i < NX; i++) y[i] = y[i] + T->Gf[i] * f;
                memcpy(x, y, sizeof x);
            }
        }
        seg_start = seg_end;
        if (impulse_here && !applied && seg_end >= m->impulse_time - TIME_TOLERANCE) {
            x[1] -= m->impulse / m->mass;
            applied = 1;
        }
        if (seg_end == t_end) break;
    }
    if (failed || !isfinite(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3])) {
        /* Only extreme coefficients get here: undo the hold, keep the last good state. */
        dl_undo(&m->dl, &mark);
        snprintf(why, why_size, "the state would become non-finite at t = %.17g s (x = [%g, %g, "
                 "%g, %g]); check the model coefficients", t_end, x[0], x[1], x[2], x[3]);
        return FMU_STEP_DISCARD;
    }
    for (int i = 0; i < NX; i++) m->x[i] = x[i];
    m->impulse_applied = applied;
    m->t = t_end;
    dl_forget_before(&m->dl, m->L, m->t);
    return FMU_STEP_OK;
}

void model_parameter_changed(ModelData *m, const double *v, unsigned int vr) {
    /* sensor_noise and sigma_* are read from v when the outputs are calculated. */
    (void)m;
    (void)v;
    (void)vr;
}

int model_check_data(FmuInstance *fmu, ModelData *m, const double *v, int core_ready, char *why,
                     size_t why_size) {
    (void)fmu;
    if (dl_check(&m->dl, why, why_size)) return 1;
    if (!isfinite(m->t)) {
        snprintf(why, why_size, "core.t = %g s is not finite", m->t);
        return 1;
    }
    for (int i = 0; i < NX; i++)
        if (!isfinite(m->x[i])) {
            snprintf(why, why_size, "core.x[%d] = %g is not finite", i, m->x[i]);
            return 1;
        }
    if ((m->impulse_applied & ~1) != 0) {
        snprintf(why, why_size, "core.impulse_applied = %d is not a boolean", m->impulse_applied);
        return 1;
    }
    if (!(m->s[0] | m->s[1] | m->s[2] | m->s[3])) {
        snprintf(why, why_size, "core.rng: the noise state is all zero");
        return 1;
    }
    /* The parameters' copies and the cache follow from v: recomputed, not trusted. */
    if (core_ready) set_matrices(m, v);
    memset(m->cache, 0, sizeof m->cache);
    m->cache_next = 0;
    return 0;
}
