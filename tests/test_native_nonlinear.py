"""The native nonlinear plant (plant_fmu/nonlinear/native/model.c) against its Python core.

The reference is the Python core (plant_fmu/nonlinear/plant.py, exponential.py) run in process
with the Python controller core: every scenario of cosim/paper (one case each here; every
case and run, pythonfmu against native, in scripts/compare_builds.py). Both builds do the
same arithmetic in the same order, the matrix exponential being dense.c's twin of
scipy.linalg.expm (equal to about 1e-13 relative), so most runs differ by round-off
(measured: 1e-12). But the Jacobian clips the valve openings to [0, 1] (slope 0 outside),
and an opening that decays to 0 sits on that edge: round-off there (or one ulp of a time)
can change a trial step's Jacobian, and the step control then takes another, equally valid
step sequence. The builds then differ by the integrator's error, not by round-off:
TOLERANCE is its documented accuracy, 20 times its relative tolerance per channel (as
tests/test_nonlinear_plant.py holds it against a tight Radau run; measured here: 1.8e-7 in
the Kalman scenario's p_a, where the exhaust valve reopens at 4.038 s). Then the refusals in
the Python build's words, saved states, the C host, valgrind, a sanitizer build and the
byte-reproducible build.
"""

import math
import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_native_fmi import DISCARD, ERROR, Native

from cosim.host.fmus import FmuPair, run_cosim
from cosim.host.inprocess import run_inprocess
from cosim.paper.scenarios import SCENARIOS
from fmu_build.catalogue import CATALOGUE
from fmu_build.native_build import build_native_fmu, compile_binary
from helpers import (CONTROLLER, NONLINEAR, DenseLibrary, compile_c_host, relative_differences,
                     unzip_fmus)
from plant_fmu.parameters import build_nonlinear_plant, plant_defaults

#: Largest relative difference per channel between the native plant and the Python core:
#: 20 times the integrator's default relative tolerance (1e-6).
TOLERANCE = 20 * plant_defaults("nonlinear")["tolerance"]
OUT = ("z", "dz", "p_a", "p_b", "z_meas", "dz_meas", "p_a_meas", "p_b_meas", "u_act")


@pytest.fixture(scope="module")
def extracted(native_fmus):
    with FmuPair(native_fmus[NONLINEAR], native_fmus[CONTROLLER]) as pair:
        yield pair.plant, pair.controller


# One case of every scenario: open loop, the single-rate law, the proposed method, the Kalman
# filter with noise, the experiment with noise and the impulse.
CASES = [(name, SCENARIOS[name].cases[0].key) for name in SCENARIOS]


@pytest.mark.parametrize("scenario, key", CASES)
def test_every_scenario_equals_the_python_core(extracted, scenario, key):
    case = next(c for c in SCENARIOS[scenario].cases if c.key == key)
    plant = {**case.plant, "seed": 1}
    plant_fmu, controller_fmu = extracted
    native = run_cosim(case.schedule, plant_fmu, controller_fmu if case.controller else None,
                       plant, case.controller, open_loop_u=case.open_loop)
    core = run_inprocess(case.schedule, plant, case.controller, open_loop_u=case.open_loop,
                         plant_model="nonlinear")
    diffs = relative_differences({name: native[name] for name in core}, core)
    worst = max(diffs, key=diffs.get)
    assert diffs[worst] <= TOLERANCE, (worst, diffs[worst])
    assert np.abs(core["z"]).max() > 1e-6                   # the table did move


# -- the phi functions' exponential (table_model/native/dense.c) -----------------------------

@pytest.fixture(scope="module")
def dense(tmp_path_factory):
    shared = Path(__file__).resolve().parents[1] / "table_model" / "native"
    lib = tmp_path_factory.mktemp("dense_block") / "dense.so"
    subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared",
                    "-I", str(shared), "-o", str(lib), str(shared / "dense.c"), "-lm"],
                   check=True)
    return DenseLibrary(lib)


