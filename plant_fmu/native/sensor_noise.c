/*
 * sensor_noise.c: the plants' sensor-noise generator, xoshiro256** seeded by splitmix64,
 * and normal pairs by the polar method; plant_fmu/noise.py is the specification (the
 * Python builds draw the same numbers). Included by the linear and the nonlinear plant's
 * model.c (each one compilation unit), so its functions are static: no symbol leaves the
 * FMU, and several FMUs load into one process.
 */
#ifndef SENSOR_NOISE_C
#define SENSOR_NOISE_C

#include <math.h>
#include <stdint.h>

static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

static void seed_noise(uint64_t s[4], uint64_t seed) {
    uint64_t x = seed;
    for (int i = 0; i < 4; i++) {
        uint64_t z;
        x += 0x9E3779B97F4A7C15ull;
        z = x;
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        s[i] = z ^ (z >> 31);
    }
}

static uint64_t next_uint64(uint64_t s[4]) {
    const uint64_t result = rotl(s[1] * 5, 7) * 9;
    const uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return result;
}

static double uniform(uint64_t s[4]) {
    return (double)(next_uint64(s) >> 11) * 0x1.0p-53;
}

static void normal_pair(uint64_t s[4], double *n1, double *n2) {
    for (;;) {
        double a = 2.0 * uniform(s) - 1.0;
        double b = 2.0 * uniform(s) - 1.0;
        double q = a * a + b * b;
        if (q > 0.0 && q < 1.0) {
            double f = sqrt(-2.0 * log(q) / q);
            *n1 = a * f;
            *n2 = b * f;
            return;
        }
    }
}

#endif /* SENSOR_NOISE_C */
