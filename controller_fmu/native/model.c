/*
 * model.c: the MultirateMPCController model for the shared native FMI layer
 * (fmu_model.h), the C twin of controller_fmu/slave.py and controller.py.
 *
 * The design (table_model/native/dense.c, linalg.c, design.c) is computed once in
 * model_setup from the parameters; each measurement then costs one decision (laws.c)
 * and one filter update (estimator.c), microseconds. All data is plain and fixed-size inside
 * ModelData, so a saved FMU state is a byte copy.
 *
 * The numerics are compiled into this translation unit (their functions static),
 * so that the model is one compilation unit for any host, beside the layer's.
 *
 * Every single-value check (method, the interpretations, G_minus < 0, ...) is
 * generated into config.h from controller_fmu/variables.py and applied by the
 * layer whenever a value is set (and to every value of a saved state); what
 * depends on several parameters is the joint rules of the same file (RULES),
 * generated into config.h with their texts (FMU_RULE_TABLE) and applied by setup()
 * through the layer's fmu_check_rules, as ControllerSettings.validate and the
 * slave apply them. The constants shared with the
 * Python core (N_Q, the method texts, the residual tolerance) are generated too
 * (FMU_CONST_*), and the measurement bounds are read from the variable table.
 */
#if defined(__GNUC__)
#define CTL_API static __attribute__((unused))
#define LA_API static __attribute__((unused))
#else
#define CTL_API static
#define LA_API static
#endif

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmu_model.h"

#include "dense.c"
#include "linalg.c"
#include "design.c"
#include "laws.c"
#include "estimator.c"
#include "settling.c"

#ifndef FMU_OPTION_N_BUILT
#error "config.h must define FMU_OPTION_N_BUILT (controller_fmu/build_options.py)"
#endif
#define N_BUILT FMU_OPTION_N_BUILT
#if N_BUILT < 1 || N_BUILT > CTL_NMAX
#error "N_BUILT must be in 1 .. CTL_NMAX"
#endif

#define N_Q FMU_CONST_N_Q          /* entries of q; design.h checks it against LA_MAX */
#define CONVENTIONAL 1
#define GRADIENT 2
#define EXACT 3
#define HIST_MAX (CTL_DMAX + CTL_NMAX)

/* controller_fmu.variables.METHODS by method number (0: none). */
static const char *method_text(int method)
{
    return (method >= 1 && method < FMU_CONST_METHOD_TEXT_LENGTH) ? FMU_CONST_METHOD_TEXT[method]
                                                                 : "";
}

struct ModelData {
    int ready;                      /* model_setup succeeded */
    /* settings fixed at setup */
    int method, n, d, kalman, continuous, step4_range, kalman_init, settle;
    double G_plus, G_minus;
    double step_size;               /* T_step, or T_y */
    int steps_per_period;           /* T_y / step_size */
    CtlDesign D;
    CtlSettleDesign S;              /* the settling mode's (also when it is off: z_rest) */
    /* dynamic state */
    double commands[HIST_MAX];      /* u[k'-d-n] .. u[k'-1], oldest first (d + n entries) */
    double estimate[4];
    double filter_x[4];             /* all NaN: no prior yet (kalman_init = 2) */
    CtlDecision last;
    double output[N_BUILT];         /* U[1..N_BUILT]: the decision, or the mode's pulses */
    double rest;                    /* z_rest [m] */
    double feedforward[LA_MAX];     /* the model's response of x~ to the mode's pulses */
    double banked;                  /* rest shift of the mode's plans that are out [m] */
    CtlShield shield;               /* the mode's pulses in the law's estimate */
    CtlSettler settler;
    int measurement_ok;
    int phase;                      /* substep % steps_per_period of the last step */
    long long substep;              /* communication steps since the start */
};

size_t model_data_size(void) { return sizeof(ModelData); }

size_t ctl_model_workspace(int d, int n)
{
    if (d < 1 || d > CTL_DMAX || n < 1 || n > CTL_NMAX) return 0;
    return ctl_design_work(4 + d, n) * sizeof(double);
}

void model_set_start_values(ModelData *m)
{
    memset(m, 0, sizeof *m);
    m->measurement_ok = 1;
}

