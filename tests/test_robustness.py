"""Random legal and illegal FMI calls (string calls and corrupted states included), a one-hour
run, and the host checks at instantiation."""

import json
import sys
from pathlib import Path

import pytest

from helpers import CONTROLLER, NONLINEAR, PLANT, RATE, run_python

FUZZ = Path(__file__).with_name("fuzz_fmi.py")
MODELS = [PLANT, NONLINEAR, CONTROLLER,
          RATE]
#: The FMUs with a native (C) build: the nonlinear plant is pythonfmu only.
NATIVE_MODELS = [PLANT, CONTROLLER, RATE]


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("seed", [1, 2])
def test_random_fmi_calls_never_crash_and_every_refusal_says_why(fmus, model, seed):
    import subprocess
    proc = subprocess.run([sys.executable, str(FUZZ), str(fmus[model]), str(seed), "2500"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]          # no crash, no hang
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert seen["calls"] >= 2500 and seen["illegal"] > 500
    assert seen["illegal_accepted"] == []                     # every illegal call refused
    assert seen["silent_refusals"] == 0                       # ... with a log message
    assert seen["legal_refused"] == []                        # and legal calls still work
    assert seen["in_doubt"] < seen["calls"] / 2               # ... judged for most calls
    assert seen["steps_ok"] > 0                               # it did get to step
    assert seen["corrupt_refused"] > 100                      # corrupted, wrongly typed states
    assert seen["final_get_status"] == 0                      # reset, initialize, get: all OK


@pytest.mark.slow
@pytest.mark.parametrize("model", NATIVE_MODELS)
@pytest.mark.parametrize("seed", [1, 2])
def test_random_fmi_calls_on_native_fmus_refuse_with_error_never_fatal(native_fmus, model, seed):
    import subprocess
    proc = subprocess.run([sys.executable, str(FUZZ), str(native_fmus[model]), str(seed), "2500"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]          # no crash, no hang
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert seen["calls"] >= 2500 and seen["illegal"] > 500
    assert seen["illegal_accepted"] == []
    assert seen["silent_refusals"] == 0
    assert seen["legal_refused"] == []
    assert seen["fatal"] == 0                                 # fmi2Error / fmi2Discard only
    # OK, Warning (e.g. the controller's non-finite measurement: valves closed, logged),
    # Discard, Error: never Fatal or Pending.
    assert set(seen["statuses"]) <= {"0", "1", "2", "3"}, seen["statuses"]
    assert seen["statuses"].get("3", 0) > 500                 # refusals: fmi2Error ...
    assert seen["statuses"].get("2", 0) > 10                  # ... and refused steps: fmi2Discard
    assert seen["steps_ok"] > 0                               # and it did step
    assert seen["corrupt_refused"] > 100                      # corrupted serialized states
    assert seen["final_get_status"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("plant_model", [PLANT,
                                         NONLINEAR])
def test_one_hour_at_5ms_keeps_memory_flat_and_outputs_finite(fmus, plant_model):
    proc = run_python(f"""
        import math, json
        from cosim.host.fmi import ExtractedFmu, FmuInstance
        from cosim.host.interface import MEASUREMENTS, PLANT_OUTPUTS

        def rss_kib():
            for line in open("/proc/self/status"):
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])

        plant = FmuInstance(ExtractedFmu({str(fmus[plant_model])!r}), "plant")
        ctrl = FmuInstance(ExtractedFmu({str(fmus[CONTROLLER])!r}), "controller")
        # Noise, Kalman filter and an impulse every... once, at 1 s; 3600 s at 5 ms.
        plant.instantiate(parameters={{"sensor_noise": True, "seed": 3}})
        ctrl.instantiate(parameters={{"kalman": True, "dV_threshold": -1.5e5}})
        get_y, set_u = plant.getter(PLANT_OUTPUTS), plant.real_setter(["u"])
        set_meas = ctrl.real_setter(MEASUREMENTS)
        get_U = ctrl.getter(["U[1]", "U[2]", "U[3]", "U[4]"])
        at = [PLANT_OUTPUTS.index(n) for n in MEASUREMENTS]
        y, U, memory, finite = get_y(), None, {{}}, True
        for k in range(720_000):
            t = k * 0.005
            if k % 4 == 0:
                set_meas([y[i] for i in at])
                ctrl.do_step(t, 0.02)
                U = get_U()
            set_u([U[k % 4]])
            plant.do_step(t, 0.005)
            y = get_y()
            if k % 1000 == 0:
                finite = finite and all(math.isfinite(v) for v in y + U)
            if k in (120_000, 719_999):            # after 10 min and at the end of the hour
                memory[k] = rss_kib()
        print(json.dumps({{"finite": finite, "memory": memory, "t": plant.time, "z": y[0]}}))
        ctrl.free(); plant.free()
    """, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    assert r["finite"]
    assert r["t"] == pytest.approx(3600.0)
    assert abs(r["z"]) < 1e-3
    growth = r["memory"]["719999"] - r["memory"]["120000"]
    assert growth < 4096, f"resident memory grew by {growth} KiB over 50 simulated minutes"


def instantiate_in_child(path, sabotage):
    """Instantiate an FMU in a fresh interpreter after ``sabotage`` (Python code) ran."""
    proc = run_python(f"""
        import sys
        from cosim.host.fmi import ExtractedFmu, FmuInstance, FmuCallError
        inst = FmuInstance(ExtractedFmu({str(path)!r}), "x")
        {sabotage}
        try:
            inst.instantiate()
            print("INSTANTIATED")
        except FmuCallError as e:
            print("REFUSED", " ".join(e.log))
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


@pytest.mark.parametrize("model, blocked, words", [
    (PLANT, "scipy", "scipy>=1.11"),
    (NONLINEAR, "scipy", "scipy>=1.11"),
    (CONTROLLER, "control", "control>=0.10.1"),
])
def test_missing_package_is_named_at_instantiation(fmus, model, blocked, words):
    # sys.modules[name] = None makes "import name" fail, as if it were not installed.
    out = instantiate_in_child(fmus[model], f"sys.modules[{blocked!r}] = None")
    assert "REFUSED" in out and words in out and "pip install" in out


def test_wrong_python_is_named_at_instantiation(fmus):
    out = instantiate_in_child(fmus[RATE],
                               'sys.version_info = (3, 8, 10, "final", 0)')  # an old host
    assert "REFUSED" in out and "needs Python >= 3.10" in out


@pytest.mark.slow
@pytest.mark.parametrize("model, stop", [(PLANT, 5.0),
                                         (NONLINEAR, 5.0),
                                         (CONTROLLER, 5.0), (RATE, 5.0)])
def test_fmpy_cli_info_and_simulate_each_fmu_alone(fmus, tmp_path, model, stop):
    import numpy as np
    out = tmp_path / f"{model}.csv"
    proc = run_python(f"""
        import sys
        from fmpy.cli import main
        sys.argv = ["fmpy", "info", {str(fmus[model])!r}]
        main()
        sys.argv = ["fmpy", "simulate", {str(fmus[model])!r}, "--output-file", {str(out)!r}]
        main()
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Default Experiment" in proc.stdout and "Variables" in proc.stdout
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data["time"][-1] == pytest.approx(stop)
