/*
 * laws.c: the control laws (see laws.h and controller_fmu/laws.py).
 *
 * The decision runs in microseconds: no design work, no allocation; the exact
 * search enumerates the 3^n candidates on the fly and the gradient walk keeps
 * its path (at most 3^n + 1 points) as base-3 codes on the stack.
 */
#include <math.h>
#include <string.h>

#include "laws.h"

CTL_API double ctl_quantize(double sigma, double G_plus, double G_minus)
{
    if (sigma >= 0.5 * G_plus) return G_plus;
    if (sigma <= 0.5 * G_minus) return G_minus;
    return 0.0;
}

/* lin = 2 Y' x */
static void linear_term(const CtlDesign *D, const double *x, double *lin)
{
    for (int k = 0; k < D->n; k++) {
        double s = 0.0;
        for (int i = 0; i < D->N; i++) s += D->Y[i][k] * x[i];
        lin[k] = 2.0 * s;
    }
}

/* J(U) = lin' U + U' X U */
static double cost(const CtlDesign *D, const double *U, const double *lin)
{
    int n = D->n;
    double a = 0.0, b = 0.0;
    for (int k = 0; k < n; k++) a += lin[k] * U[k];
    for (int j = 0; j < n; j++) {
        double c = 0.0;
        for (int i = 0; i < n; i++) c += U[i] * D->X[i][j];
        b += c * U[j];
    }
    return a + b;
}

/* Cost of a level vector as laws.gradient_search computes it (skipping zeros). */
static double cost_idx(const CtlDesign *D, const int *idx, const double *levels,
                       const double *lin)
{
    int n = D->n;
    double U[CTL_NMAX], total = 0.0;
    for (int j = 0; j < n; j++) U[j] = levels[idx[j] + 1];
    for (int r = 0; r < n; r++) {
        if (U[r] == 0.0) continue;
        double s = 0.0;
        for (int c = 0; c < n; c++) s += D->X[r][c] * U[c];
        total += U[r] * (lin[r] + s);
    }
    return total;
}

static void gradient_of(const CtlDesign *D, const int *idx, const double *levels,
                        const double *lin, double *g)
{
    int n = D->n;
    for (int k = 0; k < n; k++) g[k] = lin[k];
    for (int j = 0; j < n; j++)
        if (idx[j]) {
            double u2 = 2.0 * levels[idx[j] + 1];
            for (int k = 0; k < n; k++) g[k] = g[k] + u2 * D->X[j][k];
        }
}

static int encode(int n, const int *idx)
{
    int c = 0;
    for (int j = 0; j < n; j++) c = 3 * c + (idx[j] + 1);
    return c;
}

static void decode(int n, int code, int *idx)
{
    for (int j = n - 1; j >= 0; j--) { idx[j] = code % 3 - 1; code /= 3; }
}

/* 3^n for the largest n of the build: the search visits at most 3^n sequences. A build
 * of model.c knows its largest n (N_BUILT: the joint rules keep n <= N_BUILT), so the
 * path on the stack is 82 entries for N_BUILT = 4 instead of 6562 (13 KiB, more than a
 * microcontroller's decision may take: docs/embedded.md); elsewhere CTL_NMAX. */
#if defined(FMU_OPTION_N_BUILT) && FMU_OPTION_N_BUILT >= 1 && FMU_OPTION_N_BUILT < CTL_NMAX
#define CTL_SEARCH_NMAX FMU_OPTION_N_BUILT
#else
#define CTL_SEARCH_NMAX CTL_NMAX
#endif
#define CTL_POW3(k) ((k) <= 1 ? 3 : (k) == 2 ? 9 : (k) == 3 ? 27 : (k) == 4 ? 81 : (k) == 5 ? 243 \
                     : (k) == 6 ? 729 : (k) == 7 ? 2187 : 6561)
#define CTL_POW3_NMAX CTL_POW3(CTL_SEARCH_NMAX)

