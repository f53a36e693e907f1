/*
 * model.c of the native PneumaticIsolationTableNonlinear FMU: the physical table of
 * docs/nonlinear_model.md (air spring, buffer tank, ISO 6358 valves with a time
 * constant, command delay), integrated by the adaptive exponential Rosenbrock method
 * exprb32. The C twin of plant_fmu/nonlinear/plant.py (_Orifice, _Physics, the simulator's
 * advance), plant_fmu/nonlinear/exponential.py (integrate, exprb32_step, phi_times) and
 * plant_fmu/sensors.py, operation for operation in the same order, so that both builds
 * differ by round-off only (the matrix exponential is dense.c's twin of
 * scipy.linalg.expm; tests/test_native_nonlinear.py states the tolerance). The FMI side
 * is the layer in fmu_support/native/; every single-value check is generated into
 * config.h from plant_fmu/variables.py and applied there, and so are the joint rules
 * (FMU_RULE_TABLE, applied by model_setup through fmu_check_rules) and the constants
 * shared with the Python core (NATIVE_CONSTANTS of plant_fmu/nonlinear/slave.py).
 *
 * The state integrated is the deviation y = X - X_eq of X = [z, dz, M_a, M_b, v_sup,
 * v_exh] from the equilibrium (the tolerances then act on the small changes, and the
 * polytrope is evaluated with log1p/expm1), with the integrator's proposed next step h:
 * a saved state repeats the run bit for bit.
 *
 * The delay line and the noise generator are the linear plant's, shared:
 * plant_fmu/native/delay_line.c and sensor_noise.c (specified by plant_fmu/simulator.py
 * DelayLine and plant_fmu/noise.py), compiled into this file like dense.c.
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

#define NY 6                        /* z, dz, M_a, M_b, v_sup, v_exh (deviations) */
#define TIME_TOLERANCE FMU_CONST_TIME_TOLERANCE /* s: event times this close are one */
#define MAX_STEP FMU_CONST_MAX_STEP     /* s: longest communication step accepted */
#define MAX_TRIES FMU_CONST_MAX_TRIES   /* integrator trials per piece before a refusal */
#define RHO_ANR FMU_CONST_RHO_ANR       /* kg/m^3: ISO 6358 reference density */
#define T_ANR FMU_CONST_T_ANR           /* K: ISO 6358 reference temperature */
#define DELAY_CAPACITY 8192         /* changes of u held within one delay */
#define WHAT_SIZE 512               /* a reason inside a refusal */

#include "delay_line.c"     /* the input's delay L (plant_fmu/simulator.py) */

/* One ISO 6358 orifice (plant_fmu/nonlinear/plant.py _Orifice). */
typedef struct {
    double k;                       /* kg/(s Pa): choked flow per upstream Pa */
    double K;                       /* kg/(s Pa): laminar conductance */
    double b, r_lam;                /* critical and laminar pressure ratios */
} Orifice;

/* The physical parameters and what follows from them (plant.py _Physics). */
typedef struct {
    double m, k, c, A_e, V_a0, V_b, n_poly, P_atm, P_s, G_plus, G_minus, tau_v;
    double P0, M_a0, M_b0;          /* Pa, kg, kg: the equilibrium */
    Orifice supply, exhaust, link;
} Physics;

struct ModelData {
    /* From the parameters (model_setup; recomputed by model_check_data) */
    Physics ph;
    double L;                       /* s: the command's delay before the valves */
    double impulse, impulse_time;   /* N s, s */
    double rtol, atol[NY];
    /* Dynamic state */
    double t;                       /* s */
    double y[NY];                   /* deviation from the equilibrium */
    double h;                       /* s: the integrator's proposed next step */
    int impulse_applied;
    DelayLine dl;                   /* the input's changes over the last delay L */
    uint64_t s[4];                  /* noise generator (xoshiro256**) */
};

size_t model_data_size(void) { return sizeof(ModelData); }

void model_set_start_values(ModelData *m) {
    dl_reset(&m->dl);
    m->h = MAX_STEP;
    m->s[0] = 1;                    /* replaced at setup; never all zero */
}

