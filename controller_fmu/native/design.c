/*
 * design.c: the controller's design (see design.h), step by step as
 * controller_fmu/design.py and controller_fmu/estimator.py compute it.
 */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "design.h"

/* max |R_ij| / M_ij, M the magnitude of the terms R is computed from (relative_residual
 * in design.py): 0 where R_ij = 0, NaN counts as infinite. */
static double relative_residual(int n, const la_mat *R, const la_mat *M)
{
    double worst = 0.0;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double r = fabs(R->a[i][j]);
            if (r == 0.0) continue;
            double e = r / M->a[i][j];
            if (isnan(e)) e = INFINITY;
            if (e > worst) worst = e;
        }
    return worst;
}

/* Largest acceptable relative residual of an n-state solution (residual_bound). */
static double residual_bound(int n) { return CTL_RESIDUAL_ULPS * n * DBL_EPSILON; }

/* Refuse a solution whose refined relative residual is above residual_bound
 * (check_accuracy in design.py, the same text). Returns 1 (why written) or 0. */
static int inaccurate(const char *what, double residual, int n, char *why, size_t why_size)
{
    double bound = residual_bound(n);
    if (residual <= bound) return 0;
    snprintf(why, why_size, "%s is inaccurate: relative residual %.3g after Newton refinement, "
             "above %.3g (%d x %d states x eps); the problem is too ill-conditioned for double "
             "precision, or has no stabilizing solution", what, residual, bound,
             CTL_RESIDUAL_ULPS, n);
    return 1;
}

/* One Newton step of an equation: the relative residual of X and, if it can be
 * computed, the correction E (*has_E = 1). */
typedef double (*newton_step)(const void *ctx, const la_mat *X, la_mat *E, int *has_E);

/* Newton (Kleinman-Hewer) corrections while the relative residual decreases, at most
 * CTL_NEWTON_STEPS (newton_refine in design.py). X: the solver's solution in, the best
 * iterate out. Returns its relative residual. */
static double newton_refine(int n, const void *ctx, newton_step step, la_mat *X)
{
    la_mat E = {{{0}}}, En = {{{0}}}, Xn = {{{0}}};
    int has = 0, has_n = 0;
    double rho = step(ctx, X, &E, &has);
    for (int k = 0; k < CTL_NEWTON_STEPS && has && rho > 0.0; k++) {
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                Xn.a[i][j] = 0.5 * ((X->a[i][j] + E.a[i][j]) + (X->a[j][i] + E.a[j][i]));
        double rho_n = step(ctx, &Xn, &En, &has_n);
        if (!(rho_n < rho)) break;
        *X = Xn;
        E = En;
        rho = rho_n;
        has = has_n;
    }
    return rho;
}

static void symmetrize(int n, la_mat *X)
{
    for (int i = 0; i < n; i++)
        for (int j = i; j < n; j++) X->a[i][j] = X->a[j][i] = 0.5 * (X->a[i][j] + X->a[j][i]);
}

/* |X| entry by entry */
static void abs_of(int n, const la_mat *X, la_mat *Y)
{
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) Y->a[i][j] = fabs(X->a[i][j]);
}

static double spectral_radius(int n, const la_mat *A)
{
    double wr[LA_MAX], wi[LA_MAX], rho = 0.0;
    if (la_eigenvalues(n, A, wr, wi)) return NAN;
    for (int i = 0; i < n; i++) {
        double r = hypot(wr[i], wi[i]);
        if (r > rho) rho = r;
    }
    return rho;
}

/* y = x' M x */
static double quad(int n, const la_mat *M, const double *x)
{
    double s = 0.0;
    for (int j = 0; j < n; j++) {
        double c = 0.0;
        for (int i = 0; i < n; i++) c += x[i] * M->a[i][j];
        s += c * x[j];
    }
    return s;
}

/* The exact ZOH model over T seconds: the balanced exponential of [[A_c, B_c], [0, 0]] T
 * (la_zoh, the one the plant uses; c2d_zoh in Python). Returns 0, or 1 if it is not
 * finite. */
