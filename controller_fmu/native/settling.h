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
/* Longest delay line of the design model in pulse slots: d * slots / n. */
#define CTL_SHIELD_MAX_LINE (CTL_DMAX * CTL_NMAX)
/* settling.GAIN_TOLERANCE (generated into config.h) */
#define CTL_GAIN_TOLERANCE FMU_CONST_SETTLE_GAIN_TOLERANCE

typedef struct {
    double gain[LA_MAX];          /* gain . x~ = rest position [m] */
    la_mat period;                /* free response of x~ over T_y (the design's Am) */
    double noise[4];              /* sqrt(R_e) [m, m/s, Pa, Pa] */
    double shift_plus, shift_minus; /* rest shift of one G+ / G- pulse [m] */
    double price;                 /* [m^2] per pulse */
    int d, max_pulses, wait, slots;
    double equilibrium[LA_MAX];   /* the model at rest at 1 m, delay line empty */
    double pulse_A[4][4], pulse_B[4]; /* the design plant over one pulse slot */
    int pulse_delay;              /* the delay line in slots, d slots / n */
    double filter_gain[4][4];     /* the Kalman gain, or the identity */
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
    int has_check;                /* the last plan's outcome is still to be checked */
    double check[3];              /* its rest estimate, standard error, shift [m] */
    int down;                     /* stood down until the law next acts */
} CtlSettler;

/* settling.Shield: the mode's pulses in the law's estimate when the gain is off. */
typedef struct {
    int active;                   /* the mode has fired since the law last acted */
    double truth[4];              /* the design plant at pulse resolution */
    double line[CTL_SHIELD_MAX_LINE]; /* pulse flows in its delay line, oldest first */
    double offset[4], per_gain[4];
} CtlShield;

/* settling.settling_design; period: the design's Am ((4 + d) square), R_e: variances;
 * slots: pulse slots per period; K: the Kalman gain, or NULL without the filter.
 * Returns 0, or 1 if the model over one pulse slot is not finite. */
CTL_API int ctl_settle_design(const CtlCoefficients *c, double T_u, double T_y, int d,
                              const la_mat *period, const double *R_e, double G_plus,
                              double G_minus, double wait, double price, int max_pulses,
                              int slots, const double (*K)[4], CtlSettleDesign *S,
                              la_work *work);

/* settling.outcome_surprises at z = Z_CONFIDENCE and GAIN_TOLERANCE */
CTL_API int ctl_outcome_surprises(double before, double sigma_before, double shift,
                                  double after, double sigma_after);

/* Shield.reset, .measure (ok: the measurement was usable; ff: the feedforward), .advance
 * (pulses: the slots' flows [kg/s], NULL for none), .deviation at a relative gain error. */
CTL_API void ctl_shield_reset(CtlShield *h);
CTL_API void ctl_shield_measure(const CtlSettleDesign *S, CtlShield *h, int ok,
                                const double *ff);
CTL_API void ctl_shield_advance(const CtlSettleDesign *S, CtlShield *h, const double *pulses);
CTL_API void ctl_shield_deviation(const CtlShield *h, double error, double *out);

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
