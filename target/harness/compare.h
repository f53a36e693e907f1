/* compare.h: bit-for-bit comparison of doubles and their bits in hexadecimal (newlib's
 * printf has no %a), shared by the harness programs. */
#ifndef COMPARE_H
#define COMPARE_H

#include <stdint.h>
#include <string.h>

static inline uint64_t bits_of(double x) {
    uint64_t b;
    memcpy(&b, &x, sizeof b);
    return b;
}

/* 16 hexadecimal digits of x's bits into out[17]. */
static inline void hex_bits(double x, char out[17]) {
    uint64_t b = bits_of(x);
    for (int i = 0; i < 16; i++) out[i] = "0123456789abcdef"[(b >> (60 - 4 * i)) & 0xF];
    out[16] = '\0';
}

/* The distance of a and b in units in the last place (the count of doubles between
 * them; both finite, same sign, else a large number). */
static inline uint64_t ulps(double a, double b) {
    uint64_t x = bits_of(a), y = bits_of(b);
    if ((x >> 63) != (y >> 63)) return a == b ? 0 : UINT64_MAX;
    return x > y ? x - y : y - x;
}

#endif /* COMPARE_H */
