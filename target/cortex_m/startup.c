/*
 * startup.c: a bare-metal Cortex-M7/M4F program under qemu-system-arm (mps2-an500,
 * mps2-an386; mps2.ld), and platform.h for the harness programs:
 *   - the vector table: the initial stack pointer, reset, and a handler for every
 *     fault (NMI, HardFault, MemManage, BusFault, UsageFault) and every other
 *     exception, each of which prints what happened (the fault status registers, the
 *     stacked PC) and exits with status 3: a program that faults can never pass;
 *   - reset: the FPU enabled (CPACR, before any floating-point instruction), the
 *     configurable faults and the division-by-zero trap enabled, a guard of 128 KiB
 *     at the stack's base that no access may touch (an MPU region: an overflow is a
 *     MemManage fault, not a silent write into the heap), .data copied from its load
 *     address, .bss zeroed, the unused stack painted (to measure its depth), SysTick
 *     started, then main(), whose return value is the exit status;
 *   - semihosting (BKPT 0xAB, qemu -semihosting-config enable=on,target=native):
 *     SYS_WRITE0 for the console, SYS_EXIT_EXTENDED for the exit status;
 *   - newlib's system calls (_sbrk for the heap between .bss and the stack, and the
 *     rest as failing stubs: the programs do no file I/O), and the allocation counter:
 *     the program is linked with --wrap for malloc, calloc, realloc and their
 *     reentrant forms, which newlib calls internally (printf of a double).
 * Board glue, not library code: the counter and the heap pointer are its only
 * mutable globals.
 */
#include <errno.h>
#include <reent.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <sys/stat.h>

#include "platform.h"

#define REG(addr) (*(volatile uint32_t *)(addr))
#define SCB_CPACR REG(0xE000ED88u)
#define SCB_CCR REG(0xE000ED14u)
#define SCB_SHCSR REG(0xE000ED24u)
#define SCB_CFSR REG(0xE000ED28u)
#define SCB_HFSR REG(0xE000ED2Cu)
#define SCB_MMFAR REG(0xE000ED34u)
#define SCB_BFAR REG(0xE000ED38u)
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)
#define MPU_CTRL REG(0xE000ED94u)
#define MPU_RNR REG(0xE000ED98u)
#define MPU_RBAR REG(0xE000ED9Cu)
#define MPU_RASR REG(0xE000EDA0u)
#define PAINT 0xDEADBEEFu
/* The guard below the stack: no access. As large as the largest frame (the design's
 * ctl_c2d takes 74.5 KB): a frame that crosses the stack's limit then touches the
 * guard first, wherever its accesses are. */
#define GUARD_LOG2 17u
#define GUARD_BYTES (1u << GUARD_LOG2)

extern uint32_t __data_start[], __data_end[], __data_load[], __bss_start[], __bss_end[];
extern uint32_t __heap_start[], __heap_end[], __stack_limit[], __stack_top[];

int main(void);

/* ---- semihosting ------------------------------------------------------------------ */

