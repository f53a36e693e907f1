/*
 * run_controller.c: the controller library (mpc_embedded.h) fed the host's
 * measurements of one case (case_data.h), every decision compared bit for bit with
 * the controller FMU's on the host. Each segment (the impulse scenario, the
 * experiment, a random sweep) starts a fresh controller from a counting allocator.
 * Checked: every value equal, no allocation by anyone (plat_allocations: the
 * program's own and libc's) inside a decision, two allocator calls per controller: its
 * block, and the design's workspace, released before mpc_initialize returns.
 * Printed, per segment: the SysTick ticks of the decisions (median, worst; under
 * qemu -icount shift=0 a tick is 40 instructions), then the stack's depth.
 * Exit status 0 only if everything was equal.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "case_data.h"
#include "compare.h"
#include "mpc_embedded.h"
#include "platform.h"

#define MAX_DECISIONS 4096
#define MAX_COMMANDS 16

typedef struct { long allocations, releases; } Counter;

static void *count_allocate(void *context, size_t size) {
    ((Counter *)context)->allocations++;
    return malloc(size);
}

static void count_release(void *context, void *block) {
    ((Counter *)context)->releases++;
    free(block);
}

static int by_value(const void *a, const void *b) {
    unsigned x = *(const unsigned *)a, y = *(const unsigned *)b;
    return x < y ? -1 : x > y;
}

/* the program's scratch, not the library's: per segment, and over all of them */
static unsigned ticks[MAX_DECISIONS], all_ticks[MAX_DECISIONS];

/* SysTick against a loop of a known instruction count (two per iteration): the ticks
 * of 200000 instructions (5000 under qemu -icount shift=0). */
static unsigned calibration(void) {
    unsigned t0 = plat_ticks();
#if defined(__arm__)
    unsigned n = 100000u;
    __asm__ volatile("1: subs %0, %0, #1\n bne 1b" : "+r"(n));
#endif
    return (plat_ticks() - t0) & PLAT_TICK_MASK;
}

int main(void) {
    Counter counter = {0, 0};
    const MpcAllocator allocator = {count_allocate, count_release, &counter};
    int failures = 0, n = mpc_commands();
    size_t init_stack = 0, decide_stack = 0;    /* [bytes] below main's frame */
    if (n != CASE_N_COMMANDS || n > MAX_COMMANDS || CASE_N_DECISIONS > MAX_DECISIONS) {
        plat_printf("FAIL: the build has %d commands, the data %d\n", n, CASE_N_COMMANDS);
        return 1;
    }
    plat_printf("case %s on %s: %d decisions, controller %u bytes\n", CASE_NAME, plat_name(),
                CASE_N_DECISIONS, (unsigned)mpc_size());
    plat_printf("calibration ticks %u instructions 200000\n", calibration());
    for (int s = 0; s < CASE_N_SEGMENTS; s++) {
        const CaseSegment *seg = &CASE_SEGMENTS[s];
        int mismatches = 0;
        uint64_t worst_ulps = 0;
        long in_decisions = 0;
        unsigned t0, init_ticks;
        size_t base;
        MpcController *c = mpc_create(&allocator);
        if (!c) { plat_printf("FAIL: no controller\n"); return 1; }
        for (int i = 0; i < CASE_N_PARAMETERS; i++)
            if (mpc_set(c, CASE_PARAMETERS[i].name, CASE_PARAMETERS[i].value) != MPC_OK) {
                plat_printf("FAIL: %s: %s\n", CASE_PARAMETERS[i].name, mpc_message(c));
                return 1;
            }
        t0 = plat_ticks();
        if (mpc_initialize(c) != MPC_OK) {
            plat_printf("FAIL: initialize: %s\n", mpc_message(c));
            return 1;
        }
        init_ticks = (plat_ticks() - t0) & PLAT_TICK_MASK;
        if (counter.allocations - counter.releases != 1) {    /* the block alone is out */
            plat_printf("FAIL: %ld allocations, %ld releases after mpc_initialize\n",
                        counter.allocations, counter.releases);
            return 1;
        }
        if (plat_stack_used() > init_stack) init_stack = plat_stack_used();
        base = plat_stack_repaint();
        for (int k = 0; k < seg->count; k++) {
            const int d = seg->start + k;
            double U[MAX_COMMANDS];
            long a0 = plat_allocations();
            unsigned start = plat_ticks();
            MpcStatus status = mpc_decide(c, &CASE_Y[4 * d], U);
            unsigned end = plat_ticks();
            in_decisions += plat_allocations() - a0;
            ticks[k] = all_ticks[d] = (end - start) & PLAT_TICK_MASK;
            if (status == MPC_REFUSED) {
                plat_printf("FAIL: decision %d refused: %s\n", k, mpc_message(c));
                return 1;
            }
            for (int j = 0; j < n; j++) {
                double want = CASE_U[n * d + j];
                if (bits_of(U[j]) != bits_of(want)) {
                    if (ulps(U[j], want) > worst_ulps) worst_ulps = ulps(U[j], want);
                    char a[17], b[17];
                    hex_bits(U[j], a);
                    hex_bits(want, b);
                    if (mismatches < 5)
                        plat_printf("MISMATCH %s decision %d U[%d]: %s, host %s (%.17g vs "
                                    "%.17g)\n", seg->name, k, j + 1, a, b, U[j], want);
                    mismatches++;
                }
            }
        }
        if (plat_stack_used() - base > decide_stack) decide_stack = plat_stack_used() - base;
        mpc_destroy(c, &allocator);
        qsort(ticks, (size_t)seg->count, sizeof ticks[0], by_value);
        plat_printf("segment %s decisions %d ticks_median %u ticks_worst %u ticks_initialize %u "
                    "mismatches %d max_ulps %lu allocations_in_decisions %ld\n", seg->name,
                    seg->count, ticks[seg->count / 2], ticks[seg->count - 1], init_ticks,
                    mismatches, (unsigned long)worst_ulps, in_decisions);
        if (mismatches || (plat_allocations() >= 0 && in_decisions != 0)) failures++;
    }
    qsort(all_ticks, (size_t)CASE_N_DECISIONS, sizeof all_ticks[0], by_value);
    plat_printf("all decisions %d ticks_median %u ticks_worst %u\n", CASE_N_DECISIONS,
                all_ticks[CASE_N_DECISIONS / 2], all_ticks[CASE_N_DECISIONS - 1]);
    if (counter.allocations != 2 * CASE_N_SEGMENTS || counter.releases != 2 * CASE_N_SEGMENTS) {
        plat_printf("FAIL: %ld allocator calls, %ld releases for %d controllers\n",
                    counter.allocations, counter.releases, CASE_N_SEGMENTS);
        failures++;
    }
    plat_printf("instructions_per_tick %g stack_initialize %u stack_decide %u allocator_calls "
                "%ld allocations_total %ld\n", plat_instructions_per_tick(), (unsigned)init_stack,
                (unsigned)decide_stack, counter.allocations, plat_allocations());
    plat_printf("RESULT %s\n", failures ? "FAIL" : "PASS");
    return failures ? 1 : 0;
}
