/*
 * platform_host.c: platform.h on the host (Linux, glibc): stdout, exit(). Built with
 * -DPLAT_COUNT_ALLOCATIONS (not with the sanitizers, which own malloc), the program
 * replaces glibc's malloc, calloc, realloc and free by counting ones that forward to
 * glibc's (__libc_malloc, ...): glibc calls them for its own allocations too (printf,
 * libm), so the count is every allocation of the process.
 */
#include <stdio.h>
#include <stdlib.h>

#include "platform.h"

void plat_print(const char *text) { fputs(text, stdout); }

void plat_exit(int status) {
    fflush(stdout);
    exit(status);
}

unsigned plat_ticks(void) { return 0; }
double plat_instructions_per_tick(void) { return 0.0; }
size_t plat_stack_used(void) { return 0; }
size_t plat_stack_repaint(void) { return 0; }
size_t plat_heap_used(void) { return 0; }
const char *plat_name(void) { return "host"; }

#ifdef PLAT_COUNT_ALLOCATIONS
extern void *__libc_malloc(size_t);
extern void *__libc_calloc(size_t, size_t);
extern void *__libc_realloc(void *, size_t);
extern void __libc_free(void *);

static long allocations = 0;    /* a test program's counter, not library state */

void *malloc(size_t n) { allocations++; return __libc_malloc(n); }
void *calloc(size_t n, size_t size) { allocations++; return __libc_calloc(n, size); }
void *realloc(void *p, size_t n) { allocations++; return __libc_realloc(p, n); }
void free(void *p) { __libc_free(p); }
long plat_allocations(void) { return allocations; }
#else
long plat_allocations(void) { return -1; }
#endif
