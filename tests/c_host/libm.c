/*
 * libm: the C library's math functions the native FMUs call, on fixed arguments,
 * printed as the bits of each result ("name hex" per line), to compare one platform's
 * libm with another's (glibc on linux64; mingw-w64's runtime and msvcrt.dll on win64).
 * The arguments are made without libm (a xorshift generator, ldexp), so that both
 * platforms evaluate every function at the same doubles.
 *
 *   libm N      N arguments per function
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* xorshift64: a uniform double in [0, 1) */
static double uniform(uint64_t *s) {
    *s ^= *s << 13;
    *s ^= *s >> 7;
    *s ^= *s << 17;
    return (double)(*s >> 11) / 9007199254740992.0;
}

static void print(const char *name, double x) {
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    printf("%s %016llx\n", name, (unsigned long long)bits);
}

int main(int argc, char **argv) {
    uint64_t s = 88172645463325252ULL;
    long n = argc > 1 ? strtol(argv[1], NULL, 10) : 10000;
    for (long i = 0; i < n; i++) {
        double a = (uniform(&s) - 0.5) * 1400.0;                          /* exp's range */
        double b = ldexp(1.0 + uniform(&s), (int)(uniform(&s) * 120.0) - 60);   /* > 0 */
        double c = (uniform(&s) - 0.5) * 40.0;
        print("exp", exp(a));
        print("log", log(b));
        print("log2", log2(b));
        print("sqrt", sqrt(b));
        print("pow", pow(b, c));
        print("hypot", hypot(a, c));
        print("ceil", ceil(c));
        print("nearbyint", nearbyint(c));
        print("llround", (double)llround(c));
        print("fmin", fmin(a, c));
        print("fmax", fmax(a, c));
        print("expm1", expm1(c));
        print("log1p", log1p(b));
        print("lround", (double)lround(c));
        print("ldexp", ldexp(c, (int)(uniform(&s) * 200.0) - 100));
    }
    return 0;
}
