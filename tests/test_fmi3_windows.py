"""The paper's scenarios through the FMI 3.0 FMUs' win64 DLLs under wine.

Every run of ``cosim run all --fmi 3`` (every case of every scenario, each of its
noise seeds), with the linear and with the nonlinear plant, is run three times:
by the co-simulation master (:func:`cosim.paper.runner.run_scenario` on
:class:`cosim.host.fmi3.Fmu3Pair`, what ``cosim run --fmi 3`` does), and by the C
host ``tests/c_host/fmi3_loop_host.c`` (the master's loop, call for call, in C)
built for linux64 loading the FMUs' ``.so`` and built by mingw-w64 loading their
win64 DLLs under wine; and each linear closed-loop run again by the closed-loop
FMU (``PneumaticIsolationTableMPC``, both parts in one FMU: linear plant only), with
the same hosts. All runs are in one case file, so each host starts once.
Every 5 ms sample of every column (time, u, the plant's outputs, U[1..N], the
controller's diagnostics) is compared: the linux64 host with the master bit for
bit; the win64 DLLs with linux64 (so with the master) bit for bit on the linear
plant without sensor noise, and to :data:`TOLERANCE` where libm's round-off
enters: the noise's ``log`` and the nonlinear plant's ``expm1`` and ``pow``
(mingw-w64's differ from glibc's by an ulp or two: tests/test_native_windows.py
measures them), always with the same decisions. The test prints the largest
difference of every run that is not bit for bit (``-s``).
"""

import os
import shutil
import struct
import subprocess
import time
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.host.fmi3 import (FUNCTION_TYPES, ExtractedFmu3, Fmu3Pair, array_starts, converted,
                              set_calls)
from cosim.host.interface import CONTROLLER_DIAGNOSTICS, MEASUREMENTS, PLANT_OUTPUTS
from cosim.paper.runner import case_controller, run_scenario
from cosim.paper.scenarios import SCENARIOS
from closed_loop_fmu.variables import parameters_in_loop
from fmu_build.catalogue import closed_loop_fmu, controller_fmu, plant_fmu
from helpers import REPO, relative_differences
from test_native_windows import windows_path

pytestmark = pytest.mark.native

HOST = REPO / "tests" / "c_host" / "fmi3_loop_host.c"
PLANT_MODELS = ("linear", "nonlinear")
#: The largest relative difference (per column, to its largest magnitude) allowed between
#: the nonlinear plant's win64 and linux64 runs, and the linear plant's with sensor noise:
#: the libm round-off, carried through the loop (measured: at most 1.2e-13, in the cost J;
#: the FMI 2.0 host's tests allow the same bound).
TOLERANCE = 1e-12
#: The controller's outputs that are decisions, not round-off: equal on both platforms.
DECISIONS = ("branch", "iterations", "measurement_ok")


def _hex(x):
    """A float as the 16 hex digits of its IEEE 754 bits (the host's format)."""
    return struct.pack(">d", float(x)).hex()


def _columns(n_commands, closed):
    names = ("time", "u") + PLANT_OUTPUTS
    if closed:
        names += tuple(f"U[{j}]" for j in range(1, n_commands + 1)) + CONTROLLER_DIAGNOSTICS
    return names


def _sets(fmu, values):
    """The host's ``set`` words of ``values`` ``{name: value}``, as the master writes them."""
    words = []
    for variable, elements in set_calls(fmu.variables, array_starts(fmu.model_description),
                                        values):
        suffix = FUNCTION_TYPES[variable.type][0]
        words += ["set", suffix, variable.valueReference, len(elements)]
        words += [_hex(x) if suffix == "Float64" else int(x)
                  for x in converted(variable, elements)]
    return words


def _outputs(fmu, names):
    words = ["outputs", len(names)]
    for name in names:
        e = fmu.variables[name]
        words += [FUNCTION_TYPES[e.type][0], e.valueReference, e.index or 0, e.size]
    return words


