"""The built MultirateMPCController.fmu, alone and in closed loop with the plant FMU."""

import itertools
import json

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

import controller_fmu.controller as controller_module
from controller_fmu.controller import MultirateController
from controller_fmu.parameters import settings_from_parameters
from controller_fmu.slave import MultirateMPCController
from cosim.host.fmi import ExtractedFmu, FmuInstance
from cosim.host.fmus import run_cosim
from cosim.host.inprocess import run_inprocess
from cosim.host.schedule import Schedule
from fmu_build.catalogue import CATALOGUE
from fmu_build.python_build import build_fmu
from helpers import CONTROLLER, PLANT
from warm_python import run_warm

CONTRACT = {
    "input": {"z_meas", "dz_meas", "p_a_meas", "p_b_meas"},
    "output": {"U[1]", "U[2]", "U[3]", "U[4]"},
    "parameter": {"method", "T_y", "T_u", "L", "q[1]", "q[8]", "R", "G_plus", "G_minus",
                  "dV_threshold", "kalman", "k_m", "c_m", "Ae_m", "k_pz", "g_a", "g_b", "b_u",
                  "step4_range", "kalman_gain", "kalman_init"},
}


def test_passes_fmpy_validation(controller_fmu_path):
    assert validate_fmu(str(controller_fmu_path)) == []


def test_model_description_is_complete(controller_fmu_path):
    md = read_model_description(str(controller_fmu_path))
    by_causality = {}
    for v in md.modelVariables:
        by_causality.setdefault(v.causality, set()).add(v.name)
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit, v.name
    for causality, names in CONTRACT.items():
        assert names <= by_causality[causality], causality
    assert {"J", "V", "dV", "branch", "z_hat", "p_b_hat"} <= by_causality["output"]
    assert all(u.dependencies == [] for u in md.outputs)       # no direct feedthrough
    assert len(md.initialUnknowns) == len(by_causality["output"])
    assert md.coSimulation.needsExecutionTool is True          # runs in the host's Python
    assert float(md.defaultExperiment.stepSize) == 0.02


@pytest.mark.parametrize("controller_params", [
    {"method": 2},
    {"method": 3, "kalman": True},
    {"method": 1, "T_y": 0.02, "T_u": 0.02, "kalman": True},
], ids=["gradient", "exact+kalman", "conventional+kalman"])
def test_closed_loop_through_fmpy_equals_the_python_cores(fmus, controller_params):
    schedule = Schedule(stop_time=2.0)
    plant_params = {"sensor_noise": True, "seed": 7, "impulse_time": 0.5}
    plant, ctrl = ExtractedFmu(fmus[PLANT]), ExtractedFmu(fmus[CONTROLLER])
    try:
        fmi = run_cosim(schedule, plant, ctrl, plant_params, controller_params)
    finally:
        plant.cleanup()
        ctrl.cleanup()
    ref = run_inprocess(schedule, plant_params, controller_params)
    assert fmi.keys() == ref.keys()
    for name in ref:
        a, b = fmi[name][:-1], ref[name][:-1]
        scale = max(np.abs(b).max(), 1e-300)
        assert np.all(np.abs(a - b) <= 1e-12 * scale), name
    assert np.count_nonzero(ref["u"][:-1]) > 10              # the controller did act


def drive_controller(path, steps, params=None, step_size=0.02):
    fmu = ExtractedFmu(path)
    inst = FmuInstance(fmu, "ctrl")
    try:
        inst.instantiate(parameters=params)
        out = []
        for k, meas in enumerate(steps):
            inst.set(dict(zip(("z_meas", "dz_meas", "p_a_meas", "p_b_meas"), meas)))
            inst.do_step(k * step_size, step_size)
            out.append(inst.get(["U[1]", "U[2]", "U[3]", "U[4]", "measurement_ok", "z_hat"]))
        return out, list(inst.log)
    finally:
        inst.free()
        fmu.cleanup()


def test_nan_measurement_closes_valves_with_a_warning(controller_fmu_path):
    meas = [(3e-4, 0.0, 0.0, 0.0)] * 3 + [(float("nan"), 0.0, 0.0, 0.0)] + [(3e-4, 0.0, 0.0, 0.0)]
    out, log = drive_controller(controller_fmu_path, meas, {"kalman": True})
    assert any(out[0][:4])                        # a displaced table makes it act
    assert out[3][:4] == [0.0] * 4 and not out[3][4]
    assert np.isfinite(out[3][5]) and out[4][4]
    assert any("[Warning]" in line and "z_meas = nan" in line for line in log)


