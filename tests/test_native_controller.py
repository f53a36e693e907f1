"""The native (C) MultirateMPCController: its design against the Python design, its
decisions against the pythonfmu FMU through fmpy, its refusals, saved states, reset,
and a sanitizer build driven through legal and illegal calls.

The C numerics are also compiled from the native FMU's own sources (with its
generated config.h and the layer's fmu_util.c), with tests/native_controller/harness.c,
into a small shared library loaded by ctypes, so that the design matrices can be
compared one by one with controller_fmu.design and controller_fmu.estimator.
"""

import ctypes
import math
import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import read_model_description
from scipy.linalg import matrix_balance, solve_discrete_lyapunov

from controller_fmu.design import design, paper_weights
from controller_fmu.estimator import R_V_PAPER, kalman_gain
from cosim.host.fmi import ExtractedFmu, FmuCallError, FmuInstance
from cosim.host.fmus import run_cosim
from cosim.host.schedule import Schedule
from table_model.model import DEFAULT_COEFFICIENTS, SENSOR_NOISE_VARIANCE, PlantCoefficients
from helpers import CONTROLLER, PLANT

REPO = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent / "native_controller"
LA_MAX, NMAX = 20, 8
LAYOUT = (("A", (4, 4)), ("B", (4,)), ("At", (LA_MAX, LA_MAX)), ("Bt", (LA_MAX,)),
          ("F", (LA_MAX,)), ("P", (LA_MAX, LA_MAX)), ("Am", (LA_MAX, LA_MAX)),
          ("Bm", (LA_MAX, NMAX)), ("X", (NMAX, NMAX)), ("Y", (LA_MAX, NMAX)),
          ("W", (LA_MAX, LA_MAX)), ("K", (4, 4)), ("kalman_P", (4, 4)), ("residuals", (4,)))
OUTPUTS = ("U[1]", "U[2]", "U[3]", "U[4]", "u", "J", "V", "dV", "branch", "iterations",
           "measurement_ok", "z_hat", "dz_hat", "p_a_hat", "p_b_hat")
MISMATCH = PlantCoefficients(b_u=DEFAULT_COEFFICIENTS.b_u * 0.8, c_m=DEFAULT_COEFFICIENTS.c_m * 3)


# -- the design, through the ctypes harness ---------------------------------------------------

@pytest.fixture(scope="module")
def harness(tmp_path_factory, native_fmus):
    folder = tmp_path_factory.mktemp("native_controller")
    with zipfile.ZipFile(native_fmus[CONTROLLER]) as z:
        z.extractall(folder / "fmu")
    sources = folder / "fmu" / "sources"       # config.h: the generated constants
    lib = folder / "harness.so"
    subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared",
                    "-I", str(sources), "-o", str(lib),
                    *(str(sources / f) for f in ("dense.c", "linalg.c", "design.c", "settling.c",
                                                  "fmu_util.c")),
                    str(HERE / "harness.c"), "-lm"], check=True)
    return ctypes.CDLL(str(lib))


def c_design(lib, coeffs, T_u, n, d, q, R=1.0, kalman_steps=1):
    """The C design: ``(status, message, {name: array})``."""
    c = coeffs
    p = np.zeros(41)
    p[:7] = [c.k_m, c.c_m, c.Ae_m, c.k_pz, c.g_a, c.g_b, c.b_u]
    p[7:13] = [T_u, n, d, R, 1, kalman_steps]
    p[13:17] = SENSOR_NOISE_VARIANCE
    p[17:21] = R_V_PAPER
    p[21:21 + len(q)] = q
    out = np.zeros(sum(int(np.prod(s)) for _, s in LAYOUT))
    why = ctypes.create_string_buffer(512)
    work = np.zeros(2)
    rc = lib.ctl_test_design(p.ctypes.data_as(ctypes.c_void_p),
                             out.ctypes.data_as(ctypes.c_void_p), why, 512,
                             work.ctypes.data_as(ctypes.c_void_p))
    # the design stays within the workspace ctl_design_work sizes for it
    assert 0 < work[0] <= work[1] or (rc != 0 and work[0] <= work[1]), work
    result, k = {}, 0
    for name, shape in LAYOUT:
        size = int(np.prod(shape))
        result[name] = out[k:k + size].reshape(shape)
        k += size
    return rc, why.value.decode(), result


