/*
 * settling.c: the settling mode (see settling.h and controller_fmu/settling.py, whose
 * operations and order it follows).
 */
#include <math.h>
#include <string.h>

#include "settling.h"

CTL_API void ctl_settle_design(const CtlCoefficients *c, double T_u, double T_y, int d,
                               const la_mat *period, const double *R_e, double G_plus,
                               double G_minus, double wait, double price, int max_pulses,
                               int slots, CtlSettleDesign *S)
{
    /* table_model.model.steady_state_per_air_mass and conserved_air_weights */
    double p = c->b_u / (c->k_pz * c->Ae_m / c->k_m + 1.0 + c->g_a / c->g_b);
    double per_kg = c->Ae_m * p / c->k_m;          /* [m/kg] */
    double w[4] = {c->k_pz, 0.0, 1.0, c->g_a / c->g_b};
    double scale = per_kg / c->b_u;
    memset(S, 0, sizeof *S);
    for (int i = 0; i < 4; i++) S->gain[i] = scale * w[i];
    for (int i = 0; i < d; i++) S->gain[4 + i] = per_kg * T_u;
    S->period = *period;
    for (int i = 0; i < 4; i++) S->noise[i] = sqrt(R_e[i]);
    double pulse = T_y / slots;
    S->shift_plus = per_kg * G_plus * pulse;
    S->shift_minus = per_kg * G_minus * pulse;
    double smaller = S->shift_plus < -S->shift_minus ? S->shift_plus : -S->shift_minus;
    S->price = price * (smaller * smaller);
    S->d = d;
    S->max_pulses = max_pulses;
    int steps = (int)ceil(wait / T_y - 1e-9);
    S->wait = steps > 2 ? steps : 2;
    S->slots = slots;
}

static double plan_cost(double r, double sigma, double s, int pulses, double price)
{
    return (r + s) * (r + s) + 2.0 * FMU_CONST_SETTLE_Z * sigma * fabs(s) + price * pulses;
}

CTL_API void ctl_plan_pulses(double r, double sigma, double shift_plus, double shift_minus,
                             double price, int max_pulses, int max_net, int *n_plus,
                             int *n_minus)
{
    *n_plus = 0;
    *n_minus = 0;
    if (isinf(sigma)) return;
    /* the continuous minimiser of the strictly convex cost; two integers around it */
    double lean = FMU_CONST_SETTLE_Z * sigma;
    double s_star = -r - lean > 0.0 ? -r - lean : (-r + lean < 0.0 ? -r + lean : 0.0);
    double step = shift_plus - shift_minus;
    double best = r * r;
    for (int total = 1; total <= max_pulses; total++) {
        /* the n_plus with |n_plus - n_minus| <= max_net; the continuous best clipped */
        int low = (total - max_net + 1) / 2 > 0 ? (total - max_net + 1) / 2 : 0;
        int high = (total + max_net) / 2 < total ? (total + max_net) / 2 : total;
        if (total - max_net < 0) low = 0;
        double f = floor((s_star - total * shift_minus) / step);
        int lo = f < low ? low : (f > high ? high : (int)f);
        int hi = lo + 1 > high ? high : lo + 1;
        for (int i = lo; i <= hi; i++) {
            int j = total - i;
            double cost = plan_cost(r, sigma, i * shift_plus + j * shift_minus, total, price);
            if (cost < best) { best = cost; *n_plus = i; *n_minus = j; }
        }
    }
}

/* 4 x 4 Cholesky L L' = A; 0 if positive definite. */
static int cholesky4(const double A[4][4], double L[4][4])
{
    memset(L, 0, 16 * sizeof(double));
    for (int i = 0; i < 4; i++)
        for (int j = 0; j <= i; j++) {
            double s = A[i][j];
            for (int k = 0; k < j; k++) s -= L[i][k] * L[j][k];
            if (i == j) {
                if (!(s > 0.0) || !isfinite(s)) return 1;
                L[i][i] = sqrt(s);
            } else {
                L[i][j] = s / L[j][j];
            }
        }
    return 0;
}

/* (L L')^-1 b: forward, then back substitution */
static void cho_solve4(const double L[4][4], const double *b, double *x)
{
    for (int i = 0; i < 4; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++) s -= L[i][k] * x[k];
        x[i] = s / L[i][i];
    }
    for (int i = 3; i >= 0; i--) {
        double s = x[i];
        for (int k = i + 1; k < 4; k++) s -= L[k][i] * x[k];
        x[i] = s / L[i][i];
    }
}

