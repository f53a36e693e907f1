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
 * Sensor noise: the generator specified in plant_fmu/noise.py.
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

#define NX 4
/* plant_fmu/simulator.py's, generated into config.h */
#define TIME_TOLERANCE FMU_CONST_TIME_TOLERANCE /* s: event times this close are one */
#define MAX_PIECE FMU_CONST_MAX_PIECE   /* s: longest piece per matrix exponential */
#define MAX_STEP FMU_CONST_MAX_STEP     /* s: longest step accepted */
#define DELAY_CAPACITY 8192         /* changes of u held within one delay L */
#define CACHE_SIZE 16               /* cached transitions (by piece length) */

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
    int head, count;                /* delay line: ring buffer of (time, value) changes */
    double times[DELAY_CAPACITY];   /* s; the first entry is -inf (the flow before t0) */
    double values[DELAY_CAPACITY];  /* kg/s */
    uint64_t s[4];                  /* noise generator (xoshiro256**) */
    /* Cache (recomputed exactly when dropped) */
    int cache_next;
    Transition cache[CACHE_SIZE];
};

size_t model_data_size(void) { return sizeof(ModelData); }

void model_set_start_values(ModelData *m) {
    m->count = 1;
    m->head = 0;
    m->times[0] = -INFINITY;
    m->values[0] = 0.0;
    m->s[0] = 1;                    /* replaced at setup; never all zero */
}

/* ---- Noise: plant_fmu/noise.py is the specification -------------------------- */

static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

static void seed_noise(uint64_t s[4], uint64_t seed) {
    uint64_t x = seed;
    for (int i = 0; i < 4; i++) {
        uint64_t z;
        x += 0x9E3779B97F4A7C15ull;
        z = x;
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        s[i] = z ^ (z >> 31);
    }
}

static uint64_t next_uint64(uint64_t s[4]) {
    const uint64_t result = rotl(s[1] * 5, 7) * 9;
    const uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return result;
}

static double uniform(uint64_t s[4]) {
    return (double)(next_uint64(s) >> 11) * 0x1.0p-53;
}

static void normal_pair(uint64_t s[4], double *n1, double *n2) {
    for (;;) {
        double a = 2.0 * uniform(s) - 1.0;
        double b = 2.0 * uniform(s) - 1.0;
        double q = a * a + b * b;
        if (q > 0.0 && q < 1.0) {
            double f = sqrt(-2.0 * log(q) / q);
            *n1 = a * f;
            *n2 = b * f;
            return;
        }
    }
}

/* ---- Transitions ----------------------------------------------------------------- */

/* The exact ZOH transition over tau [s], from the cache or computed (and cached). */
static const Transition *transition(ModelData *m, double tau, int *failed) {
    la_mat A, G, Phi, Gamma;
    Transition *slot;
    for (int i = 0; i < CACHE_SIZE; i++)
        if (m->cache[i].tau == tau) return &m->cache[i];
    la_zero(&A);
    la_zero(&G);
    for (int i = 0; i < NX; i++) {
        for (int j = 0; j < NX; j++) A.a[i][j] = m->A[i][j];
        G.a[i][0] = m->Bu[i];
        G.a[i][1] = m->Ef[i];
    }
    if (la_zoh(NX, 2, &A, &G, tau, &Phi, &Gamma)) {
        *failed = 1;
        return NULL;
    }
    slot = &m->cache[m->cache_next];
    m->cache_next = (m->cache_next + 1) % CACHE_SIZE;
    slot->tau = tau;
    for (int i = 0; i < NX; i++) {
        for (int j = 0; j < NX; j++) slot->Phi[i][j] = Phi.a[i][j];
        slot->Gu[i] = Gamma.a[i][0];
        slot->Gf[i] = Gamma.a[i][1];
    }
    return slot;
}

/* ---- Delay line (plant_fmu/simulator.py DelayLine) ----------------------------- */

static int at(const ModelData *m, int i) { return (m->head + i) % DELAY_CAPACITY; }

/* u(t - L), right-continuous. */
static double delayed_value(const ModelData *m, double t) {
    double s = t - m->L + TIME_TOLERANCE;
    for (int i = m->count - 1; i >= 0; i--)
        if (m->times[at(m, i)] <= s) return m->values[at(m, i)];
    return m->values[at(m, 0)];
}

