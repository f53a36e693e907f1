/*
 * settling.h: the settling mode (beyond the paper), the C twin of
 * controller_fmu/settling.py: the rest position estimated by weighted least squares
 * over the window since the last command (the design model's free response, the
 * commands in the delay line known), and the pulse planner that brings it closest to
 * zero over its confidence interval, at a price per pulse.
 * Plain fixed-size data: a saved FMU state is a byte copy.
 */
#ifndef CTL_SETTLING_H
#define CTL_SETTLING_H

#include "design.h"

/* Most pulses in one plan (the settle_pulses parameter's upper bound). */
#define CTL_SETTLE_MAX_PULSES 64

typedef struct {
    double gain[LA_MAX];          /* gain . x~ = rest position [m] */
    la_mat period;                /* free response of x~ over T_y (the design's Am) */
    double noise[4];              /* sqrt(R_e) [m, m/s, Pa, Pa] */
    double shift_plus, shift_minus; /* rest shift of one G+ / G- pulse [m] */
    double price;                 /* [m^2] per pulse */
    int d, max_pulses, wait, slots;
} CtlSettleDesign;

/* settling.RestEstimator: the window's normal equations in units of the noise. */
typedef struct {
    int started, count;           /* the window has begun; measurements taken */
    double response[LA_MAX][5];   /* [Phi_k | xi_k]: free response of [I; 0 | 0; delay] */
    double rest_delay;            /* rest shift of the delay line at the start [m] */
    double info[4][4], vector[4], squares;
} CtlRestWindow;

typedef struct {
    int quiet;                    /* decisions since the last command */
    CtlRestWindow window;
    int pending[CTL_SETTLE_MAX_PULSES]; /* the plan's pulses still to go out, +1 / -1 */
    int n_pending;
    int acting;                   /* the last decision's commands were the mode's */
} CtlSettler;

/* settling.settling_design; period: the design's Am ((4 + d) square), R_e: variances;
 * slots: pulse slots per period. */
CTL_API void ctl_settle_design(const CtlCoefficients *c, double T_u, double T_y, int d,
                               const la_mat *period, const double *R_e, double G_plus,
                               double G_minus, double wait, double price, int max_pulses,
                               int slots, CtlSettleDesign *S);

/* settling.plan_pulses (max_net: most unpaired pulses) */
CTL_API void ctl_plan_pulses(double r, double sigma, double shift_plus, double shift_minus,
                             double price, int max_pulses, int max_net, int *n_plus,
                             int *n_minus);

/* RestEstimator.estimate: 0 with the rest [m] and its standard error [m] (INFINITY below
 * two measurements); 1 when the window holds no measurement or its normal equations are
 * not positive definite (a corrupted state). */
CTL_API int ctl_rest_estimate(const CtlSettleDesign *S, const CtlRestWindow *w, double *rest,
                              double *sigma);

/* Settler.decide: 1 with the mode's pulses in pulses[0 .. slots-1] [kg/s], or 0 for the
 * law's decision. y: the measurement, NULL when it was unusable; delay: the d commands
 * in the delay line, oldest first [kg/s]. */
CTL_API int ctl_settle_decide(const CtlSettleDesign *S, CtlSettler *t, const double *U_law,
                              int n, const double *y, const double *delay, double G_plus,
                              double G_minus, double *pulses);

#endif /* CTL_SETTLING_H */
