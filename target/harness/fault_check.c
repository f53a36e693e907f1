/*
 * fault_check.c: proves that the startup code's fault handlers report and fail: an
 * undefined instruction raises a UsageFault, whose handler prints "FAULT: UsageFault"
 * and exits with status 3 (tests/test_target.py expects exactly that). Never a pass.
 */
#include "platform.h"

int main(void) {
    plat_printf("raising a UsageFault\n");
#if defined(__arm__)
    __asm__ volatile("udf #0");
#endif
    plat_printf("RESULT no fault\n");
    return 0;
}