/* Python's repr() of a list of floats: "[0.0, 1e-05, ...]". */
static void repr_list(const double *x, int n, char *buf, size_t size) {
    size_t used = 0;
    buf[0] = '\0';
    for (int i = 0; i < n && used + 1 < size; i++) {
        char one[32];
        fmu_repr(x[i], one, sizeof one);
        used += (size_t)snprintf(buf + used, size - used, "%s%s", i ? ", " : "[", one);
    }
    if (used + 1 < size) snprintf(buf + used, size - used, "]");
}

/* ---- Physics (plant_fmu/nonlinear/plant.py) ------------------------------------- */

/* ISO 6358 flow function of the pressure ratio (1 when choked). */
static double phi_iso(double r, double b) {
    double s = fmin(fmax((r - b) / (1.0 - b), 0.0), 1.0);
    return sqrt(1.0 - s * s);
}

static Orifice orifice(double C, double b, double r_lam, double T) {
    Orifice o;
    o.k = C * RHO_ANR * sqrt(T_ANR / T);
    o.K = C * RHO_ANR * sqrt(T_ANR / T) * phi_iso(r_lam, b) / (1.0 - r_lam);
    o.b = b;
    o.r_lam = r_lam;
    return o;
}

/* Mass flow from side 1 to 2 [kg/s] and its slopes dq/dp1, dq/dp2. */
static double flow(const Orifice *o, double p1, double p2, double *d1, double *d2) {
    double r, one_b, s, ph, dph_dr;
    if (p1 < p2) {
        double q = flow(o, p2, p1, d2, d1);
        *d1 = -*d1;
        *d2 = -*d2;
        return -q;
    }
    if (p1 <= 0.0) {
        *d1 = *d2 = 0.0;
        return 0.0;
    }
    r = p2 / p1;
    if (r > o->r_lam) {
        *d1 = o->K;
        *d2 = -o->K;
        return o->K * (p1 - p2);
    }
    if (r <= o->b) {
        *d1 = o->k;
        *d2 = 0.0;
        return o->k * p1;
    }
    one_b = 1.0 - o->b;
    s = (r - o->b) / one_b;
    ph = sqrt(1.0 - s * s);
    dph_dr = -s / (ph * one_b);
    *d1 = o->k * (ph - r * dph_dr);
    *d2 = o->k * dph_dr;
    return o->k * p1 * ph;
}

/* Pressure deviations P_a - P0, P_b - P0 [Pa] and the spring volume [m^3] of y;
 * 1 (outside the domain) if an air mass or the spring volume is <= 0. */
static int pressure_deviations(const Physics *p, const double *y, double *dP_a, double *dP_b,
                               double *V_a) {
    double ra = y[2] / p->M_a0, va = p->A_e * y[0] / p->V_a0, rb = y[3] / p->M_b0;
    if (!(ra > -1.0 && va > -1.0 && rb > -1.0)) return 1;
    *dP_a = p->P0 * expm1(p->n_poly * (log1p(ra) - log1p(va)));
    *dP_b = p->P0 * expm1(p->n_poly * log1p(rb));
    *V_a = p->V_a0 * (1.0 + va);
    return 0;
}