def case_words(name, run, plant_index, plant, controller_index, controller):
    """The case file's words of one master's run (a :class:`cosim.paper.runner.RunRecord`)."""
    schedule = run.case.schedule
    assert schedule.master_delay_ticks == 0         # the paper's schedules: no master delay
    words = ["case", name, *map(_hex, (schedule.start_time, schedule.stop_time,
                                       schedule.T_plant, schedule.T_y)),
             schedule.n_ticks, schedule.ratio, "plant", plant_index, *_sets(plant, run.plant),
             *_outputs(plant, PLANT_OUTPUTS), "input", plant.variables["u"].valueReference]
    if run.case.controller is None:
        words += ["open", *(_hex(run.case.open_loop(schedule.time(k)))
                            for k in range(schedule.n_ticks))]
    else:
        # what cosim.host.fmi3.run_cosim3 sets: the schedule's T_y, then the case's own
        parameters = {"T_y": schedule.T_y, **case_controller(run.case, {})[0]}
        commands = controller.variables["U[1]"]
        words += ["controller", controller_index, *_sets(controller, parameters),
                  *_outputs(controller, CONTROLLER_DIAGNOSTICS), "measure", len(MEASUREMENTS)]
        for m in MEASUREMENTS:
            words += [PLANT_OUTPUTS.index(m), controller.variables[m].valueReference]
        words += ["commands", commands.valueReference, commands.size]
    return words + ["run"]


def schedule_fits(schedule, n_commands=4):
    """Whether the closed-loop FMU runs a schedule: ``T_plant`` divides ``T_y / N``."""
    return schedule.ratio % n_commands == 0


def loop_case_words(name, run, loop):
    """The case file's words of a master's run by the closed-loop FMU (the host's FMU 3).

    Its parameters by the loop's names; its input ``f_d`` 0 throughout (as the two-FMU
    loop leaves the plant's); recorded: ``u`` and the master's columns after it.
    """
    schedule = run.case.schedule
    parameters = parameters_in_loop(run.plant, {"T_y": schedule.T_y,
                                                **case_controller(run.case, {})[0]})
    n = loop.variables["U[1]"].size
    return (["case", name, *map(_hex, (schedule.start_time, schedule.stop_time,
                                      schedule.T_plant, schedule.T_plant)),
             schedule.n_ticks, 1, "plant", 3, *_sets(loop, parameters),
             *_outputs(loop, _columns(n, True)[1:]), "input",
             loop.variables["f_d"].valueReference, "open"]
            + [_hex(0.0)] * schedule.n_ticks + ["run"])


def parse(stdout):
    """``{case name: uint64 array (samples x columns)}`` of the host's output."""
    lines = stdout.splitlines()
    assert lines and lines[-1].startswith("OK, "), stdout[-3000:]
    out, name = {}, None
    for line in lines[:-1]:
        if line.startswith("case "):
            name = line[5:]
            out[name] = []
        else:
            out[name].append([int(x, 16) for x in line.split(",")])
    assert int(lines[-1].split()[1]) == len(out)
    return {k: np.array(v, dtype=np.uint64) for k, v in out.items()}


@pytest.fixture(scope="module")
def unzipped(fmi3_fmus, tmp_path_factory):
    """``(names, host_args)``: the model names of the two plants, the controller and the
    closed loop (the host's FMUs 0 to 3) and ``host_args(platform)``, their LIBRARY TOKEN
    RESOURCES words."""
    root = tmp_path_factory.mktemp("fmi3_unzipped")
    names = ([plant_fmu(m).model for m in PLANT_MODELS]
             + [controller_fmu().model, closed_loop_fmu().model])
    for name in names:
        with zipfile.ZipFile(fmi3_fmus[name]) as z:
            z.extractall(root / name)

    def host_args(platform):
        out = []
        for name in names:
            folder, token = root / name, read_model_description(str(root / name)).guid
            if platform == "linux64":
                out += [folder / "binaries" / "x86_64-linux" / f"{name}.so", token,
                        f"{folder / 'resources'}{os.sep}"]
            else:
                out += [windows_path(folder / "binaries" / "x86_64-windows" / f"{name}.dll"),
                        token, windows_path(folder / "resources") + "\\"]
        return [str(x) for x in out]
    return names, host_args


