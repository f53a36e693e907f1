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
static double relative_residual(int n, la_view R, la_view M)
{
    double worst = 0.0;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double r = fabs(LA_AT(R, i, j));
            if (r == 0.0) continue;
            double e = r / LA_AT(M, i, j);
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
typedef double (*newton_step)(const void *ctx, la_view X, la_view E, int *has_E, la_work *w);

/* Newton (Kleinman-Hewer) corrections while the relative residual decreases, at most
 * CTL_NEWTON_STEPS (newton_refine in design.py). X: the solver's solution in, the best
 * iterate out. Returns its relative residual. */
static double newton_refine(int n, const void *ctx, newton_step step, la_view X, la_work *w)
{
    size_t mark = w->used;
    la_view E = la_take(w, n, n), En = la_take(w, n, n), Xn = la_take(w, n, n), swap;
    int has = 0, has_n = 0;
    double rho = step(ctx, X, E, &has, w);
    for (int k = 0; k < CTL_NEWTON_STEPS && has && rho > 0.0; k++) {
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                LA_AT(Xn, i, j) = 0.5 * ((LA_AT(X, i, j) + LA_AT(E, i, j)) + (LA_AT(X, j, i) + LA_AT(E, j, i)));
        double rho_n = step(ctx, Xn, En, &has_n, w);
        if (!(rho_n < rho)) break;
        la_copy(n, n, Xn, X);
        swap = E; E = En; En = swap;
        rho = rho_n;
        has = has_n;
    }
    w->used = mark;
    return rho;
}

static void symmetrize(int n, la_view X)
{
    for (int i = 0; i < n; i++)
        for (int j = i; j < n; j++) LA_AT(X, i, j) = LA_AT(X, j, i) = 0.5 * (LA_AT(X, i, j) + LA_AT(X, j, i));
}

/* |X| entry by entry */
static void abs_of(int n, la_view X, la_view Y)
{
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) LA_AT(Y, i, j) = fabs(LA_AT(X, i, j));
}

static double spectral_radius(int n, la_view A, la_work *w)
{
    double wr[LA_MAX], wi[LA_MAX], rho = 0.0;
    if (la_eigenvalues(n, A, wr, wi, w)) return NAN;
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
CTL_API int ctl_c2d(const CtlCoefficients *c, double T, double A[4][4], double B[4], la_work *w)
{
    size_t mark = w->used;
    la_view Ac = la_take(w, 4, 4), Bc = la_take(w, 4, 1), Ad = la_take(w, 4, 4);
    la_view Bd = la_take(w, 4, 1);
    const double rows[4][4] = {{0.0, 1.0, 0.0, 0.0},
                               {-c->k_m, -c->c_m, c->Ae_m, 0.0},
                               {0.0, -c->k_pz, -c->g_a, c->g_a},
                               {0.0, 0.0, c->g_b, -c->g_b}};
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) LA_AT(Ac, i, j) = rows[i][j];
    LA_AT(Bc, 2, 0) = c->b_u;
    int failed = la_zoh(4, 1, Ac, Bc, T, Ad, Bd, w);
    if (!failed) {
        for (int i = 0; i < 4; i++) {
            for (int j = 0; j < 4; j++) A[i][j] = LA_AT(Ad, i, j);
            B[i] = LA_AT(Bd, i, 0);
        }
    }
    w->used = mark;
    return failed;
}

static void augment(CtlDesign *D)
{
    int N = D->N;
    memset(&D->At, 0, sizeof D->At);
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
    la_view A;
    const double *b;
    const double *q;
    double R;
} RiccatiCtx;

/* Res = A' S A - S - G' G / (R + B' S B) + Q with G = B' S A, and the gain K = G / (R +
 * B' S B); M (if not NULL) the magnitude |A|' |S| |A| + |S| + |G|' |G| / (R + B' S B) + |Q|,
 * |G| = |B|' |S| |A| (riccati_residual in design.py). */