CTL_API int ctl_c2d(const CtlCoefficients *c, double T, double A[4][4], double B[4])
{
    la_mat Ac = {{{0}}}, Bc = {{{0}}}, Ad = {{{0}}}, Bd = {{{0}}};
    const double rows[4][4] = {{0.0, 1.0, 0.0, 0.0},
                               {-c->k_m, -c->c_m, c->Ae_m, 0.0},
                               {0.0, -c->k_pz, -c->g_a, c->g_a},
                               {0.0, 0.0, c->g_b, -c->g_b}};
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) Ac.a[i][j] = rows[i][j];
    Bc.a[2][0] = c->b_u;
    if (la_zoh(4, 1, &Ac, &Bc, T, &Ad, &Bd)) return 1;
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) A[i][j] = Ad.a[i][j];
        B[i] = Bd.a[i][0];
    }
    return 0;
}

static void augment(CtlDesign *D)
{
    int N = D->N;
    la_zero(&D->At);
    memset(D->Bt, 0, sizeof D->Bt);
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) D->At.a[i][j] = D->A[i][j];
        D->At.a[i][4] = D->B[i];          /* the oldest stored input acts now */
    }
    for (int k = 4; k < N - 1; k++) D->At.a[k][k + 1] = 1.0;
    D->Bt[N - 1] = 1.0;
}

/* The control Riccati equation in the balanced basis, Q diagonal. */
typedef struct {
    int n;
    const la_mat *A;
    const double *b;
    const double *q;
    double R;
} RiccatiCtx;

/* Res = A' S A - S - G' G / (R + B' S B) + Q with G = B' S A, and the gain K = G / (R +
 * B' S B); M (if not NULL) the magnitude |A|' |S| |A| + |S| + |G|' |G| / (R + B' S B) + |Q|,
 * |G| = |B|' |S| |A| (riccati_residual in design.py). */
