/*
 * design.c: the controller's design (see design.h), step by step as
 * controller_fmu/design.py and controller_fmu/estimator.py compute it.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "design.h"

/* max |R_ij| / sqrt(|S_ii S_jj|): a residual that does not care about units. */
static double scaled_residual(int n, const la_mat *R, const la_mat *S)
{
    double worst = 0.0;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double di = sqrt(fabs(S->a[i][i])), dj = sqrt(fabs(S->a[j][j]));
            if (di == 0.0) di = 1.0;
            if (dj == 0.0) dj = 1.0;
            double e = fabs(R->a[i][j] / (di * dj));
            if (!(e <= worst)) worst = e;      /* NaN counts as the worst */
        }
    return worst;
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

/* The exact ZOH model at T_u: the balanced exponential of [[A_c, B_c], [0, 0]] T_u
 * (la_zoh, the one the plant uses; c2d_zoh in Python). Returns 0, or 1 if it is not
 * finite. */
static int c2d(const CtlCoefficients *c, double T_u, CtlDesign *D)
{
    la_mat Ac = {{{0}}}, Bc = {{{0}}}, Ad = {{{0}}}, Bd = {{{0}}};
    const double rows[4][4] = {{0.0, 1.0, 0.0, 0.0},
                               {-c->k_m, -c->c_m, c->Ae_m, 0.0},
                               {0.0, -c->k_pz, -c->g_a, c->g_a},
                               {0.0, 0.0, c->g_b, -c->g_b}};
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) Ac.a[i][j] = rows[i][j];
    Bc.a[2][0] = c->b_u;
    if (la_zoh(4, 1, &Ac, &Bc, T_u, &Ad, &Bd)) return 1;
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) D->A[i][j] = Ad.a[i][j];
        D->B[i] = Bd.a[i][0];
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
        if (r >= 1.0 - 1e-9) {
            double lo, hi;
            la_pbh_sigma(N, &Ah, Bh, wr[k], wi[k], &lo, &hi);
            if (lo < 1e-10 * scale) {
                snprintf(why, why_size, "the design model is not stabilizable: the mode at "
                         "(%.6g%+.6gj) (|z| = %.6g) cannot be reached by the input (check b_u)",
                         wr[k], wi[k], r);
                return 1;
            }
        }
    }
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) G.a[i][j] = Bh[i] * Bh[j] / in->R;
    if (la_dare_sda(N, &Ah, &G, &Qh, &Sh)) {
        snprintf(why, why_size, "the design model is not stabilizable with this Q and R "
                 "(the Riccati iteration did not converge)");
        return 1;
    }
    /* Kh = (B' S B + R)^-1 B' S A (control.dlqr), then Newton (Hewer) steps from it:
     * S of the closed loop by a Stein equation, the gain again. The doubling alone
     * leaves ~1e-9 relative error in F for weights like Eq. 27's at 20 ms; two steps
     * bring it to the accuracy of the problem. */
    double Kh[LA_MAX];
    for (int step = 0; step < 3; step++) {
        double SB[LA_MAX], BSB = 0.0;
        for (int i = 0; i < N; i++) {
            SB[i] = 0.0;
            for (int k = 0; k < N; k++) SB[i] += Sh.a[i][k] * Bh[k];
        }
        for (int k = 0; k < N; k++) BSB += Bh[k] * SB[k];
        for (int j = 0; j < N; j++) {
            double g = 0.0;
            for (int k = 0; k < N; k++) g += SB[k] * Ah.a[k][j];
            Kh[j] = g / (BSB + in->R);
        }
        if (step == 2) break;
        la_mat Ac = {{{0}}}, Qk = {{{0}}}, Sn = {{{0}}};
        for (int i = 0; i < N; i++)
            for (int j = 0; j < N; j++) {
                Ac.a[i][j] = Ah.a[i][j] - Bh[i] * Kh[j];
                Qk.a[i][j] = Qh.a[i][j] + in->R * Kh[i] * Kh[j];
            }
        if (la_stein(N, &Ac, &Qk, &Sn)) break;       /* not stable: keep the doubling's S */
        Sh = Sn;
    }
    for (int j = 0; j < N; j++) D->F[j] = Kh[j] / s[j];
    la_mat S = {{{0}}}, Acl = {{{0}}};
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) {
            S.a[i][j] = Sh.a[i][j] / (s[i] * s[j]);
            Acl.a[i][j] = D->At.a[i][j] - D->Bt[i] * D->F[j];
        }
    double rho = spectral_radius(N, &Acl);
    D->radius = rho;
    if (!(rho < 1.0)) {
        snprintf(why, why_size, "the LQ closed loop is not Schur stable (spectral radius %.6g)",
                 rho);
        return 1;
    }
    /* residual A' S A - S - G' (R + B' S B)^-1 G + Q, G = B' S A */
    la_mat T = {{{0}}}, ASA = {{{0}}}, Res = {{{0}}};
    double g[LA_MAX], sb[LA_MAX], bsb = 0.0;
    la_mul(N, N, N, &S, &D->At, &T);
    la_mul_tn(N, N, N, &D->At, &T, &ASA);
    for (int i = 0; i < N; i++) {
        sb[i] = 0.0;
        for (int k = 0; k < N; k++) sb[i] += S.a[i][k] * D->Bt[k];
    }
    for (int k = 0; k < N; k++) bsb += D->Bt[k] * sb[k];
    for (int j = 0; j < N; j++) {
        g[j] = 0.0;
        for (int k = 0; k < N; k++) g[j] += sb[k] * D->At.a[k][j];
    }
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++)
            Res.a[i][j] = ASA.a[i][j] - S.a[i][j] - g[i] * g[j] / (in->R + bsb)
                          + (i == j ? in->q[i] : 0.0);
    D->riccati_residual = scaled_residual(N, &Res, &S);
    return 0;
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
    la_mat P = {{{0}}};
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) P.a[i][j] = Ph.a[i][j] / (s[i] * s[j]);
    for (int i = 0; i < N; i++)
        for (int j = i; j < N; j++) {
            double m = 0.5 * (P.a[i][j] + P.a[j][i]);
            P.a[i][j] = P.a[j][i] = m;
        }
    D->P = P;
    la_mat T = {{{0}}}, Res = {{{0}}}, Pn = {{{0}}};
    la_mul(N, N, N, &P, &Acl, &T);
    la_mul_tn(N, N, N, &Acl, &T, &Res);
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) Res.a[i][j] += (i == j ? 1.0 : 0.0) - P.a[i][j];
    D->lyapunov_residual = scaled_residual(N, &Res, &P);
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