static void riccati_terms(const RiccatiCtx *c, la_view S, la_view Res, const la_view *M,
                          double *K, la_work *w)
{
    int n = c->n;
    size_t mark = w->used;
    la_view SA = la_take(w, n, n), ASA = la_take(w, n, n);
    double Sb[LA_MAX], den = 0.0;
    la_mul(n, n, n, S, c->A, SA);
    la_mul_tn(n, n, n, c->A, SA, ASA);
    for (int i = 0; i < n; i++) {
        Sb[i] = 0.0;
        for (int k = 0; k < n; k++) Sb[i] += LA_AT(S, i, k) * c->b[k];
    }
    for (int k = 0; k < n; k++) den += c->b[k] * Sb[k];
    den += c->R;
    double G[LA_MAX];
    for (int j = 0; j < n; j++) {
        G[j] = 0.0;
        for (int k = 0; k < n; k++) G[j] += c->b[k] * LA_AT(SA, k, j);
        K[j] = G[j] / den;
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            LA_AT(Res, i, j) = LA_AT(ASA, i, j) - LA_AT(S, i, j) - G[i] * K[j] + (i == j ? c->q[i] : 0.0);
    if (!M) { w->used = mark; return; }
    la_view aA = la_take(w, n, n), aS = la_take(w, n, n), T = la_take(w, n, n);
    double aG[LA_MAX];
    abs_of(n, c->A, aA);
    abs_of(n, S, aS);
    la_mul(n, n, n, aS, aA, T);
    la_mul_tn(n, n, n, aA, T, *M);
    for (int j = 0; j < n; j++) {
        aG[j] = 0.0;
        for (int k = 0; k < n; k++) aG[j] += fabs(c->b[k]) * LA_AT(T, k, j);
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            LA_AT(*M, i, j) += LA_AT(aS, i, j) + aG[i] * aG[j] / fabs(den) + (i == j ? fabs(c->q[i]) : 0.0);
    w->used = mark;
}

/* newton_step of the control Riccati equation: E solves Acl' E Acl - E + Res = 0 with
 * Acl = A - B K, if Acl is Schur stable. */
static double riccati_step(const void *ctx, la_view S, la_view E, int *has_E, la_work *w)
{
    const RiccatiCtx *c = ctx;
    int n = c->n;
    size_t mark = w->used;
    la_view Res = la_take(w, n, n), Acl = la_take(w, n, n);
    size_t mark_M = w->used;
    la_view M = la_take(w, n, n);               /* the magnitude: given back after rho */
    double K[LA_MAX];
    riccati_terms(c, S, Res, &M, K, w);
    double rho = relative_residual(n, Res, M);
    w->used = mark_M;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) LA_AT(Acl, i, j) = LA_AT(c->A, i, j) - c->b[i] * K[j];
    symmetrize(n, Res);
    *has_E = spectral_radius(n, Acl, w) < 1.0 && la_stein(n, Acl, Res, E, w) == 0;
    w->used = mark;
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
static int unseen_mode(int n, la_view A, const double *w, double rtol,
                       const UnseenText *t, const char *mid, char *why, size_t why_size,
                       la_work *work)
{
    double wr[LA_MAX], wi[LA_MAX], lo, scale;
    la_pbh_weight_sigma(n, A, w, 0.0, 0.0, &lo, &scale, work);
    if (la_eigenvalues(n, A, wr, wi, work)) {
        snprintf(why, why_size, "the eigenvalues of the design model did not converge");
        return 1;
    }
    for (int k = 0; k < n; k++) {
        double r = hypot(wr[k], wi[k]), hi;
        if (!(fabs(r - 1.0) <= CTL_UNIT_CIRCLE_TOL)) continue;
        la_pbh_weight_sigma(n, A, w, wr[k], wi[k], &lo, &hi, work);
        if (!(lo < rtol * scale)) continue;
        size_t used = (size_t)snprintf(why, why_size, "%s the mode at %.6g%+.6gj (|z| = %.6g)%s; ",
                                       t->head, wr[k], wi[k], r, mid);
        int fixes = 0;
        for (int j = 0; j < n && used < why_size; j++) {
            double w2[LA_MAX] = {0};
            for (int i = 0; i < n; i++) w2[i] = i == j ? scale : w[i];
            la_pbh_weight_sigma(n, A, w2, wr[k], wi[k], &lo, &hi, work);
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

/* The stages below take their temporaries from w and may leave them taken when they
 * refuse (ctl_design gives the workspace back after each stage). */
static int lq_gain(const CtlDesignInput *in, CtlDesign *D, char *why, size_t why_size,
                   la_work *work)
{
    int N = D->N;
    double s[LA_MAX];
    la_view Ah = la_take(work, N, N), Qh = la_take(work, N, N), Sh = la_take(work, N, N);
    double Bh[LA_MAX] = {0};
    la_balance(N, la_view_of(&D->At), s, work);
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < N; j++) LA_AT(Ah, i, j) = D->At.a[i][j] / s[i] * s[j];
        Bh[i] = D->Bt[i] / s[i];
        LA_AT(Qh, i, i) = in->q[i] * (s[i] * s[i]);
    }
    /* PBH test: every eigenvalue on or outside the unit circle must be controllable. */
    double wr[LA_MAX], wi[LA_MAX], smin, scale;
    la_pbh_sigma(N, Ah, Bh, 0.0, 0.0, &smin, &scale, work);
    if (la_eigenvalues(N, Ah, wr, wi, work)) {
        snprintf(why, why_size, "the eigenvalues of the design model did not converge");
        return 1;
    }
    for (int k = 0; k < N; k++) {
        double r = hypot(wr[k], wi[k]);
        if (r >= 1.0 - CTL_UNIT_CIRCLE_TOL) {
            double lo, hi;
            la_pbh_sigma(N, Ah, Bh, wr[k], wi[k], &lo, &hi, work);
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
    for (int i = 0; i < N; i++) w[i] = sqrt(fabs(LA_AT(Qh, i, i)));
    const UnseenText zero = {"the LQ design has no stabilizing solution: Q does not weight", "q",
                             "(the states it moves)", "must be > 0",
                             "q must weight a state it moves"};
    const UnseenText little = {"the LQ design has no accurate stabilizing solution: Q weights",
                               "q", "(the states it moves)", "must be larger",
                               "q must weight a state it moves"};
    if (unseen_mode(N, Ah, w, residual_bound(N), &zero, "", why, why_size, work)) return 1;
    size_t mark_G = work->used;
    la_view G = la_take(work, N, N);
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) LA_AT(G, i, j) = Bh[i] * Bh[j] / in->R;
    int unsolved = la_dare_sda(N, Ah, G, Qh, Sh, work);
    work->used = mark_G;
    if (unsolved) {
        /* A weight too small for an accurate solution is named when the solve fails. */
        if (unseen_mode(N, Ah, w, CTL_PBH_RTOL, &little, " too little", why, why_size, work))
            return 1;
        snprintf(why, why_size, "the design model is not stabilizable with this Q and R "
                 "(the Riccati iteration did not converge)");
        return 1;
    }
    /* Newton (Kleinman-Hewer) corrections of the doubling's S, as design.py refines
     * control.dlqr's: the doubling alone leaves relative residuals up to ~1e-8 for
     * weights like Eq. 28's with long delay lines. */
    double qh[LA_MAX];
    for (int i = 0; i < N; i++) qh[i] = LA_AT(Qh, i, i);
    RiccatiCtx ctx = {N, Ah, Bh, qh, in->R};
    symmetrize(N, Sh);
    double ric = newton_refine(N, &ctx, riccati_step, Sh, work);
    D->riccati_residual = ric;
    double Kh[LA_MAX];
    la_view Res = la_take(work, N, N);
    riccati_terms(&ctx, Sh, Res, NULL, Kh, work);
    for (int j = 0; j < N; j++) D->F[j] = Kh[j] / s[j];
    la_view Acl = Res;                              /* Res is not read: Acl in its place */
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) LA_AT(Acl, i, j) = D->At.a[i][j] - D->Bt[i] * D->F[j];
    double rho = spectral_radius(N, Acl, work);
    D->radius = rho;
    if (!(rho < 1.0 && ric <= residual_bound(N))) {
        char mid[160];
        snprintf(mid, sizeof mid, " too little (relative residual %.3g after Newton refinement, "
                 "closed-loop spectral radius %.6g)", ric, rho);
        if (unseen_mode(N, Ah, w, CTL_PBH_RTOL, &little, mid, why, why_size, work)) return 1;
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
    la_view A, Q;
} LyapunovCtx;

/* newton_step of the Lyapunov equation: the residual, its magnitude |A|' |P| |A| + |P| +
 * |Q| (lyapunov_residual in design.py), and E of the same equation with the residual. */
static double lyapunov_step(const void *ctx, la_view P, la_view E, int *has_E, la_work *w)
{
    const LyapunovCtx *c = ctx;
    int n = c->n;
    size_t mark = w->used;
    la_view Res = la_take(w, n, n);
    size_t mark_T = w->used;                      /* T, M, aA, aP: given back after rho */
    la_view T = la_take(w, n, n), M = la_take(w, n, n), aA = la_take(w, n, n);
    la_view aP = la_take(w, n, n);
    la_mul(n, n, n, P, c->A, T);
    la_mul_tn(n, n, n, c->A, T, Res);
    abs_of(n, c->A, aA);
    abs_of(n, P, aP);
    la_mul(n, n, n, aP, aA, T);
    la_mul_tn(n, n, n, aA, T, M);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            LA_AT(Res, i, j) += LA_AT(c->Q, i, j) - LA_AT(P, i, j);
            LA_AT(M, i, j) += LA_AT(aP, i, j) + fabs(LA_AT(c->Q, i, j));
        }
    double rho = relative_residual(n, Res, M);
    w->used = mark_T;
    symmetrize(n, Res);
    *has_E = la_stein(n, c->A, Res, E, w) == 0;
    w->used = mark;
    return rho;
}

static int lyapunov_matrix(CtlDesign *D, char *why, size_t why_size, la_work *work)
{
    int N = D->N;
    la_view Ah = la_take(work, N, N), Qh = la_take(work, N, N), Ph = la_take(work, N, N);
    double s[LA_MAX];
    {
        size_t mark = work->used;
        la_view Acl = la_take(work, N, N);
        for (int i = 0; i < N; i++)
            for (int j = 0; j < N; j++) LA_AT(Acl, i, j) = D->At.a[i][j] - D->Bt[i] * D->F[j];
        la_balance(N, Acl, s, work);
        for (int i = 0; i < N; i++) {
            for (int j = 0; j < N; j++) LA_AT(Ah, i, j) = LA_AT(Acl, i, j) / s[i] * s[j];
            LA_AT(Qh, i, i) = s[i] * s[i];
        }
        work->used = mark;
    }
    if (la_stein(N, Ah, Qh, Ph, work)) {
        snprintf(why, why_size, "the Lyapunov equation of the closed loop did not converge");
        return 1;
    }
    symmetrize(N, Ph);
    LyapunovCtx ctx = {N, Ah, Qh};
    D->lyapunov_residual = newton_refine(N, &ctx, lyapunov_step, Ph, work);
    la_view P = la_view_of(&D->P), Pn = la_take(work, N, N);
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) LA_AT(P, i, j) = LA_AT(Ph, i, j) / (s[i] * s[j]);
    symmetrize(N, P);
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++)
            LA_AT(Pn, i, j) = LA_AT(P, i, j) / sqrt(fabs(LA_AT(P, i, i))) / sqrt(fabs(LA_AT(P, j, j)));
    if (!la_cholesky_ok(N, Pn, work)) {
        snprintf(why, why_size, "the Lyapunov matrix P is not positive definite");
        return 1;
    }
    return 0;
}

/* numpy.linalg.matrix_power's order of products (so that A~^n matches it). */
static void matrix_power(int N, la_view A, int n, la_view out, la_work *w)
{
    size_t mark = w->used;
    la_view z = la_take(w, N, N), result = la_take(w, N, N), t = la_take(w, N, N);
    if (n == 1) {
        la_copy(N, N, A, out);
    } else if (n == 2) {
        la_mul(N, N, N, A, A, out);
    } else if (n == 3) {
        la_mul(N, N, N, A, A, t);
        la_mul(N, N, N, t, A, out);
    } else {
        int have_z = 0, have_r = 0;
        while (n > 0) {
            if (!have_z) { la_copy(N, N, A, z); have_z = 1; }
            else { la_copy(N, N, z, t); la_mul(N, N, N, t, t, z); }
            int bit = n % 2;
            n /= 2;
            if (bit) {
                if (!have_r) { la_copy(N, N, z, result); have_r = 1; }
                else { la_copy(N, N, result, t); la_mul(N, N, N, t, z, result); }
            }
        }
        la_copy(N, N, result, out);
    }
    w->used = mark;
}

static void lift_and_weights(CtlDesign *D, la_work *w)
{
    int N = D->N, n = D->n;
    size_t mark = w->used;
    la_view Bm = la_take(w, N, n), AtP = la_take(w, N, N), T = la_take(w, n, N);
    la_view X = la_take(w, n, n), Y = la_take(w, N, n);
    la_view At = la_view_of(&D->At), P = la_view_of(&D->P), Am = la_view_of(&D->Am);
    matrix_power(N, At, n, Am, w);
    double col[LA_MAX], nxt[LA_MAX];
    for (int i = 0; i < N; i++) col[i] = D->Bt[i];
    for (int k = n - 1; k >= 0; k--) {               /* column k = A~^(n-1-k) B~ */
        for (int i = 0; i < N; i++) LA_AT(Bm, i, k) = col[i];
        for (int i = 0; i < N; i++) {
            nxt[i] = 0.0;
            for (int j = 0; j < N; j++) nxt[i] += D->At.a[i][j] * col[j];
        }
        memcpy(col, nxt, sizeof col);
    }
    la_mul_tn(n, N, N, Bm, P, T);                  /* Bm' P */
    la_mul(n, N, n, T, Bm, X);
    la_mul_tn(N, N, N, Am, P, AtP);                /* Am' P */
    la_mul(N, N, n, AtP, Bm, Y);
    la_mul(N, N, N, AtP, Am, la_view_of(&D->W));
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) D->W.a[i][j] -= D->P.a[i][j];
    for (int i = 0; i < N; i++)
        for (int k = 0; k < n; k++) { D->Bm[i][k] = LA_AT(Bm, i, k); D->Y[i][k] = LA_AT(Y, i, k); }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) D->X[i][j] = 0.5 * (LA_AT(X, i, j) + LA_AT(X, j, i));
    w->used = mark;
}