def refined_gain(At, Bt, q, R, F, steps=3):
    """Hewer's Newton iteration on the Riccati equation from F: each step solves a
    Lyapunov equation (scipy, an independent method) in the balanced basis."""
    _, (s, _) = matrix_balance(At, permute=False, separate=True)
    Ah, Bh, Qh = At / s[:, None] * s, Bt / s[:, None], np.diag(q) * np.outer(s, s)
    Fh = F * s
    for _ in range(steps):
        Acl = Ah - Bh @ Fh
        S = solve_discrete_lyapunov(Acl.T, Qh + R * Fh.T @ Fh)
        Fh = np.linalg.solve(R + Bh.T @ S @ Bh, Bh.T @ S @ Ah)
    return Fh / s


def relative(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def entrywise(a, b):
    """Largest relative difference over the entries not tiny (> 1e-6 of the largest)."""
    mask = np.abs(b) > 1e-6 * np.abs(b).max()
    return np.max(np.abs(a - b)[mask] / np.abs(b)[mask])


DESIGNS = [  # T_u, n, L, extra_delay, paper equation of Q, design model
    (0.005, 4, 0.02, 0.0, 21, DEFAULT_COEFFICIENTS),
    (0.02, 1, 0.02, 0.0, 17, DEFAULT_COEFFICIENTS),
    (0.005, 4, 0.02, 0.0, 28, DEFAULT_COEFFICIENTS),
    (0.02, 1, 0.02, 0.0, 27, DEFAULT_COEFFICIENTS),
    (0.005, 1, 0.02, 0.0, 21, DEFAULT_COEFFICIENTS),
    (0.005, 2, 0.02, 0.0, 21, DEFAULT_COEFFICIENTS),
    (0.005, 4, 0.02, 0.02, 21, DEFAULT_COEFFICIENTS),
    (0.005, 4, 0.02, 0.025, 21, DEFAULT_COEFFICIENTS),
    (0.005, 4, 0.02, 0.0, 21, MISMATCH),
    (0.005, 4, 0.02, 0.0, 28, MISMATCH),
    (0.02, 1, 0.02, 0.0, 27, MISMATCH),
]


@pytest.mark.parametrize("T_u, n, L, extra, eq, coeffs", DESIGNS,
                         ids=[f"Tu{c[0]}-n{c[1]}-extra{c[3]}-eq{c[4]}-{'mismatch' if c[5] is MISMATCH else 'nominal'}"
                              for c in DESIGNS])
@pytest.mark.parametrize("kalman_gain_mode", [1, 2])
def test_design_equals_the_python_design(harness, T_u, n, L, extra, eq, coeffs, kalman_gain_mode):
    d = round((L + extra) / T_u)
    q = paper_weights(eq, d)
    D = design(coeffs, T_u=T_u, n=n, L=L, extra_delay=extra, q=q, R=1.0)
    steps = n if kalman_gain_mode == 1 else 1
    rc, why, C = c_design(harness, coeffs, T_u, n, d, q, kalman_steps=steps)
    assert rc == 0, why
    N = 4 + d
    # the ZOH model: the one balanced exponential of both builds, accurate to round-off
    assert relative(C["A"], D.A) < 1e-14 and relative(C["B"], D.B[:, 0]) < 1e-14
    assert entrywise(C["A"], D.A) < 1e-13 and entrywise(C["B"], D.B[:, 0]) < 1e-13
    assert np.array_equal(C["At"][:N, :N][4:], D.At[4:]) and np.array_equal(C["Bt"][:N], D.Bt[:, 0])
    F_c, P_c = C["F"][:N], C["P"][:N, :N]
    assert relative(F_c, D.F[0]) < 1e-9 and entrywise(F_c, D.F[0]) < 1e-9
    assert relative(P_c, D.P) < 1e-9 and entrywise(P_c, D.P) < 1e-8
    assert relative(C["W"][:N, :N], D.W) < 1e-9
    assert relative(C["X"][:n, :n], D.X) < 1e-9 and entrywise(C["X"][:n, :n], D.X) < 1e-9
    assert relative(C["Y"][:N, :n], D.Y) < 1e-9
    # and with the Python gain refined by Newton steps (an independent Lyapunov solver):
    # both designs sit at the accurate solution, not merely near each other
    F_ref = refined_gain(D.At, D.Bt, q, 1.0, D.F)
    assert relative(F_c, F_ref[0]) < 1e-9
    assert relative(C["Am"][:N, :N], D.Am) < 1e-11
    assert relative(C["Bm"][:N, :n], D.Bm) < 1e-11
    K, _, _ = kalman_gain(D.A, np.diag(R_V_PAPER), np.diag(SENSOR_NOISE_VARIANCE), steps)
    assert relative(C["K"], K) < 1e-9 and entrywise(C["K"], K) < 1e-9
    ric, lyap, kal, radius = C["residuals"]
    assert ric < 1e-12 and lyap < 1e-12 and kal < 1e-12
    assert radius == pytest.approx(np.abs(np.linalg.eigvals(D.At - D.Bt @ D.F)).max(), rel=1e-9)


def test_design_refuses_an_unstabilizable_model(harness):
    rc, why, _ = c_design(harness, PlantCoefficients(b_u=0.0), 0.005, 4, 4, paper_weights(21, 4))
    assert rc != 0 and "not stabilizable" in why and "b_u" in why



def test_the_c_planner_chooses_what_every_combination_says(harness):
    # settling.c's two-candidates-per-total search against all (n+, n-) pairs (the Python
    # test's brute force), on long plans and wide intervals.
    from test_settling import every_pair
    plan = harness.ctl_plan_pulses
    plan.restype = None
    plan.argtypes = [ctypes.c_double] * 5 + [ctypes.c_int, ctypes.c_int,
                                             ctypes.POINTER(ctypes.c_int),
                                             ctypes.POINTER(ctypes.c_int)]
    rng = np.random.default_rng(21)
    i, j = ctypes.c_int(), ctypes.c_int()
    for trial in range(300):
        plus = float(rng.uniform(20e-6, 40e-6))
        minus = -plus * float(rng.uniform(0.9, 1.1))
        M = int(rng.integers(1, 65))
        r = float(rng.uniform(-400e-6, 400e-6))
        sigma = float(rng.choice([0.0, rng.uniform(0, 20e-6), math.inf]))
        price = float(rng.uniform(0.0005, 0.5)) * min(plus, -minus) ** 2
        net = M if trial % 2 else int(rng.integers(1, 9))
        plan(r, sigma, plus, minus, price, M, net, ctypes.byref(i), ctypes.byref(j))
        want = (0, 0) if sigma == math.inf else every_pair(r, sigma, plus, minus, price, M, net)
        assert (i.value, j.value) == want, trial

def test_the_c_outcome_check_is_the_python_one(harness):
    # settling.c's stand-down test against settling.outcome_surprises (z = Z_CONFIDENCE and
    # GAIN_TOLERANCE from config.h), around its edge and far from it.
    from controller_fmu.settling import outcome_surprises
    check = harness.ctl_outcome_surprises
    check.restype = ctypes.c_int
    check.argtypes = [ctypes.c_double] * 5
    rng = np.random.default_rng(22)
    seen = set()
    for trial in range(2000):
        before = float(rng.uniform(-500e-6, 500e-6))
        shift = float(rng.choice([-1, 1]) * rng.uniform(0, 130e-6))
        sb, sa = (float(rng.uniform(0, 10e-6)) for _ in range(2))
        after = before + float(rng.uniform(0.4, 1.6)) * shift + float(rng.normal(0, 5e-6))
        want = outcome_surprises(before, sb, shift, after, sa)
        assert bool(check(before, sb, shift, after, sa)) is want, trial
        seen.add(want)
    assert seen == {True, False}


# -- the FMU against the pythonfmu build --------------------------------------------------

@pytest.fixture(scope="module")
def native_controller(native_fmus):
    return native_fmus[CONTROLLER]


def test_interface_equals_the_pythonfmu_build(native_controller, controller_fmu_path):
    nat = read_model_description(str(native_controller))
    ref = read_model_description(str(controller_fmu_path))
    key = [(v.name, v.valueReference, v.causality, v.variability, v.type, v.unit, v.start)
           for v in ref.modelVariables]
    assert [(v.name, v.valueReference, v.causality, v.variability, v.type, v.unit, v.start)
            for v in nat.modelVariables] == key
    assert nat.coSimulation.canHandleVariableCommunicationStepSize is False
    assert nat.coSimulation.needsExecutionTool is False
    with zipfile.ZipFile(native_controller) as z:
        names = z.namelist()
    assert "binaries/linux64/MultirateMPCController.so" in names
    assert {"sources/model.c", "sources/design.c", "sources/linalg.c", "sources/dense.c",
            "sources/dense.h"} <= set(names)


def closed_loop(plant, controller, plant_params, controller_params, stop_time=2.0):
    p, c = ExtractedFmu(plant), ExtractedFmu(controller)
    try:
        return run_cosim(Schedule(stop_time=stop_time), p, c, plant_params, controller_params)
    finally:
        p.cleanup()
        c.cleanup()


CLOSED_LOOPS = [
    ({"method": 2}, {}),
    ({"method": 3}, {}),
    ({"method": 1, "T_y": 0.02, "T_u": 0.02}, {}),
    ({"method": 2, "kalman": True}, {"sensor_noise": True, "seed": 3}),
    ({"method": 3, "kalman": True, "kalman_init": 2, "kalman_gain": 2},
     {"sensor_noise": True, "seed": 4}),
    ({"method": 2, "step4_range": 2, "dV_threshold": -1.5e5}, {"sensor_noise": True, "seed": 5}),
    ({"method": 1, "T_y": 0.02, "T_u": 0.02, "kalman": True, "kalman_init": 2},
     {"sensor_noise": True, "seed": 6}),
    ({"method": 2, "continuous_actuator": True}, {}),
    ({"method": 1, "T_y": 0.02, "T_u": 0.02, "continuous_actuator": True}, {}),
]


@pytest.mark.parametrize("controller_params, plant_params", CLOSED_LOOPS,
                         ids=[",".join(f"{k}={v}" for k, v in c.items()) for c, _ in CLOSED_LOOPS])
def test_closed_loop_equals_the_pythonfmu_controller(fmus, native_controller, controller_params,
                                                     plant_params):
    plant_params = {"impulse_time": 0.5, **plant_params}
    ref = closed_loop(fmus[PLANT], fmus[CONTROLLER],
                      plant_params, controller_params)
    nat = closed_loop(fmus[PLANT], native_controller, plant_params,
                      controller_params)
    assert nat.keys() == ref.keys()
    for name in ref:
        a, b = nat[name][:-1], ref[name][:-1]
        scale = max(np.abs(b).max(), 1e-300)
        assert np.all(np.abs(a - b) <= 1e-9 * scale), name
    exact = ("branch", "iterations", "measurement_ok")
    if not controller_params.get("continuous_actuator"):
        exact += ("u",)                  # a valve level: G_minus, 0 or G_plus, never nearly
    for name in exact:
        assert np.array_equal(nat[name][:-1], ref[name][:-1]), name
    assert np.count_nonzero(ref["u"][:-1]) > 10


def measurement(k):
    """A synthetic measurement sequence with NaN, inf and out-of-bound values in it."""
    t = 0.005 * k
    y = [1e-3 * math.sin(7 * t), 1e-2 * math.cos(7 * t), 3e3 * math.sin(3 * t),
         2e3 * math.cos(5 * t)]
    if k % 37 == 12:
        y[k % 4] = math.nan
    if k % 53 == 20:
        y[2] = math.inf
    if k % 61 == 30:
        y[0] = 2.0                       # beyond |z_meas| <= 1 m
    return dict(zip(("z_meas", "dz_meas", "p_a_meas", "p_b_meas"), y))


def drive(path, params, h, steps):
    fmu = ExtractedFmu(path)
    inst = FmuInstance(fmu, "ctrl")
    try:
        inst.instantiate(parameters=params)
        rows = [inst.get(OUTPUTS)]
        for k in range(steps):
            inst.set(measurement(k))
            inst.do_step(k * h, h)
            rows.append(inst.get(OUTPUTS))
        return np.array(rows, dtype=float)
    finally:
        inst.free()
        fmu.cleanup()


@pytest.mark.parametrize("params, h", [
    ({"method": 2, "T_step": 0.005, "extra_delay": 0.005}, 0.005),
    ({"method": 3, "T_step": 0.0025, "kalman": True}, 0.0025),
    ({"method": 2, "kalman": True, "kalman_init": 2, "extra_delay": 0.025}, 0.02),
    ({"method": 1, "T_y": 0.02, "T_u": 0.02, "kalman": True}, 0.02),
    ({"method": 2, "kalman": True, "step4_range": 2, "kalman_gain": 2}, 0.02),
    ({"method": 2, "T_y": 0.01, "kalman": True}, 0.01),
    ({"method": 3, "T_y": 0.005, "kalman": True, "kalman_init": 2}, 0.005),
], ids=["T_step", "T_step-half", "kalman_init2", "conventional", "interpretations2", "n2", "n1"])
def test_stepping_with_bad_measurements_equals_the_pythonfmu_controller(
        controller_fmu_path, native_controller, params, h):
    ref = drive(controller_fmu_path, params, h, 240)
    nat = drive(native_controller, params, h, 240)
    scale = np.maximum(np.abs(ref).max(axis=0), 1e-300)
    assert np.all(np.abs(nat - ref) <= 1e-9 * scale)
    assert not ref[:, OUTPUTS.index("measurement_ok")].all()        # bad values were seen
    assert np.count_nonzero(ref[:, OUTPUTS.index("u")]) > 5


BAD_PARAMETERS = [({"T_y": 0.0225}, "T_y = 0.0225 s must be a positive integer multiple"),
                  ({"T_y": 0.04}, "exceeds the n = 4"),
                  ({"T_y": 0.015}, "must divide the built n = 4"),
                  ({"L": 0.0213}, "L: delay L = 0.0213 s"), ({"q[2]": -1.0}, "q[2] = -1"),
                  ({"R": 0.0}, "R = 0"), ({"G_minus": 0.0}, "G_minus = 0"),
                  ({"G_plus": -1e-4}, "G_plus = -0.0001"),
                  ({"b_u": 0.0}, "not stabilizable"), ({"method": 1}, "T_u = 0.005 s must equal"),
                  ({"method": 7}, "method = 7"), ({"extra_delay": 0.003}, "extra_delay"),
                  ({"step4_range": 3}, "step4_range = 3"), ({"kalman_init": 0}, "kalman_init = 0"),
                  ({"kalman_gain": 5}, "kalman_gain = 5"),
                  ({"T_step": 0.003}, "T_step = 0.003 s must divide T_u"),
                  ({"L": 0.1, "extra_delay": 0.1}, "delay states, but q has entries for at most 16"),
                  ({"L": 0.0}, "at least one input period")]


@pytest.mark.parametrize("params, words", BAD_PARAMETERS,
                         ids=[",".join(p) for p, _ in BAD_PARAMETERS])
def test_invalid_parameters_are_refused_by_name(native_controller, params, words):
    fmu = ExtractedFmu(native_controller)
    try:
        inst = FmuInstance(fmu, "c")
        with pytest.raises(FmuCallError) as info:
            inst.instantiate(parameters=params)
        assert info.value.status == 3                           # fmi2Error, never fatal
        assert words in " ".join(info.value.log), info.value.log
        inst.free()
        good = FmuInstance(fmu, "good")                         # the library is fine afterwards
        good.instantiate()
        good.do_step(0.0, 0.02)
        good.free()
    finally:
        fmu.cleanup()


def test_a_wrong_step_size_is_discarded_with_a_message(native_controller):
    fmu = ExtractedFmu(native_controller)
    try:
        inst = FmuInstance(fmu, "c")
        inst.instantiate()
        with pytest.raises(FmuCallError) as info:
            inst.do_step(0.0, 0.005)
        assert info.value.status == 2                           # fmi2Discard
        assert "must equal T_y = 0.02" in " ".join(info.value.log)
        inst.do_step(0.0, 0.02)                                 # the right size still works
        inst.free()
    finally:
        fmu.cleanup()


def test_a_step_that_logs_a_warning_returns_fmi2Warning(native_controller):
    """A NaN measurement: valves closed, a warning logged, and doStep says fmi2Warning."""
    fmu = ExtractedFmu(native_controller)
    try:
        inst = FmuInstance(fmu, "c")
        inst.instantiate()
        step = inst._raw["fmi2DoStep"]
        good = {"z_meas": 1e-4, "dz_meas": 0.0, "p_a_meas": 0.0, "p_b_meas": 0.0}
        statuses = []
        for k, y in enumerate([good, {**good, "p_a_meas": math.nan}, good]):
            inst.set(y)
            before = len(inst.log)
            statuses.append(step(inst._slave.component, 0.02 * k, 0.02, True))
            if k == 1:
                warned = [m for m in inst.log[before:] if m.startswith("[Warning]")]
                assert len(warned) == 1 and "p_a_meas = nan" in warned[0]
                assert inst.get(["U[1]", "U[2]", "U[3]", "U[4]"]) == [0.0] * 4
        assert statuses == [0, 1, 0]                   # fmi2OK, fmi2Warning, fmi2OK
        inst.free()
    finally:
        fmu.cleanup()


# -- the stop time off the step grid --------------------------------------------------------

def warnings_at_initialization(path, start, stop, params):
    fmu = ExtractedFmu(path)
    inst = FmuInstance(fmu, "c")
    try:
        inst.instantiate(start_time=start, stop_time=stop, parameters=params)
        return [line for line in inst.log if line.startswith("[Warning]")]
    finally:
        inst.free()
        fmu.cleanup()


GRID_CASES = [  # startTime, stopTime, parameters, the last reachable time (None: no warning)
    (0.0, 0.05, {}, 0.04),                          # T_y = 0.02 s: 2.5 steps
    (0.0, 0.1, {}, None),                           # on the grid
    (0.01, 0.0625, {"T_step": 0.005}, 0.06),        # 10.5 steps of T_step from 0.01 s
    (0.0, 0.07, {"T_y": 0.01}, None),               # n = 2: 7 steps
    (0.0, None, {}, None),                          # no stop time
]


@pytest.mark.parametrize("start, stop, params, last", GRID_CASES,
                         ids=[f"{c[0]}-{c[1]}-{','.join(c[2]) or 'default'}" for c in GRID_CASES])
def test_a_stop_time_off_the_step_grid_is_warned_alike_by_both_builds(
        controller_fmu_path, native_controller, start, stop, params, last):
    ref = warnings_at_initialization(controller_fmu_path, start, stop, params)
    nat = warnings_at_initialization(native_controller, start, stop, params)
    assert nat == ref
    if last is None:
        assert ref == []
    else:
        assert len(ref) == 1 and f"stopTime = {stop!r} s is not startTime + a multiple" in ref[0]
        assert f"the last step that can be made ends at {last:g} s" in ref[0]


# -- saved states and reset ----------------------------------------------------------------

def test_saved_state_serialization_and_reset_are_exact(native_controller):
    params = {"method": 2, "kalman": True, "kalman_init": 2, "T_step": 0.005}
    fmu = ExtractedFmu(native_controller)
    try:
        a = FmuInstance(fmu, "a")
        a.instantiate(parameters=params)

        def run(inst, k0, k1):
            rows = []
            for k in range(k0, k1):
                inst.set(measurement(k))
                inst.do_step(k * 0.005, 0.005)
                rows.append(inst.get(OUTPUTS))
            return np.array(rows)

        first = run(a, 0, 50)
        state = a.get_state()
        blob = a.serialize_state(state)
        later = run(a, 50, 130)
        a.set_state(state)
        assert np.array_equal(run(a, 50, 130), later)
        b = FmuInstance(fmu, "b")                  # a fresh instance from the bytes
        b.instantiate(parameters=params)
        restored = b.deserialize_state(blob)
        b.set_state(restored)
        assert np.array_equal(run(b, 50, 130), later)
        a.reset()
        a.setup(parameters=params)
        assert np.array_equal(run(a, 0, 50), first)
        garbage = bytearray(blob)
        garbage[len(garbage) // 2] ^= 0xFF
        with pytest.raises(FmuCallError):
            b.deserialize_state(bytes(garbage))
        a.free_state(state)
        b.free_state(restored)
        a.free()
        b.free()
    finally:
        fmu.cleanup()


# -- a sanitizer build, driven by a C host ----------------------------------------------------

def test_sanitizer_build_survives_legal_and_illegal_calls(native_controller, tmp_path):
    if shutil.which("cc") is None:
        pytest.fail("no C compiler")
    with zipfile.ZipFile(native_controller) as z:
        z.extractall(tmp_path / "fmu")
    guid = read_model_description(str(native_controller)).guid
    sources = tmp_path / "fmu" / "sources"
    exe = tmp_path / "driver"
    units = [f.get("name") for f in ElementTree.parse(tmp_path / "fmu" / "modelDescription.xml")
             .getroot().find("CoSimulation/SourceFiles")]
    subprocess.run(["cc", "-std=c99", "-g", "-O1", "-Wall", "-Wextra", "-Werror",
                    "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
                    "-I", str(sources), "-o", str(exe), str(HERE / "sanitizer_driver.c"),
                    *(str(sources / name) for name in units), "-lm"],
                   check=True)
    env = {"PATH": os.environ.get("PATH", ""), "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
           "UBSAN_OPTIONS": "print_stacktrace=1"}
    resources = (tmp_path / "fmu" / "resources").as_uri()
    proc = subprocess.run([str(exe), guid, resources], capture_output=True, text=True, env=env,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "AddressSanitizer" not in proc.stderr and "runtime error" not in proc.stderr
    assert "driver done" in proc.stdout
    assert "refused as expected" in proc.stdout
    # a state freed before, another instance's, none: refused (a read of the freed one
    # would be AddressSanitizer's heap-use-after-free), and no FAIL among them
    for what in ("free state twice", "set a freed state", "serialize a freed state",
                 "set c2's state in c", "free c2's state in c", "set no state"):
        assert f"{what}: refused as expected (3)" in proc.stdout, what
    acted = re.search(r"settling mode acted in (\d+) steps", proc.stdout)
    assert acted and int(acted.group(1)) > 0          # the mode's paths ran
