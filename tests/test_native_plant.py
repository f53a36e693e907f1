"""The native plant equals the pythonfmu plant; its saved states, reset and analytic checks;
the shared ZOH numerics against a high-precision reference; the shared noise generator
against published reference values."""

import ctypes
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_discretization import assert_accurate_zoh, reference_zoh
from test_native_fmi import Native

from plant_fmu.noise import MASK64, NoiseGenerator, splitmix64
from table_model.discretization import c2d_zoh
from table_model.model import (DEFAULT_COEFFICIENTS, conserved_air_weights, continuous_matrices,
                               steady_state_per_air_mass)
from helpers import PLANT, DenseLibrary

SHARED = Path(__file__).resolve().parents[1] / "table_model" / "native"

OUT = ("z", "dz", "p_a", "p_b", "z_meas", "dz_meas", "p_a_meas", "p_b_meas", "u_act")
PULSE = 2.7e-4


def pulse(t, start=0.1, width=0.005):
    return PULSE if start - 1e-12 <= t < start + width - 1e-12 else 0.0


def run(path, tmp, name, steps, params=None, f_d=None, u=pulse):
    inst = Native(path, tmp, name=name, logging_on=False)
    try:
        inst.start(params)
        t, rows, times = 0.0, [inst.get(*OUT)], [0.0]
        for h in steps:
            inst.fmu.setReal([inst.vr["u"]], [u(t)])
            if f_d is not None:
                inst.fmu.setReal([inst.vr["f_d"]], [f_d(t)])
            inst.fmu.doStep(t, h)
            t += h
            rows.append(inst.get(*OUT))
            times.append(t)
        return np.array(times), np.array(rows)
    finally:
        inst.free()


def irregular_steps(total=2.0, seed=4):
    rng = np.random.default_rng(seed)
    steps, t = [], 0.0
    while t < total:
        h = float(rng.choice([0.001, 0.0023, 0.005, 0.0071, 0.02]))
        steps.append(h)
        t += h
    return steps


CASES = {
    "1ms": dict(steps=[0.001] * 1500),
    "5ms": dict(steps=[0.005] * 400),
    "20ms": dict(steps=[0.02] * 100),
    "irregular": dict(steps=irregular_steps()),
    "L not a multiple": dict(steps=[0.005] * 400, params={"L": 0.0123}),
    "impulse and f_d": dict(steps=[0.005] * 400, params={"impulse_time": 0.3, "impulse": 1.5},
                            f_d=lambda t: 2.0 * math.sin(7.0 * t)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_native_plant_equals_pythonfmu_plant_with_noise(fmus, native_fmus, tmp_path, case):
    spec = CASES[case]
    params = {"sensor_noise": True, "seed": 11, "impulse_time": 0.5, **spec.get("params", {})}
    kw = dict(steps=spec["steps"], params=params, f_d=spec.get("f_d"))
    _, py = run(fmus[PLANT], tmp_path, "py", **kw)
    _, nat = run(native_fmus[PLANT], tmp_path, "nat", **kw)
    scale = np.max(np.abs(py), axis=0)
    rel = np.max(np.abs(nat - py), axis=0) / np.where(scale > 0, scale, 1.0)
    # Both builds take the balanced exponential, each accurate to round-off, so they
    # agree to about 1e-14 (an unbalanced one differed by 4e-9 at 1 ms).
    assert np.all(rel <= 1e-12), dict(zip(OUT, rel))
    noise_py, noise_nat = py[:, 4:8] - py[:, :4], nat[:, 4:8] - nat[:, :4]
    assert np.std(noise_py[:, 2]) > 100            # noise is on (sigma_p_a = 233 Pa)
    assert np.allclose(noise_nat, noise_py, rtol=1e-12, atol=1e-12 * scale[4:8])


# -- the shared ZOH numerics (table_model/native/dense.c) -----------------------------------

@pytest.fixture(scope="module")
def dense(tmp_path_factory):
    lib = tmp_path_factory.mktemp("dense") / "dense.so"
    subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared",
                    "-I", str(SHARED), "-o", str(lib), str(SHARED / "dense.c"), "-lm"],
                   check=True)
    return DenseLibrary(lib)


