/*
 * estimator.h: the Kalman filter of Sec. 6.2 (Eq. 22-26) for the multirate loop, the
 * C twin of controller_fmu/estimator.KalmanFilter: predict through the known,
 * delayed inputs at T_u, correct once per measurement with the design's gain.
 */
#ifndef CTL_ESTIMATOR_H
#define CTL_ESTIMATOR_H

#include "design.h"

/* Advance the estimate x (4 entries; all NaN: no prior yet) through the n acting
 * inputs [kg/s] and correct it with y if `measured`. Without a prior the first
 * measured y becomes the estimate. */
CTL_API void ctl_filter_update(const CtlDesign *D, double *x, const double *u_acting, int n,
                               const double *y, int measured);

/* Whether the filter has an estimate to predict from (every entry finite). */
CTL_API int ctl_filter_has_prior(const double *x);

#endif /* CTL_ESTIMATOR_H */
