/*
 * harness.c: a test-only entry point into the native controller's design and laws,
 * compiled with table_model/native/dense.c and controller_fmu/native/{linalg,design}.c
 * into a shared library that tests/test_native_controller.py loads with ctypes.
 *
 * ctl_test_design(p, out, why, why_size, work): p and out are flat arrays, laid out as
 * DESIGN_INPUT and DESIGN_OUTPUT in the test (every matrix LA_MAX x LA_MAX or
 * LA_MAX x CTL_NMAX, row-major); work[0] gets the most of its workspace the design used,
 * work[1] ctl_design_work (doubles), the size it was given.
 */
#include <stdlib.h>
#include <string.h>

#include "design.h"

int ctl_test_design(const double *p, double *out, char *why, int why_size, double *work);

int ctl_test_design(const double *p, double *out, char *why, int why_size, double *work)
{
    CtlDesignInput in;
    CtlDesign D;
    la_work w;
    memset(&in, 0, sizeof in);
    in.coeffs.k_m = p[0]; in.coeffs.c_m = p[1]; in.coeffs.Ae_m = p[2]; in.coeffs.k_pz = p[3];
    in.coeffs.g_a = p[4]; in.coeffs.g_b = p[5]; in.coeffs.b_u = p[6];
    in.T_u = p[7];
    in.n = (int)p[8];
    in.d = (int)p[9];
    in.R = p[10];
    in.kalman = (int)p[11];
    in.kalman_steps = (int)p[12];
    for (int i = 0; i < 4; i++) { in.R_e[i] = p[13 + i]; in.R_v[i] = p[17 + i]; }
    for (int i = 0; i < LA_MAX; i++) in.q[i] = p[21 + i];
    size_t size = in.d >= 1 && in.d <= CTL_DMAX && in.n >= 1 && in.n <= CTL_NMAX
                  ? ctl_design_work(4 + in.d, in.n) : 0;
    double *base = malloc((size ? size : 1) * sizeof *base);
    if (!base) return -1;
    la_work_init(&w, base, size);
    int rc = ctl_design(&in, &D, why, (size_t)why_size, &w);
    work[0] = (double)w.peak;
    work[1] = (double)size;
    free(base);
    double *o = out;
    for (int i = 0; i < 4; i++) for (int j = 0; j < 4; j++) *o++ = D.A[i][j];
    for (int i = 0; i < 4; i++) *o++ = D.B[i];
    for (int i = 0; i < LA_MAX; i++) for (int j = 0; j < LA_MAX; j++) *o++ = D.At.a[i][j];
    for (int i = 0; i < LA_MAX; i++) *o++ = D.Bt[i];
    for (int i = 0; i < LA_MAX; i++) *o++ = D.F[i];
    for (int i = 0; i < LA_MAX; i++) for (int j = 0; j < LA_MAX; j++) *o++ = D.P.a[i][j];
    for (int i = 0; i < LA_MAX; i++) for (int j = 0; j < LA_MAX; j++) *o++ = D.Am.a[i][j];
    for (int i = 0; i < LA_MAX; i++) for (int j = 0; j < CTL_NMAX; j++) *o++ = D.Bm[i][j];
    for (int i = 0; i < CTL_NMAX; i++) for (int j = 0; j < CTL_NMAX; j++) *o++ = D.X[i][j];
    for (int i = 0; i < LA_MAX; i++) for (int j = 0; j < CTL_NMAX; j++) *o++ = D.Y[i][j];
    for (int i = 0; i < LA_MAX; i++) for (int j = 0; j < LA_MAX; j++) *o++ = D.W.a[i][j];
    for (int i = 0; i < 4; i++) for (int j = 0; j < 4; j++) *o++ = D.K[i][j];
    for (int i = 0; i < 4; i++) for (int j = 0; j < 4; j++) *o++ = D.kalman_P[i][j];
    *o++ = D.riccati_residual;
    *o++ = D.lyapunov_residual;
    *o++ = D.kalman_residual;
    *o++ = D.radius;
    return rc;
}