static void riccati_terms(const RiccatiCtx *c, const la_mat *S, la_mat *Res, la_mat *M,
                          double *K)
{
    int n = c->n;
    la_mat SA = {{{0}}}, ASA = {{{0}}};
    double Sb[LA_MAX], den = 0.0;
    la_mul(n, n, n, S, c->A, &SA);
    la_mul_tn(n, n, n, c->A, &SA, &ASA);
    for (int i = 0; i < n; i++) {
        Sb[i] = 0.0;
        for (int k = 0; k < n; k++) Sb[i] += S->a[i][k] * c->b[k];
    }
    for (int k = 0; k < n; k++) den += c->b[k] * Sb[k];
    den += c->R;
    double G[LA_MAX];
    for (int j = 0; j < n; j++) {
        G[j] = 0.0;
        for (int k = 0; k < n; k++) G[j] += c->b[k] * SA.a[k][j];
        K[j] = G[j] / den;
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            Res->a[i][j] = ASA.a[i][j] - S->a[i][j] - G[i] * K[j] + (i == j ? c->q[i] : 0.0);
    if (!M) return;
    la_mat aA = {{{0}}}, aS = {{{0}}}, T = {{{0}}};
    double aG[LA_MAX];
    abs_of(n, c->A, &aA);
    abs_of(n, S, &aS);
    la_mul(n, n, n, &aS, &aA, &T);
    la_mul_tn(n, n, n, &aA, &T, M);
    for (int j = 0; j < n; j++) {
        aG[j] = 0.0;
        for (int k = 0; k < n; k++) aG[j] += fabs(c->b[k]) * T.a[k][j];
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            M->a[i][j] += aS.a[i][j] + aG[i] * aG[j] / fabs(den) + (i == j ? fabs(c->q[i]) : 0.0);
}

/* newton_step of the control Riccati equation: E solves Acl' E Acl - E + Res = 0 with
 * Acl = A - B K, if Acl is Schur stable. */
static double riccati_step(const void *ctx, const la_mat *S, la_mat *E, int *has_E)
{
    const RiccatiCtx *c = ctx;
    int n = c->n;
    la_mat Res = {{{0}}}, M = {{{0}}}, Acl = {{{0}}};
    double K[LA_MAX];
    riccati_terms(c, S, &Res, &M, K);
    double rho = relative_residual(n, &Res, &M);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) Acl.a[i][j] = c->A->a[i][j] - c->b[i] * K[j];
    symmetrize(n, &Res);
    *has_E = spectral_radius(n, &Acl) < 1.0 && la_stein(n, &Acl, &Res, E) == 0;
    return rho;
}

/* The words of a message about a mode no weight sees (unseen_mode_text in design.py). */
typedef struct {
    const char *head, *name, *states, *tail, *otherwise;
} UnseenText;

/* The dual PBH test (unit_circle_modes_unseen in design.py): a mode of A on the unit
 * circle that the weight diag(w)^2 does not see, [A - lambda I; diag(w)] singular to
 * rtol. If there is one, writes "<head> the mode at <lambda><mid>; one of <name>[j], ...
 * <states> <tail>" (the weights that would see it) or "...; <otherwise>" into why and
 * returns 1; else 0. */
static int unseen_mode(int n, const la_mat *A, const double *w, double rtol,
                       const UnseenText *t, const char *mid, char *why, size_t why_size)
{
    double wr[LA_MAX], wi[LA_MAX], lo, scale;
    la_pbh_weight_sigma(n, A, w, 0.0, 0.0, &lo, &scale);
    if (la_eigenvalues(n, A, wr, wi)) {
        snprintf(why, why_size, "the eigenvalues of the design model did not converge");
        return 1;
    }
    for (int k = 0; k < n; k++) {
        double r = hypot(wr[k], wi[k]), hi;
        if (!(fabs(r - 1.0) <= CTL_UNIT_CIRCLE_TOL)) continue;
        la_pbh_weight_sigma(n, A, w, wr[k], wi[k], &lo, &hi);
        if (!(lo < rtol * scale)) continue;
        size_t used = (size_t)snprintf(why, why_size, "%s the mode at %.6g%+.6gj (|z| = %.6g)%s; ",
                                       t->head, wr[k], wi[k], r, mid);
        int fixes = 0;
        for (int j = 0; j < n && used < why_size; j++) {
            double w2[LA_MAX] = {0};
            for (int i = 0; i < n; i++) w2[i] = i == j ? scale : w[i];
            la_pbh_weight_sigma(n, A, w2, wr[k], wi[k], &lo, &hi);
            if (lo >= rtol * scale)
                used += (size_t)snprintf(why + used, why_size - used, "%s%s[%d]",
                                         fixes++ ? ", " : "one of ", t->name, j + 1);
        }
        if (used < why_size) {
            if (fixes) snprintf(why + used, why_size - used, " %s %s", t->states, t->tail);
            else snprintf(why + used, why_size - used, "%s", t->otherwise);
        }
        return 1;
    }
    return 0;
}

static int lq_gain(const CtlDesignInput *in, CtlDesign *D, char *why, size_t why_size)
{
    int N = D->N;
    double s[LA_MAX];
    la_mat Ah = {{{0}}}, G = {{{0}}}, Qh = {{{0}}}, Sh = {{{0}}};
    double Bh[LA_MAX] = {0};
    la_balance(N, &D->At, s);
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < N; j++) Ah.a[i][j] = D->At.a[i][j] / s[i] * s[j];
        Bh[i] = D->Bt[i] / s[i];
        Qh.a[i][i] = in->q[i] * (s[i] * s[i]);
    }
    /* PBH test: every eigenvalue on or outside the unit circle must be controllable. */
    double wr[LA_MAX], wi[LA_MAX], smin, scale;
    la_pbh_sigma(N, &Ah, Bh, 0.0, 0.0, &smin, &scale);
    if (la_eigenvalues(N, &Ah, wr, wi)) {
        snprintf(why, why_size, "the eigenvalues of the design model did not converge");
        return 1;
    }
    for (int k = 0; k < N; k++) {
        double r = hypot(wr[k], wi[k]);
        if (r >= 1.0 - CTL_UNIT_CIRCLE_TOL) {
            double lo, hi;
            la_pbh_sigma(N, &Ah, Bh, wr[k], wi[k], &lo, &hi);
            if (lo < CTL_PBH_RTOL * scale) {
                snprintf(why, why_size, "the design model is not stabilizable: the mode at "
                         "(%.6g%+.6gj) (|z| = %.6g) cannot be reached by the input (check b_u, and "
                         "k_m, c_m, Ae_m, k_pz, g_a, g_b, which carry it)",
                         wr[k], wi[k], r);
                return 1;
            }
        }
    }
    /* Q must see every mode on the unit circle. With a zero weight on every state such a
     * mode moves there is no stabilizing solution, although the numerics may find one:
     * the air's integrator, which rounding puts just inside the circle, gives S = 0. */
    double w[LA_MAX] = {0};
    for (int i = 0; i < N; i++) w[i] = sqrt(fabs(Qh.a[i][i]));
    const UnseenText zero = {"the LQ design has no stabilizing solution: Q does not weight", "q",
                             "(the states it moves)", "must be > 0",
                             "q must weight a state it moves"};
    const UnseenText little = {"the LQ design has no accurate stabilizing solution: Q weights",
                               "q", "(the states it moves)", "must be larger",
                               "q must weight a state it moves"};
    if (unseen_mode(N, &Ah, w, residual_bound(N), &zero, "", why, why_size)) return 1;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) G.a[i][j] = Bh[i] * Bh[j] / in->R;
    if (la_dare_sda(N, &Ah, &G, &Qh, &Sh)) {
        /* A weight too small for an accurate solution is named when the solve fails. */
        if (unseen_mode(N, &Ah, w, CTL_PBH_RTOL, &little, " too little", why, why_size)) return 1;
        snprintf(why, why_size, "the design model is not stabilizable with this Q and R "
                 "(the Riccati iteration did not converge)");
        return 1;
    }
    /* Newton (Kleinman-Hewer) corrections of the doubling's S, as design.py refines
     * control.dlqr's: the doubling alone leaves relative residuals up to ~1e-8 for
     * weights like Eq. 28's with long delay lines. */
    double qh[LA_MAX];
    for (int i = 0; i < N; i++) qh[i] = Qh.a[i][i];
    RiccatiCtx ctx = {N, &Ah, Bh, qh, in->R};
    symmetrize(N, &Sh);
    double ric = newton_refine(N, &ctx, riccati_step, &Sh);
    D->riccati_residual = ric;
    double Kh[LA_MAX];
    la_mat Res = {{{0}}};
    riccati_terms(&ctx, &Sh, &Res, NULL, Kh);
    for (int j = 0; j < N; j++) D->F[j] = Kh[j] / s[j];
    la_mat Acl = {{{0}}};
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) Acl.a[i][j] = D->At.a[i][j] - D->Bt[i] * D->F[j];
    double rho = spectral_radius(N, &Acl);
    D->radius = rho;
    if (!(rho < 1.0 && ric <= residual_bound(N))) {
        char mid[160];
        snprintf(mid, sizeof mid, " too little (relative residual %.3g after Newton refinement, "
                 "closed-loop spectral radius %.6g)", ric, rho);
        if (unseen_mode(N, &Ah, w, CTL_PBH_RTOL, &little, mid, why, why_size)) return 1;
    }
    if (!(rho < 1.0)) {
        snprintf(why, why_size, "the LQ closed loop is not Schur stable (spectral radius %.6g)",
                 rho);
        return 1;
    }
    return 0;
}