/* dy/dt into F and, if J is not NULL, its Jacobian; 1 outside the domain. */
static int evaluate(const Physics *p, const double *y, const double *v_cmd, double f_d,
                    double *F, la_mat *J) {
    double z = y[0], dz = y[1], dM_a = y[2], dM_b = y[3], v_sup, v_exh;
    double dP_a, dP_b, V_a, P_a, P_b, q_s, q_e, q_l, unused, dqs_dPa, dqe_dPa, dql_dPa,
        dql_dPb, n, dPa_dz, dPa_dM, dPb_dM, dqa_dPa;
    if (pressure_deviations(p, y, &dP_a, &dP_b, &V_a)) return 1;
    P_a = p->P0 + dP_a;
    P_b = p->P0 + dP_b;
    v_sup = fmin(fmax(y[4], 0.0), 1.0);
    v_exh = fmin(fmax(y[5], 0.0), 1.0);
    q_s = flow(&p->supply, p->P_s, P_a, &unused, &dqs_dPa);
    q_e = flow(&p->exhaust, P_a, p->P_atm, &dqe_dPa, &unused);
    q_l = flow(&p->link, P_a, P_b, &dql_dPa, &dql_dPb);
    F[0] = dz;
    /* A_e (P_a - P_atm) - m g = A_e (P_a - P0): the equilibrium balances gravity. */
    F[1] = (-p->k * z - p->c * dz + p->A_e * dP_a + f_d) / p->m;
    F[2] = v_sup * q_s - v_exh * q_e - q_l;
    F[3] = q_l;
    if (p->tau_v > 0) {
        F[4] = (v_cmd[0] - y[4]) / p->tau_v;
        F[5] = (v_cmd[1] - y[5]) / p->tau_v;
    } else {
        F[4] = F[5] = 0.0;
    }
    if (J == NULL) return 0;
    n = p->n_poly;
    dPa_dz = -n * P_a * p->A_e / V_a;
    dPa_dM = n * P_a / (p->M_a0 + dM_a);
    dPb_dM = n * P_b / (p->M_b0 + dM_b);
    dqa_dPa = v_sup * dqs_dPa - v_exh * dqe_dPa - dql_dPa;
    memset(J, 0, sizeof *J);
    J->a[0][1] = 1.0;
    J->a[1][0] = (-p->k + p->A_e * dPa_dz) / p->m;
    J->a[1][1] = -p->c / p->m;
    J->a[1][2] = p->A_e * dPa_dM / p->m;
    J->a[2][0] = dqa_dPa * dPa_dz;
    J->a[2][2] = dqa_dPa * dPa_dM;
    J->a[2][3] = -dql_dPb * dPb_dM;
    J->a[3][0] = dql_dPa * dPa_dz;
    J->a[3][2] = dql_dPa * dPa_dM;
    J->a[3][3] = dql_dPb * dPb_dM;
    /* The clip of the openings has slope 0 outside [0, 1]. */
    J->a[2][4] = (0.0 <= y[4] && y[4] <= 1.0) ? q_s : 0.0;
    J->a[2][5] = (0.0 <= y[5] && y[5] <= 1.0) ? -q_e : 0.0;
    if (p->tau_v > 0) J->a[4][4] = J->a[5][5] = -1.0 / p->tau_v;
    return 0;
}

/* ---- exprb32 (plant_fmu/nonlinear/exponential.py) ------------------------------ */

/* out = phi_k(A) v by dense.c's la_phi_times (plant_fmu/nonlinear/exponential.py phi_times takes
 * it from the augmented matrix's exponential; both agree to round-off, the Taylor series
 * in a balanced basis costing a tenth); NaN where it cannot be computed (a non-finite
 * matrix), as scipy.linalg.expm returns it: the step control then rejects the trial.
 * A step's two products share one balancing of its hJ (la_phi_basis: the same bits as two
 * la_phi_times, half the work of each). */
typedef struct {
    double B[NY * NY], d[LA_MAX], norm;     /* D^-1 hJ D, the powers of two d, ||B||_1 */
    int bad;                                /* hJ is not finite */
} PhiBasis;

static void phi_basis(double *hJ, PhiBasis *b) {
    la_view A = {hJ, NY}, B = {b->B, NY};
    b->bad = la_phi_basis(NY, A, B, b->d, &b->norm);
}

static void phi_times(PhiBasis *b, const double *v, int k, double *out) {
    /* the temporaries for these dimensions only (dense.h); k is 1 or 3 */
    double work[LA_WORK_PHI(NY, 3)];
    la_work w;
    la_view B = {b->B, NY};
    la_work_init(&w, work, sizeof work / sizeof *work);
    if (k > 3 || b->bad || la_phi_times_in(NY, B, b->d, b->norm, v, k, out, &w))
        for (int i = 0; i < NY; i++) out[i] = NAN;
}

typedef enum { TRIAL_OK = 0, TRIAL_DOMAIN = 1, TRIAL_NONFINITE = 2 } Trial;