def c_zoh(lib, A, B, dt):
    """la_zoh of dense.c: ``(status, Ad, Bd)``; its workspace within LA_WORK_ZOH."""
    n, m = B.shape
    a, b, ad, bd = (np.zeros((20, 20)) for _ in range(4))
    a[:n, :n], b[:n, :m] = A, B
    rc = lib.call("la_zoh", n, m, a, b, ctypes.c_double(dt), ad, bd)
    assert lib.peak <= 16 * (n + m) ** 2                    # LA_WORK_ZOH(n, m), dense.h
    return rc, ad[:n, :n], bd[:n, :m]


@pytest.mark.parametrize("dt", [0.001, 0.005, 0.02, 10.0])
def test_c_zoh_is_accurate_against_a_70_digit_reference_and_equals_python(dense, dt):
    M, ref = reference_zoh(dt)
    A, B, E = continuous_matrices()
    G = np.hstack([B, E])
    rc, Ad, Gd = c_zoh(dense, A, G, dt)
    assert rc == 0
    assert_accurate_zoh(np.hstack([Ad, Gd]), ref, M, dt)
    if dt <= 0.02:                                # every entry resolved: equal to Python's
        Ad_py, Gd_py = c2d_zoh(A, G, dt)
        assert np.allclose(Ad, Ad_py, rtol=1e-13, atol=0)
        assert np.allclose(Gd, Gd_py, rtol=1e-13, atol=0)


def test_c_zoh_refuses_what_it_cannot_compute(dense):
    A, B, _ = continuous_matrices()
    assert c_zoh(dense, A, B, math.nan)[0] == 1
    assert c_zoh(dense, A * 1e300, B, 1e10)[0] == 1         # A dt overflows
    assert c_zoh(dense, np.full((4, 4), 1e12), B, 1e12)[0] == 1   # the exponential overflows
    rc, Ad, Bd = c_zoh(dense, np.zeros((4, 4)), B, 0.5)     # nilpotent: exact Ad = I, Bd = B dt
    assert rc == 0 and np.array_equal(Ad, np.eye(4)) and np.allclose(Bd, B * 0.5, rtol=1e-15)


def test_saved_state_serialization_and_reset_are_bit_identical(native_fmus, tmp_path):
    import ctypes

    from fmpy.fmi2 import fmi2FMUstate
    path = native_fmus[PLANT]
    params = {"sensor_noise": True, "seed": 9, "L": 0.0177}
    steps = irregular_steps(1.5, seed=8)
    _, ref = run(path, tmp_path, "ref", steps, params)
    a = Native(path, tmp_path, name="a", logging_on=False)
    b = Native(path, tmp_path, name="b", logging_on=False)
    try:
        a.start(params)
        t, rows = 0.0, [a.get(*OUT)]
        half = len(steps) // 2
        for h in steps[:half]:
            a.fmu.setReal([a.vr["u"]], [pulse(t)])
            a.fmu.doStep(t, h)
            t += h
            rows.append(a.get(*OUT))
        state = a.fmu.getFMUstate()
        data = a.fmu.serializeFMUstate(state)
        a.fmu.freeFMUstate(state)
        b.start()                                      # another instance, other parameters
        s = b.fmu.deSerializeFMUstate(data)
        b.fmu.setFMUstate(s)
        b.fmu.freeFMUstate(s)
        for h in steps[half:]:
            b.fmu.setReal([b.vr["u"]], [pulse(t)])
            b.fmu.doStep(t, h)
            t += h
            rows.append(b.get(*OUT))
        assert np.array_equal(np.array(rows), ref)
        a.fmu.reset()                                  # reset, then the same run again
        a.start(params)
        t, again = 0.0, [a.get(*OUT)]
        for h in steps:
            a.fmu.setReal([a.vr["u"]], [pulse(t)])
            a.fmu.doStep(t, h)
            t += h
            again.append(a.get(*OUT))
        assert np.array_equal(np.array(again), ref)
    finally:
        a.free()
        b.free()
    del ctypes, fmi2FMUstate