/* The filter's Riccati equation in noise units (R = I): P prior, A = A_n, Q = Q_n. */
typedef struct {
    la_view A, Q;
} FilterCtx;

/* A 4 x 4 copy of A from w. */
static la_view copy4(la_view A, la_work *w)
{
    la_view C = la_take(w, 4, 4);
    la_copy(4, 4, A, C);
    return C;
}

/* newton_step of the filter equation (kalman_gain in estimator.py): K = P (P + I)^-1,
 * Res = A (P - K P) A' + Q - P, M = |A| (|P| + |K| |P|) |A|' + |Q| + |P|, and E of
 * Af E Af' - E + Res = 0 with Af = A (I - K), if Af is Schur stable. */
static double filter_step(const void *ctx, la_view P, la_view E, int *has_E, la_work *w)
{
    const FilterCtx *c = ctx;
    size_t mark = w->used;
    la_view T = copy4(P, w), K = la_take(w, 4, 4), Res = la_take(w, 4, 4);
    la_view U = la_take(w, 4, 4), PI = copy4(P, w), post = la_take(w, 4, 4);
    la_view aA = la_take(w, 4, 4), aP = la_take(w, 4, 4), aK = la_take(w, 4, 4);
    la_view M = la_take(w, 4, 4), Af = la_take(w, 4, 4), Aft = la_take(w, 4, 4);
    double rho;
    int piv[LA_MAX];
    for (int i = 0; i < 4; i++) LA_AT(PI, i, i) += 1.0;
    if (la_lu(4, PI, piv)) { *has_E = 0; w->used = mark; return INFINITY; }
    la_lu_solve(4, PI, piv, 4, T);                /* (P + I)^-1 P */
    la_transpose(4, 4, T, K);
    la_mul(4, 4, 4, K, P, T);
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) LA_AT(post, i, j) = LA_AT(P, i, j) - LA_AT(T, i, j);
    la_mul(4, 4, 4, c->A, post, T);
    la_mul_nt(4, 4, 4, T, c->A, Res);
    abs_of(4, c->A, aA);
    abs_of(4, P, aP);
    abs_of(4, K, aK);
    la_mul(4, 4, 4, aK, aP, U);
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) LA_AT(U, i, j) += LA_AT(aP, i, j);
    la_mul(4, 4, 4, aA, U, T);
    la_mul_nt(4, 4, 4, T, aA, M);
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            LA_AT(Res, i, j) += LA_AT(c->Q, i, j) - LA_AT(P, i, j);
            LA_AT(M, i, j) += fabs(LA_AT(c->Q, i, j)) + LA_AT(aP, i, j);
        }
    rho = relative_residual(4, Res, M);
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) LA_AT(U, i, j) = (i == j ? 1.0 : 0.0) - LA_AT(K, i, j);
    la_mul(4, 4, 4, c->A, U, Af);
    la_transpose(4, 4, Af, Aft);
    symmetrize(4, Res);
    *has_E = spectral_radius(4, Af, w) < 1.0 && la_stein(4, Aft, Res, E, w) == 0;
    w->used = mark;
    return rho;
}

