"""Random legal and illegal FMI calls (string calls and corrupted states included; on the
native FMUs also saved states freed twice, used after their free, of another instance; on
the FMI 3.0 FMUs (tests/fuzz_fmi3.py) also wrong nValues, clock and event calls, and a twin
instance that shows a refused call changed nothing; the controller also by Scheduled
Execution, its partition activated at random times), a long run, and the host checks at
instantiation."""

import json
import sys
from pathlib import Path

import pytest

from helpers import CLOSED_LOOP, CONTROLLER, NONLINEAR, PLANT, RATE, SANITIZE
from warm_python import run_warm

FUZZ = Path(__file__).with_name("fuzz_fmi.py")
MODELS = [PLANT, NONLINEAR, CONTROLLER,
          RATE]
#: The FMUs with a native (C) build: every one, and the closed loop (native only).
NATIVE_MODELS = MODELS + [CLOSED_LOOP]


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
    # Saved states freed, then freed again, set, sized, serialized, reused; a second
    # instance's live state and a pointer to no state: every one refused (illegal_accepted
    # above is empty), fmi2Error (no status but 0-3), with a message (no silent refusal).
    misuse = seen["state_misuse"]
    assert seen["states_freed"] > 20
    assert misuse.get("free a state freed", 0) > 3                     # double frees
    for what in ("free", "set", "size", "serialize", "get", "deserialize"):
        for kind in ("freed", "of another instance", "no state"):
            assert f"{what} a state {kind}" in misuse, (what, kind, misuse)
    assert seen["final_get_status"] == 0


FUZZ3 = Path(__file__).with_name("fuzz_fmi3.py")
#: The clock and event functions, which an instance without Event Mode refuses (but the
#: interval and shift getters of a declared clock, and a Scheduled Execution instance's
#: activations at the next tick).
CLOCK_CALLS = ("fmi3GetClock", "fmi3SetClock", "fmi3ActivateModelPartition",
               "fmi3UpdateDiscreteStates", "fmi3EnterEventMode", "fmi3EnterStepMode",
               "fmi3GetIntervalDecimal", "fmi3GetShiftDecimal", "fmi3SetIntervalDecimal")


def fuzz3(path, seed, calls, env=None, scheduled=False):
    """Run tests/fuzz_fmi3.py on an FMI 3.0 FMU in a child process (with ``scheduled``:
    on Scheduled Execution instances); its report."""
    import subprocess
    proc = subprocess.run([sys.executable, str(FUZZ3), str(path), str(seed), str(calls)]
                          + (["scheduled"] if scheduled else []),
                          capture_output=True, text=True, timeout=300, env=env,
                          cwd=Path(__file__).parent)
    assert proc.returncode == 0, proc.stderr[-3000:]          # no crash, no hang
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


def check_fuzz3(seen, scheduled=False):
    """What every FMI 3.0 fuzz run must show (tests/fuzz_fmi3.py's report)."""
    assert seen["calls"] > 2000 and seen["illegal"] > 1000
    assert seen["illegal_accepted"] == []                     # every illegal call refused
    assert seen["silent_refusals"] == 0                       # ... with a message
    assert seen["unnamed_refusals"] == []                     # ... naming the function
    assert seen["legal_refused"] == []                        # legal calls still work
    assert seen["fatal"] == 0
    assert set(seen["statuses"]) <= {"0", "1", "2", "3"}, seen["statuses"]
    assert seen["statuses"].get("3", 0) > 1000                # refusals: fmi3Error
    # The instance after each refusal equals a twin that never got the call: serialized
    # state, every variable, and (now and then) one more step of both.
    assert seen["twin_diverged"] == []
    assert seen["twin_checks"] > 1000 and seen["twin_steps"] > 100
    if scheduled:
        # Every fmi3DoStep refused; the partition activated at the next tick, and refused
        # at every other time, of every other reference, outside Clock Activation Mode.
        assert seen["interface"] == "ScheduledExecution" and seen["steps_ok"] == 0
        assert seen["activations_legal"] > 30 and seen["activations_ok"] > 30
        assert seen["activations_illegal"] > 200
        for why in ("in instantiated", "in init", "in terminated", "of no clock",
                    "not at the next tick", "past stopTime"):
            assert seen["activations_refused"].get(why, 0) > 3, (why, seen["activations_refused"])
        assert seen["interval_calls_ok"] > 0          # fmi3GetIntervalDecimal of decide
    else:
        assert seen["interface"] == "CoSimulation" and seen["steps_ok"] > 10
    assert seen["clock_values_wrong"] == []           # the interval: T_y's value; shift 0
    assert all(seen["in_state"].get(s, 0) > 50 for s in
               ("instantiated", "init", "step", "terminated")), seen["in_state"]
    assert seen["corrupt_refused"] > 100 and seen["corrupt_accepted"] == 0   # checksummed
    assert seen["states_freed"] > 20 and seen["state_misuse"].get("free a state freed", 0) > 3
    for what in ("free", "set", "size", "serialize", "get", "deserialize"):
        for kind in ("freed", "of another instance", "no state"):
            assert f"{what} a state {kind}" in seen["state_misuse"], (what, kind)
    assert all(seen["clock_calls"].get(c, 0) > 5 for c in CLOCK_CALLS), seen["clock_calls"]
    assert seen["final_get_status"] == 0                      # reset, initialize, get: all OK