/* The Lyapunov equation A' P A - P + Q = 0 (Eq. 10) in the balanced basis. */
typedef struct {
    int n;
    const la_mat *A, *Q;
} LyapunovCtx;

/* newton_step of the Lyapunov equation: the residual, its magnitude |A|' |P| |A| + |P| +
 * |Q| (lyapunov_residual in design.py), and E of the same equation with the residual. */
static double lyapunov_step(const void *ctx, const la_mat *P, la_mat *E, int *has_E)
{
    const LyapunovCtx *c = ctx;
    int n = c->n;
    la_mat T = {{{0}}}, Res = {{{0}}}, M = {{{0}}}, aA = {{{0}}}, aP = {{{0}}};
    la_mul(n, n, n, P, c->A, &T);
    la_mul_tn(n, n, n, c->A, &T, &Res);
    abs_of(n, c->A, &aA);
    abs_of(n, P, &aP);
    la_mul(n, n, n, &aP, &aA, &T);
    la_mul_tn(n, n, n, &aA, &T, &M);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            Res.a[i][j] += c->Q->a[i][j] - P->a[i][j];
            M.a[i][j] += aP.a[i][j] + fabs(c->Q->a[i][j]);
        }
    double rho = relative_residual(n, &Res, &M);
    symmetrize(n, &Res);
    *has_E = la_stein(n, c->A, &Res, E) == 0;
    return rho;
}