static int kalman(const CtlDesignInput *in, CtlDesign *D, char *why, size_t why_size)
{
    la_mat A = {{{0}}}, An = {{{0}}}, Qn = {{{0}}}, T = {{{0}}}, T2 = {{{0}}}, Rv = {{{0}}};
    la_mat As = {{{0}}}, Ast = {{{0}}}, Qs = {{{0}}}, I = {{{0}}}, Ps = {{{0}}};
    double s[4];
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) A.a[i][j] = D->A[i][j];
        Rv.a[i][i] = in->R_v[i];
    }
    la_eye(4, &An);
    for (int k = 0; k < in->kalman_steps; k++) {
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
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            As.a[i][j] = An.a[i][j] / s[i] * s[j];
            Qs.a[i][j] = Qn.a[i][j] / (s[i] * s[j]);
        }
    la_transpose(4, 4, &As, &Ast);
    la_eye(4, &I);                 /* B = I and R = R_e / (s s') = I in noise units */
    if (la_dare_sda(4, &Ast, &I, &Qs, &Ps)) {
        snprintf(why, why_size, "the Kalman Riccati iteration did not converge");
        return 1;
    }
    la_mat P = {{{0}}}, PR = {{{0}}}, K = {{{0}}}, post = {{{0}}}, Res = {{{0}}};
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) P.a[i][j] = Ps.a[i][j] * (s[i] * s[j]);
    for (int i = 0; i < 4; i++)
        for (int j = i; j < 4; j++) P.a[i][j] = P.a[j][i] = 0.5 * (P.a[i][j] + P.a[j][i]);
    /* K = P (P + R_e)^-1 = ((P + R_e)^-1 P)' with both symmetric */
    int piv[LA_MAX];
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) PR.a[i][j] = P.a[i][j] + (i == j ? in->R_e[i] : 0.0);
    T = P;
    la_lu(4, &PR, piv);
    la_lu_solve(4, &PR, piv, 4, &T);
    la_transpose(4, 4, &T, &K);
    la_mul(4, 4, 4, &K, &P, &T);
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) post.a[i][j] = P.a[i][j] - T.a[i][j];
    la_mul(4, 4, 4, &An, &post, &T);
    la_mul_nt(4, 4, 4, &T, &An, &Res);
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) Res.a[i][j] += Qn.a[i][j] - P.a[i][j];
    D->kalman_residual = scaled_residual(4, &Res, &P);
    if (!(D->kalman_residual < CTL_RESIDUAL_TOLERANCE)) {
        snprintf(why, why_size, "the Kalman Riccati solution is inaccurate (scaled residual "
                 "%.3g)", D->kalman_residual);
        return 1;
    }
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) { D->K[i][j] = K.a[i][j]; D->kalman_P[i][j] = P.a[i][j]; }
    D->has_kalman = 1;
    return 0;
}

