"""The closed loop as one FMU (PneumaticIsolationTableMPC, native): the master's loop to the bit.

The reference of every trajectory is the fmpy master (``cosim.host.fmus.run_cosim``)
on the native plant and controller FMUs of the same session, with the same
parameters; the closed-loop FMU is run by fmpy's own ``simulate_fmu`` and ``fmpy``
command (they choose its calls), by a raw fmpy driver, and by the C host. The
master's run is one controller period longer: its last recorded row is before the
final decision (u = NaN there), while the FMU's outputs at every communication
point include the decision taken at that instant.
"""

import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from xml.etree.ElementTree import fromstring

from closed_loop_fmu.variables import VARIABLES, name_in_loop
from cosim.host.fmus import FmuPair, run_cosim
from cosim.host.schedule import Schedule
from cosim.paper.scenarios import SCENARIOS
from fmu_build.catalogue import CATALOGUE
from helpers import CLOSED_LOOP, CONTROLLER, PLANT, rebuild_with_fmpy
from test_native_fmi import DISCARD, ERROR, OK, Native, c_host, messages  # noqa: F401

REPO = Path(__file__).resolve().parents[1]
STOP = 5.0


@pytest.fixture(scope="module")
def loop_fmu(native_fmus):
    return native_fmus[CLOSED_LOOP]


@pytest.fixture(scope="module")
def parts(native_fmus):
    with FmuPair(native_fmus[PLANT], native_fmus[CONTROLLER]) as pair:
        yield pair.plant, pair.controller


def loop_names(plant_params, controller_params):
    """The closed loop's start values of a (plant, controller) parameter pair."""
    out = {name_in_loop("plant", k): v for k, v in plant_params.items()}
    out.update({name_in_loop("controller", k): v for k, v in controller_params.items()})
    return out


def master(parts, plant_params, controller_params, stop=STOP):
    plant, controller = parts
    return run_cosim(Schedule(0.005, controller_params.get("T_y", 0.02), stop + 0.02), plant,
                     controller, plant_params, controller_params)


def assert_equal_to_master(result, reference, least=24):
    """Every output the master records, at every point: within 1e-12 of its scale.

    ``least``: how many columns at least (time, u, the plant's 9, U[1..4], diagnostics).
    """
    names = [n for n in result.dtype.names if n in reference]
    assert len(names) >= least
    n = len(result)
    for name in names:
        got, ref = np.asarray(result[name], float), np.asarray(reference[name][:n], float)
        scale = max(1.0, float(np.max(np.abs(ref))))
        assert np.max(np.abs(got - ref)) <= 1e-12 * scale, name


def _case(scenario, key):
    return next(c for c in SCENARIOS[scenario].cases if c.key == key)