@pytest.mark.slow
@pytest.mark.native
@pytest.mark.parametrize("model", NATIVE_MODELS)
@pytest.mark.parametrize("seed", [1, 2])
def test_random_fmi3_calls_are_refused_with_a_message_naming_the_call_and_change_nothing(
        fmi3_fmus, model, seed):
    seen, _ = fuzz3(fmi3_fmus[model], seed, 2500)
    check_fuzz3(seen)


@pytest.mark.slow
@pytest.mark.native
@pytest.mark.parametrize("seed", [1, 2])
def test_random_fmi3_calls_on_a_scheduled_execution_instance_are_refused_and_change_nothing(
        fmi3_fmus, seed):
    seen, _ = fuzz3(fmi3_fmus[CONTROLLER], seed, 2500, scheduled=True)
    check_fuzz3(seen, scheduled=True)


@pytest.mark.slow
@pytest.mark.native
def test_the_fmi3_fuzzer_is_deterministic_for_a_seed(fmi3_fmus):
    first, _ = fuzz3(fmi3_fmus[CONTROLLER], 3, 600)
    assert fuzz3(fmi3_fmus[CONTROLLER], 3, 600)[0] == first


def sanitized_fmu(path, archive, folder):
    """A copy of an FMI 3.0 FMU whose linux64 binary is ``archive`` (its own sources under
    ASan and UBSan: the ``sanitized_fmi3`` fixture) linked as a shared library."""
    import shutil
    import subprocess
    import zipfile
    unzipped = folder / "fmu"
    with zipfile.ZipFile(path) as z:
        z.extractall(unzipped)
    library = next((unzipped / "binaries" / "x86_64-linux").glob("*.so"))
    subprocess.run(["cc", "-shared", *SANITIZE, "-o", str(library), "-Wl,--whole-archive",
                    str(archive), "-Wl,--no-whole-archive", "-lm"], check=True)
    out = folder / Path(path).name
    shutil.make_archive(str(out.with_suffix("")), "zip", unzipped)
    out.with_suffix(".zip").rename(out)
    return out


@pytest.mark.slow
@pytest.mark.native
@pytest.mark.parametrize("model, scheduled", [pytest.param(m, False, id=m) for m in NATIVE_MODELS]
                         + [pytest.param(CONTROLLER, True, id=f"{CONTROLLER}-scheduled")])
def test_random_fmi3_calls_on_a_sanitizer_build_show_no_fault(fmi3_fmus, sanitized_fmi3,
                                                              tmp_path, model, scheduled):
    # The FMU's own sources under ASan and UBSan, loaded into the fuzzing interpreter with
    # the sanitizers' runtimes preloaded; an invalid access or undefined behaviour aborts
    # the child (-fno-sanitize-recover). Leaks: the C hosts' valgrind and ASan runs.
    import os
    import subprocess
    fmu = sanitized_fmu(fmi3_fmus[model], sanitized_fmi3(model), tmp_path)
    runtimes = [subprocess.run(["cc", f"-print-file-name={lib}"], capture_output=True,
                               text=True, check=True).stdout.strip()
                for lib in ("libasan.so", "libubsan.so")]
    env = {**os.environ, "LD_PRELOAD": ":".join(runtimes), "ASAN_OPTIONS": "detect_leaks=0",
           "UBSAN_OPTIONS": "print_stacktrace=1"}
    seen, stderr = fuzz3(fmu, 1, 2500, env=env, scheduled=scheduled)
    assert "AddressSanitizer" not in stderr and "runtime error" not in stderr, stderr[-3000:]
    check_fuzz3(seen, scheduled)


SOAK = Path(__file__).resolve().parents[1] / "scripts" / "soak_memory.py"


@pytest.mark.slow
@pytest.mark.parametrize("plant_model", [PLANT, NONLINEAR])
def test_a_long_run_at_5ms_keeps_memory_flat_and_outputs_finite(fmus, plant_model):
    # The soak script's loop, reduced: 5 simulated minutes, memory read after the first
    # minute. A leak of 100 bytes per 5 ms step shows as 4.6 MiB (> 4 MiB) here; the full
    # hour is `python scripts/soak_memory.py` (minutes per plant, no place in the suite).
    seconds = 300.0
    import subprocess
    proc = subprocess.run([sys.executable, str(SOAK), "--plant", str(fmus[plant_model]),
                           "--controller", str(fmus[CONTROLLER]), "--seconds", str(seconds),
                           "--warm-up", "60", "--json"],
                          capture_output=True, text=True, timeout=900)
    assert proc.stdout.strip(), proc.stderr[-3000:]           # it ran to its report
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    assert proc.returncode == 0, (r, proc.stderr[-3000:])
    assert r["finite"]
    assert r["t"] == pytest.approx(seconds)
    assert abs(r["z"]) < 1e-3
    assert r["growth"] < 4096, f"resident memory grew by {r['growth']} KiB after the first minute"


