"""The built PneumaticIsolationTable.fmu, driven through fmpy."""

import json
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from helpers import STATE, run_fmu
from warm_python import run_warm
from plant_fmu import NoisySensors, PlantSimulator
from plant_fmu.noise import NoiseGenerator
from table_model.model import BALL_DROP_IMPULSE, VALVE_FLOW_PLUS

MEAS = tuple(f"{n}_meas" for n in STATE)
CONTRACT_PARAMETERS = ("L", "k_m", "c_m", "Ae_m", "k_pz", "g_a", "g_b", "b_u", "m", "sensor_noise",
                       "seed", "sigma_z", "sigma_dz", "sigma_p_a", "sigma_p_b", "impulse_time",
                       "impulse")


def test_passes_fmpy_validation(plant_fmu_path):
    assert validate_fmu(str(plant_fmu_path)) == []


def test_model_description_is_complete(plant_fmu_path):
    md = read_model_description(str(plant_fmu_path))
    by_name = {v.name: v for v in md.modelVariables}
    assert {n for n, v in by_name.items() if v.causality == "input"} == {"u", "f_d"}
    assert {n for n, v in by_name.items() if v.causality == "output"} == set(STATE + MEAS + ("u_act",))
    assert set(CONTRACT_PARAMETERS) <= {n for n, v in by_name.items() if v.causality == "parameter"}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit, v.name
    assert by_name["u"].unit == "kg/s" and by_name["z"].unit == "m" and by_name["p_a"].unit == "Pa"
    # No direct feedthrough, and every output is an initial unknown.
    assert all(u.dependencies == [] for u in md.outputs)
    assert {u.variable.name for u in md.initialUnknowns} == set(STATE + MEAS + ("u_act",))
    # A pythonfmu FMU runs in the host's Python (numpy, scipy): not self-contained.
    assert md.coSimulation.needsExecutionTool is True
    assert md.coSimulation.canHandleVariableCommunicationStepSize is True
    ex = md.defaultExperiment
    assert (float(ex.startTime), float(ex.stopTime), float(ex.stepSize)) == (0.0, 5.0, 0.005)
    with zipfile.ZipFile(plant_fmu_path) as z:
        units = z.read("modelDescription.xml").decode()
    assert '<Unit name="Pa">' in units and 'kg="1" m="-1" s="-2"' in units


def scenario_inputs(t):
    k = int(np.floor(t / 0.005 + 1e-9))
    u = (VALVE_FLOW_PLUS, 0.0, -2.57e-4, 0.0)[k % 4] if 20 <= k < 80 else 0.0
    return {"u": u, "f_d": 0.5 if 0.3 <= t < 0.35 else 0.0}


def test_fmu_matches_the_python_core(plant_fmu_path):
    rng = np.random.default_rng(0)
    steps = rng.choice([0.001, 0.0025, 0.005], size=300)     # varying step sizes
    params = {"sensor_noise": True, "seed": 11, "impulse_time": 0.2013, "L": 0.0173}
    times, fmu_out = run_fmu(plant_fmu_path, steps, scenario_inputs, params,
                             outputs=STATE + MEAS + ("u_act",))
    sim = PlantSimulator(impulse_time=0.2013, L=0.0173)
    sensors = NoisySensors(rng=NoiseGenerator(11))    # the FMU's generator, seeded by seed
    rows = [np.concatenate([sim.x, sensors.measure(sim.x), [sim.u_act]])]
    for t, t_next in zip(times[:-1], times[1:]):
        inp = scenario_inputs(t)
        x = sim.advance(t_next, inp["u"], inp["f_d"])
        rows.append(np.concatenate([x, sensors.measure(x), [sim.u_act]]))
    core = np.array(rows)
    scale = np.maximum(np.abs(core).max(axis=0), 1e-300)
    assert np.all(abs(fmu_out - core) <= 1e-12 * scale)
    assert abs(core[:, 0]).max() > 1e-5            # the scenario does move the table


