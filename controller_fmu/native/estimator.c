/*
 * estimator.c: the Kalman filter (see estimator.h).
 */
#include <math.h>
#include <string.h>

#include "estimator.h"

CTL_API int ctl_filter_has_prior(const double *x)
{
    for (int i = 0; i < 4; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

CTL_API void ctl_filter_update(const CtlDesign *D, double *x, const double *u_acting, int n,
                               const double *y, int measured)
{
    if (!ctl_filter_has_prior(x)) {
        if (measured) memcpy(x, y, 4 * sizeof *x);
        return;
    }
    double prior[4], t[4];
    memcpy(prior, x, sizeof prior);
    for (int k = 0; k < n; k++) {
        for (int i = 0; i < 4; i++) {
            double s = 0.0;
            for (int j = 0; j < 4; j++) s += D->A[i][j] * prior[j];
            t[i] = s + D->B[i] * u_acting[k];
        }
        memcpy(prior, t, sizeof prior);
    }
    if (!measured) { memcpy(x, prior, sizeof prior); return; }
    double e[4];
    for (int i = 0; i < 4; i++) e[i] = y[i] - prior[i];
    for (int i = 0; i < 4; i++) {
        double s = 0.0;
        for (int j = 0; j < 4; j++) s += D->K[i][j] * e[j];
        x[i] = prior[i] + s;
    }
}