def test_native_steady_state_delay_and_conserved_air_are_analytic(native_fmus, tmp_path):
    L = 0.0123
    times, x = run(native_fmus[PLANT], tmp_path, "an", [0.005] * 1000,
                   {"L": L, "impulse_time": 0.5, "impulse": 0.0})
    air = PULSE * 0.005                                       # kg
    z_ss = steady_state_per_air_mass(DEFAULT_COEFFICIENTS)[0] * air
    assert x[-1, 0] == pytest.approx(z_ss, rel=1e-6)         # the integral property
    # w @ x changes only through the air: b_u * air after the pulse, impulse or not.
    w = conserved_air_weights(DEFAULT_COEFFICIENTS)
    after = times > 0.1 + L + 0.005 + 1e-9
    assert np.allclose(x[after][:, :4] @ w, DEFAULT_COEFFICIENTS.b_u * air, rtol=1e-9)
    # The flow acts L after the command: nothing moves before 0.1 + L.
    before = times < 0.1 + L - 1e-9
    assert np.all(x[before][:, :4] == 0.0)
    assert np.all(x[(times > 0.1 + L + 1e-9) & (times < 0.1 + L + 0.005 - 1e-9), 8] == PULSE)


# -- the noise generator ------------------------------------------------------------------------

def test_splitmix64_and_xoshiro256starstar_match_published_reference_values():
    # splitmix64 seeded with 0 (Vigna's reference splitmix64.c), first outputs:
    x, out = 0, []
    for _ in range(3):
        x, z = splitmix64(x)
        out.append(z)
    assert out == [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F]
    # xoshiro256** from the state {1, 2, 3, 4} (reference xoshiro256starstar.c; the
    # same vector is in rand_xoshiro's tests):
    gen = NoiseGenerator.from_words([1, 2, 3, 4])
    assert [gen.next_uint64() for _ in range(6)] == [
        11520, 0, 1509978240, 1215971899390074240, 1216172134540287360, 607988272756665600]


def test_first_normals_of_a_seed_follow_the_documented_transform():
    gen = NoiseGenerator(42)
    # The integer stream, computed independently with numpy's wrapping uint64 arithmetic.
    s = [np.uint64(0)] * 4
    x = np.uint64(42)
    with np.errstate(over="ignore"):
        for i in range(4):
            x = x + np.uint64(0x9E3779B97F4A7C15)
            z = x
            z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            s[i] = z ^ (z >> np.uint64(31))

        def rotl(v, k):
            return (v << np.uint64(k)) | (v >> np.uint64(64 - k))

        def nxt():
            r = rotl(s[1] * np.uint64(5), 7) * np.uint64(9)
            t = s[1] << np.uint64(17)
            s[2] ^= s[0]; s[3] ^= s[1]; s[1] ^= s[2]; s[0] ^= s[3]; s[2] ^= t  # noqa: E702
            s[3] = rotl(s[3], 45)
            return int(r)
        expected = []
        while len(expected) < 4:
            a = 2.0 * ((nxt() >> 11) * 2.0 ** -53) - 1.0
            b = 2.0 * ((nxt() >> 11) * 2.0 ** -53) - 1.0
            q = a * a + b * b
            if 0 < q < 1:
                f = math.sqrt(-2.0 * math.log(q) / q)
                expected += [a * f, b * f]
    assert list(gen.standard_normal(4)) == expected
    big = NoiseGenerator(7).standard_normal(20000)
    assert abs(big.mean()) < 0.03 and abs(big.std() - 1.0) < 0.02
    assert NoiseGenerator.state_problem({"generator": "x", "s": [1, 2, 3, 4]})
    assert NoiseGenerator(MASK64).state["s"] != [0, 0, 0, 0]


def test_c_generator_equals_python_generator_over_100000_draws(native_fmus, tmp_path):
    # With the state at rest and sigma = 1, each *_meas output is exactly one normal draw.
    params = {"sensor_noise": True, "seed": 123, "impulse": 0.0, "sigma_z": 1.0,
              "sigma_dz": 1.0, "sigma_p_a": 1.0, "sigma_p_b": 1.0}
    _, rows = run(native_fmus[PLANT], tmp_path, "noise",
                  [0.005] * 24999, params, u=lambda t: 0.0)
    drawn = rows[:, 4:8].reshape(-1)
    assert drawn.size == 100000 and np.all(rows[:, :4] == 0.0)
    assert np.array_equal(drawn, NoiseGenerator(123).standard_normal(100000))