def write_cases(path, words):
    """The case file: the words, 12 on a line."""
    path.write_text("\n".join(" ".join(map(str, words[i:i + 12]))
                              for i in range(0, len(words), 12)) + "\n")
    return path


@pytest.fixture(scope="module")
def scenario_runs(fmi3_fmus, unzipped, tmp_path_factory, mingw, wine, c_hosts, request):
    """Every run of ``cosim run all --fmi 3`` with both plants, by the master and the hosts.

    ``{"master": {case: float array (samples x columns)}, "linux64": {case: uint64 array
    of the same floats' bits}, "win64": {...}, "seconds": {...}, "noisy": {case, ...},
    "continuous": {case, ...}, "words": {case: the case file's words}}`` (the runs with
    sensor noise, with a continuous actuator)
    """
    root = tmp_path_factory.mktemp("fmi3_scenarios")
    names, host_args = unzipped
    master, by_case, seconds, noisy, continuous = {}, {}, {}, set(), set()
    loop_fmu = ExtractedFmu3(fmi3_fmus[names[3]])
    request.addfinalizer(loop_fmu.cleanup)
    started = time.perf_counter()
    for index, model in enumerate(PLANT_MODELS):
        with Fmu3Pair(fmi3_fmus[names[index]], fmi3_fmus[names[2]]) as pair:
            for scenario in SCENARIOS.values():
                result = run_scenario(scenario, root / "out" / model, "fmu", pair, seed=0,
                                      figures=False, plant_model=model)
                for run in result.runs:
                    case = f"{model}/{scenario.name}/{run.csv.stem}"
                    closed = run.case.controller is not None
                    columns = _columns(pair.controller.variables["U[1]"].size, closed)
                    assert tuple(run.data) == columns, case
                    master[case] = np.column_stack([run.data[c] for c in columns])
                    if run.plant.get("sensor_noise"):
                        noisy.add(case)
                    if closed and run.case.controller.get("continuous_actuator"):
                        continuous.add(case)
                    by_case[case] = case_words(case, run, index, pair.plant, 2,
                                               pair.controller)
                    if model == "linear" and closed and schedule_fits(run.case.schedule):
                        loop_case = f"closed_loop/{scenario.name}/{run.csv.stem}"
                        by_case[loop_case] = loop_case_words(loop_case, run, loop_fmu)
    seconds["master"] = time.perf_counter() - started
    cases = write_cases(root / "cases.txt", [w for words in by_case.values() for w in words])

    started = time.perf_counter()
    linux = subprocess.run([str(c_hosts(source=HOST)), str(cases), *host_args("linux64")],
                           capture_output=True, text=True, timeout=300)
    seconds["linux64"] = time.perf_counter() - started
    assert linux.returncode == 0, linux.stdout[-3000:] + linux.stderr[-3000:]
    started = time.perf_counter()
    win = wine([c_hosts("win64", source=HOST), windows_path(cases), *host_args("win64")])
    seconds["win64"] = time.perf_counter() - started
    assert win.returncode == 0, win.stdout[-3000:] + win.stderr[-3000:]
    out = {"master": master, "linux64": parse(linux.stdout), "win64": parse(win.stdout),
           "seconds": seconds, "noisy": noisy, "continuous": continuous, "words": by_case}
    print(f"{len(master)} runs: master {seconds['master']:.1f} s; {len(out['linux64'])} "
          f"(with the closed-loop FMU's): linux64 host {seconds['linux64']:.1f} s, win64 "
          f"host under wine {seconds['win64']:.1f} s")
    return out


def _floats(bits):
    return bits.view(np.float64)


def test_every_scenario_run_is_there_with_both_plants(scenario_runs):
    master = scenario_runs["master"]
    expected = {f"{m}/{s.name}/{c.key}" + ("" if s.runs == 1 else f"_run{k:02d}")
                for m in PLANT_MODELS for s in SCENARIOS.values() for c in s.cases
                for k in range(1, s.runs + 1)}
    assert set(master) == expected
    for platform in ("linux64", "win64"):
        assert {c for c in scenario_runs[platform] if not c.startswith("closed_loop/")} \
            == expected
    for case, data in master.items():             # runs that move the table
        assert np.abs(data[:, 2]).max() > 0, case  # z