/* table_model.discretization.delay_steps: d with L = d dt (fmu_whole_multiple), or -1;
 * also -1 beyond 1e6 periods (no count here may be that large). */
static long delay_steps(double L, double dt)
{
    long long d;
    if (!fmu_whole_multiple(L, dt, &d) || d > 1000000) return -1;
    return (long)d;
}

#if FMU_N_RULES < 1
#error "config.h must carry the controller's joint rules (controller_fmu/variables.py RULES)"
#endif
/* The joint rules of the parameters (controller_fmu/variables.py RULES: the settings',
 * the delays' of design() and T_step's), generated with their texts. */
static const FmuRule RULES[FMU_N_RULES] = { FMU_RULE_TABLE };

/* The joint rules of the Python build (each value alone has passed its generated check
 * in the layer), then the design itself, its temporaries in the layer's workspace
 * (fmu_workspace). log: write the design to the log. */
static int setup(FmuInstance *fmu, int log, ModelData *m, const double *v, char *why,
                 size_t size)
{
    const double T_y = v[VR_T_y], T_u = v[VR_T_u], L = v[VR_L], extra = v[VR_extra_delay];
    const double T_step = v[VR_T_step];
    const int method = (int)v[VR_method];
    model_set_start_values(m);
    if (fmu_check_rules(RULES, FMU_N_RULES, v, why, size)) return 1;
    /* The counts the rules have bounded: n <= N_BUILT, d <= N_Q - 4, the pulse slots
     * dividing N_BUILT, at most 1e6 steps per period. */
    double h = T_step != 0.0 ? T_step : T_y;
    long per_period = delay_steps(T_y, h), n = delay_steps(T_y, T_u);
    long d_plant = delay_steps(L, T_u), d_extra = delay_steps(extra, T_u);
    int slots = v[VR_settle] != 0.0 ? (int)nearbyint(T_y / v[VR_settle_pulse]) : N_BUILT;
    CtlDesignInput in;
    memset(&in, 0, sizeof in);
    in.coeffs.k_m = v[VR_k_m]; in.coeffs.c_m = v[VR_c_m]; in.coeffs.Ae_m = v[VR_Ae_m];
    in.coeffs.k_pz = v[VR_k_pz]; in.coeffs.g_a = v[VR_g_a]; in.coeffs.g_b = v[VR_g_b];
    in.coeffs.b_u = v[VR_b_u];
    in.T_u = T_u;
    in.n = (int)n;
    in.d = (int)(d_plant + d_extra);
    for (int j = 0; j < N_Q; j++) in.q[j] = v[VR_q_1_ + j];
    in.R = v[VR_R];
    in.kalman = v[VR_kalman] != 0.0;
    in.kalman_steps = v[VR_kalman_gain] == 2.0 ? 1 : (int)n;
    for (int j = 0; j < 4; j++) { in.R_e[j] = v[VR_R_e_1_ + j]; in.R_v[j] = v[VR_R_v_1_ + j]; }
    size_t need = (in.d >= 1 && in.d <= CTL_DMAX && in.n >= 1 && in.n <= CTL_NMAX)
                  ? ctl_design_work(4 + in.d, in.n) : 0;
    double *base = need ? (double *)fmu_workspace(fmu, need * sizeof(double)) : NULL;
    la_work work;
    la_work_init(&work, base, base ? need : 0);
    if (need && !base) {
        snprintf(why, size, "the design of %d states needs %lu bytes of workspace, which the "
                 "host did not provide (allocateMemory returned NULL, or an embedded block "
                 "smaller than mpc_size() + mpc_workspace_size())", 4 + in.d,
                 (unsigned long)(need * sizeof(double)));
        return 1;
    }
    if (ctl_design(&in, &m->D, why, size, &work)) return 1;
    m->method = method;
    m->n = (int)n;
    m->d = in.d;
    m->kalman = in.kalman;
    m->continuous = v[VR_continuous_actuator] != 0.0;
    m->step4_range = (int)v[VR_step4_range];
    m->kalman_init = (int)v[VR_kalman_init];
    m->G_plus = v[VR_G_plus];
    m->G_minus = v[VR_G_minus];
    m->step_size = h;
    m->steps_per_period = (int)per_period;
    m->settle = v[VR_settle] != 0.0;
    if (ctl_settle_design(&in.coeffs, T_u, T_y, in.d, &m->D.Am, in.R_e, m->G_plus, m->G_minus,
                          v[VR_settle_wait], v[VR_settle_price], (int)v[VR_settle_pulses],
                          slots, m->kalman ? (const double (*)[4])m->D.K : NULL, &m->S,
                          &work)) {
        snprintf(why, size, "the settling mode's model over one pulse slot is not finite");
        return 1;
    }
    for (int i = 0; i < 4; i++)
        m->filter_x[i] = (m->kalman && m->kalman_init == 2) ? NAN : 0.0;
    m->ready = 1;
    if (log) {
        char F[LA_MAX * 16 + 8];
        size_t k = 0;
        F[k++] = '[';
        for (int j = 0; j < m->D.N; j++)
            k += (size_t)snprintf(F + k, sizeof F - k, "%s%.3e", j ? " " : "", m->D.F[j]);
        snprintf(F + k, sizeof F - k, "]");
        fmu_log(fmu, FMU_LOG_EVENTS, "design: %s; n = %d, d = %d; F = %s; closed-loop spectral "
                "radius %.6f; relative residuals: Riccati %.1e, Lyapunov %.1e", method_text(method),
                m->n, m->d, F, m->D.radius, m->D.riccati_residual, m->D.lyapunov_residual);
    }
    return 0;
}

