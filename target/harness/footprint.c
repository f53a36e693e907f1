/*
 * footprint.c: the least a firmware needs of the controller library: a controller from
 * the heap (one allocation), the paper's parameters (the start values: gradient MPC,
 * N = 4, here with the Kalman filter), the design, and decisions. Its flash and RAM
 * (arm-none-eabi-size, plus the heap and the stack it was measured to use) are the
 * library's cost on a board, with newlib's part of it (scripts/bench_target.py).
 */
#include <stdlib.h>

#include "mpc_embedded.h"
#include "platform.h"

static void *allocate(void *context, size_t size) { (void)context; return malloc(size); }
static void release(void *context, void *block) { (void)context; free(block); }

int main(void) {
    const MpcAllocator allocator = {allocate, release, NULL};
    double U[16], y[MPC_MEASUREMENTS] = {2e-4, 0.0, 0.0, 0.0};
    MpcController *c = mpc_create(&allocator);
    size_t stack_initialize, stack_decide, base;
    if (!c || mpc_set(c, "kalman", 1.0) != MPC_OK || mpc_initialize(c) != MPC_OK) {
        plat_printf("FAIL: %s\n", c ? mpc_message(c) : "no memory");
        return 1;
    }
    stack_initialize = plat_stack_used();
    base = plat_stack_repaint();
    for (int k = 0; k < 50; k++) {
        if (mpc_decide(c, y, U) == MPC_REFUSED) {
            plat_printf("FAIL: %s\n", mpc_message(c));
            return 1;
        }
        y[0] *= 0.9;
    }
    stack_decide = plat_stack_used() - base;
    plat_printf("footprint controller %u heap_used %u stack_initialize %u stack_decide %u\n",
                (unsigned)mpc_size(), (unsigned)plat_heap_used(), (unsigned)stack_initialize,
                (unsigned)stack_decide);
    plat_printf("RESULT PASS\n");
    return 0;
}