def test_same_seed_same_outputs_noise_off_gives_the_truth(plant_fmu_path):
    steps = np.full(100, 0.005)
    outputs = STATE + MEAS
    noisy = {"sensor_noise": True, "seed": 3}
    _, a = run_fmu(plant_fmu_path, steps, scenario_inputs, noisy, outputs=outputs)
    _, b = run_fmu(plant_fmu_path, steps, scenario_inputs, noisy, outputs=outputs)
    _, c = run_fmu(plant_fmu_path, steps, scenario_inputs, {**noisy, "seed": 4}, outputs=outputs)
    _, quiet = run_fmu(plant_fmu_path, steps, scenario_inputs, {"seed": 3}, outputs=outputs)
    assert np.array_equal(a, b)
    assert not np.array_equal(a[:, 4:], c[:, 4:])
    assert np.array_equal(a[:, :4], c[:, :4])       # noise never touches the true state
    assert np.array_equal(quiet[:, 4:], quiet[:, :4])


def test_u_act_shows_the_flow_exactly_L_later(plant_fmu_path):
    steps = np.full(40, 0.005)
    u = lambda t: {"u": VALVE_FLOW_PLUS if abs(t - 0.05) < 1e-9 else 0.0}
    times, out = run_fmu(plant_fmu_path, steps, u, outputs=("u_act", "p_a"))
    arrived = times[np.nonzero(out[:, 0])[0]]
    assert np.allclose(arrived, [0.07], atol=1e-12)   # held 0.05..0.055, seen at 0.07 only
    assert np.all(out[times <= 0.07 + 1e-12, 1] == 0.0) and out[times > 0.0701, 1].max() > 0


ABUSE = """
import json, math, sys
from cosim.host.fmi import ExtractedFmu, FmuInstance, FmuCallError
fmu = ExtractedFmu(sys.argv[1])
results = {}
def attempt(key, fn):
    try:
        fn()
        results[key] = ["ok", ""]
    except FmuCallError as e:
        results[key] = [e.status, " ".join(e.log[-2:])]
bad = FmuInstance(fmu, "bad-parameter")
attempt("L negative", lambda: bad.instantiate(parameters={"L": -0.01}))
attempt("m zero", lambda: FmuInstance(fmu, "m").instantiate(parameters={"m": 0.0}))
inst = FmuInstance(fmu, "dut")
inst.instantiate(stop_time=1.0)
attempt("u nan", lambda: inst.set({"u": float("nan")}))
attempt("f_d inf", lambda: inst.set({"f_d": float("inf")}))
attempt("set output", lambda: inst.set({"z": 1.0}))
attempt("fixed after init", lambda: inst.set({"L": 0.01}))
attempt("zero step", lambda: inst.do_step(0.0, 0.0))
attempt("negative step", lambda: inst.do_step(0.0, -0.005))
attempt("wrong time", lambda: inst.do_step(0.5, 0.005))
attempt("past stop", lambda: inst.do_step(0.0, 2.0))
attempt("unknown vr", lambda: inst.get_real([999]))
# The instance is still usable and unchanged after all of that.
inst.set({"u": 2.7e-4})
for k in range(10):
    inst.do_step(k * 0.005, 0.005)
results["after"] = inst.get(["z", "p_a", "u_act"])
results["time"] = inst.time
inst.free()
bad.free()
print(json.dumps(results))
"""


def test_bad_input_is_refused_by_name_and_the_host_survives(plant_fmu_path):
    proc = run_warm(ABUSE.replace("sys.argv[1]", repr(str(plant_fmu_path))))
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    for key, word in [("L negative", "L = -0.01"), ("m zero", "m = 0.0"), ("u nan", "u = nan"),
                      ("f_d inf", "f_d = inf"), ("set output", "z is an output"),
                      ("fixed after init", "L is a fixed parameter"),
                      ("zero step", "communicationStepSize = 0.0"),
                      ("negative step", "communicationStepSize = -0.005"),
                      ("wrong time", "currentCommunicationPoint = 0.5"),
                      ("past stop", "stopTime = 1.0"), ("unknown vr", "valueReference 999")]:
        status, log = r[key]
        assert status in (2, 4), f"{key}: accepted"          # Discard (steps) or Fatal (others)
        assert word in log, f"{key}: log does not say {word!r}: {log}"
    assert r["zero step"][0] == 2 and r["wrong time"][0] == 2
    assert r["time"] == pytest.approx(0.05)
    assert r["after"][1] > 0 and r["after"][2] == pytest.approx(2.7e-4)