CTL_API int ctl_rest_estimate(const CtlSettleDesign *S, const CtlRestWindow *w, double *rest,
                              double *sigma)
{
    double L[4][4], x0[4], h[4], v[4];
    if (w->count < 1 || cholesky4(w->info, L)) return 1;
    for (int i = 0; i < 4; i++) h[i] = S->gain[i] * S->noise[i];
    cho_solve4(L, w->vector, x0);
    double r = w->rest_delay, fit = 0.0, var = 0.0;
    for (int i = 0; i < 4; i++) { r += h[i] * x0[i]; fit += w->vector[i] * x0[i]; }
    *rest = r;
    if (w->count < 2) { *sigma = INFINITY; return 0; }
    double scale = w->squares - fit;
    scale = (scale > 0.0 ? scale : 0.0) / (4.0 * w->count - 4.0);
    cho_solve4(L, h, v);
    for (int i = 0; i < 4; i++) var += h[i] * v[i];
    *sigma = sqrt(scale * var);
    return 0;
}

/* RestEstimator.add */
static void window_add(const CtlSettleDesign *S, CtlRestWindow *w, const double *y,
                       const double *delay)
{
    int N = 4 + S->d;
    if (!w->started) {
        memset(w->response, 0, sizeof w->response);
        for (int i = 0; i < 4; i++) w->response[i][i] = 1.0;
        w->rest_delay = 0.0;
        for (int i = 0; i < S->d; i++) {
            w->response[4 + i][4] = delay[i];
            w->rest_delay += S->gain[4 + i] * delay[i];
        }
        w->started = 1;
    } else {
        double next[LA_MAX][5];
        for (int i = 0; i < N; i++)
            for (int c = 0; c < 5; c++) {
                double s = 0.0;
                for (int k = 0; k < N; k++) s += S->period.a[i][k] * w->response[k][c];
                next[i][c] = s;
            }
        memcpy(w->response, next, (size_t)N * sizeof next[0]);   /* rows >= N stay 0 */
    }
    if (!y) return;
    double phi[4][4], e[4];
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) phi[i][j] = w->response[i][j] / S->noise[i] * S->noise[j];
        e[i] = (y[i] - w->response[i][4]) / S->noise[i];
    }
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) {
            double s = 0.0;
            for (int k = 0; k < 4; k++) s += phi[k][i] * phi[k][j];
            w->info[i][j] += s;
        }
        double s = 0.0;
        for (int k = 0; k < 4; k++) s += phi[k][i] * e[k];
        w->vector[i] += s;
    }
    double ss = 0.0;
    for (int i = 0; i < 4; i++) ss += e[i] * e[i];
    w->squares += ss;
    w->count++;
}

static void settle_restart(CtlSettler *t)
{
    t->quiet = 0;
    memset(&t->window, 0, sizeof t->window);
    t->n_pending = 0;
    memset(t->pending, 0, sizeof t->pending);
}

CTL_API int ctl_settle_decide(const CtlSettleDesign *S, CtlSettler *t, const double *U_law,
                              int n, const double *y, const double *delay, double G_plus,
                              double G_minus, double *pulses)
{
    t->acting = 0;
    for (int k = 0; k < n; k++)
        if (U_law[k] != 0.0) {                 /* the law has priority */
            settle_restart(t);
            return 0;
        }
    t->quiet++;
    window_add(S, &t->window, y, delay);
    if (!y) return 0;
    if (t->n_pending == 0 && t->quiet >= S->wait) {
        double rest, sigma;
        int np = 0, nm = 0, k = 0;
        if (ctl_rest_estimate(S, &t->window, &rest, &sigma) == 0)
            ctl_plan_pulses(rest, sigma, S->shift_plus, S->shift_minus, S->price,
                            S->max_pulses, S->slots, &np, &nm);
        /* settling.pulse_sequence: the unpaired pulses, then the pairs +- -+ +- ... */
        int pairs = np < nm ? np : nm, sign = np > nm ? 1 : -1;
        for (int s = 0; s < np + nm - 2 * pairs; s++) t->pending[k++] = sign;
        for (int p = 0; p < pairs; p++) {
            t->pending[k++] = p % 2 == 0 ? 1 : -1;
            t->pending[k++] = p % 2 == 0 ? -1 : 1;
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