def test_the_block_exponential_is_the_full_ones_bits_and_scipys_to_round_off(dense):
    # The integrator's augmented matrices [[hJ, v, 0], [0, 0, I], [0, 0, 0]] of the plant's
    # Jacobians at two states of a pulse response, and random ones (norms up to about 10).

    from scipy.linalg import expm

    from plant_fmu.nonlinear.exponential import phi_times
    from plant_fmu.nonlinear.plant import DEFAULT_NONLINEAR_PARAMETERS, _Physics
    physics, rng = _Physics(DEFAULT_NONLINEAR_PARAMETERS), np.random.default_rng(3)
    mats = []
    for y in ([1e-5, 1e-4, 1e-7, 0.0, 0.3, 0.0], [-2e-4, 3e-3, -5e-7, 2e-7, 0.0, 0.9]):
        F, J = physics.evaluate(np.array(y), [0.3, 0.0], 0.0, jacobian=True)
        for h, k in ((0.005, 1), (0.005, 3), (2e-4, 3)):
            mats.append((h * J, h * F, k))
    for _ in range(40):
        n = int(rng.integers(1, 8))
        mats.append((rng.normal(size=(n, n)) * 10.0 ** rng.integers(-4, 1),
                     rng.normal(size=n), int(rng.integers(1, 4))))
    for A, v, k in mats:
        n = A.shape[0]
        M = np.zeros((20, 20))
        M[:n, :n], M[:n, n] = A, v
        for i in range(k - 1):
            M[n + i, n + i + 1] = 1.0
        full, block = np.zeros((20, 20)), np.zeros((20, 20))
        assert dense.call("la_expm", n + k, M, full) == 0
        assert dense.peak <= 12 * (n + k) ** 2                  # LA_WORK_EXPM, dense.h
        assert dense.call("la_expm_block", n + k, n, M, block) == 0
        assert np.array_equal(full, block)                      # the same bits
        ref = expm(M[:n + k, :n + k])
        scale = np.abs(ref).max()
        assert np.abs(block[:n + k, :n + k] - ref).max() <= 1e-13 * scale
        assert np.allclose(block[:n, n + k - 1], phi_times(A, v, k), rtol=0,
                           atol=1e-13 * scale)


def test_la_phi_times_is_the_augmented_exponentials_column_to_round_off(dense):
    # The plant's Jacobians over a closed-loop run (entries over 12 orders of magnitude,
    # ||hJ||_1 up to 3600: the balanced Taylor series), random badly scaled matrices, and
    # norms beyond LA_PHI_TAYLOR_NORM after balancing (the exponential's path).

    from plant_fmu.nonlinear.exponential import phi_times
    from plant_fmu.nonlinear.plant import DEFAULT_NONLINEAR_PARAMETERS, _Physics
    physics, rng = _Physics(DEFAULT_NONLINEAR_PARAMETERS), np.random.default_rng(5)
    cases = []
    for y in ([1e-5, 1e-4, 1e-7, 0.0, 0.3, 0.0], [-2e-4, 3e-3, -5e-7, 2e-7, 0.0, 0.9],
              [3e-5, -1e-3, 2e-7, -1e-7, 1.0, 0.2]):
        for v_cmd in ([0.3, 0.0], [0.0, 0.8], [1.0, 1.0]):
            F, J = physics.evaluate(np.array(y), v_cmd, 0.0, jacobian=True)
            for h, k in ((0.005, 1), (0.005, 3), (2e-4, 1), (0.02, 3)):
                cases.append((h * J, h * F, k))
    for _ in range(60):
        n = int(rng.integers(1, 8))
        scale = 10.0 ** rng.integers(-6, 7, size=n)
        A = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-3, 1.3) * scale[:, None] / scale
        cases.append((A, rng.normal(size=n) * scale, int(rng.integers(1, 4))))
    norms = []
    for A, v, k in cases:
        n = A.shape[0]
        M = np.zeros((20, 20))
        M[:n, :n] = A
        out = np.zeros(20)
        assert dense.call("la_phi_times", n, M, np.ascontiguousarray(v), k, out) == 0
        assert dense.peak <= n * n + 14 * (n + k) ** 2          # LA_WORK_PHI, dense.h
        ref = phi_times(A, v, k)
        assert np.abs(out[:n] - ref).max() <= 1e-12 * np.abs(ref).max(), (A, v, k)
        norms.append(np.abs(A).sum(axis=0).max())
    assert max(norms) > 1e3                      # the badly scaled ones are among them
    bad = np.zeros((20, 20))
    bad[0, 0] = np.nan
    assert dense.call("la_phi_times", 2, bad, np.ones(20), 1, np.zeros(20)) == 1


