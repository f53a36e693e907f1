/*
 * design.h: the controller's design at initialization (Eq. 3-12, 22-26), the C
 * twin of controller_fmu/design.py and estimator.kalman_gain.
 *
 * Every solve is done in a basis balanced by the diagonal scaling of LAPACK
 * dgebal (powers of two, hence exact, the same scaling scipy.linalg.matrix_balance
 * gives); each solver's solution is refined by Newton steps while its residual
 * decreases and refused if its relative residual (the residual over the magnitude of
 * the terms it is computed from) stays above CTL_RESIDUAL_ULPS * N * eps, as the
 * Python design does.
 */
#ifndef CTL_DESIGN_H
#define CTL_DESIGN_H

#include <stddef.h>

#include "fmu_model.h"   /* config.h (FMU_CONST_*), fmu_repr */
#include "linalg.h"

/* Largest n = T_y / T_u any build supports (N_BUILT is 4, 6 or 8). */
#define CTL_NMAX 8
/* Largest number of delay states: q has N_Q entries (controller_fmu.variables.N_Q,
 * generated into config.h), 4 of them physical; the matrices hold them all. */
#if FMU_CONST_N_Q > LA_MAX || FMU_CONST_N_Q < 5
#error "N_Q (controller_fmu/variables.py) must be in 5 .. LA_MAX (table_model/native/dense.h)"
#endif
#define CTL_DMAX (FMU_CONST_N_Q - 4)

/* The design model (Eq. 1): the seven coefficients the controller has as parameters. */
typedef struct {
    double k_m, c_m, Ae_m, k_pz, g_a, g_b, b_u;
} CtlCoefficients;

/* What the design is computed from. */
typedef struct {
    CtlCoefficients coeffs;
    double T_u;              /* input period [s] */
    int n;                   /* T_y / T_u, 1 .. CTL_NMAX */
    int d;                   /* delay states (L + extra_delay) / T_u, 1 .. CTL_DMAX */
    double q[LA_MAX];        /* diagonal of Q, the first 4 + d entries are used */
    double R;                /* input weight */
    int kalman;              /* compute the Kalman gain */
    int kalman_steps;        /* model steps per correction: n (lifted) or 1 (Eq. 24) */
    double R_e[4], R_v[4];   /* noise variances (Eq. 25, 26) */
} CtlDesignInput;

/* Everything the laws and the filter need; plain data (copied with a saved state). */
typedef struct {
    int n, d, N;                        /* N = 4 + d */
    double A[4][4], B[4];               /* ZOH model at T_u */
    la_mat At;                          /* delay-augmented model (Eq. 3-4) */
    double Bt[LA_MAX];
    double F[LA_MAX];                   /* u = -F x~ */
    la_mat P;                           /* Lyapunov matrix (Eq. 10) */
    la_mat Am;                          /* A~^n (Eq. 8) */
    double Bm[LA_MAX][CTL_NMAX];        /* [A~^(n-1) B~ ... B~] */
    double X[CTL_NMAX][CTL_NMAX];       /* Bm' P Bm */
    double Y[LA_MAX][CTL_NMAX];         /* Am' P Bm */
    la_mat W;                           /* Am' P Am - P */
    double riccati_residual, lyapunov_residual, radius;   /* relative residuals */
    int has_kalman;
    double K[4][4];                     /* Kalman gain, x+ = x- + K (y - x-) */
    double kalman_P[4][4];              /* steady-state prior covariance */
    double kalman_residual;
} CtlDesign;

/* A refined solution is refused if its relative residual is above
 * CTL_RESIDUAL_ULPS * N * DBL_EPSILON for N states; at most CTL_NEWTON_STEPS Newton steps
 * refine a solver's solution (controller_fmu.accuracy.RESIDUAL_ULPS and NEWTON_STEPS,
 * generated into config.h). */
#define CTL_RESIDUAL_ULPS FMU_CONST_RESIDUAL_ULPS
#define CTL_NEWTON_STEPS FMU_CONST_NEWTON_STEPS
/* Singular value, relative to the largest, below which a PBH matrix counts as singular,
 * and the distance of |lambda| from 1 within which a mode counts as on the unit circle
 * (controller_fmu.accuracy.PBH_RTOL, UNIT_CIRCLE_TOL). */
#define CTL_PBH_RTOL FMU_CONST_PBH_RTOL
#define CTL_UNIT_CIRCLE_TOL FMU_CONST_UNIT_CIRCLE_TOL

/* Doubles of workspace ctl_design needs for N = 4 + d states and n = T_y / T_u (also
 * enough for ctl_c2d). */
CTL_API size_t ctl_design_work(int N, int n);

/* Compute the design, its temporaries in w (at least ctl_design_work(4 + in->d, in->n)
 * doubles free, given back when it returns). Returns 0, or nonzero with `why` saying
 * what is wrong. */
CTL_API int ctl_design(const CtlDesignInput *in, CtlDesign *D, char *why, size_t why_size,
                       la_work *w);

/* The design plant's exact ZOH model over T [s] (c2d_zoh in Python): A, B, the
 * temporaries in w (ctl_design_work(4, 1) doubles). Returns 0, or 1 if it is not finite. */
CTL_API int ctl_c2d(const CtlCoefficients *c, double T, double A[4][4], double B[4], la_work *w);

/* x' M x over the first n entries. */
CTL_API double ctl_quadratic(int n, const la_mat *M, const double *x);

/* Bytes of workspace the controller model's setup needs for d delay states and
 * n = T_y / T_u (0 out of range): defined in model.c, for the embedded library. */
size_t ctl_model_workspace(int d, int n);

#endif /* CTL_DESIGN_H */