def test_soak_script_refuses_a_length_off_the_controller_grid_in_one_line(fmus):
    import subprocess
    proc = subprocess.run([sys.executable, str(SOAK), "--plant", str(fmus[PLANT]),
                           "--controller", str(fmus[CONTROLLER]), "--seconds", "1.01"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "whole number of 20 ms periods" in proc.stderr


def instantiate_in_child(path, sabotage):
    """Instantiate an FMU in a process of its own (tests/warm_python.py) after ``sabotage`` ran.

    Returns the child's ``(stdout, stderr)``.
    """
    proc = run_warm(f"""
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
    return proc.stdout, proc.stderr


@pytest.mark.parametrize("model, blocked, words", [
    (PLANT, "scipy", "scipy>=1.11"),
    (NONLINEAR, "scipy", "scipy>=1.11"),
    (CONTROLLER, "control", "control>=0.10.1"),
])
def test_missing_package_is_named_at_instantiation(fmus, model, blocked, words):
    # sys.modules[name] = None makes "import name" fail, as if it were not installed.
    out, err = instantiate_in_child(fmus[model], f"sys.modules[{blocked!r}] = None")
    assert "REFUSED" in out and words in out and "pip install" in out
    assert f"sys.prefix {sys.prefix}" in out                    # which installation lacks it
    assert "lacks" not in err                                   # a Python host: the log only


def test_wrong_python_is_named_at_instantiation(fmus):
    out, _ = instantiate_in_child(fmus[RATE],
                                  'sys.version_info = (3, 8, 10, "final", 0)')  # an old host
    assert "REFUSED" in out and "needs Python >= 3.10" in out


def _libpython():
    """This interpreter's shared library (what a C/C++ host loads with LD_PRELOAD)."""
    import sysconfig
    lib = Path(sysconfig.get_config_var("LIBDIR") or "") / (sysconfig.get_config_var("LDLIBRARY")
                                                            or "")
    if not (lib.suffix == ".so" or ".so." in lib.name) or not lib.is_file():
        pytest.fail(f"this Python ({sys.executable}) has no shared libpython ({lib}): the test "
                    f"needs one built with --enable-shared, as a C/C++ host does")
    return lib


def test_a_c_host_that_a_null_category_kills_still_shows_the_missing_package(fmus, tmp_path):
    # As in OMSimulator with LD_PRELOAD of a libpython whose packages lack python-control:
    # pythonfmu reports the refused instantiation with a NULL category, the host's logger
    # aborts on it (this host on purpose, OMSimulator in std::string), and the message is lost
    # with it -- unless the FMU wrote it to stderr first, which it does in a C/C++ host.
    import signal
    import site
    import subprocess
    import zipfile
    from xml.etree import ElementTree
    from helpers import C_HOST, NATIVE_INCLUDE
    exe = tmp_path / "null_category"
    subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-I",
                    str(NATIVE_INCLUDE), "-D_POSIX_C_SOURCE=200809L", "-o", str(exe),
                    str(C_HOST.with_name("null_category.c")), "-ldl"], check=True)
    folder = tmp_path / "controller"
    with zipfile.ZipFile(fmus[CONTROLLER]) as z:
        z.extractall(folder)
    root = ElementTree.parse(folder / "modelDescription.xml").getroot()
    identifier = root.find("CoSimulation").get("modelIdentifier")
    # The embedded interpreter: PYTHONHOME its libpython's installation (else it takes the
    # prefix of whichever python3 is on PATH, here Debian's, and fails on the standard
    # library), this interpreter's packages through PYTHONPATH, and a "control" ahead of them
    # that cannot be imported (the installation lacks it).
    shadow = tmp_path / "shadow" / "control"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text('raise ImportError("no python-control here")\n')
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "LD_PRELOAD": str(_libpython()),
           "PYTHONHOME": sys.base_prefix,
           "PYTHONPATH": ":".join([str(shadow.parent), *site.getsitepackages()])}
    proc = subprocess.run([str(exe), str(folder / "binaries" / "linux64" / f"{identifier}.so"),
                           root.get("guid"), (folder / "resources").as_uri()],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == -signal.SIGABRT, (proc.returncode, proc.stderr[-2000:])
    err = proc.stderr
    assert "NULL category; aborting" in err                     # the host did die of it ...
    said = err.find("MultirateMPCController.fmu runs on the importing host's Python")
    assert 0 <= said < err.find("NULL category"), err[-2000:]    # ... after the FMU said why
    assert "lacks: control>=0.10.1 (ImportError: no python-control here)" in err
    assert "python -m pip install" in err and "'control>=0.10.1'" in err


@pytest.mark.slow
@pytest.mark.parametrize("model, stop", [(PLANT, 5.0),
                                         (NONLINEAR, 5.0),
                                         (CONTROLLER, 5.0), (RATE, 5.0)])
def test_fmpy_cli_info_and_simulate_each_fmu_alone(fmus, tmp_path, model, stop):
    import numpy as np
    out = tmp_path / f"{model}.csv"
    proc = run_warm(f"""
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