/* Hold value from t on; 0, or 1 if the line is full. */
static int hold(ModelData *m, double t, double value) {
    int last = at(m, m->count - 1);
    if (fabs(t - m->times[last]) <= TIME_TOLERANCE) {
        m->values[last] = value;       /* re-set at the same instant: the last write wins */
        if (m->count > 1 && m->values[at(m, m->count - 2)] == value) m->count--;
    } else if (value != m->values[last]) {
        if (m->count == DELAY_CAPACITY) return 1;
        m->times[at(m, m->count)] = t;
        m->values[at(m, m->count)] = value;
        m->count++;
    }
    return 0;
}

static void forget_before(ModelData *m, double t) {
    double horizon = t - m->L - TIME_TOLERANCE;
    while (m->count > 1 && m->times[at(m, 1)] <= horizon) {
        m->head = (m->head + 1) % DELAY_CAPACITY;
        m->count--;
    }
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
    v[VR_u_act] = delayed_value(m, m->t);
}

/* The next event time in (lo, hi) of the delayed flow after index *k, or hi. */
static double next_change(const ModelData *m, int *k, double lo, double hi) {
    while (*k < m->count) {
        double te = m->times[at(m, *k)] + m->L;
        (*k)++;
        if (lo < te && te < hi) return te;
    }
    return hi;
}

FmuStepResult model_do_step(FmuInstance *fmu, ModelData *m, const double *v, double t, double h,
                            char *why, size_t why_size) {
    double u = v[VR_u], f = v[VR_f_d], t_end = t + h, t_start = m->t, x[NX], seg_start;
    double saved_time[2], saved_value[2], lo, hi, te, impulse_event = 0.0;
    int saved_count, saved_head, applied, impulse_here, impulse_pending, k = 0, failed = 0;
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
    /* The hold changes at most the last two entries: kept to undo a refused step. */
    saved_count = m->count;
    saved_head = m->head;
    for (int i = 0; i < 2; i++) {
        int j = m->count - 1 - i >= 0 ? at(m, m->count - 1 - i) : at(m, 0);
        saved_time[i] = m->times[j];
        saved_value[i] = m->values[j];
    }
    if (hold(m, t_start, u)) {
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
    te = next_change(m, &k, lo, hi);
    for (;;) {
        double seg_end, tau;
        /* The next point: the earlier of the next delayed change and the impulse. */
        if (impulse_pending && impulse_event <= te) {
            seg_end = impulse_event;
            impulse_pending = 0;
        } else if (te < hi) {
            seg_end = te;
            te = next_change(m, &k, lo, hi);
        } else {
            seg_end = t_end;
        }
        tau = seg_end - seg_start;
        if (tau > 0.0) {
            int pieces = tau <= MAX_PIECE ? 1 : (int)ceil(tau / MAX_PIECE);
            const Transition *T = transition(m, tau / pieces, &failed);
            double u_seg = delayed_value(m, seg_start);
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
        m->count = saved_count;
        m->head = saved_head;
        for (int i = 0; i < 2 && saved_count - 1 - i >= 0; i++) {
            int j = at(m, saved_count - 1 - i);
            m->times[j] = saved_time[i];
            m->values[j] = saved_value[i];
        }
        snprintf(why, why_size, "the state would become non-finite at t = %.17g s (x = [%g, %g, "
                 "%g, %g]); check the model coefficients", t_end, x[0], x[1], x[2], x[3]);
        return FMU_STEP_DISCARD;
    }
    for (int i = 0; i < NX; i++) m->x[i] = x[i];
    m->impulse_applied = applied;
    m->t = t_end;
    forget_before(m, m->t);
    return FMU_STEP_OK;
}

void model_parameter_changed(ModelData *m, const double *v, unsigned int vr) {
    /* sensor_noise and sigma_* are read from v when the outputs are calculated. */
    (void)m;
    (void)v;
    (void)vr;
}

int model_check_data(ModelData *m, const double *v, int core_ready, char *why, size_t why_size) {
    if (m->count < 1 || m->count > DELAY_CAPACITY || m->head < 0 || m->head >= DELAY_CAPACITY) {
        snprintf(why, why_size, "core.delay_line: %d entries from %d is not within its capacity "
                 "%d", m->count, m->head, DELAY_CAPACITY);
        return 1;
    }
    for (int i = 0; i < m->count; i++) {
        double ti = m->times[at(m, i)], ui = m->values[at(m, i)];
        if (ti != ti || ti == INFINITY || (i > 0 && ti < m->times[at(m, i - 1)])) {
            snprintf(why, why_size, "core.delay_times is not a non-decreasing list of times");
            return 1;
        }
        if (!(fabs(ui) <= 1.0)) {
            snprintf(why, why_size, "core.delay_values: %g kg/s is beyond the bound of u, 1 kg/s",
                     ui);
            return 1;
        }
    }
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
