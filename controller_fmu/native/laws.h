/*
 * laws.h: the control laws (Eq. 6, 12, 15, 19-20, Steps 1-5, exact search), the C
 * twin of controller_fmu/laws.py with the same update, tie-breaking and stopping
 * rules (see that module's docstring for the reading of Step 2).
 */
#ifndef CTL_LAWS_H
#define CTL_LAWS_H

#include "design.h"

/* step4_range: every element of U may shift in Step 4 / only u[k'+1] .. u[k'+n-1]. */
#define CTL_STEP4_ALL 1
#define CTL_STEP4_PAPER 2

/* One decision and its diagnostics (laws.Decision). */
typedef struct {
    double U[CTL_NMAX];      /* applied over the next n input periods [kg/s] */
    double U_opt[CTL_NMAX];  /* the search result before the branch */
    double J, V, dV;
    int branch;
    int iterations;
} CtlDecision;

/* Three-valued quantizer of Eq. 6 (NaN gives 0). */
CTL_API double ctl_quantize(double sigma, double G_plus, double G_minus);

/* Searches: 1 gradient (Steps 1-4), 2 exact over 3^n, 3 continuous (-X^-1 Y' x). */
enum { CTL_SEARCH_GRADIENT = 1, CTL_SEARCH_EXACT = 2, CTL_SEARCH_CONTINUOUS = 3 };

/* Multirate MPC: search, then the branch condition of Eq. 15. */
CTL_API void ctl_mpc_decision(const CtlDesign *D, const double *x, int search, double G_plus,
                              double G_minus, double dV_threshold, int step4_range,
                              CtlDecision *out);

/* Conventional single-rate switching law of Eq. 19-20 (U of length 1). */
CTL_API void ctl_conventional_decision(const CtlDesign *D, const double *x, double G_plus,
                                       double G_minus, double dV_threshold, int continuous,
                                       CtlDecision *out);

#endif /* CTL_LAWS_H */