def test_one_balancing_for_several_products_gives_la_phi_times_bits(dense):
    # The integrator balances a step's hJ once for its phi_1 and phi_3 products
    # (la_phi_basis, la_phi_times_in): each product the bits of la_phi_times, on both of its
    # paths (the Taylor series and, past LA_PHI_TAYLOR_NORM, the exponential).
    import ctypes

    from plant_fmu.nonlinear.plant import DEFAULT_NONLINEAR_PARAMETERS, _Physics
    physics, rng = _Physics(DEFAULT_NONLINEAR_PARAMETERS), np.random.default_rng(8)
    mats = []
    for y in ([1e-5, 1e-4, 1e-7, 0.0, 0.3, 0.0], [-2e-4, 3e-3, -5e-7, 2e-7, 0.0, 0.9]):
        F, J = physics.evaluate(np.array(y), [0.3, 0.0], 0.0, jacobian=True)
        mats += [(h * J, h * F) for h in (0.005, 2e-4, 0.02)]
    for _ in range(30):
        n = int(rng.integers(1, 8))
        scale = 10.0 ** rng.integers(-6, 7, size=n)
        A = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-3, 1.6) * scale[:, None] / scale
        mats.append((A, rng.normal(size=n) * scale))
    paths = set()
    for A, v in mats:
        n = A.shape[0]
        M, B, d, norm = np.zeros((20, 20)), np.zeros((20, 20)), np.zeros(20), np.zeros(1)
        M[:n, :n] = A
        assert dense.lib.la_phi_basis(n, dense.view(M), dense.view(B),
                                      d.ctypes.data_as(ctypes.c_void_p),
                                      norm.ctypes.data_as(ctypes.c_void_p)) == 0
        assert np.all(np.log2(d[:n]) % 1 == 0)                   # powers of two
        assert norm[0] == np.abs(B[:n, :n]).sum(axis=0).max()
        paths.add(bool(norm[0] <= 8.0))                          # LA_PHI_TAYLOR_NORM
        for k in (1, 2, 3):
            whole, parts = np.zeros(20), np.zeros(20)
            assert dense.call("la_phi_times", n, M, np.ascontiguousarray(v), k, whole) == 0
            assert dense.call("la_phi_times_in", n, B, d, ctypes.c_double(norm[0]),
                              np.ascontiguousarray(v), k, parts) == 0
            assert dense.peak <= 14 * (n + k) ** 2
            assert np.array_equal(whole, parts), (A, v, k)
    assert paths == {True, False}
    bad = np.zeros((20, 20))
    bad[0, 1] = np.inf
    assert dense.lib.la_phi_basis(2, dense.view(bad), dense.view(np.zeros((20, 20))),
                                  np.zeros(20).ctypes.data_as(ctypes.c_void_p),
                                  np.zeros(1).ctypes.data_as(ctypes.c_void_p)) == 1
    assert dense.call("la_phi_times_in", 2, np.eye(20), np.ones(20), ctypes.c_double(1.0),
                      np.array([1.0, np.nan] + [0.0] * 18), 1, np.zeros(20)) == 1


# -- refusals in the Python build's words -----------------------------------------------------

def _python_refusal(params):
    """The text the Python core refuses ``params`` with (the pythonfmu build's message)."""
    with pytest.raises(ValueError) as err:
        build_nonlinear_plant(params)
    return str(err.value)


def _native_refusal(path, tmp, params):
    inst = Native(path, tmp, name="bad")
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        for name, value in params.items():
            status = inst.set_status(name, value)
            if status != 0:              # a value refused alone: at the set, as in Python
                return status, " ".join(m for _, _, m in inst.log)
        status = inst.status("fmi2ExitInitializationMode")
        return status, " ".join(m for _, _, m in inst.log)
    finally:
        inst.free()