static int kalman(const CtlDesignInput *in, CtlDesign *D, char *why, size_t why_size,
                  la_work *work)
{
    la_view As = la_take(work, 4, 4), Qs = la_take(work, 4, 4), Avt = la_take(work, 4, 4);
    la_view A = la_take(work, 4, 4), An = la_take(work, 4, 4), Qn = la_take(work, 4, 4);
    la_view Rv = la_take(work, 4, 4), T = la_take(work, 4, 4), T2 = la_take(work, 4, 4);
    double s[4];
    double w[LA_MAX] = {0};
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) LA_AT(A, i, j) = D->A[i][j];
        LA_AT(Rv, i, i) = in->R_v[i];
    }
    la_eye(4, An);
    for (int k = 0; k < in->kalman_steps; k++) {
        la_mul(4, 4, 4, An, Rv, T);
        la_mul_nt(4, 4, 4, T, An, T2);
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) LA_AT(Qn, i, j) += LA_AT(T2, i, j);
        la_mul(4, 4, 4, A, An, T);
        la_copy(4, 4, T, An);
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
        for (int j = 0; j < 4; j++) LA_AT(Avt, j, i) = LA_AT(A, i, j) / s[i] * s[j];
        w[i] = sqrt(fabs(in->R_v[i])) / s[i];
    }
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            LA_AT(As, i, j) = LA_AT(An, i, j) / s[i] * s[j];
            LA_AT(Qs, i, j) = LA_AT(Qn, i, j) / (s[i] * s[j]);
        }
    const UnseenText zero = {"the Kalman filter has no stabilizing gain: the process noise R_v "
                             "does not excite", "R_v", "(the states whose noise reaches it)",
                             "must be > 0", "R_v must excite a state it moves"};
    const UnseenText little = {"the Kalman filter has no accurate stabilizing gain: the process "
                               "noise R_v excites", "R_v", "(the states whose noise reaches it)",
                               "must be larger", "R_v must excite a state it moves"};
    if (unseen_mode(4, Avt, w, residual_bound(4), &zero, "", why, why_size, work)) return 1;
    la_view Ps = la_take(work, 4, 4), Ast = la_take(work, 4, 4), I = la_take(work, 4, 4);
    la_transpose(4, 4, As, Ast);
    la_eye(4, I);                  /* B = I and R = R_e / (s s') = I in noise units */
    if (la_dare_sda(4, Ast, I, Qs, Ps, work)) {
        if (unseen_mode(4, Avt, w, CTL_PBH_RTOL, &little, " too little", why, why_size, work))
            return 1;
        snprintf(why, why_size, "the Kalman Riccati iteration did not converge");
        return 1;
    }
    symmetrize(4, Ps);
    FilterCtx ctx = {As, Qs};
    D->kalman_residual = newton_refine(4, &ctx, filter_step, Ps, work);
    if (!(D->kalman_residual <= residual_bound(4))) {
        char mid[100];
        snprintf(mid, sizeof mid, " too little (relative residual %.3g after Newton refinement)",
                 D->kalman_residual);
        if (unseen_mode(4, Avt, w, CTL_PBH_RTOL, &little, mid, why, why_size, work)) return 1;
    }
    la_view P = la_take(work, 4, 4), PR = la_take(work, 4, 4), K = la_take(work, 4, 4);
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) LA_AT(P, i, j) = LA_AT(Ps, i, j) * (s[i] * s[j]);
    symmetrize(4, P);
    /* K = P (P + R_e)^-1 = ((P + R_e)^-1 P)' with both symmetric */
    int piv[LA_MAX];
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) LA_AT(PR, i, j) = LA_AT(P, i, j) + (i == j ? in->R_e[i] : 0.0);
    la_copy(4, 4, P, T);
    la_lu(4, PR, piv);
    la_lu_solve(4, PR, piv, 4, T);
    la_transpose(4, 4, T, K);
    if (inaccurate("the Kalman filter's Riccati solution for R_v, R_e and the design model "
                   "(k_m, c_m, Ae_m, k_pz, g_a, g_b, b_u)", D->kalman_residual, 4, why,
                   why_size))
        return 1;
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) { D->K[i][j] = LA_AT(K, i, j); D->kalman_P[i][j] = LA_AT(P, i, j); }
    D->has_kalman = 1;
    return 0;
}

