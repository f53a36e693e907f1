/*
 * overflow_check.c: proves that a stack overflow faults instead of writing on into the
 * heap: a recursion of 1 KiB frames runs past the 1 MiB stack into the MPU's guard
 * (startup.c), whose MemManage handler prints "FAULT: MemManage ... (the stack
 * overflowed)" and exits with status 3 (tests/test_target.py expects exactly that).
 */
#include "platform.h"

static volatile int sink;

static int deep(int n) {
    volatile char frame[1024];
    frame[0] = (char)n;
    sink = frame[0];
    return n ? deep(n - 1) + frame[0] : 0;
}

int main(void) {
    plat_printf("recursing past the stack\n");
    sink = deep(4000);
    plat_printf("RESULT no fault\n");
    return 0;
}
