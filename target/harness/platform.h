/*
 * platform.h: what the harness programs (run_controller.c, run_loop.c, bad_input.c,
 * libm_check.c) need of the machine they run on, so that the same program runs on the
 * emulated Cortex-M (cortex_m/startup.c: semihosting, SysTick) and on the host
 * (platform_host.c: stdio), and its output can be compared line by line.
 */
#ifndef PLATFORM_H
#define PLATFORM_H

#include <stddef.h>

/* Write text to the console (semihosting SYS_WRITE0 on the target, stdout on the host). */
void plat_print(const char *text);

/* printf into a line buffer, then plat_print. */
void plat_printf(const char *format, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 1, 2)))
#endif
    ;

/* End the program with this status (semihosting SYS_EXIT_EXTENDED on the target). */
void plat_exit(int status)
#if defined(__GNUC__)
    __attribute__((noreturn))
#endif
    ;

/* An up-counting timer (SysTick on the target, 24 bits: differences modulo
 * PLAT_TICK_MASK + 1; 0 on the host) and the instructions one tick is under
 * qemu -icount shift=0 (each instruction 1 ns of virtual time, SysTick at the
 * board's 25 MHz: 40), 0 where ticks mean nothing. */
#define PLAT_TICK_MASK 0xFFFFFFu
unsigned plat_ticks(void);
double plat_instructions_per_tick(void);

/* Allocations by malloc, calloc or realloc anywhere in the program (libc's own
 * included) so far, or -1 where the build does not count them. */
long plat_allocations(void);

/* The deepest the main stack has been [bytes] since reset or the last
 * plat_stack_repaint (which paints the stack below its caller again and returns the
 * depth at its call), or 0 where the build does not measure it. */
size_t plat_stack_used(void);
size_t plat_stack_repaint(void);

/* The bytes the heap has grown to (sbrk's high-water mark), 0 where not measured. */
size_t plat_heap_used(void);

/* "cortex-m7", "cortex-m4", "host". */
const char *plat_name(void);

#endif /* PLATFORM_H */
