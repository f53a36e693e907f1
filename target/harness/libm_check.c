/*
 * libm_check.c: this platform's libm (newlib's on the target) against the host's
 * (glibc's results, libm_data.h) for exp, log, log2, pow and hypot over the ranges
 * the C code uses: per function the inputs whose results differ and the largest
 * difference in units in the last place. A measurement: the exit status is 0 when it
 * ran (the closed loop's bit-for-bit comparisons say whether a difference matters).
 */
#include <math.h>

#include "compare.h"
#include "libm_data.h"
#include "platform.h"

typedef double (*Fn)(double, double);

static double f_exp(double x, double y) { (void)y; return exp(x); }
static double f_log(double x, double y) { (void)y; return log(x); }
static double f_log2(double x, double y) { (void)y; return log2(x); }
static double f_pow(double x, double y) { return pow(x, y); }
static double f_hypot(double x, double y) { return hypot(x, y); }

static void check(const char *name, Fn f, const double *in, const double *out) {
    int differing = 0;
    uint64_t worst = 0;
    for (int i = 0; i < LIBM_COUNT; i++) {
        /* volatile: the call is made here, not folded by the compiler */
        volatile double x = in[2 * i], y = in[2 * i + 1];
        double got = f(x, y);
        if (bits_of(got) != bits_of(out[i])) {
            uint64_t d = ulps(got, out[i]);
            differing++;
            if (d > worst) worst = d;
        }
    }
    plat_printf("libm %s inputs %d differing %d max_ulps %lu\n", name, LIBM_COUNT, differing,
                (unsigned long)worst);
}

int main(void) {
    check("exp", f_exp, LIBM_EXP_IN, LIBM_EXP_OUT);
    check("log", f_log, LIBM_LOG_IN, LIBM_LOG_OUT);
    check("log2", f_log2, LIBM_LOG2_IN, LIBM_LOG2_OUT);
    check("pow", f_pow, LIBM_POW_IN, LIBM_POW_OUT);
    check("hypot", f_hypot, LIBM_HYPOT_IN, LIBM_HYPOT_OUT);
    plat_printf("RESULT PASS\n");
    return 0;
}