/* One exprb32 step from y with F = f(y), J = f'(y): the order-3 solution and the
 * correction (its difference from the order-2 one, the error estimate); TRIAL_DOMAIN if
 * f is undefined at the intermediate state. */
static Trial exprb32_step(const Physics *p, const double *v_cmd, double f_d, const double *y,
                          const double *F, const la_mat *J, double h, double *y_new,
                          double *correction) {
    double hJ[NY * NY], hF[NY], U[NY], FU[NY], D[NY], w[NY], dU[NY];
    PhiBasis basis;
    for (int i = 0; i < NY; i++) {
        for (int j = 0; j < NY; j++) hJ[i * NY + j] = h * J->a[i][j];
        hF[i] = h * F[i];
    }
    phi_basis(hJ, &basis);
    phi_times(&basis, hF, 1, U);
    for (int i = 0; i < NY; i++) U[i] = y[i] + U[i];
    if (evaluate(p, U, v_cmd, f_d, FU, NULL)) return TRIAL_DOMAIN;
    for (int i = 0; i < NY; i++) dU[i] = U[i] - y[i];
    for (int i = 0; i < NY; i++) {
        double s = 0.0;
        for (int j = 0; j < NY; j++) s += J->a[i][j] * dU[j];
        D[i] = FU[i] - F[i] - s;
        w[i] = 2.0 * h * D[i];
    }
    phi_times(&basis, w, 3, correction);
    for (int i = 0; i < NY; i++) y_new[i] = U[i] + correction[i];
    return TRIAL_OK;
}

/* numpy's maximum: NaN if either is NaN. */
static double nan_max(double a, double b) { return (a != a || b != b) ? NAN : (a > b ? a : b); }

typedef enum { INT_OK = 0, INT_DOMAIN_START, INT_TOO_SMALL } IntegrateResult;

/* Integrate y' = f(y) over [t, t_end] with exprb32 and step-size control (exponential.py
 * integrate). *h: the first trial step in, the proposed next one out. On INT_TOO_SMALL,
 * *t_fail, *reason (TRIAL_*: why the last trials failed, TRIAL_OK: the tolerance) and the
 * state reached y_fail are set, with the message in what. */
static IntegrateResult integrate(const ModelData *m, const double *v_cmd, double f_d,
                                 double *y, double t, double t_end, double *h_io,
                                 double *t_fail, Trial *reason, double *y_fail, char *what,
                                 size_t what_size) {
    double F[NY], F_new[NY], y_new[NY], correction[NY], h = *h_io;
    la_mat J, J_new;
    int tries = 0, seen_domain = 0, seen_nonfinite = 0, any = 0;
    if (evaluate(&m->ph, y, v_cmd, f_d, F, &J)) return INT_DOMAIN_START;
    for (int i = 0; i < NY; i++) any |= F[i] != 0.0;
    if (!any) return INT_OK;        /* an equilibrium: it stays put, exactly */
    h = fmin(h, t_end - t);
    while (t < t_end) {
        double h_min = FMU_CONST_H_MIN_REL * fmax(1.0, fabs(t)), proposed, err, factor;
        int last;
        Trial trial;
        if (h < h_min || tries >= MAX_TRIES) {
            *reason = seen_domain ? TRIAL_DOMAIN : seen_nonfinite ? TRIAL_NONFINITE : TRIAL_OK;
            *t_fail = t;
            memcpy(y_fail, y, sizeof(double) * NY);
            char hm[32];
            snprintf(hm, sizeof hm, "%.3g", h_min);
            snprintf(what, what_size, "no step of at least %s s meets the tolerance (after %d "
                     "tries)", hm, tries);
            return INT_TOO_SMALL;
        }
        proposed = h;
        last = t_end - (t + h) <= FMU_CONST_LAST_REL * fmax(1.0, fabs(t_end));
        if (last) h = t_end - t;
        tries++;
        trial = exprb32_step(&m->ph, v_cmd, f_d, y, F, &J, h, y_new, correction);
        if (trial == TRIAL_OK) {
            /* The mean as numpy's reduction adds six numbers: the first, then the rest. */
            double q[NY], rest = 0.0;
            for (int i = 0; i < NY; i++) {
                double scale = m->atol[i] + m->rtol * nan_max(fabs(y[i]), fabs(y_new[i]));
                q[i] = correction[i] / scale;
                q[i] = q[i] * q[i];
            }
            for (int i = 1; i < NY; i++) rest += q[i];
            err = sqrt((q[0] + rest) / NY);
            if (err <= 1.0 && evaluate(&m->ph, y_new, v_cmd, f_d, F_new, &J_new)) {
                err = INFINITY;
                seen_domain = 1;
            } else if (!isfinite(err)) {
                seen_nonfinite = 1;
            }
        } else {
            err = INFINITY;
            seen_domain = 1;
        }
        if (!isfinite(err)) {
            h *= FMU_CONST_FAIL_SHRINK;
            continue;
        }
        factor = err == 0.0 ? FMU_CONST_GROW_MAX
                            : fmin(FMU_CONST_GROW_MAX,
                                   fmax(FMU_CONST_SHRINK_MIN,
                                        FMU_CONST_SAFETY * pow(err, -1.0 / 3.0)));
        if (err <= 1.0) {
            t = last ? t_end : t + h;
            memcpy(y, y_new, sizeof y_new);
            memcpy(F, F_new, sizeof F_new);
            J = J_new;
            seen_domain = seen_nonfinite = 0;
            /* A step cut short to land on t_end says nothing against the longer one. */
            h = (last && factor >= 1.0) ? fmax(h * factor, proposed) : h * factor;
        } else {
            h *= fmin(factor, FMU_CONST_REJECT_MAX);
        }
    }
    *h_io = h;
    return INT_OK;
}