P0 = plant_defaults("nonlinear")["P_atm"] + (plant_defaults("nonlinear")["m"] *
                                             plant_defaults("nonlinear")["g"] /
                                             plant_defaults("nonlinear")["A_e"])
BAD_PARAMETERS = {
    "no spring volume": {"V_a0": 0.0},
    "a negative tank": {"V_b": -1e-3},
    "n_poly above 1.67": {"n_poly": 1.7},
    "r_lam below b": {"r_lam": 0.4},
    "b at 1": {"b": 1.0, "r_lam": 0.99},
    "G_minus positive": {"G_minus": 1e-4},
    "negative damping": {"c": -1.0},
    "supply below P0": {"P_s": P0 * (1 - 1e-6)},
    "valve lag beyond L": {"tau_v": 0.03},
    "negative spring pressure": {"p_a0": -2.0 * P0},
    "spring volume from z0": {"z0": -0.9},
}


@pytest.mark.parametrize("label", list(BAD_PARAMETERS))
def test_non_physical_parameters_are_refused_in_the_python_builds_words(native_fmus, tmp_path,
                                                                        label):
    params = BAD_PARAMETERS[label]
    expected = _python_refusal(params)
    status, log = _native_refusal(native_fmus[NONLINEAR], tmp_path, params)
    assert status == ERROR
    assert expected in log, (expected, log)


def test_a_step_out_of_the_domain_and_a_wrong_step_are_refused_and_change_nothing(
        native_fmus, tmp_path):
    params = {"impulse": 0.0}
    sim, _ = build_nonlinear_plant(params)
    inst = Native(native_fmus[NONLINEAR], tmp_path, name="dom")
    try:
        inst.start(params)
        h = 0.005
        for j in range(3):
            inst.fmu.setReal([inst.vr["u"]], [2.7e-4 if j == 1 else 0.0])
            inst.fmu.doStep(j * h, h)
            sim.advance((j + 1) * h, 2.7e-4 if j == 1 else 0.0)
        before = inst.get(*OUT)
        # A downward force at its bound on the 7 kg table: the spring would vanish.
        inst.fmu.setReal([inst.vr["u"], inst.vr["f_d"]], [2.7e-4, -1e6])
        assert inst.status("fmi2DoStep", 3 * h, h, 1) == DISCARD
        with pytest.raises(ValueError) as err:
            sim.advance(4 * h, 2.7e-4, -1e6)
        # The same words; the time of the failure (after the same number of tries) to
        # round-off.
        near = re.compile(r"near t = ([0-9.e+-]+) s")
        python_text, native_text = str(err.value), inst.log[-1][2]
        assert near.sub("near t = T s", python_text) in near.sub("near t = T s", native_text), (
            python_text, native_text)
        t_python, t_native = (float(near.search(x).group(1)) for x in (python_text, native_text))
        assert t_native == pytest.approx(t_python, rel=1e-12, abs=0)
        assert "physical domain" in native_text and "tries" in native_text
        assert inst.get(*OUT) == before                      # nothing changed
        # The wrong communication point: refused by the layer, naming it.
        assert inst.status("fmi2DoStep", 2 * h, h, 1) == DISCARD
        assert "currentCommunicationPoint" in inst.log[-1][2]
        # Both cores carry on from the same state: the refused steps left no trace.
        inst.fmu.setReal([inst.vr["u"], inst.vr["f_d"]], [0.0, 0.0])
        rows, ref = [], []
        for j in range(3, 40):
            inst.fmu.doStep(j * h, h)
            rows.append(inst.get("z", "dz", "p_a", "p_b"))
            ref.append(sim.advance((j + 1) * h, 0.0))
        rows, ref = np.array(rows), np.array(ref)
        scale = np.abs(ref).max(axis=0)
        assert np.all(np.abs(rows - ref).max(axis=0) <= TOLERANCE * scale)
    finally:
        inst.free()


# -- saved states -----------------------------------------------------------------------------

