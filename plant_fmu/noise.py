"""The sensor-noise generator of the plant, specified so that C and Python agree bit for bit.

Both builds of the plant FMU (pythonfmu and native C, ``plant_fmu/native/model.c``)
implement exactly this; a seed gives the same noise in both.

Specification
-------------
State
    Four unsigned 64-bit words ``s[0..3]`` (all arithmetic modulo 2**64).
Seeding
    splitmix64 (Steele, Lea, Flood; the seeding Vigna recommends for
    xoshiro): ``x = seed``; four times ``x += 0x9E3779B97F4A7C15;
    z = x; z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EB; s[i] = z ^ (z >> 31)``.
Integer update
    xoshiro256** 1.0 (Blackman and Vigna, 2018): the output is
    ``rotl(s[1] * 5, 7) * 9``, then ``t = s[1] << 17; s[2] ^= s[0];
    s[3] ^= s[1]; s[1] ^= s[2]; s[0] ^= s[3]; s[2] ^= t; s[3] = rotl(s[3], 45)``.
Uniform variate
    ``(output >> 11) * 2**-53``, in [0, 1), exact in a double.
Normal variates
    Marsaglia's polar method, two at a time: draw ``a = 2 U1 - 1`` then
    ``b = 2 U2 - 1`` (two uniforms in that order); ``q = a*a + b*b``; if
    ``q >= 1`` or ``q == 0`` draw both again; else ``f = sqrt(-2 log(q) / q)``
    and the pair is ``(a f, b f)``, in that order. Every operation is one
    IEEE-754 double operation, rounded to nearest, evaluated left to right
    (no fused multiply-add); ``log`` is the C library's.
Sensor channels
    One measurement draws two pairs: ``(z, dz)`` from the first and
    ``(p_a, p_b)`` from the second; channel ``i`` is ``x[i] + sigma[i] * n[i]``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["NoiseGenerator", "splitmix64", "MASK64", "GENERATOR_NAME"]

MASK64 = (1 << 64) - 1
GENERATOR_NAME = "xoshiro256** seeded by splitmix64"
_TWO_M53 = 2.0 ** -53


def splitmix64(x):
    """One splitmix64 step: ``(new state, output)``, both unsigned 64-bit ints."""
    x = (x + 0x9E3779B97F4A7C15) & MASK64
    z = x
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return x, z ^ (z >> 31)


def _rotl(x, k):
    return ((x << k) | (x >> (64 - k))) & MASK64


class NoiseGenerator:
    """xoshiro256** with polar-method normals (see the module docstring).

    Parameters
    ----------
    seed : int
        Any integer in ``0 ... 2**64 - 1``; the plant's ``seed`` parameter.
    """

    def __init__(self, seed=0):
        seed = int(seed)
        if not 0 <= seed <= MASK64:
            raise ValueError(f"seed = {seed!r} must be in 0 ... 2**64 - 1")
        x, words = seed, []
        for _ in range(4):
            x, z = splitmix64(x)
            words.append(z)
        self._s = words

    @classmethod
    def from_words(cls, words):
        """A generator in the given raw state ``s[0..3]`` (for reference tests)."""
        gen = cls(0)
        gen.state = {"generator": GENERATOR_NAME, "s": list(words)}
        return gen

    def next_uint64(self):
        """The next raw 64-bit output (and the state update)."""
        s = self._s
        result = (_rotl((s[1] * 5) & MASK64, 7) * 9) & MASK64
        t = (s[1] << 17) & MASK64
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = _rotl(s[3], 45)
        return result

    def uniform(self):
        """A uniform variate in [0, 1)."""
        return (self.next_uint64() >> 11) * _TWO_M53

    def normal_pair(self):
        """Two independent standard normal variates (polar method)."""
        while True:
            a = 2.0 * self.uniform() - 1.0
            b = 2.0 * self.uniform() - 1.0
            q = a * a + b * b
            if 0.0 < q < 1.0:
                f = math.sqrt(-2.0 * math.log(q) / q)
                return a * f, b * f

    def standard_normal(self, n):
        """``n`` standard normals as an array (pairs in order; an odd ``n`` drops the last)."""
        out = []
        while len(out) < n:
            out.extend(self.normal_pair())
        return np.array(out[:n])

    @property
    def state(self):
        """The generator's state as JSON-compatible data."""
        return {"generator": GENERATOR_NAME, "s": list(self._s)}

    @state.setter
    def state(self, value):
        problem = self.state_problem(value)
        if problem:
            raise ValueError(problem)
        self._s = [int(w) for w in value["s"]]

    @staticmethod
    def state_problem(value):
        """None if ``value`` is a state of this generator, else a text saying what is wrong."""
        if not isinstance(value, dict) or value.get("generator") != GENERATOR_NAME:
            return f"the noise state is not a {GENERATOR_NAME} state"
        words = value.get("s")
        if (not isinstance(words, list) or len(words) != 4
                or any(isinstance(w, bool) or not isinstance(w, int) or not 0 <= w <= MASK64
                       for w in words)):
            return "the noise state needs 4 unsigned 64-bit integers"
        if not any(words):
            return "the noise state is all zero (xoshiro256** would only produce zeros)"
        return None
