/*
 * model.c of the native PneumaticIsolationTable FMU: the table of Eq. 1 with the
 * delayed, zero-order-held air flow, integrated exactly (the C twin of
 * plant_fmu/simulator.py, plant_fmu/discretization.py and plant_fmu/sensors.py;
 * the FMI side is fmu_support/native/fmi2Functions.c).
 *
 * A step is split wherever the delayed flow u(t - L) changes or the impulse
 * acts; each piece uses the exact ZOH transition of its length,
 * expm([[A, B, E], [0, 0, 0]] tau), cached by length. The matrix exponential
 * is the scaling-and-squaring Pade algorithm of Al-Mohy and Higham (2009), the
 * one scipy.linalg.expm implements, so both builds take the same path.
 * Sensor noise: the generator specified in plant_fmu/noise.py.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmu_model.h"

#define NX 4
#define NM 6                        /* the augmented ZOH matrix: x, u, f */
#define TIME_TOLERANCE 1e-9         /* s: event times this close are one */
#define MAX_PIECE 10.0              /* s: longest piece per matrix exponential */
#define MAX_STEP (1000 * MAX_PIECE) /* s: longest step accepted */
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

const char *model_check_value(unsigned int vr, double value) {
    if (vr == VR_m && !(value >= 1e-3))
        return "must be >= 0.001 kg";   /* a lighter table turns the impulse into > 100 m/s */
    if (vr == VR_seed && !(value >= 0 && value <= 2147483647.0))
        return "must be in 0 ... 2147483647";
    return NULL;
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

/* ---- Matrix exponential (Al-Mohy and Higham 2009, as scipy.linalg.expm) ------- */

typedef double Mat[NM][NM];

static void mat_mul(Mat r, Mat a, Mat b) {
    Mat t;
    for (int i = 0; i < NM; i++)
        for (int j = 0; j < NM; j++) {
            double sum = 0.0;
            for (int k = 0; k < NM; k++) sum += a[i][k] * b[k][j];
            t[i][j] = sum;
        }
    memcpy(r, t, sizeof t);
}

static double norm1(Mat a) {
    double best = 0.0;
    for (int j = 0; j < NM; j++) {
        double sum = 0.0;
        for (int i = 0; i < NM; i++) sum += fabs(a[i][j]);
        if (sum > best) best = sum;
    }
    return best;
}

/* ell(A, m) of Al-Mohy and Higham: extra squarings that keep the Pade error at
 * unit round-off, from the 1-norm of |A|^(2m+1). */
static int ell(Mat a, int m, double scale) {
    double row[NM], next[NM], anorm = 0.0, abs_norm = 0.0, alpha, c;
    int p = 2 * m + 1;
    /* 1 / |c_{2m+1}| = (2m)! (2m + 1)! / (m!)^2 (Al-Mohy and Higham 2009, Eq. 2.6) */
    c = m == 3 ? 100800. : m == 5 ? 10059033600. : m == 7 ? 4487938430976000.
        : m == 9 ? 5914384781877411840000. : 113250775606021113483283660800000000.;
    /* 1^T |A|^p by p row-vector products: its largest entry is ||A|^p||_1 */
    for (int j = 0; j < NM; j++) row[j] = 1.0;
    for (int step = 0; step < p; step++) {
        for (int j = 0; j < NM; j++) {
            double sum = 0.0;
            for (int i = 0; i < NM; i++) sum += row[i] * fabs(a[i][j] * scale);
            next[j] = sum;
        }
        memcpy(row, next, sizeof row);
    }
    for (int j = 0; j < NM; j++) if (row[j] > abs_norm) abs_norm = row[j];
    for (int j = 0; j < NM; j++) {
        double sum = 0.0;
        for (int i = 0; i < NM; i++) sum += fabs(a[i][j] * scale);
        if (sum > anorm) anorm = sum;
    }
    if (abs_norm == 0.0 || anorm == 0.0) return 0;
    alpha = abs_norm / (anorm * c);
    {
        double value = ceil(log2(alpha / 0x1.0p-53) / (2.0 * m));
        return value > 0 ? (int)value : 0;
    }
}

/* Solve (V - U) X = (V + U) by Gaussian elimination with partial pivoting. */
static int solve(Mat P, Mat Q, Mat X) {
    for (int k = 0; k < NM; k++) {
        int piv = k;
        for (int i = k + 1; i < NM; i++)
            if (fabs(P[i][k]) > fabs(P[piv][k])) piv = i;
        if (P[piv][k] == 0.0) return 1;
        if (piv != k) {
            for (int j = 0; j < NM; j++) {
                double t = P[k][j]; P[k][j] = P[piv][j]; P[piv][j] = t;
                t = Q[k][j]; Q[k][j] = Q[piv][j]; Q[piv][j] = t;
            }
        }
        for (int i = k + 1; i < NM; i++) {
            double f = P[i][k] / P[k][k];
            P[i][k] = 0.0;
            for (int j = k + 1; j < NM; j++) P[i][j] -= f * P[k][j];
            for (int j = 0; j < NM; j++) Q[i][j] -= f * Q[k][j];
        }
    }
    for (int j = 0; j < NM; j++)
        for (int i = NM - 1; i >= 0; i--) {
            double sum = Q[i][j];
            for (int k = i + 1; k < NM; k++) sum -= P[i][k] * X[k][j];
            X[i][j] = sum / P[i][i];
        }
    return 0;
}

static int expm(Mat a, Mat out) {
    static const double theta[5] = {1.495585217958292e-2, 2.539398330063230e-1,
                                    9.504178996162932e-1, 2.097847961257068e0,
                                    5.371920351148152e0};
    static const double b3[4] = {120., 60., 12., 1.};
    static const double b5[6] = {30240., 15120., 3360., 420., 30., 1.};
    static const double b7[8] = {17297280., 8648640., 1995840., 277200., 25200., 1512., 56., 1.};
    static const double b9[10] = {17643225600., 8821612800., 2075673600., 302702400.,
                                  30270240., 2162160., 110880., 3960., 90., 1.};
    static const double b13[14] = {64764752532480000., 32382376266240000., 7771770303897600.,
                                   1187353796428800., 129060195264000., 10559470521600.,
                                   670442572800., 33522128640., 1323241920., 40840800.,
                                   960960., 16380., 182., 1.};
    Mat A2, A4, A6, A8, U, V, W, P, Q;
    double d4, d6, d8, d10, eta1, eta3, eta4, eta5;
    int m = 13, s = 0;

    mat_mul(A2, a, a);
    mat_mul(A4, A2, A2);
    mat_mul(A6, A4, A2);
    d4 = pow(norm1(A4), 0.25);
    d6 = pow(norm1(A6), 1.0 / 6.0);
    eta1 = fmax(d4, d6);
    if (eta1 <= theta[0] && ell(a, 3, 1.0) == 0) m = 3;
    else if (eta1 <= theta[1] && ell(a, 5, 1.0) == 0) m = 5;
    else {
        mat_mul(A8, A4, A4);
        d8 = pow(norm1(A8), 0.125);
        eta3 = fmax(d6, d8);
        if (eta3 <= theta[2] && ell(a, 7, 1.0) == 0) m = 7;
        else if (eta3 <= theta[3] && ell(a, 9, 1.0) == 0) m = 9;
        else {
            Mat A10;
            double sc;
            mat_mul(A10, A4, A6);
            d10 = pow(norm1(A10), 0.1);
            eta4 = fmax(d8, d10);
            eta5 = fmin(eta3, eta4);
            if (eta5 > 0) {
                double r = ceil(log2(eta5 / theta[4]));
                s = r > 0 ? (int)r : 0;
            }
            s += ell(a, 13, ldexp(1.0, -s));
            if (s > 1000) return 1;
            sc = ldexp(1.0, -s);
            for (int i = 0; i < NM; i++)
                for (int j = 0; j < NM; j++) {
                    a[i][j] *= sc;           /* exact: powers of two */
                    A2[i][j] *= sc * sc;
                    A4[i][j] *= (sc * sc) * (sc * sc);
                    A6[i][j] *= (sc * sc) * (sc * sc) * (sc * sc);
                }
        }
    }
    if (m == 3 || m == 5 || m == 7 || m == 9) {
        const double *b = m == 3 ? b3 : m == 5 ? b5 : m == 7 ? b7 : b9;
        Mat *pw[5];
        pw[0] = NULL; pw[1] = &A2; pw[2] = &A4; pw[3] = &A6; pw[4] = &A8;
        for (int i = 0; i < NM; i++)
            for (int j = 0; j < NM; j++) {
                double u = i == j ? b[1] : 0.0, v = i == j ? b[0] : 0.0;
                for (int k = 1; k <= (m - 1) / 2; k++) {
                    u += b[2 * k + 1] * (*pw[k])[i][j];
                    v += b[2 * k] * (*pw[k])[i][j];
                }
                W[i][j] = u;
                V[i][j] = v;
            }
        mat_mul(U, a, W);
    } else {
        Mat T;
        for (int i = 0; i < NM; i++)
            for (int j = 0; j < NM; j++)
                T[i][j] = b13[13] * A6[i][j] + b13[11] * A4[i][j] + b13[9] * A2[i][j];
        mat_mul(T, A6, T);
        for (int i = 0; i < NM; i++)
            for (int j = 0; j < NM; j++)
                W[i][j] = T[i][j] + b13[7] * A6[i][j] + b13[5] * A4[i][j] + b13[3] * A2[i][j]
                          + (i == j ? b13[1] : 0.0);
        mat_mul(U, a, W);
        for (int i = 0; i < NM; i++)
            for (int j = 0; j < NM; j++)
                T[i][j] = b13[12] * A6[i][j] + b13[10] * A4[i][j] + b13[8] * A2[i][j];
        mat_mul(T, A6, T);
        for (int i = 0; i < NM; i++)
            for (int j = 0; j < NM; j++)
                V[i][j] = T[i][j] + b13[6] * A6[i][j] + b13[4] * A4[i][j] + b13[2] * A2[i][j]
                          + (i == j ? b13[0] : 0.0);
    }
    for (int i = 0; i < NM; i++)
        for (int j = 0; j < NM; j++) {
            P[i][j] = V[i][j] - U[i][j];
            Q[i][j] = V[i][j] + U[i][j];
        }
    if (solve(P, Q, out)) return 1;
    for (int k = 0; k < s; k++) mat_mul(out, out, out);
    return 0;
}

/* The exact ZOH transition over tau [s], from the cache or computed (and cached). */
static const Transition *transition(ModelData *m, double tau, int *failed) {
    Mat M, E;
    Transition *slot;
    for (int i = 0; i < CACHE_SIZE; i++)
        if (m->cache[i].tau == tau) return &m->cache[i];
    memset(M, 0, sizeof M);
    for (int i = 0; i < NX; i++) {
        for (int j = 0; j < NX; j++) M[i][j] = m->A[i][j] * tau;
        M[i][4] = m->Bu[i] * tau;
        M[i][5] = m->Ef[i] * tau;
    }
    if (expm(M, E)) {
        *failed = 1;
        return NULL;
    }
    slot = &m->cache[m->cache_next];
    m->cache_next = (m->cache_next + 1) % CACHE_SIZE;
    slot->tau = tau;
    for (int i = 0; i < NX; i++) {
        for (int j = 0; j < NX; j++) slot->Phi[i][j] = E[i][j];
        slot->Gu[i] = E[i][4];
        slot->Gf[i] = E[i][5];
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
