/*
 * run_loop.c: the closed loop (the PneumaticIsolationTableMPC's model.c with the
 * plant's and the controller's model.c as its parts) through the FMI-free layer
 * (fmu_embedded.h), every output at every 5 ms sample compared bit for bit with the
 * closed-loop FMU's on the host (case_data.h). Exit status 0 only if all are equal.
 */
#include <math.h>
#include <stdio.h>

#include "case_data.h"
#include "compare.h"
#include "fmu_embedded.h"
#include "platform.h"

#define MAX_OUTPUTS 64
#define BLOCK_BYTES (512 * 1024)

static double block[BLOCK_BYTES / sizeof(double)];   /* the instance (the board's RAM) */

static double worst_relative = 0.0;      /* the largest |got - want| / max(1, |want|) */
static int command_mismatches = 0;       /* of them, in the commands u and U[1..N] */

static int compare(int sample, const FmuEmbedded *e, const int *vr, int *mismatches) {
    for (int i = 0; i < CASE_N_OUTPUTS; i++) {
        double got = fmu_embedded_get(e, vr[i]), want = CASE_SAMPLES[sample * CASE_N_OUTPUTS + i];
        if (bits_of(got) != bits_of(want)) {
            char a[17], b[17];
            double scale = fabs(want) > 1.0 ? fabs(want) : 1.0;
            if (!(fabs(got - want) / scale <= worst_relative)) worst_relative = fabs(got - want) / scale;
            if (CASE_OUTPUTS[i][0] == 'U' || (CASE_OUTPUTS[i][0] == 'u' && !CASE_OUTPUTS[i][1]))
                command_mismatches++;
            hex_bits(got, a);
            hex_bits(want, b);
            if (*mismatches < 5)
                plat_printf("MISMATCH sample %d (t = %.3f s) %s: %s, host %s (%.17g vs %.17g)\n",
                            sample, sample * CASE_STEP, CASE_OUTPUTS[i], a, b, got, want);
            ++*mismatches;
        }
    }
    return 0;
}

int main(void) {
    int vr[MAX_OUTPUTS], mismatches = 0;
    unsigned worst = 0;
    FmuEmbedded *e = fmu_embedded_place(block, sizeof block);
    if (!e || CASE_N_OUTPUTS > MAX_OUTPUTS) {
        plat_printf("FAIL: the instance needs %u bytes\n", (unsigned)fmu_embedded_size());
        return 1;
    }
    for (int i = 0; i < CASE_N_OUTPUTS; i++)
        if ((vr[i] = fmu_embedded_find(CASE_OUTPUTS[i])) < 0) {
            plat_printf("FAIL: no output %s\n", CASE_OUTPUTS[i]);
            return 1;
        }
    for (int i = 0; i < CASE_N_PARAMETERS; i++)
        if (fmu_embedded_set_named(e, CASE_PARAMETERS[i].name, CASE_PARAMETERS[i].value)) {
            plat_printf("FAIL: %s: %s\n", CASE_PARAMETERS[i].name, fmu_embedded_message(e));
            return 1;
        }
    if (fmu_embedded_initialize(e) == FMU_EMBEDDED_REFUSED) {
        plat_printf("FAIL: initialize: %s\n", fmu_embedded_message(e));
        return 1;
    }
    compare(0, e, vr, &mismatches);
    for (int k = 1; k < CASE_N_SAMPLES; k++) {
        unsigned t0 = plat_ticks(), dt;
        if (fmu_embedded_step(e, CASE_STEP) == FMU_EMBEDDED_REFUSED) {
            plat_printf("FAIL: step %d: %s\n", k, fmu_embedded_message(e));
            return 1;
        }
        dt = (plat_ticks() - t0) & PLAT_TICK_MASK;
        if (dt > worst) worst = dt;
        compare(k, e, vr, &mismatches);
    }
    plat_printf("loop %s on %s: %d samples of %d outputs, mismatches %d, instance %u bytes, "
                "ticks_worst_step %u, stack_used %u\n", CASE_NAME, plat_name(), CASE_N_SAMPLES,
                CASE_N_OUTPUTS, mismatches, (unsigned)fmu_embedded_size(), worst,
                (unsigned)plat_stack_used());
    plat_printf("largest relative difference %.3g, in the commands %d\n", worst_relative,
                command_mismatches);
    plat_printf("RESULT %s\n", mismatches ? "FAIL" : "PASS");
    return mismatches ? 1 : 0;
}