/* A stop time off the step grid cannot be reached: say so at initialization, not at
 * the end (controller_fmu/slave.py check_experiment, the same text). */
static void check_experiment(FmuInstance *fmu, const ModelData *m)
{
    int defined = 0;
    double start_time = fmu_start_time(fmu), stop = fmu_stop_time(fmu, &defined);
    double h = m->step_size;
    if (!defined) return;
    if (!fmu_whole_multiple(stop - start_time, h, NULL)) {
        double steps = (stop - start_time) / h;
        char a[40], b[40];
        fmu_repr(stop, a, sizeof a);
        fmu_repr(h, b, sizeof b);
        fmu_log(fmu, FMU_LOG_WARNING, "stopTime = %s s is not startTime + a multiple of the "
                "step size %s s (this FMU accepts no other step size): the last step that can "
                "be made ends at %.6g s, a step to stopTime will be refused", a, b,
                start_time + floor(steps) * h);
    }
}

int model_setup(FmuInstance *fmu, ModelData *m, const double *v, double start_time, char *why,
                size_t why_size)
{
    /* The layer calls this in Initialization Mode (at its exit, or for a getter before
     * it), after fmi2SetupExperiment: the experiment's times are final. */
    (void)start_time;                   /* = fmu_start_time(fmu) */
    if (setup(fmu, 1, m, v, why, why_size)) return 1;
    check_experiment(fmu, m);
    return 0;
}

void model_calculate_outputs(FmuInstance *fmu, ModelData *m, double *v)
{
    (void)fmu;
    for (int j = 0; j < N_BUILT; j++) v[VR_U_1_ + j] = m->output[j];
    int spp = m->steps_per_period > 0 ? m->steps_per_period : 1;
    v[VR_u] = m->output[m->phase * N_BUILT / spp];
    v[VR_J] = m->last.J;
    v[VR_V] = m->last.V;
    v[VR_dV] = m->last.dV;
    v[VR_branch] = m->last.branch ? 1.0 : 0.0;
    v[VR_iterations] = (double)m->last.iterations;
    v[VR_measurement_ok] = m->measurement_ok ? 1.0 : 0.0;
    v[VR_z_hat] = m->estimate[0];
    v[VR_dz_hat] = m->estimate[1];
    v[VR_p_a_hat] = m->estimate[2];
    v[VR_p_b_hat] = m->estimate[3];
    v[VR_settling] = m->settler.acting ? 1.0 : 0.0;
    v[VR_z_rest] = m->rest;
}

