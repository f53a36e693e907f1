/* libm_data.h: inputs and the host's (glibc's) results of the libm functions the C
 * code calls whose results IEEE 754 leaves open (cosim/export/target.py writes them). */
#ifndef LIBM_DATA_H
#define LIBM_DATA_H
extern const int LIBM_COUNT;
/* inputs in pairs (the second 0 for one-argument functions), results */
extern const double LIBM_EXP_IN[], LIBM_EXP_OUT[], LIBM_LOG_IN[], LIBM_LOG_OUT[];
extern const double LIBM_LOG2_IN[], LIBM_LOG2_OUT[], LIBM_POW_IN[], LIBM_POW_OUT[];
extern const double LIBM_HYPOT_IN[], LIBM_HYPOT_OUT[];
#endif
