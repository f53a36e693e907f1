"""The native (C) builds in the co-simulation: every scenario gives the pythonfmu builds'
trajectories and decisions, a C host with no Python in its process runs the closed loop
like our fmpy master, and the CLI, the provenance and the OSP export know both builds."""

import dataclasses
import subprocess
import zipfile

import numpy as np
import pytest

from cosim.host.fmi import ExtractedFmu
from cosim.host.fmus import FmuPair, run_cosim
from cosim.host.schedule import Schedule
from cosim.paper.runner import run_scenario
from cosim.paper.scenarios import SCENARIOS
from fmu_build.catalogue import build_of_description as fmu_build
from helpers import (C_HOST, CONTROLLER, PLANT, rebuild_with_fmpy,
                     relative_differences, unzip_fmus)

#: The largest relative difference per channel allowed between the two builds.
TOLERANCE = 1e-9
#: Runs per case of the repeated scenario (the experiment's 10 runs differ only by seed).
RUNS = 2


@pytest.fixture(scope="module")
def pairs(fmus, native_fmus):
    python = FmuPair(fmus[PLANT], fmus[CONTROLLER])
    native = FmuPair(native_fmus[PLANT], native_fmus[CONTROLLER])
    yield {"python": python, "native": native}
    python.close()
    native.close()


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_scenario_gives_the_same_trajectories_and_decisions_with_both_builds(
        pairs, tmp_path, name):
    scenario = SCENARIOS[name]
    if scenario.runs > RUNS:
        scenario = dataclasses.replace(scenario, runs=RUNS)
    results = {build: run_scenario(scenario, tmp_path / build, "fmu", pair, figures=False)
               for build, pair in pairs.items()}
    assert results["native"].metrics["provenance"]["build"] == "native"
    assert results["python"].metrics["provenance"]["build"] == "python"
    noisy = any(case.plant.get("sensor_noise") for case in scenario.cases)
    worst = 0.0
    for py, nat in zip(results["python"].runs, results["native"].runs):
        assert (py.case.key, py.seed) == (nat.case.key, nat.seed)
        diffs = relative_differences(nat.data, py.data)
        bad = {k: v for k, v in diffs.items() if not v <= TOLERANCE}
        assert not bad, (py.case.key, py.run, bad)
        worst = max(worst, max(diffs.values()))
        if noisy:                      # the noise is on, and the same in both builds
            assert np.abs(py.data["z_meas"] - py.data["z"]).max() > 0
        if py.case.controller is not None:   # decisions were made, and they are the same
            assert np.abs(py.data["U[1]"]).max() > 0
            assert np.array_equal(nat.data["branch"], py.data["branch"])
    print(f"{name}: largest relative difference native vs pythonfmu {worst:.3g}")
    # The same claims hold or fail with both builds.
    verdicts = {build: [c["holds"] for c in r.metrics["claims"]] for build, r in results.items()}
    assert verdicts["native"] == verdicts["python"]


def test_the_comparison_sees_a_difference_that_is_there(pairs):
    # The same native loop once with a 1e-7 smaller valve flow G_plus: the check must fail.
    case = next(c for c in SCENARIOS["impulse"].cases if c.key == "proposed")
    params = {**case.plant, "seed": 1}
    a = run_cosim(case.schedule, pairs["native"].plant, pairs["native"].controller, params,
                  case.controller)
    b = run_cosim(case.schedule, pairs["native"].plant, pairs["native"].controller, params,
                  {**case.controller, "G_plus": case.controller.get("G_plus", 2.7e-4) * (1 - 1e-7)})
    assert max(relative_differences(a, b).values()) > TOLERANCE


def test_provenance_names_the_build_from_the_fmus_own_description(native_fmus, fmus):
    for path, build in ((native_fmus[PLANT], "native"), (fmus[PLANT], "python")):
        with zipfile.ZipFile(path) as z:
            xml = z.read("modelDescription.xml").decode()
        assert (f'needsExecutionTool="{"false" if build == "native" else "true"}"' in xml)
        with ExtractedFmu(path) as f:
            assert fmu_build(f.model_description) == build


# -- a C host with no Python in its process ----------------------------------------------------

@pytest.fixture(scope="module")
def c_host(tmp_path_factory, native_fmus, c_hosts):
    folder = tmp_path_factory.mktemp("c_host_closed_loop")
    exe = c_hosts()
    return exe, unzip_fmus({name: native_fmus[name] for name in (PLANT, CONTROLLER)}, folder)