CTL_API int ctl_design(const CtlDesignInput *in, CtlDesign *D, char *why, size_t why_size)
{
    char a[40];
    memset(D, 0, sizeof *D);
    if (in->d < 1) {
        snprintf(why, why_size, "the augmented model needs a delay of at least one input "
                 "period (L + extra_delay = 0 s)");
        return 1;
    }
    if (in->d > CTL_DMAX) {
        snprintf(why, why_size, "(L + extra_delay) / T_u = %d delay states, but q has entries "
                 "for at most %d", in->d, CTL_DMAX);
        return 1;
    }
    if (in->n < 1 || in->n > CTL_NMAX) {
        snprintf(why, why_size, "n = T_y / T_u = %d must be in 1 .. %d", in->n, CTL_NMAX);
        return 1;
    }
    for (int j = 0; j < 4 + in->d; j++)
        if (!(isfinite(in->q[j]) && in->q[j] >= 0.0)) {
            fmu_repr(in->q[j], a, sizeof a);
            snprintf(why, why_size, "q[%d] = %s must be finite and >= 0 (Q positive "
                     "semidefinite)", j + 1, a);
            return 1;
        }
    if (!(isfinite(in->R) && in->R > 0.0)) {
        fmu_repr(in->R, a, sizeof a);
        snprintf(why, why_size, "R = %s must be > 0", a);
        return 1;
    }
    D->n = in->n;
    D->d = in->d;
    D->N = 4 + in->d;
    if (c2d(&in->coeffs, in->T_u, D)) {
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
    if (!(D->riccati_residual < CTL_RESIDUAL_TOLERANCE)) {
        snprintf(why, why_size, "the Riccati solution is inaccurate (scaled residual %.3g)",
                 D->riccati_residual);
        return 1;
    }
    if (!(D->lyapunov_residual < CTL_RESIDUAL_TOLERANCE)) {
        snprintf(why, why_size, "the Lyapunov solution is inaccurate (scaled residual %.3g)",
                 D->lyapunov_residual);
        return 1;
    }
    if (in->kalman && kalman(in, D, why, why_size)) return 1;
    return 0;
}

/* x' P x, for the laws. */
CTL_API double ctl_quadratic(int n, const la_mat *M, const double *x) { return quad(n, M, x); }