/* MultirateController._law */
static void run_law(const ModelData *m, const double *xl, double dV_threshold, CtlDecision *dec)
{
    if (m->method == CONVENTIONAL) {
        ctl_conventional_decision(&m->D, xl, m->G_plus, m->G_minus, dV_threshold, m->continuous,
                                  dec);
    } else {
        int search = m->continuous ? CTL_SEARCH_CONTINUOUS
                     : (m->method == EXACT ? CTL_SEARCH_EXACT : CTL_SEARCH_GRADIENT);
        ctl_mpc_decision(&m->D, xl, search, m->G_plus, m->G_minus, dV_threshold, m->step4_range,
                         dec);
    }
}

static int commands_any(const CtlDecision *dec, int n)
{
    for (int k = 0; k < n; k++)
        if (dec->U[k] != 0.0) return 1;
    return 0;
}

/* settling.Shield.explains: a gain error of -tol, 0 or +tol under which the law is quiet */
static int shield_explains(const ModelData *m, const double *xl, double dV_threshold)
{
    if (!m->shield.active) return 0;
    const double errors[3] = {-CTL_GAIN_TOLERANCE, 0.0, CTL_GAIN_TOLERANCE};
    for (int e = 0; e < 3; e++) {
        double x[LA_MAX], dev[4];
        CtlDecision dec;
        memcpy(x, xl, sizeof x);
        ctl_shield_deviation(&m->shield, errors[e], dev);
        for (int i = 0; i < 4; i++) x[i] -= dev[i];
        run_law(m, x, dV_threshold, &dec);
        if (!commands_any(&dec, m->n)) return 1;
    }
    return 0;
}

/* MultirateController.decide */
static void decide(ModelData *m, const double *y, int ok, double dV_threshold)
{
    int n = m->n, d = m->d, hist = d + n;
    CtlDecision dec;
    if (m->kalman) {
        /* over the last period the plant felt the oldest n commands of the history */
        ctl_filter_update(&m->D, m->filter_x, m->commands, n, y, ok);
        if (ctl_filter_has_prior(m->filter_x)) memcpy(m->estimate, m->filter_x, sizeof m->estimate);
    } else if (ok) {
        memcpy(m->estimate, y, sizeof m->estimate);
    }
    double x[LA_MAX];
    memcpy(x, m->estimate, 4 * sizeof *x);
    for (int i = 0; i < d; i++) x[4 + i] = m->commands[hist - d + i];
    /* the law regulates the state minus the model's response to the mode's pulses,
     * plus the rest shift of the plans that are out */
    if (m->settle) ctl_shield_measure(&m->S, &m->shield, ok, m->feedforward);
    double xl[LA_MAX] = {0};
    for (int i = 0; i < m->D.N; i++) xl[i] = x[i] - m->feedforward[i];
    if (m->banked != 0.0)
        for (int i = 0; i < m->D.N; i++) xl[i] = xl[i] + m->banked * m->S.equilibrium[i];
    if (!ok) {
        memset(&dec, 0, sizeof dec);
        dec.V = ctl_quadratic(m->D.N, &m->D.P, xl);
    } else {
        run_law(m, xl, dV_threshold, &dec);
        /* a decision a gain error within the tolerance explains is held */
        if (m->settle && commands_any(&dec, n) && shield_explains(m, xl, dV_threshold))
            memset(dec.U, 0, sizeof dec.U);
    }
    /* z_rest: the rest predicted from this measurement (else the estimate), or the
     * settling mode's estimate over its window */
    double rest = 0.0;
    for (int i = 0; i < 4; i++) rest += m->S.gain[i] * (ok ? y[i] : m->estimate[i]);
    for (int i = 0; i < d; i++) rest += m->S.gain[4 + i] * x[4 + i];
    int r = N_BUILT / n, per = m->S.slots / n;
    double pulses[N_BUILT];
    int mode = m->settle && ctl_settle_decide(&m->S, &m->settler, dec.U, n, ok ? y : NULL,
                                              x + 4, m->G_plus, m->G_minus, pulses);
    int law_acts = 0;
    if (mode) {
        /* one history command per T_u: the pulses' mean flow over it; the outputs
         * U[1..N] repeat each pulse slot over the N / slots parts it covers */
        for (int k = 0; k < n; k++) {
            double sum = 0.0;
            for (int j = 0; j < per; j++) sum += pulses[k * per + j];
            dec.U[k] = sum / per;
        }
        for (int j = 0; j < N_BUILT; j++) m->output[j] = pulses[j * m->S.slots / N_BUILT];
    } else {
        for (int j = 0; j < N_BUILT; j++) m->output[j] = dec.U[j / r];
        for (int k = 0; k < n; k++) if (dec.U[k] != 0.0) law_acts = 1;
    }
    if (m->settle) {
        /* the law acting (a disturbance), or the mode standing down (its model of its
         * pulses is off beyond the tolerance): from now on the law regulates the whole
         * state, unheld */
        if (law_acts || (m->settler.down && m->shield.active)) {
            memset(m->feedforward, 0, sizeof m->feedforward);
            m->banked = 0.0;
            ctl_shield_reset(&m->shield);
        }
        double next[LA_MAX];
        for (int i = 0; i < m->D.N; i++) {
            double sum = 0.0;
            for (int k = 0; k < m->D.N; k++) sum += m->D.Am.a[i][k] * m->feedforward[k];
            if (mode)
                for (int j = 0; j < n; j++) sum += m->D.Bm[i][j] * dec.U[j];
            next[i] = sum;
        }
        memcpy(m->feedforward, next, (size_t)m->D.N * sizeof *next);
        if (mode) {
            ctl_shield_advance(&m->S, &m->shield, pulses);
            if (m->settler.n_pending == 0) {   /* the plan is out: its rest is the law's */
                double b = 0.0;
                for (int i = 0; i < m->D.N; i++) b += m->S.gain[i] * m->feedforward[i];
                m->banked = b;
            }
        } else if (!law_acts) {
            ctl_shield_advance(&m->S, &m->shield, NULL);
        }
    }
    double window_rest, window_sigma;
    if (m->settle && ctl_rest_estimate(&m->S, &m->settler.window, &window_rest,
                                       &window_sigma) == 0)
        rest = window_rest;
    m->rest = rest;
    memmove(m->commands, m->commands + n, (size_t)d * sizeof *m->commands);
    memcpy(m->commands + d, dec.U, (size_t)n * sizeof *m->commands);
    m->last = dec;
    m->measurement_ok = ok;
}