def test_design_and_its_residuals_are_logged(controller_fmu_path):
    import re
    fmu = ExtractedFmu(controller_fmu_path)
    inst = FmuInstance(fmu, "ctrl")
    try:
        inst.instantiate()
        line = next(m for m in inst.log if "design:" in m)
    finally:
        inst.free()
        fmu.cleanup()
    radius = float(re.search(r"spectral radius ([0-9.]+)", line).group(1))
    riccati = float(re.search(r"Riccati ([0-9.e+-]+)", line).group(1))
    lyapunov = float(re.search(r"Lyapunov ([0-9.e+-]+)", line).group(1))
    assert 0 < radius < 1 and riccati < 1e-8 and lyapunov < 1e-8
    assert "-1.53" in line                        # F2's first entry


def test_outputs_are_always_valve_levels(controller_fmu_path):
    rng = np.random.default_rng(8)
    meas = [tuple(rng.normal(0, [5e-4, 2e-2, 300, 100])) for _ in range(40)]
    out, _ = drive_controller(controller_fmu_path, meas, {"method": 2})
    values = {v for row in out for v in row[:4]}
    assert values <= {2.70e-4, 0.0, -2.57e-4} and len(values) > 1


@pytest.mark.slow
def test_wrong_step_size_is_refused(controller_fmu_path):
    proc = run_warm(f"""
        from cosim.host.fmi import ExtractedFmu, FmuInstance, FmuCallError
        inst = FmuInstance(ExtractedFmu({str(controller_fmu_path)!r}), "c")
        inst.instantiate()
        try:
            inst.do_step(0.0, 0.005)
        except FmuCallError as e:
            print(e.status, e.log[-1])
        inst.do_step(0.0, 0.02)          # the right size still works
        print("ok", inst.time)
        inst.free()
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith("2 ") and "must equal T_y = 0.02" in proc.stdout
    assert "ok 0.02" in proc.stdout


BAD_PARAMETERS = [({"T_y": 0.0225}, "T_y = 0.0225 s must be a positive integer multiple"),
                  ({"T_y": 0.04}, "exceeds the n = 4"),
                  ({"L": 0.0213}, "L"), ({"q[2]": -1.0}, "q[2] = -1.0"), ({"R": 0.0}, "R = 0.0"),
                  ({"G_minus": 0.0}, "G_minus = 0.0"), ({"G_plus": -1e-4}, "G_plus = -0.0001"),
                  ({"b_u": 0.0}, "not stabilizable"), ({"method": 1}, "T_u"),
                  ({"method": 7}, "method = 7"), ({"extra_delay": 0.003}, "extra_delay"),
                  # designs that cannot be solved (tests/test_design_accuracy.py: the words)
                  ({f"q[{j}]": 0.0 for j in range(1, 21)},
                   "Q does not weight the mode at 1+0j (|z| = 1); one of q[1], q[3], q[4]"),
                  ({"kalman": True, **{f"R_v[{j}]": 0.0 for j in range(1, 5)}},
                   "R_v does not excite the mode at 1+0j (|z| = 1); one of R_v[1], R_v[3]")]


@pytest.mark.slow
def test_invalid_parameters_are_refused_by_name(controller_fmu_path):
    proc = run_warm(f"""
        import json
        from cosim.host.fmi import ExtractedFmu, FmuInstance, FmuCallError
        fmu = ExtractedFmu({str(controller_fmu_path)!r})
        out = []
        for params, _ in {BAD_PARAMETERS!r}:
            inst = FmuInstance(fmu, "c")
            try:
                inst.instantiate(parameters=params)
                out.append([0, ""])
            except FmuCallError as e:
                out.append([e.status, " ".join(e.log)])
            inst.free()
        good = FmuInstance(fmu, "good")          # the process is fine afterwards
        good.instantiate()
        good.do_step(0.0, 0.02)
        good.free()
        print(json.dumps(out))
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    for (params, words), (status, log) in zip(BAD_PARAMETERS, results):
        assert status >= 3, f"{params} accepted"
        assert words in log, f"{params}: {log}"


def test_design_is_computed_once_at_initialization(monkeypatch):
    calls = []
    real = controller_module.design
    monkeypatch.setattr(controller_module, "design", lambda *a, **k: calls.append(1) or real(*a, **k))
    slave = MultirateMPCController(instance_name="c")
    index = slave.variable_index()
    # Every parameter can be set before initialization.
    params = [v for v in slave.VARIABLES if v.causality == "parameter"]
    for v in params:
        setter = {"Real": slave.set_real, "Integer": slave.set_integer,
                  "Boolean": slave.set_boolean}[v.type]
        setter([index[v.name]], [v.start])
    slave.setup_experiment(0.0, None, None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    for k in range(10):
        slave.set_real([index["z_meas"]], [1e-4 * k])
        assert slave.do_step(k * 0.02, 0.02)
    assert len(calls) == 1


@pytest.fixture(scope="module")
def six_output_fmu(tmp_path_factory):
    return build_fmu(CATALOGUE[CONTROLLER], tmp_path_factory.mktemp("six"),
                     options={"N_BUILT": 6})


def brute_force_decisions(params, ys):
    """The exact MPC by brute force: every sequence in {G-, 0, G+}^n stepped through the
    augmented model one T_u step at a time, the one with the smallest V[i+1] applied if
    Delta V < 0 (Eq. 15, threshold 0). The command history (the delay states) is kept here.

    Returns one list of n commands per measurement.
    """
    c = MultirateController(settings_from_parameters(params))   # the design model only
    D, n = c.design, c.n
    levels = (0.0, -2.57e-4, 2.70e-4)
    C = np.array(list(itertools.product(levels, repeat=n)))
    history, decisions = [0.0] * D.d, []
    for y in ys:
        x = np.concatenate([y, history[-D.d:]])
        xs = np.tile(x, (len(C), 1))
        for j in range(n):
            xs = xs @ D.At.T + np.outer(C[:, j], D.Bt[:, 0])
        V_next = np.einsum("ij,jk,ik->i", xs, D.P, xs)
        best = int(np.argmin(V_next))
        U = list(C[best]) if V_next[best] - x @ D.P @ x < 0 else [0.0] * n
        decisions.append(U)
        history += U
    return decisions


def drive_outputs(path, params, ys, n_outputs):
    fmu = ExtractedFmu(path)
    inst = FmuInstance(fmu, "ctrl")
    try:
        inst.instantiate(parameters=params)
        out = []
        for k, y in enumerate(ys):
            inst.set(dict(zip(("z_meas", "dz_meas", "p_a_meas", "p_b_meas"), y)))
            inst.do_step(k * params["T_y"], params["T_y"])
            out.append(inst.get([f"U[{j}]" for j in range(1, n_outputs + 1)]))
        return out
    finally:
        inst.free()
        fmu.cleanup()


def check_against_brute_force(path, params, n_outputs):
    rng = np.random.default_rng(int(params["T_y"] * 1e4))
    ys = rng.normal(0, [3e-4, 2e-2, 300, 100], (12, 4))
    expected = brute_force_decisions(params, ys)
    out = drive_outputs(path, params, ys, n_outputs)
    n = len(expected[0])
    for k, (U_fmu, U) in enumerate(zip(out, expected)):
        # each command repeated over the n_outputs / n parts of the period it covers
        assert U_fmu == [U[j * n // n_outputs] for j in range(n_outputs)], k
    assert sum(any(U) for U in expected) >= 6                 # it did act, and varied
    assert len({tuple(U) for U in expected}) >= 4


def test_controller_built_with_six_outputs(six_output_fmu, tmp_path):
    md = read_model_description(str(six_output_fmu))
    names = {v.name for v in md.modelVariables}
    assert {"U[5]", "U[6]"} <= names and "U[7]" not in names
    with pytest.raises(ValueError, match="no build option"):
        build_fmu(CATALOGUE[CONTROLLER], tmp_path, options={"N": 6})


@pytest.mark.parametrize("T_y", [0.030, 0.015, 0.010], ids=["n=6", "n=3", "n=2"])
def test_six_output_fmu_by_value(six_output_fmu, T_y):
    # n = 6 reads U[5], U[6] as commands of their own; n = 3, 2 repeat each command.
    check_against_brute_force(six_output_fmu, {"T_y": T_y, "method": 3}, 6)


def test_n_2_on_the_four_output_fmu_by_value(controller_fmu_path):
    check_against_brute_force(controller_fmu_path, {"T_y": 0.010, "method": 3}, 4)