static int semihost(int op, const void *arg) {
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void plat_print(const char *text) { semihost(0x04, text); }          /* SYS_WRITE0 */

void plat_exit(int status) {
    /* SYS_EXIT_EXTENDED: {ADP_Stopped_ApplicationExit, status}; qemu exits with it */
    uint32_t block[2] = {0x20026u, (uint32_t)status};
    semihost(0x20, block);
    for (;;) __asm__ volatile("wfi");
}

/* ---- faults ----------------------------------------------------------------------- */

static void hex(char *out, uint32_t x) {
    for (int i = 0; i < 8; i++) out[i] = "0123456789abcdef"[(x >> (28 - 4 * i)) & 0xF];
    out[8] = '\0';
}

/* Print without printf (the heap or the stack may be what broke) and exit 3. */
static void report_fault(const char *name, const uint32_t *frame) {
    char h[9];
    plat_print("\nFAULT: ");
    plat_print(name);
    plat_print(" CFSR=0x"); hex(h, SCB_CFSR); plat_print(h);
    plat_print(" HFSR=0x"); hex(h, SCB_HFSR); plat_print(h);
    plat_print(" MMFAR=0x"); hex(h, SCB_MMFAR); plat_print(h);
    plat_print(" BFAR=0x"); hex(h, SCB_BFAR); plat_print(h);
    /* a frame in the guard (the overflow) cannot be read */
    if (frame && frame >= __stack_limit + GUARD_BYTES / 4 && frame + 8 <= __stack_top) {
        plat_print(" PC=0x");
        hex(h, frame[6]);
        plat_print(h);
    } else {
        plat_print(" (the stack overflowed)");
    }
    plat_print("\n");
    plat_exit(3);
}

/* The exception frame is on the stack the fault interrupted (EXC_RETURN bit 2). The
 * handler reports on a stack of its own (the top of the main stack: the program ends
 * here), so that it runs even when the fault is the stack's overflow into the guard. */
#define FAULT_HANDLER(fn, text)                                                          \
    __attribute__((naked)) void fn(void) {                                               \
        __asm__ volatile("tst lr, #4\n ite eq\n mrseq r1, msp\n mrsne r1, psp\n"          \
                         "ldr r0, =" #fn "_name\n ldr r2, =__stack_top\n mov sp, r2\n"     \
                         "b fault_entry\n");                                             \
    }                                                                                    \
    const char fn##_name[] = text;

__attribute__((used)) static void fault_entry(const char *name, const uint32_t *frame) {
    report_fault(name, frame);
}

FAULT_HANDLER(nmi_handler, "NMI")
FAULT_HANDLER(hardfault_handler, "HardFault")
FAULT_HANDLER(memmanage_handler, "MemManage")
FAULT_HANDLER(busfault_handler, "BusFault")
FAULT_HANDLER(usagefault_handler, "UsageFault")
FAULT_HANDLER(unexpected_handler, "unexpected exception or interrupt")

/* ---- reset -------------------------------------------------------------------------- */

__attribute__((noreturn)) void reset_handler(void) {
    SCB_CPACR |= 0xFu << 20;                     /* CP10, CP11: full access to the FPU */
    __asm__ volatile("dsb\n isb" ::: "memory");
    SCB_SHCSR |= (1u << 16) | (1u << 17) | (1u << 18);   /* MemManage, BusFault, UsageFault */
    SCB_CCR |= 1u << 4;                          /* DIV_0_TRP: integer division by zero */
    for (uint32_t *s = __data_load, *d = __data_start; d < __data_end;) *d++ = *s++;
    for (uint32_t *d = __bss_start; d < __bss_end;) *d++ = 0u;
    /* region 0: the guard, no access, never executed; the default map elsewhere */
    MPU_RNR = 0u;
    MPU_RBAR = (uint32_t)(uintptr_t)__stack_limit;
    MPU_RASR = (1u << 28) | (0u << 24) | ((GUARD_LOG2 - 1u) << 1) | 1u;  /* XN, no access */
    MPU_CTRL = (1u << 2) | 1u;                                      /* PRIVDEFENA, ENABLE */
    __asm__ volatile("dsb\n isb" ::: "memory");
    plat_stack_repaint();
    SYST_RVR = PLAT_TICK_MASK;
    SYST_CVR = 0u;
    SYST_CSR = 5u;                               /* enabled, the processor clock, no interrupt */
    plat_exit(main());
}

unsigned plat_ticks(void) { return PLAT_TICK_MASK - (SYST_CVR & PLAT_TICK_MASK); }

double plat_instructions_per_tick(void) { return 40.0; }   /* 1 ns per instruction, 25 MHz */

/* Paint the stack below the caller's frame (256 bytes of margin, above the guard). */
size_t plat_stack_repaint(void) {
    uint32_t *sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    for (uint32_t *p = __stack_limit + GUARD_BYTES / 4; p < sp - 64; p++) *p = PAINT;
    return (size_t)((char *)__stack_top - (char *)sp);
}

size_t plat_stack_used(void) {
    const uint32_t *p = __stack_limit + GUARD_BYTES / 4;
    while (p < __stack_top && *p == PAINT) p++;
    return (size_t)((const char *)__stack_top - (const char *)p);
}

const char *plat_name(void) {
#if defined(__ARM_FEATURE_FMA) && defined(__ARM_FP) && (__ARM_FP & 8)
    return "cortex-m7";
#else
    return "cortex-m4";
#endif
}

/* ---- the vector table ------------------------------------------------------------ */

typedef void (*Vector)(void);

__attribute__((section(".vectors"), used)) const Vector VECTORS[16 + 32] = {
    (Vector)(uintptr_t)__stack_top, reset_handler, nmi_handler, hardfault_handler,
    memmanage_handler, busfault_handler, usagefault_handler, unexpected_handler,
    unexpected_handler, unexpected_handler, unexpected_handler, unexpected_handler,
    unexpected_handler, unexpected_handler, unexpected_handler, unexpected_handler,
    /* external interrupts 0..31: none is enabled; one that fires is a failure */
    unexpected_handler, unexpected_handler, unexpected_handler, unexpected_handler,
    unexpected_handler, unexpected_handler, unexpected_handler, unexpected_handler,
    unexpected_handler, unexpected_handler, unexpected_handler, unexpected_handler,
    unexpected_handler, unexpected_handler, unexpected_handler, unexpected_handler,
    unexpected_handler, unexpected_handler, unexpected_handler, unexpected_handler,
    unexpected_handler, unexpected_handler, unexpected_handler, unexpected_handler,
    unexpected_handler, unexpected_handler, unexpected_handler, unexpected_handler,
    unexpected_handler, unexpected_handler, unexpected_handler, unexpected_handler,
};

/* ---- newlib ------------------------------------------------------------------------ */

static char *heap_top = (char *)__heap_start;
static long allocations = 0;

void *_sbrk(ptrdiff_t increment) {
    char *old = heap_top;
    if (increment < 0 || (size_t)increment > (size_t)((char *)__heap_end - heap_top)) {
        errno = ENOMEM;
        return (void *)-1;
    }
    heap_top += increment;
    return old;
}

size_t plat_heap_used(void) { return (size_t)(heap_top - (char *)__heap_start); }

void *__real_malloc(size_t n);
void *__real_calloc(size_t n, size_t size);
void *__real_realloc(void *p, size_t n);
void *__real__malloc_r(struct _reent *r, size_t n);
void *__real__calloc_r(struct _reent *r, size_t n, size_t size);
void *__real__realloc_r(struct _reent *r, void *p, size_t n);
void *__wrap_malloc(size_t n) { allocations++; return __real_malloc(n); }
void *__wrap_calloc(size_t n, size_t size) { allocations++; return __real_calloc(n, size); }
void *__wrap_realloc(void *p, size_t n) { allocations++; return __real_realloc(p, n); }
void *__wrap__malloc_r(struct _reent *r, size_t n) { allocations++; return __real__malloc_r(r, n); }
void *__wrap__calloc_r(struct _reent *r, size_t n, size_t size) {
    allocations++;
    return __real__calloc_r(r, n, size);
}
void *__wrap__realloc_r(struct _reent *r, void *p, size_t n) {
    allocations++;
    return __real__realloc_r(r, p, n);
}
long plat_allocations(void) { return allocations; }

/* No files, no processes: every call fails (nothing in the programs makes one). */
int _close(int fd) { (void)fd; errno = EBADF; return -1; }
int _fstat(int fd, struct stat *st) { (void)fd; memset(st, 0, sizeof *st); st->st_mode = S_IFCHR; return 0; }
int _isatty(int fd) { (void)fd; return 1; }
int _lseek(int fd, int offset, int whence) { (void)fd; (void)offset; (void)whence; return 0; }
int _read(int fd, char *buf, int n) { (void)fd; (void)buf; (void)n; return 0; }
int _write(int fd, const char *buf, int n) { (void)fd; (void)buf; errno = EBADF; return n > 0 ? -1 : 0; }
int _getpid(void) { return 1; }
int _kill(int pid, int sig) { (void)pid; (void)sig; errno = EINVAL; return -1; }
void _exit(int status) { plat_exit(status); }
