/*
 * settling.h: the settling mode (beyond the paper), the C twin of
 * controller_fmu/settling.py: the rest position predicted from the measurement and
 * the delay line, averaged (Welford) since the last command, and the pulse planner
 * that brings it closest to zero over its confidence interval, at a price per pulse.
 * Plain fixed-size data: a saved FMU state is a byte copy.
 */
#ifndef CTL_SETTLING_H
#define CTL_SETTLING_H

#include "design.h"

/* Most pulses in one plan (the settle_pulses parameter's upper bound). */
#define CTL_SETTLE_MAX_PULSES 32

typedef struct {
    double gain[LA_MAX];          /* gain . [y, u[k-d] .. u[k-1]] = rest position [m] */
    double shift_plus, shift_minus; /* rest shift of one G+ / G- pulse [m] */
    double price;                 /* [m^2] per pulse */
    int max_pulses, wait, slots;
} CtlSettleDesign;

typedef struct {
    int quiet, count;             /* decisions since the last command, predictions averaged */
    double mean, m2;              /* Welford's running mean [m] and squared deviations [m^2] */
    int pending[CTL_SETTLE_MAX_PULSES]; /* the plan's pulses still to go out, +1 / -1 */
    int n_pending;
    int acting;                   /* the last decision's commands were the mode's */
} CtlSettler;

/* settling.settling_design; slots: pulse slots per period. */
CTL_API void ctl_settle_design(const CtlCoefficients *c, double T_u, double T_y, int d,
                               double G_plus, double G_minus, double wait, double price,
                               int max_pulses, int slots, CtlSettleDesign *S);

/* settling.plan_pulses */
CTL_API void ctl_plan_pulses(double r, double sigma, double shift_plus, double shift_minus,
                             double price, int max_pulses, int *n_plus, int *n_minus);

/* Settler.decide: 1 with the mode's pulses in pulses[0 .. slots-1] [kg/s], or 0 for the
 * law's decision. has_rest = 0: the measurement was unusable. */
CTL_API int ctl_settle_decide(const CtlSettleDesign *S, CtlSettler *t, const double *U_law,
                              int n, int has_rest, double rest, double G_plus, double G_minus,
                              double *pulses);

#endif /* CTL_SETTLING_H */