/* The workspace of ctl_design (and ctl_c2d) for N states and n = T_y / T_u, in doubles:
 * the most its stages hold at once (each stage's own matrices and the deepest solver
 * under it), at least that of the Kalman filter's 4-state stage. */
CTL_API size_t ctl_design_work(int N, int n)
{
    size_t NN = (size_t)N * (size_t)N, m = (size_t)(N > n ? N : n);
    /* lq_gain: Ah, Qh, Sh + the largest of: the PBH matrix; G + the doubling; the Newton
     * refinement (E, En, Xn + riccati_step's Res, Acl + max(M + riccati_terms' 5, the
     * Stein solver)); Res + the eigenvalues */
    size_t stein = LA_WORK_STEIN(N), eig = LA_WORK_EIGENVALUES(N);
    size_t step = 2 * NN + (3 * NN + 3 * NN > stein ? 6 * NN : stein);
    if (2 * NN + eig > step) step = 2 * NN + eig;
    size_t lq = LA_WORK_PBH_WEIGHT(N);
    if (LA_WORK_PBH(N) > lq) lq = LA_WORK_PBH(N);
    if (NN + LA_WORK_DARE(N) > lq) lq = NN + LA_WORK_DARE(N);
    if (3 * NN + step > lq) lq = 3 * NN + step;
    if (NN + eig > lq) lq = NN + eig;
    lq += 3 * NN;
    /* lyapunov_matrix: Ah, Qh, Ph + the Newton refinement (3 + Res + the Stein solver) */
    size_t lyap = 3 * NN + 3 * NN + NN + stein;
    /* lift_and_weights: Bm, AtP, T, X, Y + matrix_power's 3 */
    size_t lift = 3 * m * m + NN + (size_t)n * (size_t)n + 3 * NN;
    /* kalman: 15 4 x 4 matrices + newton (3 + filter_step's 12 + the Stein solver) */
    size_t kal = 16 * (15 + 3 + 12) + LA_WORK_STEIN(4) + LA_WORK_PBH_WEIGHT(4);
    /* ctl_c2d: Ac, Bc, Ad, Bd + la_zoh of 4 states and 1 input */
    size_t c2d = 40 + LA_WORK_ZOH(4, 1);
    size_t most = lq;
    if (lyap > most) most = lyap;
    if (lift > most) most = lift;
    if (kal > most) most = kal;
    if (c2d > most) most = c2d;
    return most;
}