static int gradient_search(const CtlDesign *D, const double *lin, double G_plus,
                           double G_minus, int step4_range, double *U)
{
    int n = D->n;
    const double levels[3] = {G_minus, 0.0, G_plus};
    unsigned short path[CTL_POW3_NMAX + 1];
    int idx[CTL_NMAX], nxt[CTL_NMAX], cand_lo = 0, cand_hi = 0, pair = 0;
    double g[CTL_NMAX];
    int limit = 1;
    for (int j = 0; j < n; j++) { limit *= 3; idx[j] = 0; }
    int len = 1, iterations = 0;
    path[0] = (unsigned short)encode(n, idx);
    int cand_a = path[0], cand_b = -1;           /* the candidates of Step 3 */
    for (int k = 0; k < n; k++) g[k] = lin[k];
    while (iterations < limit) {                 /* Step 2 */
        int same = 1;
        for (int j = 0; j < n; j++) {
            int t = idx[j] + (g[j] < 0) - (g[j] > 0);
            nxt[j] = (t >= -1 && t <= 1) ? t : idx[j];
            if (nxt[j] != idx[j]) same = 0;
        }
        iterations++;
        if (same) break;                          /* nothing can move */
        int code = encode(n, nxt);
        if (len >= 2 && code == path[len - 2]) {  /* the paper's U^{l+1} = U^{l-1} */
            cand_a = path[len - 1];
            cand_b = code;
            pair = 1;
            break;
        }
        int seen = -1;
        for (int p = 0; p < len; p++)
            if (path[p] == code) { seen = p; break; }
        if (seen >= 0) {                          /* a longer cycle */
            cand_lo = seen;
            cand_hi = len;
            pair = 2;
            break;
        }
        path[len++] = (unsigned short)code;
        memcpy(idx, nxt, sizeof idx);
        cand_a = code;
        gradient_of(D, idx, levels, lin, g);
    }
    /* Step 3: the better candidate (the first on ties, like min()). */
    int best_code = cand_a;
    if (pair == 1) {
        int ia[CTL_NMAX], ib[CTL_NMAX];
        decode(n, cand_a, ia);
        decode(n, cand_b, ib);
        if (cost_idx(D, ib, levels, lin) < cost_idx(D, ia, levels, lin)) best_code = cand_b;
    } else if (pair == 2 && cand_hi - cand_lo > 1) {
        int ic[CTL_NMAX];
        decode(n, path[cand_lo], ic);
        double best = cost_idx(D, ic, levels, lin);
        best_code = path[cand_lo];
        for (int p = cand_lo + 1; p < cand_hi; p++) {
            decode(n, path[p], ic);
            double c = cost_idx(D, ic, levels, lin);
            if (c < best) { best = c; best_code = path[p]; }
        }
    } else if (pair == 2) {
        best_code = path[cand_lo];
    }
    decode(n, best_code, idx);
    /* Step 4: shift single elements in their descent direction while J decreases;
     * shifting element j by delta changes J by exactly delta (g_j + X_jj delta). */
    gradient_of(D, idx, levels, lin, g);
    int first = step4_range == CTL_STEP4_ALL ? 0 : 1;
    for (;;) {
        double best = 0.0, best_delta = 0.0;
        int best_j = -1;
        for (int j = first; j < n; j++) {
            int target = idx[j] + (g[j] < 0) - (g[j] > 0);
            if (target == idx[j] || target < -1 || target > 1) continue;
            double delta = levels[target + 1] - levels[idx[j] + 1];
            double change = delta * (g[j] + D->X[j][j] * delta);
            if (change < best) { best = change; best_j = j; best_delta = delta; }
        }
        if (best_j < 0) break;
        idx[best_j] += (best_delta > 0) - (best_delta < 0);
        for (int k = 0; k < n; k++) g[k] = g[k] + 2.0 * best_delta * D->X[best_j][k];
    }
    for (int j = 0; j < n; j++) U[j] = levels[idx[j] + 1];
    return iterations;
}