/* ---- Setup, outputs, step -------------------------------------------------------------- */

static void set_physics(ModelData *m, const double *v) {
    Physics *p = &m->ph;
    double rho0;
    p->m = v[VR_m];
    p->k = v[VR_k];
    p->c = v[VR_c];
    p->A_e = v[VR_A_e];
    p->V_a0 = v[VR_V_a0];
    p->V_b = v[VR_V_b];
    p->n_poly = v[VR_n_poly];
    p->P_atm = v[VR_P_atm];
    p->P_s = v[VR_P_s];
    p->G_plus = v[VR_G_plus];
    p->G_minus = v[VR_G_minus];
    p->tau_v = v[VR_tau_v];
    p->P0 = v[VR_P_atm] + v[VR_m] * v[VR_g] / v[VR_A_e];
    rho0 = p->P0 / (v[VR_R] * v[VR_T]);
    p->M_a0 = rho0 * v[VR_V_a0];
    p->M_b0 = rho0 * v[VR_V_b];
    p->supply = orifice(v[VR_C_sup], v[VR_b], v[VR_r_lam], v[VR_T]);
    p->exhaust = orifice(v[VR_C_exh], v[VR_b], v[VR_r_lam], v[VR_T]);
    p->link = orifice(v[VR_C_ab], v[VR_b], v[VR_r_lam], v[VR_T]);
    /* plant_fmu/parameters.py command_delay: tau_v_in_L puts the valves' lag inside L. */
    m->L = v[VR_tau_v_in_L] != 0.0 ? v[VR_L] - v[VR_tau_v] : v[VR_L];
    m->impulse = v[VR_impulse];
    m->impulse_time = v[VR_impulse_time];
    m->rtol = v[VR_tolerance];
    {
        static const double scale[NY] = {FMU_CONST_ATOL_0, FMU_CONST_ATOL_1, FMU_CONST_ATOL_2,
                                         FMU_CONST_ATOL_3, FMU_CONST_ATOL_4, FMU_CONST_ATOL_5};
        for (int i = 0; i < NY; i++) m->atol[i] = v[VR_tolerance] * scale[i];
    }
}

