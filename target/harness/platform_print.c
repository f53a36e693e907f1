/* platform_print.c: plat_printf for every platform (a line of at most 1 KiB). */
#include <stdarg.h>
#include <stdio.h>

#include "platform.h"

void plat_printf(const char *format, ...) {
    char line[1024];
    va_list args;
    va_start(args, format);
    vsnprintf(line, sizeof line, format, args);
    va_end(args);
    plat_print(line);
}
