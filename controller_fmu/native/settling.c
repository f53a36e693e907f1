/*
 * settling.c: the settling mode (see settling.h and controller_fmu/settling.py, whose
 * operations and order it follows).
 */
#include <math.h>
#include <string.h>

#include "settling.h"

CTL_API void ctl_settle_design(const CtlCoefficients *c, double T_u, double T_y, int d,
                               double G_plus, double G_minus, double wait, double price,
                               int max_pulses, int slots, CtlSettleDesign *S)
{
    /* table_model.model.steady_state_per_air_mass and conserved_air_weights */
    double p = c->b_u / (c->k_pz * c->Ae_m / c->k_m + 1.0 + c->g_a / c->g_b);
    double per_kg = c->Ae_m * p / c->k_m;          /* [m/kg] */
    double w[4] = {c->k_pz, 0.0, 1.0, c->g_a / c->g_b};
    double scale = per_kg / c->b_u;
    memset(S, 0, sizeof *S);
    for (int i = 0; i < 4; i++) S->gain[i] = scale * w[i];
    for (int i = 0; i < d; i++) S->gain[4 + i] = per_kg * T_u;
    double pulse = T_y / slots;
    S->shift_plus = per_kg * G_plus * pulse;
    S->shift_minus = per_kg * G_minus * pulse;
    double smaller = S->shift_plus < -S->shift_minus ? S->shift_plus : -S->shift_minus;
    S->price = price * (smaller * smaller);
    S->max_pulses = max_pulses;
    int steps = (int)ceil(wait / T_y - 1e-9);
    S->wait = steps > 2 ? steps : 2;
    S->slots = slots;
}

CTL_API void ctl_plan_pulses(double r, double sigma, double shift_plus, double shift_minus,
                             double price, int max_pulses, int *n_plus, int *n_minus)
{
    const double z = FMU_CONST_SETTLE_Z;
    double best = r * r;
    int bi = 0, bj = 0;
    for (int total = 1; total <= max_pulses; total++)
        for (int i = 0; i <= total; i++) {
            int j = total - i;
            double s = i * shift_plus + j * shift_minus;
            double cost = (r + s) * (r + s) + 2.0 * z * sigma * fabs(s) + price * total;
            if (cost < best) { best = cost; bi = i; bj = j; }
        }
    *n_plus = bi;
    *n_minus = bj;
}

static void settle_restart(CtlSettler *t)
{
    t->quiet = 0;
    t->count = 0;
    t->mean = 0.0;
    t->m2 = 0.0;
    t->n_pending = 0;
    memset(t->pending, 0, sizeof t->pending);
}

CTL_API int ctl_settle_decide(const CtlSettleDesign *S, CtlSettler *t, const double *U_law,
                              int n, int has_rest, double rest, double G_plus, double G_minus,
                              double *pulses)
{
    t->acting = 0;
    for (int k = 0; k < n; k++)
        if (U_law[k] != 0.0) {                 /* the law has priority */
            settle_restart(t);
            return 0;
        }
    t->quiet++;
    if (!has_rest) return 0;
    t->count++;
    double delta = rest - t->mean;
    t->mean += delta / t->count;
    t->m2 += delta * (rest - t->mean);
    if (t->n_pending == 0 && t->quiet >= S->wait) {
        double sigma = t->count < 2 ? INFINITY : sqrt(t->m2 / (t->count - 1) / t->count);
        int np, nm, k = 0;
        ctl_plan_pulses(t->mean, sigma, S->shift_plus, S->shift_minus, S->price,
                        S->max_pulses, &np, &nm);
        while (np || nm) {                     /* settling.pulse_sequence */
            if (np) { t->pending[k++] = 1; np--; }
            if (nm) { t->pending[k++] = -1; nm--; }
        }
        t->n_pending = k;
    }
    if (t->n_pending == 0) return 0;
    int out = t->n_pending < S->slots ? t->n_pending : S->slots;
    for (int k = 0; k < S->slots; k++)
        pulses[k] = k < out ? (t->pending[k] > 0 ? G_plus : G_minus) : 0.0;
    int rest_pending[CTL_SETTLE_MAX_PULSES];
    int left = t->n_pending - out;
    memcpy(rest_pending, t->pending + out, (size_t)left * sizeof *rest_pending);
    settle_restart(t);                         /* a new window from this command on */
    memcpy(t->pending, rest_pending, (size_t)left * sizeof *rest_pending);
    t->n_pending = left;
    t->acting = 1;
    return 1;
}