static int lyapunov_matrix(CtlDesign *D, char *why, size_t why_size)
{
    int N = D->N;
    la_mat Acl = {{{0}}}, Ah = {{{0}}}, Qh = {{{0}}}, Ph = {{{0}}};
    double s[LA_MAX];
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) Acl.a[i][j] = D->At.a[i][j] - D->Bt[i] * D->F[j];
    la_balance(N, &Acl, s);
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < N; j++) Ah.a[i][j] = Acl.a[i][j] / s[i] * s[j];
        Qh.a[i][i] = s[i] * s[i];
    }
    if (la_stein(N, &Ah, &Qh, &Ph)) {
        snprintf(why, why_size, "the Lyapunov equation of the closed loop did not converge");
        return 1;
    }
    symmetrize(N, &Ph);
    LyapunovCtx ctx = {N, &Ah, &Qh};
    D->lyapunov_residual = newton_refine(N, &ctx, lyapunov_step, &Ph);
    la_mat P = {{{0}}}, Pn = {{{0}}};
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) P.a[i][j] = Ph.a[i][j] / (s[i] * s[j]);
    symmetrize(N, &P);
    D->P = P;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++)
            Pn.a[i][j] = P.a[i][j] / sqrt(fabs(P.a[i][i])) / sqrt(fabs(P.a[j][j]));
    if (!la_cholesky_ok(N, &Pn)) {
        snprintf(why, why_size, "the Lyapunov matrix P is not positive definite");
        return 1;
    }
    return 0;
}

/* numpy.linalg.matrix_power's order of products (so that A~^n matches it). */
static void matrix_power(int N, const la_mat *A, int n, la_mat *out)
{
    la_mat z = {{{0}}}, result = {{{0}}}, t = {{{0}}};
    if (n == 1) { *out = *A; return; }
    if (n == 2) { la_mul(N, N, N, A, A, out); return; }
    if (n == 3) { la_mul(N, N, N, A, A, &t); la_mul(N, N, N, &t, A, out); return; }
    int have_z = 0, have_r = 0;
    while (n > 0) {
        if (!have_z) { z = *A; have_z = 1; }
        else { t = z; la_mul(N, N, N, &t, &t, &z); }
        int bit = n % 2;
        n /= 2;
        if (bit) {
            if (!have_r) { result = z; have_r = 1; }
            else { t = result; la_mul(N, N, N, &t, &z, &result); }
        }
    }
    *out = result;
}

