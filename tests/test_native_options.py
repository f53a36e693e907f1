"""The native controller built with a build option (N_BUILT = 6 outputs) against the
pythonfmu build with the same option, by value: T_y = 6 T_u = 30 ms reads U[5] and U[6]
as commands of their own; n = 3 repeats each command over two outputs."""

import numpy as np
import pytest
from fmpy import read_model_description
from test_controller_fmu import check_against_brute_force
from test_native_controller import measurement

from cosim.host.fmi import ExtractedFmu, FmuInstance
from cosim.host.fmus import run_cosim
from cosim.host.schedule import Schedule
from fmu_build.catalogue import CATALOGUE
from fmu_build.native_build import build_native_fmu
from fmu_build.python_build import build_fmu
from helpers import CONTROLLER, PLANT

SIX = [f"U[{j}]" for j in range(1, 7)]
OUTPUTS = tuple(SIX) + ("u", "J", "V", "dV", "branch", "iterations", "measurement_ok",
                        "z_hat", "dz_hat", "p_a_hat", "p_b_hat")


@pytest.fixture(scope="module")
def six(tmp_path_factory):
    """``(pythonfmu, native)`` controller FMUs built with N_BUILT = 6."""
    folder = tmp_path_factory.mktemp("six_outputs")
    py = build_fmu(CATALOGUE[CONTROLLER], folder / "python", options={"N_BUILT": 6})
    nat = build_native_fmu(CATALOGUE[CONTROLLER], folder / "native",
                           options={"N_BUILT": 6})
    return py, nat


def test_the_six_output_builds_have_the_same_interface(six):
    py, nat = (read_model_description(str(p)) for p in six)
    key = [(v.name, v.valueReference, v.causality, v.variability, v.type, v.unit, v.start)
           for v in py.modelVariables]
    assert [(v.name, v.valueReference, v.causality, v.variability, v.type, v.unit, v.start)
            for v in nat.modelVariables] == key
    names = {v.name for v in nat.modelVariables}
    assert set(SIX) <= names and "U[7]" not in names


def drive(path, params, steps):
    """Every output after each of ``steps`` steps of T_y with synthetic measurements."""
    h = params["T_y"]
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


CASES = [
    {"T_y": 0.03, "method": 2},
    {"T_y": 0.03, "method": 3},
    {"T_y": 0.03, "method": 2, "kalman": True, "kalman_init": 2},
    {"T_y": 0.03, "method": 3, "kalman": True, "kalman_gain": 2, "extra_delay": 0.005},
    {"T_y": 0.015, "method": 2, "kalman": True},
    {"T_y": 0.015, "method": 3},
]


@pytest.mark.parametrize("params", CASES, ids=[",".join(f"{k}={v}" for k, v in c.items())
                                               for c in CASES])
def test_native_six_output_build_equals_the_pythonfmu_build(six, params):
    ref = drive(six[0], params, 120)
    nat = drive(six[1], params, 120)
    scale = np.maximum(np.abs(ref).max(axis=0), 1e-300)
    assert np.all(np.abs(nat - ref) <= 1e-9 * scale)
    U = slice(0, 6)
    assert np.array_equal(nat[:, U], ref[:, U])                # valve levels, exactly
    if params["T_y"] == 0.03:
        # n = 6: U[5] and U[6] are commands of their own, and they act
        assert np.any(ref[:, 4] != ref[:, 3]) and np.any(ref[:, 5] != 0.0)
    else:
        # n = 3 on six outputs: each command covers two outputs
        assert np.array_equal(ref[:, 0:6:2], ref[:, 1:6:2])
    assert np.count_nonzero(ref[:, U]) > 20


@pytest.mark.parametrize("T_y", [0.030, 0.015], ids=["n=6", "n=3"])
def test_native_six_output_build_equals_the_brute_force_mpc(six, T_y):
    # every sequence of {G-, 0, G+}^n through the augmented model (an independent search)
    check_against_brute_force(six[1], {"T_y": T_y, "method": 3}, 6)


def test_native_six_output_closed_loop_at_30_ms_equals_the_pythonfmu_build(fmus, six):
    schedule = Schedule(T_y=0.03, stop_time=1.5)
    plant = {"impulse_time": 0.5, "sensor_noise": True, "seed": 8}
    ctrl = {"T_y": 0.03, "method": 2, "kalman": True}
    runs = []
    for path in six:
        p, c = ExtractedFmu(fmus[PLANT]), ExtractedFmu(path)
        try:
            runs.append(run_cosim(schedule, p, c, plant, ctrl))
        finally:
            p.cleanup()
            c.cleanup()
    ref, nat = runs
    assert nat.keys() == ref.keys() and {"U[5]", "U[6]"} <= set(ref)
    for name in ref:                      # the last point has no controller output yet
        a, b = nat[name][:-1], ref[name][:-1]
        scale = max(np.abs(b).max(), 1e-300)
        assert np.all(np.abs(a - b) <= 1e-9 * scale), name
    assert np.array_equal(nat["u"][:-1], ref["u"][:-1]) and np.count_nonzero(ref["u"][:-1]) > 10
    assert np.count_nonzero(ref["U[6]"][:-1]) > 0