FmuStepResult model_do_step(FmuInstance *fmu, ModelData *m, const double *v, double t, double h,
                            char *why, size_t why_size)
{
    double H = m->step_size;
    if (fabs(h - H) > fmu_time_tolerance(H)) {
        char a[40], b[40];
        fmu_repr(h, a, sizeof a);
        fmu_repr(H, b, sizeof b);
        if (m->steps_per_period > 1)
            snprintf(why, why_size, "communicationStepSize = %s s must equal T_step = %s s "
                     "(T_step is set)", a, b);
        else
            snprintf(why, why_size, "communicationStepSize = %s s must equal T_y = %s s (this "
                     "controller measures once per step)", a, b);
        return FMU_STEP_DISCARD;
    }
    int phase = (int)(m->substep % m->steps_per_period);
    if (phase == 0) {
        double y[4];
        int ok = 1;
        for (int i = 0; i < 4; i++) {
            double raw = v[VR_z_meas + i], bound = fmu_variable(VR_z_meas + i)->bound;
            y[i] = (raw >= -bound && raw <= bound) ? raw : NAN;
            if (!isfinite(y[i])) ok = 0;
        }
        decide(m, y, ok, v[VR_dV_threshold]);
        if (!ok) {
            char bad[512], r[40];
            size_t k = 0;
            bad[0] = '\0';
            for (int i = 0; i < 4; i++) {
                if (isfinite(y[i])) continue;
                const FmuVariable *meas = fmu_variable(VR_z_meas + i);
                double raw = v[VR_z_meas + i];
                fmu_repr(raw, r, sizeof r);
                k += (size_t)snprintf(bad + k, sizeof bad - k, "%s%s = %s", k ? ", " : "",
                                      meas->name, r);
                if (isfinite(raw) && k < sizeof bad)
                    k += (size_t)snprintf(bad + k, sizeof bad - k, " (beyond |%s| <= %g %s)",
                                          meas->name, meas->bound, meas->unit);
                if (k >= sizeof bad) k = sizeof bad - 1;
            }
            fmu_log(fmu, FMU_LOG_WARNING, "t = %.6g s: %s; valves closed until the next "
                    "measurement, the estimator predicts without correcting", t, bad);
        }
    }
    m->phase = phase;
    m->substep++;
    return FMU_STEP_OK;
}