static void lift_and_weights(CtlDesign *D)
{
    int N = D->N, n = D->n;
    la_mat Bm = {{{0}}}, AtP = {{{0}}}, T = {{{0}}}, X = {{{0}}}, Y = {{{0}}};
    matrix_power(N, &D->At, n, &D->Am);
    double col[LA_MAX], nxt[LA_MAX];
    for (int i = 0; i < N; i++) col[i] = D->Bt[i];
    for (int k = n - 1; k >= 0; k--) {               /* column k = A~^(n-1-k) B~ */
        for (int i = 0; i < N; i++) Bm.a[i][k] = col[i];
        for (int i = 0; i < N; i++) {
            nxt[i] = 0.0;
            for (int j = 0; j < N; j++) nxt[i] += D->At.a[i][j] * col[j];
        }
        memcpy(col, nxt, sizeof col);
    }
    la_mul_tn(n, N, N, &Bm, &D->P, &T);            /* Bm' P */
    la_mul(n, N, n, &T, &Bm, &X);
    la_mul_tn(N, N, N, &D->Am, &D->P, &AtP);       /* Am' P */
    la_mul(N, N, n, &AtP, &Bm, &Y);
    la_mul(N, N, N, &AtP, &D->Am, &D->W);
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) D->W.a[i][j] -= D->P.a[i][j];
    for (int i = 0; i < N; i++)
        for (int k = 0; k < n; k++) { D->Bm[i][k] = Bm.a[i][k]; D->Y[i][k] = Y.a[i][k]; }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) D->X[i][j] = 0.5 * (X.a[i][j] + X.a[j][i]);
}

/* The filter's Riccati equation in noise units (R = I): P prior, A = A_n, Q = Q_n. */
typedef struct {
    const la_mat *A, *Q;
} FilterCtx;

/* newton_step of the filter equation (kalman_gain in estimator.py): K = P (P + I)^-1,
 * Res = A (P - K P) A' + Q - P, M = |A| (|P| + |K| |P|) |A|' + |Q| + |P|, and E of
 * Af E Af' - E + Res = 0 with Af = A (I - K), if Af is Schur stable. */
static double filter_step(const void *ctx, const la_mat *P, la_mat *E, int *has_E)
{
    /* The temporaries live in nested blocks, so that the compiler can give blocks that do
     * not overlap the same stack (3.2 KB a matrix: the initialization's stack). */
    const FilterCtx *c = ctx;
    la_mat T = *P, K = {{{0}}}, Res = {{{0}}}, U = {{{0}}};
    double rho;
    {
        la_mat PI = *P;
        int piv[LA_MAX];
        for (int i = 0; i < 4; i++) PI.a[i][i] += 1.0;
        if (la_lu(4, &PI, piv)) { *has_E = 0; return INFINITY; }
        la_lu_solve(4, &PI, piv, 4, &T);          /* (P + I)^-1 P */
    }
    la_transpose(4, 4, &T, &K);
    la_mul(4, 4, 4, &K, P, &T);
    {
        la_mat post = {{{0}}};
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) post.a[i][j] = P->a[i][j] - T.a[i][j];
        la_mul(4, 4, 4, c->A, &post, &T);
    }
    la_mul_nt(4, 4, 4, &T, c->A, &Res);
    {
        la_mat aA = {{{0}}}, aP = {{{0}}};
        abs_of(4, c->A, &aA);
        abs_of(4, P, &aP);
        {
            la_mat aK = {{{0}}};
            abs_of(4, &K, &aK);
            la_mul(4, 4, 4, &aK, &aP, &U);
        }
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) U.a[i][j] += aP.a[i][j];
        la_mul(4, 4, 4, &aA, &U, &T);
        {
            la_mat M = {{{0}}};
            la_mul_nt(4, 4, 4, &T, &aA, &M);
            for (int i = 0; i < 4; i++)
                for (int j = 0; j < 4; j++) {
                    Res.a[i][j] += c->Q->a[i][j] - P->a[i][j];
                    M.a[i][j] += fabs(c->Q->a[i][j]) + aP.a[i][j];
                }
            rho = relative_residual(4, &Res, &M);
        }
    }
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) U.a[i][j] = (i == j ? 1.0 : 0.0) - K.a[i][j];
    {
        la_mat Af = {{{0}}}, Aft = {{{0}}};
        la_mul(4, 4, 4, c->A, &U, &Af);
        la_transpose(4, 4, &Af, &Aft);
        symmetrize(4, &Res);
        *has_E = spectral_radius(4, &Af) < 1.0 && la_stein(4, &Aft, &Res, E) == 0;
    }
    return rho;
}