#if FMU_N_RULES < 1
#error "config.h must carry the joint rules (plant_fmu/variables.py NONLINEAR_RULES)"
#endif
/* What relates several parameter values (plant_fmu/nonlinear/physical.py PHYSICAL_RULES and
 * VALVE_LAG_RULES: r_lam above b, P_s above P0, the valve lag within L), generated with
 * their texts and applied by model_setup through the layer's fmu_check_rules, in the order
 * and words of the Python build. Each value alone was judged when it was set, by the checks
 * that config.h carries from the variable table. */
static const FmuRule RULES[FMU_N_RULES] = { FMU_RULE_TABLE };

/* The deviation state of the initial [z, dz, p_a, p_b], valves closed (plant.py
 * state_from_deviations); 1 with why if a pressure or the spring volume is <= 0. */
static int initial_state(ModelData *m, const double *v, char *why, size_t why_size) {
    const Physics *p = &m->ph;
    double x0[4] = {v[VR_z0], v[VR_dz0], v[VR_p_a0], v[VR_p_b0]};
    double rho0 = p->P0 / (v[VR_R] * v[VR_T]), V_a = p->V_a0 + p->A_e * x0[0];
    double value[3] = {p->P0 + x0[2], p->P0 + x0[3], V_a};
    static const char *const names[3] = {"spring pressure P0 + p_a", "tank pressure P0 + p_b",
                                         "spring volume V_a = V_a0 + A_e z"};
    static const char *const given[3] = {"p_a", "p_b", "z"};
    static const int given_index[3] = {2, 3, 0};
    /* the units of the initial state's variables, from the table (the volume's: m^3) */
    static const unsigned int given_vr[3] = {VR_p_a0, VR_p_b0, VR_z0};
    for (int i = 0; i < 3; i++)
        if (!(value[i] > 0)) {
            char a[32], g[32], list[160];
            const char *given_unit = fmu_variable(given_vr[i])->unit;
            const char *unit = i < 2 ? given_unit : "m^3";
            fmu_repr(value[i], a, sizeof a);
            fmu_repr(x0[given_index[i]], g, sizeof g);
            repr_list(x0, 4, list, sizeof list);
            snprintf(why, why_size, "%s must be > 0, got %s %s from %s = %s %s (initial state "
                     "z0, dz0, p_a0, p_b0 = %s)", names[i], a, unit, given[i], g,
                     given_unit, list);
            return 1;
        }
    m->y[0] = x0[0];                /* the equilibrium is at z = 0, dz = 0 */
    m->y[1] = x0[1];
    m->y[2] = rho0 * V_a * pow((p->P0 + x0[2]) / p->P0, 1.0 / p->n_poly) - p->M_a0;
    m->y[3] = rho0 * p->V_b * pow((p->P0 + x0[3]) / p->P0, 1.0 / p->n_poly) - p->M_b0;
    m->y[4] = m->y[5] = 0.0;
    return 0;
}

int model_setup(FmuInstance *fmu, ModelData *m, const double *v, double start_time,
                char *why, size_t why_size) {
    (void)fmu;
    if (fmu_check_rules(RULES, FMU_N_RULES, v, why, why_size)) return 1;
    memset(m, 0, sizeof *m);
    model_set_start_values(m);
    set_physics(m, v);
    if (initial_state(m, v, why, why_size)) return 1;
    m->t = start_time;
    m->impulse_applied = m->impulse == 0.0 || m->impulse_time < start_time - TIME_TOLERANCE;
    if (!m->impulse_applied && fabs(m->impulse_time - start_time) <= TIME_TOLERANCE) {
        m->y[1] -= m->impulse / m->ph.m;
        m->impulse_applied = 1;
    }
    seed_noise(m->s, (uint64_t)v[VR_seed]);
    return 0;
}