def test_the_linux64_c_host_equals_the_cosim_fmi3_master_bit_for_bit(scenario_runs):
    for case, data in scenario_runs["master"].items():
        got = scenario_runs["linux64"][case]
        assert got.shape == data.shape, case
        assert np.array_equal(got, data.view(np.uint64)), case


@pytest.mark.parametrize("model", PLANT_MODELS)
def test_the_win64_dlls_under_wine_run_every_scenario_as_the_linux64_binaries(scenario_runs,
                                                                             model):
    worst, largest, differ, moved = {}, {}, {}, {}
    for case, data in scenario_runs["master"].items():
        if not case.startswith(f"{model}/"):
            continue
        win, lin = scenario_runs["win64"][case], scenario_runs["linux64"][case]
        assert win.shape == lin.shape, case
        closed = data.shape[1] > 2 + len(PLANT_OUTPUTS)
        columns = _columns(data.shape[1] - 2 - len(PLANT_OUTPUTS) - len(CONTROLLER_DIAGNOSTICS),
                           closed)
        got = {c: _floats(win[:, i]) for i, c in enumerate(columns)}
        ref = {c: _floats(lin[:, i]) for i, c in enumerate(columns)}
        differ[case] = [c for i, c in enumerate(columns) if not np.array_equal(win[:, i],
                                                                               lin[:, i])]
        diffs = relative_differences(got, ref)
        worst[case] = max(diffs.values())
        largest[case] = max(diffs, key=diffs.get)
        # the same decisions and valve pulses (a continuous actuator's flows: round-off)
        same = ("time",) + DECISIONS + (() if case in scenario_runs["continuous"] else
                                        ("u",) + tuple(c for c in columns if c[:2] == "U["))
        moved[case] = [c for c in same if c in differ[case]]
    equal = [c for c, d in differ.items() if not d]
    print(f"\n{model} plant, win64 under wine vs linux64: {len(equal)} of {len(worst)} runs "
          f"bit for bit; the others' largest relative difference (columns that differ):")
    for case, d in worst.items():
        if differ[case]:
            print(f"  {case}: {d:.3g} in {largest[case]} (differ: {', '.join(differ[case])})")
    assert not any(moved.values()), {c: m for c, m in moved.items() if m}
    if model == "linear":
        # Without sensor noise every bit is the same; the noise's log (sensor_noise.c) is an
        # ulp off on some samples, carried into the Kalman filter's estimates.
        assert {c for c, d in differ.items() if d} <= scenario_runs["noisy"]
    assert max(worst.values()) <= TOLERANCE, worst


def test_the_host_refuses_a_bad_case_file_and_a_refused_parameter_readably(
        fmi3_fmus, unzipped, c_hosts, tmp_path):
    names, host_args = unzipped
    exe = str(c_hosts(source=HOST))

    def host(words):
        return subprocess.run([exe, str(write_cases(tmp_path / "cases.txt", words)),
                               *host_args("linux64")], capture_output=True, text=True,
                              timeout=60)
    head = ["case", "bad", *map(_hex, (0.0, 0.1, 0.005, 0.02)), 20, 4, "plant", 0]
    proc = host(head + ["set", "Float32", 1, 1, _hex(1.0), "run"])
    assert proc.returncode == 1
    assert proc.stdout == "case file: a type (Float64, Int32, Int64, Boolean), got 'Float32'\n"
    proc = host(head + ["run"])                      # neither a controller nor an input
    assert proc.returncode == 1 and "either a controller or an open-loop input" in proc.stdout
    # A parameter the plant refuses: its own message after the instance and the call.
    plant = ExtractedFmu3(fmi3_fmus[names[0]])
    try:
        vr = plant.variables["L"].valueReference
    finally:
        plant.cleanup()
    proc = host(head + ["set", "Float64", vr, 1, _hex(-1.0), "open",
                        *[_hex(0.0)] * 20, "run"])
    assert proc.returncode == 2
    assert proc.stdout.splitlines() == [
        "case bad", "FAIL plant: fmi3SetFloat64 at t = 0 s: fmi3SetFloat64: L = -1.0 s must be "
        "finite and >= 0"]