#: (plant parameters, controller parameters) of the scenarios, and points off the defaults.
CASES = {
    "proposed": (_case("impulse", "proposed").plant, _case("impulse", "proposed").controller),
    "conventional": (_case("impulse", "conventional").plant,
                     _case("impulse", "conventional").controller),
    "exact": (_case("impulse", "exact").plant, _case("impulse", "exact").controller),
    "experiment_proposed": ({**_case("experiment", "proposed").plant, "seed": 11},
                            _case("experiment", "proposed").controller),
    "experiment_conventional": ({**_case("experiment", "conventional").plant, "seed": 11},
                                _case("experiment", "conventional").controller),
    "impulse_and_threshold": ({"impulse": 0.5, "impulse_time": 1.2},
                              {**_case("impulse", "proposed").controller, "dV_threshold": -1e5}),
    "settling_mismatch_force": ({"sensor_noise": True, "seed": 5, "L": 0.025, "f_d": 0.3},
                                {**_case("experiment", "proposed").controller, "settle": True}),
    # a valve 30 % stronger than the design's: the settling mode's hold (seed 2's drawn impulse)
    "settling_stronger_valve": ({**_case("experiment", "conventional").plant, "seed": 2,
                                 "b_u": 2.71795e9 * 1.3, "impulse": 0.8953953462853836,
                                 "impulse_time": 1.005677478122548},
                                {**_case("experiment", "conventional").controller,
                                 "settle": True}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_fmpy_simulate_equals_the_master_on_every_output(loop_fmu, parts, case):
    plant_params, controller_params = CASES[case]
    ref = master(parts, plant_params, controller_params)
    result = fmpy.simulate_fmu(str(loop_fmu), stop_time=STOP, output_interval=0.005,
                               start_values=loop_names(plant_params, controller_params))
    assert len(result) == 1001 and result["time"][-1] == pytest.approx(STOP)
    assert_equal_to_master(result, ref)
    assert np.all(np.isfinite(result["z_rest"])) and np.all(np.isfinite(result["u"]))


def test_parameters_change_the_run_as_in_the_master(loop_fmu):
    # Each case above equals its master run; here, the runs differ where they must.
    runs = {case: fmpy.simulate_fmu(str(loop_fmu), stop_time=2.0, output_interval=0.005,
                                    start_values=loop_names(*CASES[case]))
            for case in ("proposed", "conventional", "impulse_and_threshold")}
    z = {case: r["z"] for case, r in runs.items()}
    assert not np.array_equal(z["proposed"], z["conventional"])
    assert not np.array_equal(z["proposed"], z["impulse_and_threshold"])
    # the impulse acts at its time: before 1.2 s the table rests at 0
    t = runs["impulse_and_threshold"]["time"]
    assert np.all(z["impulse_and_threshold"][t < 1.2 - 1e-9] == 0.0)
    assert np.min(z["impulse_and_threshold"][t > 1.2]) < -1e-4
    # the conventional law is single rate: its command holds over 20 ms
    u = runs["conventional"]["u"][:-1].reshape(-1, 4)
    assert np.all(u == u[:, :1]) and np.any(u != 0.0)


def test_the_fmpy_command_line_runs_it(loop_fmu, parts, tmp_path):
    plant_params, controller_params = CASES["experiment_conventional"]
    values = loop_names(plant_params, controller_params)
    args = [str(x).lower() if isinstance(x, bool) else str(x)
            for name, value in values.items() for x in (name, value)]
    out = tmp_path / "run.csv"
    fmpy_cli = Path(sys.executable).with_name("fmpy")
    proc = subprocess.run([str(fmpy_cli), "simulate", str(loop_fmu), "--stop-time", str(STOP),
                           "--output-interval", "0.005", "--output-file", str(out),
                           "--start-values", *args], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    # fmpy writes a Boolean as True/False
    text = out.read_text().replace("True", "1").replace("False", "0")
    data = np.genfromtxt(text.splitlines(), delimiter=",", names=True, deletechars="")
    assert_equal_to_master(data, master(parts, plant_params, controller_params))


@pytest.mark.parametrize("interval", [0.005, 0.02])
def test_the_loop_delay_is_the_plants_l_whatever_the_step(loop_fmu, interval):
    # docs/importing.md, "Measure the delay in your tool": the table starts displaced, the
    # first decision (at t = 0, in the initial outputs) commands a flow, and the plant
    # feels it L later.
    r = fmpy.simulate_fmu(str(loop_fmu), stop_time=0.1, output_interval=interval,
                          start_values={"z0": 0.001, "impulse": 0.0, "plant.L": 0.02})
    assert r["u"][0] != 0.0 and r["U[1]"][0] == r["u"][0]
    first = r["time"][np.flatnonzero(r["u_act"])[0]]
    assert first == pytest.approx(0.02, abs=1e-12)


def test_any_whole_multiple_of_t_plant_is_a_step_and_gives_the_same_run(loop_fmu, tmp_path):
    # 5, 20 and 15 ms steps (and one a few ulps off 5 ms, as hosts that add steps send)
    # through the same points as 5 ms steps: the same outputs there.
    names = ("u", "z", "z_meas", "U[1]", "V", "z_hat")
    start = {"sensor_noise": True, "seed": 4}

    def run(steps):
        inst = Native(loop_fmu, tmp_path, name=f"s{len(steps)}", logging_on=False)
        try:
            inst.start(start, stop=1.5)
            t, rows = 0.0, {0.0: inst.get(*names)}
            for h in steps:
                assert inst.status("fmi2DoStep", t, h, 1) == OK
                t += h
                rows[round(t, 9)] = inst.get(*names)
            return rows
        finally:
            inst.free()

    fine = run([0.005] * 300)
    mixed = run([0.005 * (1 + 4e-16), 0.015, 0.02] * 25 + [0.02] * 25)
    assert max(mixed) == pytest.approx(1.5)
    for t, row in mixed.items():
        assert row == fine[t], t


def test_a_step_that_is_no_multiple_of_t_plant_is_refused_by_name_and_changes_nothing(loop_fmu,
                                                                                      tmp_path):
    inst = Native(loop_fmu, tmp_path, name="odd")
    try:
        inst.start({"T_plant": 0.0025})
        before = inst.get("z", "u", "U[1]")
        k = len(inst.log)
        assert inst.status("fmi2DoStep", 0.0, 0.006, 1) == DISCARD
        text = messages(inst)
        assert "communicationStepSize = 0.006 s must be a whole multiple of T_plant = 0.0025 s" \
            in text, inst.log[k:]
        assert inst.get("z", "u", "U[1]") == before
        assert inst.status("fmi2DoStep", 0.0, 0.005, 1) == OK
        assert inst.status("fmi2DoStep", 0.005, 1e4, 1) == DISCARD
        assert "more than 1000000 steps of T_plant" in messages(inst)
    finally:
        inst.free()


def test_a_step_the_plant_refuses_half_way_leaves_the_fmu_as_it_was(loop_fmu, tmp_path):
    # A continuous actuator at T_u = 0.1 ms changes u on every plant step; within the
    # plant's L = 10 s its delay line (8192 changes) is full after about 0.82 s of
    # control, from the impulse at 1 s: in the 20 ms step from 1.8 s, at its 192nd tick.
    start = {"plant.L": 10.0, "controller.L": 0.0004, "T_plant": 1e-4, "T_y": 0.0004,
             "T_u": 0.0001, "continuous_actuator": True}
    names = ("z", "u", "u_act", "U[1]", "z_hat")

    def fine_steps(inst):
        rows = []
        for k in range(400):
            t = 1.8 + k * 1e-4
            if inst.status("fmi2DoStep", t, 1e-4, 1) != OK:
                return rows, t
            rows.append(inst.get(*names))
        return rows, None

    a = Native(loop_fmu, tmp_path, name="full")
    b = Native(loop_fmu, tmp_path, name="copy", logging_on=False)
    try:
        for inst in (a, b):                       # the same run to 1.8 s
            inst.start(start)
            for k in range(90):
                assert inst.status("fmi2DoStep", k * 0.02, 0.02, 1) == OK
        before = a.get(*names)
        assert a.status("fmi2DoStep", 1.8, 0.02, 1) == DISCARD
        assert "plant at t = 1.819" in messages(a) and "delay line is full" in messages(a)
        assert a.get(*names) == before
        rows_a, end_a = fine_steps(a)             # goes on from where the refused step began
        rows_b, end_b = fine_steps(b)             # as the run that never tried it
        assert len(rows_a) == 191 and end_a == pytest.approx(1.8191)
        assert rows_a == rows_b and end_a == end_b
    finally:
        a.free()
        b.free()


# -- bad parameters: refused by name, in the part FMUs' words ----------------------------------

def _refusal(path, tmp, name, value, label):
    inst = Native(path, tmp, name=label)
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        status = inst.set_status(name, value)
        return status, inst.log[-1][2] if inst.log else ""
    finally:
        inst.free()


@pytest.mark.parametrize("part, name, value", [
    ("plant", "L", -0.01), ("plant", "m", 1e-4), ("plant", "seed", -3),
    ("plant", "impulse", 2e3), ("controller", "method", 4), ("controller", "G_minus", 1e-4),
    ("controller", "settle_pulses", 65), ("controller", "k_m", math.nan)])
def test_a_bad_parameter_is_refused_with_the_part_fmus_words(loop_fmu, native_fmus, tmp_path,
                                                             part, name, value):
    own = name_in_loop(part, name)
    status, text = _refusal(loop_fmu, tmp_path, own, value, "loop")
    part_status, part_text = _refusal(native_fmus[PLANT if part == "plant" else CONTROLLER],
                                      tmp_path, name, value, "part")
    assert status == part_status == ERROR
    said = part_text.split(f"{name} = ", 1)[1]              # "VALUE UNIT text", as the part's
    assert f"{own} = {said}" in text, (text, part_text)


def test_every_check_of_the_closed_loop_table_is_applied(loop_fmu, tmp_path):
    # The oracle: Variable.coerce of the table (the part FMUs' entries as they are).
    inst = Native(loop_fmu, tmp_path, name="checks")
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        checked = inst.sets_like_the_table(
            VARIABLES, [0.0, -1.0, 1e-4, 2e-3], [0, 1, -1, 4, 65, 2 ** 31 - 1])
        assert checked > 500
    finally:
        inst.free()


@pytest.mark.parametrize("values, words", [
    ({"T_plant": 0.003}, "T_y = 0.02 s is not a positive integer multiple of T_plant = 0.003 s"),
    ({"T_plant": 0.01}, "T_plant = 0.01 s must divide T_y / N = 0.005 s"),
    ({"method": 1}, "controller: the conventional law (method 1) is single rate"),
    ({"controller.L": 0.0123}, "controller: L: delay L = 0.0123 s is not an integer multiple"),
])
def test_parameters_that_do_not_fit_together_are_refused_at_initialization(loop_fmu, tmp_path,
                                                                           values, words):
    inst = Native(loop_fmu, tmp_path, name="joint")
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        for name, value in values.items():
            inst.set(name, value)
        assert inst.status("fmi2ExitInitializationMode") == ERROR
        assert words in messages(inst)
    finally:
        inst.free()


def test_a_stop_time_off_the_plant_grid_is_warned_about(loop_fmu, tmp_path):
    inst = Native(loop_fmu, tmp_path, name="stop")
    try:
        inst.start(stop=1.0025)
        warned = [m for s, _, m in inst.log if s == 1]
        assert len(warned) == 1 and "stopTime = 1.0025 s" in warned[0]
        assert "T_plant = 0.005 s" in warned[0] and "ends at 1 s" in warned[0]
    finally:
        inst.free()


# -- saved states -----------------------------------------------------------------------------

def test_saved_state_get_set_and_serialize_round_trip(loop_fmu, tmp_path):
    names = ("z", "z_meas", "u", "U[1]", "U[4]", "V", "z_hat", "z_rest")
    start = {"sensor_noise": True, "seed": 9, "kalman": True, "settle": True}

    def steps(inst, k0, n):
        rows = []
        for k in range(k0, k0 + n):
            inst.fmu.doStep(k * 0.005, 0.005)
            rows.append(inst.get(*names))
        return rows

    a = Native(loop_fmu, tmp_path, name="a", logging_on=False)
    b = Native(loop_fmu, tmp_path, name="b", logging_on=False)
    try:
        a.start(start)
        b.start({"seed": 1})                       # another run: its state is replaced
        steps(a, 0, 203)                           # 1.015 s: between two measurements
        state = a.fmu.getFMUstate()
        blob = a.fmu.serializeFMUstate(state)
        first = steps(a, 203, 300)
        a.fmu.setFMUstate(state)
        assert steps(a, 203, 300) == first         # the same instance, set back
        restored = b.fmu.deSerializeFMUstate(blob)
        b.fmu.setFMUstate(restored)
        assert steps(b, 203, 300) == first         # another instance, from the bytes
        corrupt = bytearray(blob)
        corrupt[len(corrupt) // 2] ^= 0xFF
        with pytest.raises(Exception):
            b.fmu.deSerializeFMUstate(bytes(corrupt))
        a.fmu.freeFMUstate(state)
        b.fmu.freeFMUstate(restored)
    finally:
        a.free()
        b.free()


# -- the C host, valgrind, the FMU's own sources ------------------------------------------------

def _csv(text):
    return np.genfromtxt(text.splitlines(), delimiter=",", names=True)


def test_the_c_host_runs_the_closed_loop_fmu_as_the_two_fmus_and_the_master(c_host, parts):
    exe, dirs = c_host
    one = subprocess.run(["env", "-i", str(exe), "mpc", str(dirs[CLOSED_LOOP])],
                         capture_output=True, text=True, timeout=60)
    two = subprocess.run(["env", "-i", str(exe), "run", str(dirs[PLANT]), str(dirs[CONTROLLER])],
                         capture_output=True, text=True, timeout=60)
    assert one.returncode == 0 and two.returncode == 0, one.stderr + two.stderr
    a, b = _csv(one.stdout), _csv(two.stdout)
    assert a.dtype.names == b.dtype.names and len(a) == len(b) == 1001
    for name in a.dtype.names:                  # the two-FMU run prints u = 0 after the end
        n = 1000 if name == "u" else 1001
        scale = max(1.0, float(np.max(np.abs(b[name]))))
        assert np.max(np.abs(a[name][:n] - b[name][:n])) <= 1e-12 * scale, name
    ref = master(parts, {"sensor_noise": True, "seed": 3}, {})
    assert_equal_to_master(a, ref, least=11)
    assert np.any(a["u"] != 0.0) and np.min(a["z"]) < -1e-4       # the impulse, controlled


@pytest.mark.valgrind
@pytest.mark.parametrize("mode", ["abuse", "mpc"])
def test_the_closed_loop_under_valgrind_no_invalid_access_no_leak(c_host, mode):
    exe, dirs = c_host
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is needed (apt-get install -y valgrind)")
    proc = subprocess.run(["valgrind", "-q", "--error-exitcode=9", "--leak-check=full",
                           "--errors-for-leak-kinds=definite,indirect", str(exe), mode,
                           str(dirs[CLOSED_LOOP])], capture_output=True, text=True, timeout=600,
                          env={"PATH": os.environ.get("PATH", "/usr/bin:/bin")})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "OK" in proc.stderr


def test_its_sources_rebuild_the_binary_with_one_include_dir(loop_fmu, tmp_path):
    # <SourceFiles>: the layer's three units, model.c and one unit per part, compiled
    # from sources/ as it is (fmpy's CMake build), give the same run.
    with zipfile.ZipFile(loop_fmu) as z:
        cs = fromstring(z.read("modelDescription.xml")).find("CoSimulation")
    assert [f.get("name") for f in cs.find("SourceFiles")] == [
        "fmi2Functions.c", "cosimulation.c", "fmu_util.c", "model.c", "plant_part.c",
        "controller_part.c"]
    unzipped = tmp_path / "rebuilt"
    rebuild_with_fmpy(loop_fmu, unzipped)
    start = {"sensor_noise": True, "seed": 2}
    a = fmpy.simulate_fmu(str(loop_fmu), stop_time=1.5, output_interval=0.005,
                          start_values=start)
    b = fmpy.simulate_fmu(str(unzipped), stop_time=1.5, output_interval=0.005,
                          start_values=start)
    for name in a.dtype.names:
        assert np.allclose(a[name], b[name], rtol=1e-12, atol=0.0), name


def test_the_build_script_builds_it_native_only(tmp_path):
    # linux64 only: which builds are made does not depend on the platforms (the win64
    # binaries have tests of their own, tests/test_native_windows.py).
    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "build_fmus.py"), "--out",
                           str(tmp_path), "--platforms", "linux64", CLOSED_LOOP],
                          capture_output=True, text=True, cwd=str(REPO), timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "native" / f"{CLOSED_LOOP}.fmu").is_file()
    assert (tmp_path / "fmi3" / f"{CLOSED_LOOP}.fmu").is_file()
    assert not (tmp_path / f"{CLOSED_LOOP}.fmu").exists()
    assert CATALOGUE[CLOSED_LOOP].builds == ("native",)