void model_calculate_outputs(FmuInstance *fmu, ModelData *m, double *v) {
    static const int vr_true[4] = {VR_z, VR_dz, VR_p_a, VR_p_b};
    static const int vr_meas[4] = {VR_z_meas, VR_dz_meas, VR_p_a_meas, VR_p_b_meas};
    static const int vr_sigma[4] = {VR_sigma_z, VR_sigma_dz, VR_sigma_p_a, VR_sigma_p_b};
    double x[4] = {m->y[0], m->y[1], NAN, NAN}, V_a;
    (void)fmu;
    /* Outside the domain only from a refused setup: the layer then fails on the NaN. */
    pressure_deviations(&m->ph, m->y, &x[2], &x[3], &V_a);
    for (int i = 0; i < 4; i++) v[vr_true[i]] = x[i];
    if (v[VR_sensor_noise] != 0.0) {
        double n[4];
        normal_pair(m->s, &n[0], &n[1]);
        normal_pair(m->s, &n[2], &n[3]);
        for (int i = 0; i < 4; i++) v[vr_meas[i]] = x[i] + v[vr_sigma[i]] * n[i];
    } else {
        for (int i = 0; i < 4; i++) v[vr_meas[i]] = x[i];
    }
    v[VR_u_act] = dl_value(&m->dl, m->L, m->t);
}

/* Whether the spring volume or an air mass is below 0.1 % of its equilibrium value. */
static int near_domain_edge(const Physics *p, const double *y) {
    return fmin(fmin(1.0 + p->A_e * y[0] / p->V_a0, 1.0 + y[2] / p->M_a0),
                1.0 + y[3] / p->M_b0) < 1e-3;
}

/* One piece [t_a, t_b] under the delayed command u (plant.py _integrate); 1 with why
 * (the Python build's words) if refused. */
static int integrate_piece(ModelData *m, double *y, double *h, double t_a, double t_b,
                           double u, double f_d, char *why, size_t why_size) {
    const Physics *p = &m->ph;
    double v_cmd[2] = {0.0, 0.0}, t_fail = t_a, y_fail[NY];
    char what[WHAT_SIZE], tb[32], tf[32], tk[32];
    const char *reason_text;
    Trial reason = TRIAL_DOMAIN;
    IntegrateResult r;
    if (u > 0) v_cmd[0] = fmin(u / p->G_plus, 1.0);
    else if (u < 0) v_cmd[1] = fmin(u / p->G_minus, 1.0);
    if (p->tau_v == 0) {
        y[4] = v_cmd[0];
        y[5] = v_cmd[1];
    }
    r = integrate(m, v_cmd, f_d, y, t_a, t_b, h, &t_fail, &reason, y_fail, what, sizeof what);
    if (r == INT_OK) return 0;
    if (r == INT_DOMAIN_START) {
        char list[WHAT_SIZE - 64];
        repr_list(y, NY, list, sizeof list);
        snprintf(what, sizeof what, "spring volume or an air mass <= 0 (state deviation %s)",
                 list);
        reason = TRIAL_DOMAIN;
    } else if (reason == TRIAL_OK && near_domain_edge(p, y_fail)) {
        reason = TRIAL_DOMAIN;      /* the stiffness of a vanishing volume or mass */
    }
    reason_text = reason == TRIAL_DOMAIN
        ? "the state would leave the physical domain (spring volume or an air mass <= 0)"
        : reason == TRIAL_NONFINITE
        ? "the integration met non-finite numbers (parameters or inputs beyond what the "
          "physics can take)"
        : "the integrator cannot meet the tolerance";
    fmu_repr(t_b, tb, sizeof tb);
    fmu_repr(t_fail, tf, sizeof tf);
    fmu_repr(m->t, tk, sizeof tk);
    snprintf(why, why_size, "the step to t = %s s is refused: %s near t = %s s (%s); the "
             "state at t = %s s is kept", tb, reason_text, tf, what, tk);
    return 1;
}