static int kalman(const CtlDesignInput *in, CtlDesign *D, char *why, size_t why_size)
{
    /* As in filter_step, the temporaries of each stage live in a block of their own. */
    la_mat As = {{{0}}}, Qs = {{{0}}}, Avt = {{{0}}};
    double s[4];
    double w[LA_MAX] = {0};
    {
        la_mat A = {{{0}}}, An = {{{0}}}, Qn = {{{0}}}, Rv = {{{0}}};
        for (int i = 0; i < 4; i++) {
            for (int j = 0; j < 4; j++) A.a[i][j] = D->A[i][j];
            Rv.a[i][i] = in->R_v[i];
        }
        la_eye(4, &An);
        for (int k = 0; k < in->kalman_steps; k++) {
            la_mat T = {{{0}}}, T2 = {{{0}}};
            la_mul(4, 4, 4, &An, &Rv, &T);
            la_mul_nt(4, 4, 4, &T, &An, &T2);
            for (int i = 0; i < 4; i++)
                for (int j = 0; j < 4; j++) Qn.a[i][j] += T2.a[i][j];
            la_mul(4, 4, 4, &A, &An, &T);
            An = T;
        }
        for (int i = 0; i < 4; i++) {
            s[i] = sqrt(in->R_e[i]);
            if (!(s[i] > 0.0)) {
                snprintf(why, why_size, "the measurement noise covariance R_e must be positive "
                         "definite");
                return 1;
            }
        }
        /* The noise must excite every mode on the unit circle (else no stabilizing gain):
         * the dual PBH test on A and R_v (a mode of A_n = A^n on the circle is one of A,
         * and Q_n sees it iff R_v does), below. */
        for (int i = 0; i < 4; i++) {
            for (int j = 0; j < 4; j++) Avt.a[j][i] = A.a[i][j] / s[i] * s[j];
            w[i] = sqrt(fabs(in->R_v[i])) / s[i];
        }
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) {
                As.a[i][j] = An.a[i][j] / s[i] * s[j];
                Qs.a[i][j] = Qn.a[i][j] / (s[i] * s[j]);
            }
    }
    const UnseenText zero = {"the Kalman filter has no stabilizing gain: the process noise R_v "
                             "does not excite", "R_v", "(the states whose noise reaches it)",
                             "must be > 0", "R_v must excite a state it moves"};
    const UnseenText little = {"the Kalman filter has no accurate stabilizing gain: the process "
                               "noise R_v excites", "R_v", "(the states whose noise reaches it)",
                               "must be larger", "R_v must excite a state it moves"};
    if (unseen_mode(4, &Avt, w, residual_bound(4), &zero, "", why, why_size)) return 1;
    {
        la_mat Ps = {{{0}}};
        {
            la_mat Ast = {{{0}}}, I = {{{0}}};
            la_transpose(4, 4, &As, &Ast);
            la_eye(4, &I);             /* B = I and R = R_e / (s s') = I in noise units */
            if (la_dare_sda(4, &Ast, &I, &Qs, &Ps)) {
                if (unseen_mode(4, &Avt, w, CTL_PBH_RTOL, &little, " too little", why, why_size))
                    return 1;
                snprintf(why, why_size, "the Kalman Riccati iteration did not converge");
                return 1;
            }
        }
        symmetrize(4, &Ps);
        FilterCtx ctx = {&As, &Qs};
        D->kalman_residual = newton_refine(4, &ctx, filter_step, &Ps);
        if (!(D->kalman_residual <= residual_bound(4))) {
            char mid[100];
            snprintf(mid, sizeof mid, " too little (relative residual %.3g after Newton refinement)",
                     D->kalman_residual);
            if (unseen_mode(4, &Avt, w, CTL_PBH_RTOL, &little, mid, why, why_size)) return 1;
        }
        la_mat P = {{{0}}}, PR = {{{0}}}, K = {{{0}}}, T = {{{0}}};
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) P.a[i][j] = Ps.a[i][j] * (s[i] * s[j]);
        symmetrize(4, &P);
        /* K = P (P + R_e)^-1 = ((P + R_e)^-1 P)' with both symmetric */
        int piv[LA_MAX];
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) PR.a[i][j] = P.a[i][j] + (i == j ? in->R_e[i] : 0.0);
        T = P;
        la_lu(4, &PR, piv);
        la_lu_solve(4, &PR, piv, 4, &T);
        la_transpose(4, 4, &T, &K);
        if (inaccurate("the Kalman filter's Riccati solution for R_v, R_e and the design model "
                       "(k_m, c_m, Ae_m, k_pz, g_a, g_b, b_u)", D->kalman_residual, 4, why,
                       why_size))
            return 1;
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) { D->K[i][j] = K.a[i][j]; D->kalman_P[i][j] = P.a[i][j]; }
        D->has_kalman = 1;
    }
    return 0;
}