static void exact_search(const CtlDesign *D, const double *lin, double G_plus, double G_minus,
                         double *U)
{
    int n = D->n, total = 1;
    const double order[3] = {0.0, G_minus, G_plus};   /* zero first: ties keep 0 */
    for (int j = 0; j < n; j++) total *= 3;
    double best = INFINITY, C[CTL_NMAX];
    int best_k = 0;
    for (int k = 0; k < total; k++) {
        int code = k;
        for (int j = n - 1; j >= 0; j--) { C[j] = order[code % 3]; code /= 3; }
        double q = 0.0, l = 0.0;
        for (int i = 0; i < n; i++) {
            double r = 0.0;
            for (int j = 0; j < n; j++) r += D->X[i][j] * C[j];
            q += C[i] * r;
        }
        for (int j = 0; j < n; j++) l += C[j] * lin[j];
        double c = l + q;
        if (c < best) { best = c; best_k = k; }
    }
    for (int j = n - 1; j >= 0; j--) { U[j] = order[best_k % 3]; best_k /= 3; }
}

static void continuous_search(const CtlDesign *D, const double *lin, double *U)
{
    int n = D->n, piv[LA_MAX];
    double Xs[CTL_NMAX * CTL_NMAX], bs[CTL_NMAX];
    la_view X = {Xs, CTL_NMAX}, b = {bs, 1};
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) LA_AT(X, i, j) = D->X[i][j];
        LA_AT(b, i, 0) = -0.5 * lin[i];
    }
    la_lu(n, X, piv);
    la_lu_solve(n, X, piv, 1, b);
    for (int i = 0; i < n; i++) U[i] = LA_AT(b, i, 0);
}

CTL_API void ctl_mpc_decision(const CtlDesign *D, const double *x, int search, double G_plus,
                              double G_minus, double dV_threshold, int step4_range,
                              CtlDecision *out)
{
    double lin[CTL_NMAX];
    int n = D->n;
    memset(out, 0, sizeof *out);
    linear_term(D, x, lin);
    if (search == CTL_SEARCH_GRADIENT)
        out->iterations = gradient_search(D, lin, G_plus, G_minus, step4_range, out->U_opt);
    else if (search == CTL_SEARCH_EXACT)
        exact_search(D, lin, G_plus, G_minus, out->U_opt);
    else
        continuous_search(D, lin, out->U_opt);
    out->J = cost(D, out->U_opt, lin);
    out->dV = out->J + ctl_quadratic(D->N, &D->W, x);
    out->branch = out->J <= 0.0 && out->dV < dV_threshold;
    for (int j = 0; j < n; j++) out->U[j] = out->branch ? out->U_opt[j] : 0.0;
    out->V = ctl_quadratic(D->N, &D->P, x);
}

CTL_API void ctl_conventional_decision(const CtlDesign *D, const double *x, double G_plus,
                                       double G_minus, double dV_threshold, int continuous,
                                       CtlDecision *out)
{
    int N = D->N;
    double sigma = 0.0, xn[LA_MAX];
    memset(out, 0, sizeof *out);
    for (int i = 0; i < N; i++) sigma += D->F[i] * x[i];
    sigma = -sigma;
    double u = continuous ? sigma : ctl_quantize(sigma, G_plus, G_minus);
    for (int i = 0; i < N; i++) {
        double s = 0.0;
        for (int j = 0; j < N; j++) s += D->At.a[i][j] * x[j];
        xn[i] = s + D->Bt[i] * u;
    }
    out->V = ctl_quadratic(N, &D->P, x);
    out->dV = ctl_quadratic(N, &D->P, xn) - out->V;
    /* W = A~' P A~ - P for n = 1 (the conventional law is single rate) */
    out->J = out->dV - ctl_quadratic(N, &D->W, x);
    out->branch = out->dV < dV_threshold;
    out->U_opt[0] = u;
    out->U[0] = out->branch ? u : 0.0;
}
