/*
 * settling.c: the settling mode (see settling.h and controller_fmu/settling.py, whose
 * operations and order it follows).
 */
#include <math.h>
#include <string.h>

#include "settling.h"

CTL_API int ctl_settle_design(const CtlCoefficients *c, double T_u, double T_y, int d,
                              const la_mat *period, const double *R_e, double G_plus,
                              double G_minus, double wait, double price, int max_pulses,
                              int slots, const double (*K)[4], CtlSettleDesign *S,
                              la_work *work)
{
    /* table_model.model.steady_state_per_air_mass and conserved_air_weights */
    /* written without dividing by k_m: k_m = 0 (the air spring alone) is a model too */
    double den = c->k_pz * c->Ae_m + c->k_m * (1.0 + c->g_a / c->g_b);
    double p = c->k_m * c->b_u / den;
    double per_kg = c->Ae_m * c->b_u / den;        /* [m/kg] */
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
    /* steady_state_per_air_mass / per_kg: the rest at 1 m */
    S->equilibrium[0] = per_kg / per_kg;
    S->equilibrium[2] = S->equilibrium[3] = p / per_kg;
    /* the design plant over one pulse slot (the exact ZOH model, as the design's) */
    if (ctl_c2d(c, pulse, S->pulse_A, S->pulse_B, work)) return 1;
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) S->filter_gain[i][j] = K ? K[i][j] : (i == j ? 1.0 : 0.0);
    int n = (int)nearbyint(T_y / T_u);
    S->pulse_delay = d * (slots / n);
    return 0;
}

CTL_API int ctl_outcome_surprises(double before, double sigma_before, double shift,
                                  double after, double sigma_after)
{
    double miss = fabs(after - before - shift);
    return miss > FMU_CONST_SETTLE_Z * hypot(sigma_before, sigma_after)
                  + CTL_GAIN_TOLERANCE * fabs(shift);
}

CTL_API void ctl_shield_reset(CtlShield *h)
{
    memset(h, 0, sizeof *h);
}

/* y = M x, 4 x 4 */
static void mul4(const double M[4][4], const double *x, double *y)
{
    for (int i = 0; i < 4; i++) {
        double s = 0.0;
        for (int k = 0; k < 4; k++) s += M[i][k] * x[k];
        y[i] = s;
    }
}

CTL_API void ctl_shield_measure(const CtlSettleDesign *S, CtlShield *h, int ok,
                                const double *ff)
{
    if (!h->active) return;
    double A[4][4], o[4], g[4];
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) A[i][j] = S->period.a[i][j];   /* A^n */
    mul4(A, h->offset, o);
    mul4(A, h->per_gain, g);
    if (ok) {
        double e[4], f[4], de[4], df[4];
        for (int i = 0; i < 4; i++) {
            e[i] = h->truth[i] - ff[i] - o[i];
            f[i] = h->truth[i] - g[i];
        }
        mul4(S->filter_gain, e, de);
        mul4(S->filter_gain, f, df);
        for (int i = 0; i < 4; i++) { o[i] = o[i] + de[i]; g[i] = g[i] + df[i]; }
    }
    memcpy(h->offset, o, sizeof o);
    memcpy(h->per_gain, g, sizeof g);
}

CTL_API void ctl_shield_advance(const CtlSettleDesign *S, CtlShield *h, const double *pulses)
{
    if (pulses) h->active = 1;
    if (!h->active) return;
    int L = S->pulse_delay;
    for (int k = 0; k < S->slots; k++) {
        double u = pulses ? pulses[k] : 0.0, acting = u, next[4];
        if (L > 0) {
            acting = h->line[0];
            memmove(h->line, h->line + 1, (size_t)(L - 1) * sizeof *h->line);
            h->line[L - 1] = u;
        }
        mul4(S->pulse_A, h->truth, next);
        for (int i = 0; i < 4; i++) h->truth[i] = next[i] + S->pulse_B[i] * acting;
    }
}

CTL_API void ctl_shield_deviation(const CtlShield *h, double error, double *out)
{
    for (int i = 0; i < 4; i++) out[i] = h->offset[i] + error * h->per_gain[i];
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
            t->has_check = 0;                  /* a new disturbance */
            memset(t->check, 0, sizeof t->check);
            t->down = 0;
            return 0;
        }
    t->quiet++;
    window_add(S, &t->window, y, delay);
    if (!y) return 0;
    if (t->n_pending == 0 && t->quiet >= S->wait && !t->down) {
        double rest, sigma;
        int np = 0, nm = 0, k = 0;
        int estimated = ctl_rest_estimate(S, &t->window, &rest, &sigma) == 0;
        if (estimated && t->has_check && isfinite(sigma)) {
            /* the last plan's outcome against the gain tolerance */
            t->down = ctl_outcome_surprises(t->check[0], t->check[1], t->check[2], rest, sigma);
            t->has_check = 0;
            memset(t->check, 0, sizeof t->check);
        }
        if (estimated && !t->down)
            ctl_plan_pulses(rest, sigma, S->shift_plus, S->shift_minus, S->price,
                            S->max_pulses, S->slots, &np, &nm);
        if (np + nm > 0) {
            t->has_check = 1;
            t->check[0] = rest;
            t->check[1] = sigma;
            t->check[2] = np * S->shift_plus + nm * S->shift_minus;
        }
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