CTL_API int ctl_design(const CtlDesignInput *in, CtlDesign *D, char *why, size_t why_size)
{
    char a[40];
    memset(D, 0, sizeof *D);
    /* The capacity of the tables (the FMU's joint rules, controller_fmu/variables.py RULES,
     * refuse such parameters first, in the user's words). */
    if (in->d < 1 || in->d > CTL_DMAX) {
        snprintf(why, why_size, "d = %d delay states must be in 1 .. %d", in->d, CTL_DMAX);
        return 1;
    }
    if (in->n < 1 || in->n > CTL_NMAX) {
        snprintf(why, why_size, "n = T_y / T_u = %d must be in 1 .. %d", in->n, CTL_NMAX);
        return 1;
    }
    /* q[j] was judged when it was set, by its check of the variable table (config.h). */
    if (!(isfinite(in->R) && in->R > 0.0)) {
        fmu_repr(in->R, a, sizeof a);
        snprintf(why, why_size, "R = %s must be > 0", a);
        return 1;
    }
    D->n = in->n;
    D->d = in->d;
    D->N = 4 + in->d;
    if (ctl_c2d(&in->coeffs, in->T_u, D->A, D->B)) {
        char a[32];
        fmu_repr(in->T_u, a, sizeof a);
        snprintf(why, why_size, "the ZOH model of the design coefficients over T_u = %s s is "
                 "not finite; check k_m, c_m, Ae_m, k_pz, g_a, g_b, b_u", a);
        return 1;
    }
    augment(D);
    if (lq_gain(in, D, why, why_size)) return 1;
    if (lyapunov_matrix(D, why, why_size)) return 1;
    lift_and_weights(D);
    char what[200], Tu[32];
    fmu_repr(in->T_u, Tu, sizeof Tu);
    snprintf(what, sizeof what, "the Riccati solution of the LQ design (F) for q[1..%d], R and "
             "the design model (k_m, c_m, Ae_m, k_pz, g_a, g_b, b_u) at T_u = %s s with %d "
             "delay states", D->N, Tu, D->d);
    if (inaccurate(what, D->riccati_residual, D->N, why, why_size)) return 1;
    snprintf(what, sizeof what, "the Lyapunov matrix P (Eq. 10) for q[1..%d], R and the design "
             "model (k_m, c_m, Ae_m, k_pz, g_a, g_b, b_u) at T_u = %s s with %d delay states",
             D->N, Tu, D->d);
    if (inaccurate(what, D->lyapunov_residual, D->N, why, why_size)) return 1;
    if (in->kalman && kalman(in, D, why, why_size)) return 1;
    return 0;
}

/* x' P x, for the laws. */
CTL_API double ctl_quadratic(int n, const la_mat *M, const double *x) { return quad(n, M, x); }