FmuStepResult model_do_step(FmuInstance *fmu, ModelData *m, const double *v, double t, double h,
                            char *why, size_t why_size) {
    double u = v[VR_u], f = v[VR_f_d], t_end = t + h, t_start = m->t, y[NY], h_int = m->h;
    DelayLineMark mark;
    double lo, hi, te, seg_start, impulse_event = 0.0;
    int applied, impulse_here, impulse_pending, k = 0, failed = 0;
    (void)fmu;
    if (!(isfinite(t_end) && t_end > m->t)) {
        char a[32], b[32];
        fmu_repr(t_end, a, sizeof a);
        fmu_repr(m->t, b, sizeof b);
        snprintf(why, why_size, "t_end = %s s must be after the current time %s s", a, b);
        return FMU_STEP_DISCARD;
    }
    if (t_end - m->t > MAX_STEP) {
        char a[32];
        fmu_repr(t_end - m->t, a, sizeof a);
        snprintf(why, why_size, "a step of %s s is longer than %g s", a, MAX_STEP);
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

    memcpy(y, m->y, sizeof y);
    applied = m->impulse_applied;
    seg_start = t_start;
    lo = t_start + TIME_TOLERANCE;
    hi = t_end - TIME_TOLERANCE;
    te = dl_next_change(&m->dl, m->L, &k, lo, hi);
    for (;;) {
        double seg_end;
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
        if (seg_end - seg_start > 0.0
            && integrate_piece(m, y, &h_int, seg_start, seg_end, dl_value(&m->dl, m->L, seg_start),
                               f, why, why_size)) {
            failed = 1;
            break;
        }
        seg_start = seg_end;
        if (impulse_here && !applied && seg_end >= m->impulse_time - TIME_TOLERANCE) {
            y[1] -= m->impulse / m->ph.m;
            applied = 1;
        }
        if (seg_end == t_end) break;
    }
    if (failed) {
        /* Undo the hold; the state and the next step size are kept. */
        dl_undo(&m->dl, &mark);
        return FMU_STEP_DISCARD;
    }
    memcpy(m->y, y, sizeof y);
    m->h = h_int;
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
    char a[32], list[WHAT_SIZE];
    double dP_a, dP_b, V_a;
    if (dl_check(&m->dl, why, why_size)) return 1;
    if (!isfinite(m->t)) {
        snprintf(why, why_size, "core.t = %g s is not finite", m->t);
        return 1;
    }
    if (m->dl.times[dl_at(&m->dl, m->dl.count - 1)] > m->t + fmu_time_tolerance(m->t)) {
        fmu_repr(m->dl.times[dl_at(&m->dl, m->dl.count - 1)], a, sizeof a);
        snprintf(why, why_size, "core.delay_times holds %s s, after the state's time", a);
        return 1;
    }
    for (int i = 0; i < NY; i++)
        if (!isfinite(m->y[i])) {
            fmu_repr(m->y[i], a, sizeof a);
            snprintf(why, why_size, "core.y[%d] = %s is not finite", i, a);
            return 1;
        }
    if (!(m->h > 0.0 && m->h <= MAX_STEP)) {
        fmu_repr(m->h, a, sizeof a);
        snprintf(why, why_size, "core.y[6], the integrator's next step, must be in (0, %g] s, "
                 "got %s", MAX_STEP, a);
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
    if (!core_ready) return 0;
    /* The parameters' copies follow from v: recomputed, not trusted. */
    set_physics(m, v);
    repr_list(m->y, NY, list, sizeof list);
    if (pressure_deviations(&m->ph, m->y, &dP_a, &dP_b, &V_a)) {
        snprintf(why, why_size, "core.y is outside the physical domain: spring volume or an air "
                 "mass <= 0 (state deviation %s)", list);
        return 1;
    }
    if (!(isfinite(dP_a) && isfinite(dP_b) && isfinite(V_a))) {
        snprintf(why, why_size, "core.y gives a pressure beyond the largest float (state "
                 "deviation %s)", list);
        return 1;
    }
    /* The openings relax towards commands in [0, 1] and cannot leave it; the slack is far
     * above the integrator's round-off. */
    for (int j = 4; j < NY; j++)
        if (!(-FMU_CONST_OPENING_SLACK <= m->y[j] && m->y[j] <= 1.0 + FMU_CONST_OPENING_SLACK)) {
            fmu_repr(m->y[j], a, sizeof a);
            snprintf(why, why_size, "core.y[%d], the valve opening %s, must be in [0, 1], got %s",
                     j, j == 4 ? "v_sup" : "v_exh", a);
            return 1;
        }
    return 0;
}