def _steps(inst, t0, n, h=0.005):
    rows = []
    for j in range(n):
        t = t0 + j * h
        inst.fmu.setReal([inst.vr["u"]], [2.7e-4 if (j // 3) % 5 == 0 else -2.7e-4 * (j % 2)])
        inst.fmu.doStep(t, h)
        rows.append(inst.get(*OUT))
    return rows


def test_saved_states_and_their_serialization_repeat_the_run_bit_for_bit(native_fmus, tmp_path):
    params = {"sensor_noise": True, "seed": 5, "impulse_time": 0.05}
    a = Native(native_fmus[NONLINEAR], tmp_path, name="a", logging_on=False)
    b = Native(native_fmus[NONLINEAR], tmp_path, name="b", logging_on=False)
    try:
        a.start(params)
        b.start({"seed": 9})
        _steps(a, 0.0, 20)
        state = a.fmu.getFMUstate()
        blob = a.fmu.serializeFMUstate(state)
        first = _steps(a, 0.1, 30)                          # across the impulse, noisy
        a.fmu.setFMUstate(state)
        again = _steps(a, 0.1, 30)
        b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))  # another instance, from bytes
        other = _steps(b, 0.1, 30)
        a.fmu.freeFMUstate(state)
        assert first == again == other
        assert len({row[0] for row in first}) > 10           # it moved
    finally:
        a.free()
        b.free()


#: Where ModelData (model.c) keeps y: after Physics (27 doubles) and L, impulse,
#: impulse_time, rtol, atol[6] (10 doubles) and t (1 double); it starts with m, k.
Y_OFFSET = (27 + 10 + 1) * 8


def test_saved_states_outside_the_domain_are_refused_by_name(native_fmus, tmp_path):
    # The saved state is the layer's copy of the model data: found by its first two
    # doubles (m, k), changed in place, then offered back to fmi2SetFMUstate.
    import ctypes
    import struct

    from fmpy.fmi2 import fmi2FMUstate
    defaults = plant_defaults("nonlinear")
    inst = Native(native_fmus[NONLINEAR], tmp_path, name="c")
    try:
        inst.start()
        _steps(inst, 0.0, 5)
        s = fmi2FMUstate()
        assert inst.status("fmi2GetFMUstate", ctypes.byref(s)) == 0
        size = ctypes.c_size_t()
        assert inst.status("fmi2SerializedFMUstateSize", s, ctypes.byref(size)) == 0
        raw = ctypes.string_at(s.value, size.value)
        at = raw.rindex(struct.pack("<2d", defaults["m"], defaults["k"])) + Y_OFFSET
        y = struct.unpack_from("<7d", raw, at)                 # y[0..5], then h
        assert 0 < y[6] <= 0.005 and abs(y[0]) < 1e-3           # found: a small z, a step
        rho0 = P0 / (defaults["R"] * defaults["T"])
        before = inst.get(*OUT)
        cases = {2: (-1.5 * rho0 * defaults["V_a0"], "physical domain"),
                 3: (-1.01 * rho0 * defaults["V_b"], "physical domain"),
                 0: (-1.01 * defaults["V_a0"] / defaults["A_e"], "physical domain"),
                 1: (math.nan, "core.y[1] = nan is not finite"),
                 4: (5.0, "core.y[4], the valve opening v_sup, must be in [0, 1], got 5.0"),
                 6: (0.0, "core.y[6], the integrator's next step, must be in (0, 10000] s"),
                 5: (-0.5, "core.y[5], the valve opening v_exh, must be in [0, 1]")}
        for index, (value, words) in cases.items():
            ctypes.memmove(s.value + at + 8 * index, struct.pack("<d", value), 8)
            n = len(inst.log)
            assert inst.status("fmi2SetFMUstate", s) == ERROR, index
            text = " ".join(m for _, _, m in inst.log[n:])
            assert "fmi2SetFMUstate" in text and words in text, (index, text)
            ctypes.memmove(s.value + at + 8 * index, struct.pack("<d", y[index]), 8)
        ctypes.memmove(s.value + at + 16, struct.pack("<d", 1e300), 8)   # M_a: no float P_a
        n = len(inst.log)
        assert inst.status("fmi2SetFMUstate", s) == ERROR
        assert "beyond the largest float" in " ".join(m for _, _, m in inst.log[n:])
        ctypes.memmove(s.value + at + 16, struct.pack("<d", y[2]), 8)
        assert inst.get(*OUT) == before                          # nothing was taken
        assert inst.status("fmi2SetFMUstate", s) == 0            # the good state is taken
        assert inst.get(*OUT) == before
        inst.status("fmi2FreeFMUstate", ctypes.byref(s))
    finally:
        inst.free()


# -- the C host, valgrind, sanitizers ---------------------------------------------------------

@pytest.fixture(scope="module")
def c_host(tmp_path_factory, native_fmus, c_hosts):
    folder = tmp_path_factory.mktemp("c_host_nonlinear")
    exe = c_hosts()
    return exe, unzip_fmus({name: native_fmus[name] for name in (NONLINEAR, CONTROLLER)}, folder)


def test_c_host_runs_the_closed_loop_without_python_like_the_python_core(c_host):
    exe, dirs = c_host
    proc = subprocess.run(["env", "-i", str(exe), "run", str(dirs[NONLINEAR]),
                           str(dirs[CONTROLLER])], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr              # 3 would mean libpython is mapped
    data = np.genfromtxt(proc.stdout.splitlines(), delimiter=",", names=True)
    assert data.shape == (1001,) and np.all(np.isfinite(data["z"]))
    # The host's loop (controller first, no added delay) is not the master's, but the
    # physics is the core's: replay the host's commands through the Python core.
    sim, sensors = build_nonlinear_plant({"sensor_noise": True, "seed": 3})
    z = [sim.x[0]]
    for k in range(1000):
        z.append(sim.advance((k + 1) * 0.005, float(data["u"][k]))[0])
    assert np.abs(data["z"] - np.array(z)).max() <= TOLERANCE * np.abs(z).max()


@pytest.mark.valgrind
def test_closed_loop_and_abuse_under_valgrind_no_invalid_access_no_leak(c_host):
    exe, dirs = c_host
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is needed (apt-get install -y valgrind)")
    for args in (["abuse", str(dirs[NONLINEAR])],
                 ["run", str(dirs[NONLINEAR]), str(dirs[CONTROLLER])]):
        proc = subprocess.run(["valgrind", "-q", "--error-exitcode=9", "--leak-check=full",
                               "--errors-for-leak-kinds=definite,indirect", str(exe), *args],
                              capture_output=True, text=True, timeout=900,
                              env={"PATH": os.environ.get("PATH", "/usr/bin:/bin")})
        assert proc.returncode == 0, (args[0], proc.stderr[-3000:])


def test_a_sanitizer_build_runs_the_closed_loop_and_the_abuse_clean(native_fmus, tmp_path):
    if shutil.which("cc") is None:
        pytest.fail("no C compiler (apt-get install -y gcc)")
    flags = ["-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
    folder = tmp_path / "plant"
    with zipfile.ZipFile(native_fmus[NONLINEAR]) as z:
        z.extractall(folder)
    compile_binary(folder / "sources", folder / "binaries" / "linux64" / f"{NONLINEAR}.so", flags)
    with zipfile.ZipFile(native_fmus[CONTROLLER]) as z:
        z.extractall(tmp_path / "controller")
    exe = compile_c_host(tmp_path / "host", extra_flags=("-O1", *flags))
    env = {"PATH": os.environ.get("PATH", ""), "ASAN_OPTIONS": "detect_leaks=1",
           "UBSAN_OPTIONS": "print_stacktrace=1"}
    # "step": a summing host's last step of 250 x 20 ms, empty (the layer's note)
    for args in (["abuse", str(folder)], ["run", str(folder), str(tmp_path / "controller")],
                 ["step", str(folder), "1.865174681370263e-14"]):
        proc = subprocess.run([str(exe), *args], capture_output=True, text=True, env=env,
                              timeout=300)
        assert proc.returncode == 0, (args[0], proc.stderr[-3000:])
        assert "AddressSanitizer" not in proc.stderr and "runtime error" not in proc.stderr
    assert "shorter than the time tolerance (1e-09 s): nothing changes" in proc.stdout


# -- the build --------------------------------------------------------------------------------

def test_two_builds_are_the_same_bytes(native_fmus, tmp_path):
    again = build_native_fmu(CATALOGUE[NONLINEAR], tmp_path, validate=False)
    assert again.read_bytes() == Path(native_fmus[NONLINEAR]).read_bytes()