def host_closed_loop(c_host):
    exe, dirs = c_host
    # env -i: an empty environment (no PYTHONPATH, no LD_PRELOAD, no virtualenv); the host
    # exits 3 if libpython is mapped into it after loading the FMUs or after the run.
    return subprocess.run(["env", "-i", str(exe), "run", str(dirs[PLANT]), str(dirs[CONTROLLER])],
                          capture_output=True, text=True, timeout=60)


def test_c_host_runs_the_closed_loop_without_python_and_matches_the_fmpy_master(
        c_host, pairs):
    proc = host_closed_loop(c_host)
    assert proc.returncode == 0, proc.stderr
    got = np.genfromtxt(proc.stdout.splitlines(), delimiter=",", names=True)
    # Our master, through fmpy, on the same native FMUs with the host's settings: 5 ms plant,
    # 20 ms controller with its default parameters, sensor noise with seed 3.
    native = pairs["native"]
    ref = run_cosim(Schedule(stop_time=5.0), native.plant, native.controller,
                    {"sensor_noise": True, "seed": 3}, {})
    assert len(got) == len(ref["time"]) == 1001
    for name in got.dtype.names:
        want = ref[name][:-1] if name == "u" else ref[name]      # no input after the end
        have = got[name][:-1] if name == "u" else got[name]
        assert np.array_equal(have, want), name                  # the same calls: the same bits
    # It is a closed loop that controls: half a second after the impulse at 1 s the table
    # moves far less than when it is left alone (u = 0, the same impulse).
    assert np.abs(got["u"]).max() > 0
    free = run_cosim(Schedule(stop_time=5.0), native.plant, None, {"seed": 3},
                     open_loop_u=lambda t: 0.0)
    late = (got["time"] > 1.5) & (got["time"] < 2.5)
    assert np.abs(got["z"][late]).max() < 0.3 * np.abs(free["z"][late]).max()


def test_c_host_closed_loop_100_runs_never_crash(c_host):
    outputs = set()
    for _ in range(100):
        proc = host_closed_loop(c_host)
        assert proc.returncode == 0, proc.stderr
        outputs.add(proc.stdout)
    assert len(outputs) == 1                              # and the same result every time


def test_the_host_and_every_native_binary_need_nothing_but_libc_libdl_and_libm(
        c_host, native_fmus, tmp_path):
    exe, _ = c_host
    targets = [exe]
    for name, path in native_fmus.items():
        with zipfile.ZipFile(path) as z:
            z.extractall(tmp_path / name)
        targets.append(tmp_path / name / "binaries" / "linux64" / f"{name}.so")
    assert len(targets) == len(native_fmus) + 1 >= 5      # the closed loop among them
    for target in targets:
        out = subprocess.run(["ldd", str(target)], capture_output=True, text=True).stdout
        libs = {line.split()[0] for line in out.splitlines() if "=>" in line}
        assert not any("python" in lib for lib in libs), (target, libs)
        assert {lib.split(".so")[0] for lib in libs} <= {"libc", "libdl", "libm"}, libs


def test_a_host_without_libm_loads_the_shipped_binaries_and_cmake_ones_only_with_libm(
        native_fmus, tmp_path):
    # docs/importing.md: fmpy's build_platform_binary (CMake) does not link libm; a host
    # program without libm then cannot load the binary, unless libm is added to the build.
    exe = tmp_path / "load"
    subprocess.run(["cc", "-std=c99", "-D_POSIX_C_SOURCE=200809L", "-o", str(exe),
                    str(C_HOST.with_name("load.c")), "-ldl"], check=True)
    libs = subprocess.run(["ldd", str(exe)], capture_output=True, text=True).stdout
    assert "libm" not in libs
    binaries = {}
    for variant, options in (("shipped", None), ("cmake", {}),
                             ("cmake_lm", {"CMAKE_C_STANDARD_LIBRARIES": "-lm"})):
        folder = tmp_path / variant
        if options is None:
            with zipfile.ZipFile(native_fmus[CONTROLLER]) as z:
                z.extractall(folder)
            binaries[variant] = folder / "binaries" / "linux64" / f"{CONTROLLER}.so"
        else:
            binaries[variant] = rebuild_with_fmpy(native_fmus[CONTROLLER], folder, options)
    run = {v: subprocess.run(["env", "-i", str(exe), str(b)], capture_output=True, text=True,
                             timeout=60) for v, b in binaries.items()}
    assert run["shipped"].returncode == 0 and run["cmake_lm"].returncode == 0
    assert run["cmake"].returncode == 1 and "undefined symbol" in run["cmake"].stdout
