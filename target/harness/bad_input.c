/*
 * bad_input.c: the controller library refusing what the FMU refuses, with the FMU's
 * words: a decision before initialization, parameters out of range, unknown or
 * fixed after initialization, parameters that break a joint rule, measurements that
 * are NaN, infinite or beyond their bound, a block without room for the design's
 * workspace. Each call's status and message is printed
 * (tests/test_target.py compares them with the controller FMU's log and the
 * target's lines with the host's); a refused call must leave the controller's bytes
 * as they were. Exit status 0 if every status is the expected one and every
 * refusal changed nothing; a fault would end the program with 3 instead.
 */
#include <math.h>
#include <string.h>

#include "mpc_embedded.h"
#include "platform.h"

#define BLOCK_BYTES (64 * 1024)

static double block[BLOCK_BYTES / sizeof(double)], before[BLOCK_BYTES / sizeof(double)];
static int failures = 0;

static void snapshot(void) { memcpy(before, block, mpc_size()); }

/* The state (all but the message) as the snapshot has it. */
static int unchanged(void) {
    size_t skip = mpc_state_offset();
    return memcmp((const char *)before + skip, (const char *)block + skip, mpc_size() - skip) == 0;
}

static void expect(MpcController *c, const char *what, MpcStatus got, MpcStatus want) {
    int same = unchanged();
    plat_printf("%s: status %d message \"%s\"%s\n", what, (int)got, mpc_message(c),
                got == MPC_REFUSED ? (same ? " unchanged" : " CHANGED") : "");
    if (got != want || (got == MPC_REFUSED && !same)) {
        plat_printf("FAIL: %s: expected status %d%s\n", what, (int)want,
                    got == MPC_REFUSED && !same ? " and the controller unchanged" : "");
        failures++;
    }
}

int main(void) {
    MpcController *c = mpc_place(block, sizeof block);
    double U[16], y[4] = {1e-4, 0.0, 0.0, 0.0};
    if (!c) { plat_printf("FAIL: a controller needs %u bytes\n", (unsigned)mpc_size()); return 1; }
    snapshot();
    expect(c, "decide before initialize", mpc_decide(c, y, U), MPC_REFUSED);
    expect(c, "method = 7", mpc_set(c, "method", 7.0), MPC_REFUSED);
    expect(c, "q[1] = nan", mpc_set(c, "q[1]", NAN), MPC_REFUSED);
    expect(c, "T_u = -1", mpc_set(c, "T_u", -1.0), MPC_REFUSED);
    expect(c, "G_minus = 1", mpc_set(c, "G_minus", 1.0), MPC_REFUSED);
    expect(c, "R = inf", mpc_set(c, "R", INFINITY), MPC_REFUSED);
    expect(c, "unknown parameter", mpc_set(c, "no_such_parameter", 1.0), MPC_REFUSED);
    expect(c, "T_u = 0.003", mpc_set(c, "T_u", 0.003), MPC_OK);
    snapshot();
    expect(c, "initialize with T_y / T_u not whole", mpc_initialize(c), MPC_REFUSED);
    expect(c, "T_u = 0.005", mpc_set(c, "T_u", 0.005), MPC_OK);
    expect(c, "kalman = 1", mpc_set(c, "kalman", 1.0), MPC_OK);
    expect(c, "initialize", mpc_initialize(c), MPC_OK);
    expect(c, "decide", mpc_decide(c, y, U), MPC_OK);
    snapshot();
    expect(c, "method = 3 after initialize", mpc_set(c, "method", 3.0), MPC_REFUSED);
    y[0] = NAN;
    long before_warnings = plat_allocations();
    expect(c, "decide z_meas = nan", mpc_decide(c, y, U), MPC_WARNING);
    for (int j = 0; j < mpc_commands(); j++)
        if (U[j] != 0.0) { plat_printf("FAIL: valves not closed\n"); failures++; }
    y[0] = 1e-4;
    y[2] = INFINITY;
    expect(c, "decide p_a_meas = inf", mpc_decide(c, y, U), MPC_WARNING);
    y[2] = 0.0;
    y[1] = -1e6;
    expect(c, "decide dz_meas = -1e6", mpc_decide(c, y, U), MPC_WARNING);
    y[1] = 0.0;
    /* the warnings' texts are printf'd (fmu_repr): what that allocates, if anything */
    plat_printf("allocations in the three warned decisions: %ld\n",
                before_warnings < 0 ? -1L : plat_allocations() - before_warnings);
    expect(c, "decide again", mpc_decide(c, y, U), MPC_OK);
    snapshot();
    expect(c, "dV_threshold = nan", mpc_set(c, "dV_threshold", NAN), MPC_REFUSED);
    expect(c, "dV_threshold = -1e5", mpc_set(c, "dV_threshold", -1e5), MPC_OK);
    /* the design's workspace: the block beyond mpc_size(), refused when one double short */
    size_t need = mpc_workspace_size(c);
    plat_printf("workspace %u bytes\n", (unsigned)need);
    if (need == 0 || mpc_size() + need > sizeof block) {
        plat_printf("FAIL: workspace of %u bytes\n", (unsigned)need);
        failures++;
    } else {
        c = mpc_place(block, mpc_size() + need - sizeof(double));
        expect(c, "kalman = 1 (short block)", mpc_set(c, "kalman", 1.0), MPC_OK);
        snapshot();
        expect(c, "initialize in a block short of its workspace", mpc_initialize(c),
               MPC_REFUSED);
        c = mpc_place(block, mpc_size() + need);
        expect(c, "kalman = 1 (whole block)", mpc_set(c, "kalman", 1.0), MPC_OK);
        expect(c, "initialize in mpc_size() + mpc_workspace_size() bytes", mpc_initialize(c),
               MPC_OK);
        expect(c, "decide in it", mpc_decide(c, y, U), MPC_OK);
    }
    plat_printf("RESULT %s\n", failures ? "FAIL" : "PASS");
    return failures ? 1 : 0;
}