/* Runs a stage with the workspace given back after it (also when it refuses). */
#define CTL_STAGE(w, call) \
    do { size_t stage_mark_ = (w)->used; int stage_rc_ = (call); (w)->used = stage_mark_; \
         if (stage_rc_) return 1; } while (0)

CTL_API int ctl_design(const CtlDesignInput *in, CtlDesign *D, char *why, size_t why_size,
                       la_work *w)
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
    size_t need = ctl_design_work(D->N, D->n);
    if (w->size - w->used < need) {
        snprintf(why, why_size, "the design of %d states needs a workspace of %lu bytes, %lu "
                 "were given", D->N, (unsigned long)(need * sizeof(double)),
                 (unsigned long)((w->size - w->used) * sizeof(double)));
        return 1;
    }
    if (ctl_c2d(&in->coeffs, in->T_u, D->A, D->B, w)) {
        char a[32];
        fmu_repr(in->T_u, a, sizeof a);
        snprintf(why, why_size, "the ZOH model of the design coefficients over T_u = %s s is "
                 "not finite; check k_m, c_m, Ae_m, k_pz, g_a, g_b, b_u", a);
        return 1;
    }
    augment(D);
    CTL_STAGE(w, lq_gain(in, D, why, why_size, w));
    CTL_STAGE(w, lyapunov_matrix(D, why, why_size, w));
    lift_and_weights(D, w);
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
    if (in->kalman) CTL_STAGE(w, kalman(in, D, why, why_size, w));
    if (w->failed) {                    /* ctl_design_work is the bound: never */
        snprintf(why, why_size, "the design of %d states ran out of its workspace", D->N);
        return 1;
    }
    return 0;
}

/* x' P x, for the laws. */
CTL_API double ctl_quadratic(int n, const la_mat *M, const double *x) { return quad(n, M, x); }