def test_the_closed_loop_fmu_runs_the_linear_scenarios_as_the_two_fmus_on_both_platforms(
        scenario_runs):
    """PneumaticIsolationTableMPC (FMI 3.0), one FMU of both parts, stepped every 5 ms."""
    master, linux, win = (scenario_runs[k] for k in ("master", "linux64", "win64"))
    cases = sorted(c for c in linux if c.startswith("closed_loop/"))
    # every closed-loop run of the linear plant but the two at T_y = T_plant = 5 ms (the
    # closed loop holds each U[j] for T_y / N, a whole number of plant steps)
    assert len(cases) == 26 and set(cases) == {c for c in win if c.startswith("closed_loop/")}
    columns = _columns(4, True)[1:]
    plant_columns = [columns.index(c) for c in PLANT_OUTPUTS]
    worst = {}
    for case in cases:
        two = master[case.replace("closed_loop/", "linear/", 1)].view(np.uint64)
        one = linux[case]
        assert one.shape == (two.shape[0], two.shape[1] + 1), case
        assert np.array_equal(one[:, 0], two[:, 0])                        # time
        assert not _floats(one[:-1, 1]).any()                              # f_d = 0
        one = one[:, 2:]
        # Every sample the master records, bit for bit, but the controller's at the stop
        # time: the closed loop decides at the end of the step that reaches a measurement
        # instant, so its last row holds the decision at 5 s (and u, the command after it)
        # where the master, which steps no controller at its stop time, holds the one
        # before (closed_loop_fmu/README.md).
        assert np.array_equal(one[:-1], two[:-1, 1:]), case
        assert np.array_equal(one[-1, plant_columns], two[-1, 1:][plant_columns]), case
        # The win64 DLL: the linux64 bits without sensor noise, else its log's round-off.
        got = win[case][:, 2:]
        if np.array_equal(got, one):
            continue
        assert case.replace("closed_loop/", "linear/", 1) in scenario_runs["noisy"], case
        diffs = relative_differences({c: _floats(got[:, i]) for i, c in enumerate(columns)},
                                     {c: _floats(one[:, i]) for i, c in enumerate(columns)})
        worst[case] = max(diffs.values())
        for c in ("u",) + DECISIONS + tuple(c for c in columns if c[:2] == "U["):
            assert np.array_equal(got[:, columns.index(c)], one[:, columns.index(c)]), case
    print(f"\nthe closed-loop FMU: {len(cases)} runs equal the two FMUs' (linux64); win64 "
          f"under wine vs linux64: {len(cases) - len(worst)} bit for bit, the others:")
    for case, d in worst.items():
        print(f"  {case}: {d:.3g}")
    assert max(worst.values(), default=0.0) <= TOLERANCE


@pytest.mark.valgrind
def test_the_host_and_the_fmus_under_valgrind_have_no_invalid_access_and_no_leak(
        scenario_runs, unzipped, c_hosts, tmp_path):
    """One run of each kind: open loop, both plants, noise and Kalman filter, the closed loop."""
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is needed (apt-get install -y valgrind)")
    cases = ("nonlinear/pulse/pulse_20ms", "linear/impulse/proposed",
             "nonlinear/experiment/conventional_run01", "closed_loop/kalman/proposed_kalman")
    path = write_cases(tmp_path / "cases.txt",
                       [w for case in cases for w in scenario_runs["words"][case]])
    started = time.perf_counter()
    proc = subprocess.run(["valgrind", "-q", "--error-exitcode=9", "--leak-check=full",
                           "--errors-for-leak-kinds=definite,indirect",
                           str(c_hosts(source=HOST)), str(path), *unzipped[1]("linux64")],
                          capture_output=True, text=True, timeout=600)
    print(f"{len(cases)} runs under valgrind: {time.perf_counter() - started:.1f} s")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "==" not in proc.stderr                  # no valgrind report at all
    got = parse(proc.stdout)
    assert list(got) == list(cases)
    for case in cases:
        assert np.array_equal(got[case], scenario_runs["linux64"][case]), case