def test_fmu_runs_its_own_code_not_the_hosts(plant_fmu_path):
    # The host has a broken package of the same name imported: the FMU must not use it.
    proc = run_warm(f"""
        import sys, types
        poison = types.ModuleType("plant_fmu"); poison.__path__ = []
        sys.modules["plant_fmu"] = poison
        from fmpy import simulate_fmu
        r = simulate_fmu({str(plant_fmu_path)!r}, stop_time=1.2, output=["dz"])
        assert sys.modules["plant_fmu"] is poison
        print(min(r["dz"]))
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert float(proc.stdout.split()[-1]) < -0.05          # the impulse at 1 s happened


def test_fmpy_simulate_cli_runs_the_default_experiment(plant_fmu_path, tmp_path):
    out = tmp_path / "out.csv"
    proc = run_warm(f"""
        import sys
        from fmpy.cli import main
        sys.argv = ["fmpy", "simulate", {str(plant_fmu_path)!r}, "--output-file", {str(out)!r}]
        main()
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data["time"][-1] == pytest.approx(5.0)
    assert np.diff(data["time"]) == pytest.approx(0.005)
    assert data["dz"][data["time"] >= 1.0][0] == pytest.approx(-BALL_DROP_IMPULSE / 7.07, rel=1e-12)


def test_many_instances_and_two_copies_in_one_process(plant_fmu_path):
    # pythonfmu re-runs the entry script per instantiation; 40 instances must all work, and
    # a modified copy of the FMU (impulse doubled in its own resources) must run its own code.
    proc = run_warm(f"""
        from pathlib import Path
        from cosim.host.fmi import ExtractedFmu, FmuInstance
        a = ExtractedFmu({str(plant_fmu_path)!r})
        b = ExtractedFmu({str(plant_fmu_path)!r})
        sim = Path(b.unzipdir, "resources", "plant_fmu", "simulator.py")
        text = sim.read_text()
        assert text.count("x[1] -= self.impulse") == 1
        sim.write_text(text.replace("x[1] -= self.impulse", "x[1] -= 2 * self.impulse"))
        dz = []
        for k in range(40):
            inst = FmuInstance(a if k % 2 == 0 else b, f"i{{k}}")
            inst.instantiate(parameters={{"impulse_time": 0.0}})
            dz.append(inst.get(["dz"])[0])
            inst.free()
        # Unloading one copy does not disturb the next one loaded.
        a.cleanup()
        again = FmuInstance(ExtractedFmu({str(plant_fmu_path)!r}), "again")
        again.instantiate(parameters={{"impulse_time": 0.0}})
        assert again.get(["dz"])[0] == dz[0]
        print(dz[0], dz[1], len(set(dz[0::2])), len(set(dz[1::2])))
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    a, b, distinct_a, distinct_b = proc.stdout.split()
    assert float(a) == pytest.approx(-BALL_DROP_IMPULSE / 7.07, rel=1e-12)
    assert float(b) == pytest.approx(2 * float(a), rel=1e-12)
    assert (distinct_a, distinct_b) == ("1", "1")


def test_the_plant_models_are_listed_once_and_agree():
    # The catalogue reads the plant models from its plant FMUs; plant_fmu.parameters gives
    # each its defaults and builder: the same models, in the same order, each building
    # from its own defaults.
    from fmu_build.catalogue import PLANT_MODELS, plant_fmu
    from plant_fmu.parameters import PLANT_BUILDERS, PLANT_DEFAULTS
    assert PLANT_MODELS == tuple(PLANT_DEFAULTS) == tuple(PLANT_BUILDERS) == ("linear",
                                                                              "nonlinear")
    for model in PLANT_MODELS:
        assert plant_fmu(model).plant_model == model
        simulator, sensors = PLANT_BUILDERS[model](PLANT_DEFAULTS[model])
        assert simulator.L <= PLANT_DEFAULTS[model]["L"] and sensors.enabled is False