void model_parameter_changed(ModelData *m, const double *v, unsigned int vr)
{
    /* dV_threshold (the one tunable parameter) is read from v at each decision. */
    (void)m; (void)v; (void)vr;
}

static int all_finite(const double *x, int n)
{
    for (int i = 0; i < n; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

static int check_fail(char *why, size_t size, const char *field)
{
    snprintf(why, size, "the controller state's %s is not one this model can produce", field);
    return 1;
}

int model_check_data(FmuInstance *fmu, ModelData *m, const double *v, int core_ready, char *why,
                     size_t why_size)
{
    if (!core_ready) {                    /* nothing computed yet: the start values */
        model_set_start_values(m);
        return 0;
    }
    /* Rebuild the design from the saved values (it is a cache of them), then check the
     * dynamic part against it. */
    ModelData fresh;
    if (setup(fmu, 0, &fresh, v, why, why_size)) return 1;
    if (m->ready != 1) return check_fail(why, why_size, "ready flag");
    int n = fresh.n, hist = fresh.d + fresh.n;
    if (!all_finite(m->commands, hist)) return check_fail(why, why_size, "commands");
    for (int i = hist; i < HIST_MAX; i++)
        if (m->commands[i] != 0.0) return check_fail(why, why_size, "commands");
    if (!all_finite(m->estimate, 4)) return check_fail(why, why_size, "estimate");
    if (fresh.kalman) {
        int nan = 1;
        for (int i = 0; i < 4; i++) nan = nan && isnan(m->filter_x[i]);
        if (!(all_finite(m->filter_x, 4) || (fresh.kalman_init == 2 && nan)))
            return check_fail(why, why_size, "filter estimate");
    } else if (memcmp(m->filter_x, fresh.filter_x, sizeof m->filter_x) != 0) {
        return check_fail(why, why_size, "filter estimate");
    }
    const CtlDecision *dec = &m->last;
    if (!all_finite(dec->U, n) || !all_finite(dec->U_opt, n))
        return check_fail(why, why_size, "decision U");
    for (int i = n; i < CTL_NMAX; i++)
        if (dec->U[i] != 0.0 || dec->U_opt[i] != 0.0) return check_fail(why, why_size, "decision U");
    if (!isfinite(dec->J) || !isfinite(dec->V) || !isfinite(dec->dV))
        return check_fail(why, why_size, "decision J, V or dV");
    if (dec->branch != 0 && dec->branch != 1) return check_fail(why, why_size, "decision branch");
    int grid = 1;
    for (int j = 0; j < n; j++) grid *= 3;
    if (dec->iterations < 0 || dec->iterations > grid)
        return check_fail(why, why_size, "decision iterations");
    if (m->measurement_ok != 0 && m->measurement_ok != 1)
        return check_fail(why, why_size, "measurement_ok");
    if (m->substep < 0 || m->phase < 0 || m->phase >= fresh.steps_per_period)
        return check_fail(why, why_size, "step counter");
    /* a valve level, or for a continuous actuator (the unquantized optimum) any flow
     * within the valve flows' physical bound */
    double u_max = fresh.continuous ? fmu_variable(VR_G_plus)->bound
                   : fresh.G_plus > -fresh.G_minus ? fresh.G_plus : -fresh.G_minus;
    for (int j = 0; j < N_BUILT; j++)
        if (!isfinite(m->output[j]) || fabs(m->output[j]) > u_max)
            return check_fail(why, why_size, "outputs U");
    if (!isfinite(m->rest)) return check_fail(why, why_size, "z_rest");
    for (int i = 0; i < LA_MAX; i++)
        if (!isfinite(m->feedforward[i]) || (i >= fresh.D.N && m->feedforward[i] != 0.0)
            || (!fresh.settle && m->feedforward[i] != 0.0))
            return check_fail(why, why_size, "settling mode's feedforward");
    if (!isfinite(m->banked) || (!fresh.settle && m->banked != 0.0))
        return check_fail(why, why_size, "settling mode's banked shift");
    const CtlShield *sh = &m->shield;
    if (sh->active != 0 && sh->active != 1)
        return check_fail(why, why_size, "settling mode's shield");
    for (int i = 0; i < 4; i++)
        if (!isfinite(sh->truth[i]) || !isfinite(sh->offset[i]) || !isfinite(sh->per_gain[i])
            || (!sh->active && (sh->truth[i] != 0.0 || sh->offset[i] != 0.0
                                || sh->per_gain[i] != 0.0)))
            return check_fail(why, why_size, "settling mode's shield");
    for (int i = 0; i < CTL_SHIELD_MAX_LINE; i++)
        if (!isfinite(sh->line[i]) || fabs(sh->line[i]) > u_max
            || ((i >= fresh.S.pulse_delay || !sh->active) && sh->line[i] != 0.0))
            return check_fail(why, why_size, "settling mode's shield");
    if (!fresh.settle && sh->active) return check_fail(why, why_size, "settling mode's shield");
    const CtlSettler *t = &m->settler;
    const CtlRestWindow *w = &t->window;
    if (t->quiet < 0 || w->count < 0 || w->count > t->quiet || (t->acting != 0 && t->acting != 1)
        || (w->started != 0 && w->started != 1) || (w->count > 0 && !w->started)
        || t->n_pending < 0 || t->n_pending > fresh.S.max_pulses
        || !isfinite(w->rest_delay) || !isfinite(w->squares) || w->squares < 0.0
        || (t->has_check != 0 && t->has_check != 1) || (t->down != 0 && t->down != 1))
        return check_fail(why, why_size, "settling mode");
    for (int i = 0; i < 3; i++)
        if (!isfinite(t->check[i]) || (!t->has_check && t->check[i] != 0.0)
            || (i == 1 && t->check[i] < 0.0))
            return check_fail(why, why_size, "settling mode");
    for (int i = 0; i < LA_MAX; i++)
        for (int c = 0; c < 5; c++)
            if (!isfinite(w->response[i][c]))
                return check_fail(why, why_size, "settling mode");
    for (int i = 0; i < 4; i++) {
        if (!isfinite(w->vector[i])) return check_fail(why, why_size, "settling mode");
        for (int j = 0; j < 4; j++)
            if (!isfinite(w->info[i][j]) || w->info[i][j] != w->info[j][i])
                return check_fail(why, why_size, "settling mode");
    }
    double check_rest, check_sigma;
    if (w->count > 0 && ctl_rest_estimate(&fresh.S, w, &check_rest, &check_sigma))
        return check_fail(why, why_size, "settling mode");
    for (int k = 0; k < CTL_SETTLE_MAX_PULSES; k++)
        if (k < t->n_pending ? (t->pending[k] != 1 && t->pending[k] != -1) : t->pending[k] != 0)
            return check_fail(why, why_size, "settling mode");
    if (!fresh.settle) {
        CtlSettler off;
        memset(&off, 0, sizeof off);
        if (memcmp(t, &off, sizeof off) != 0) return check_fail(why, why_size, "settling mode");
    }
    /* take the recomputed design and settings, keep the dynamic state */
    memcpy(fresh.commands, m->commands, sizeof fresh.commands);
    memcpy(fresh.estimate, m->estimate, sizeof fresh.estimate);
    memcpy(fresh.filter_x, m->filter_x, sizeof fresh.filter_x);
    fresh.last = m->last;
    memcpy(fresh.output, m->output, sizeof fresh.output);
    fresh.rest = m->rest;
    memcpy(fresh.feedforward, m->feedforward, sizeof fresh.feedforward);
    fresh.banked = m->banked;
    fresh.shield = m->shield;
    fresh.settler = m->settler;
    fresh.measurement_ok = m->measurement_ok;
    fresh.phase = m->phase;
    fresh.substep = m->substep;
    *m = fresh;
    return 0;
}
