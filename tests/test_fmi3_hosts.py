"""The FMI 3.0 layer with no Python in the process: a C host (tests/c_host/fmi3_host.c) runs
every FMI 3.0 FMU and a fixed sequence of illegal calls, linked with the FMU's sources under
AddressSanitizer and UBSan, loading its linux64 binary under valgrind, and, built by
mingw-w64, loading its win64 DLL under wine (the run equal to the linux64 one).
"""

import os
import shutil
import subprocess
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description

from helpers import NATIVE_INCLUDE, NATIVE_MODELS, REPO, link_sanitized_fmi3_host

pytestmark = pytest.mark.native

HOST = REPO / "tests" / "c_host" / "fmi3_host.c"
#: Checks of the host's abuse sequence (a change of the host changes it).
N_CHECKS = 52
#: Steps of the host's run.
N_STEPS = 200
#: Inputs the host sets before initialization, where a model has them: a valve flow into
#: the plants, a displacement measured by the controller, commands into the rate
#: transition (the FMI 3 array U, all its elements; the closed loop's default impulse
#: moves it by itself).
INPUTS = {"u": [2.0e-4], "z_meas": [1.0e-4], "U": [1.0e-4, -1.0e-4, 0.0, 1.0e-4]}
#: The largest relative difference allowed between the win64 and the linux64 run (mingw's
#: libm rounds exp and pow differently in the last bits; the FMI 2 win64 tests allow it too).
TOLERANCE = 1e-12


@pytest.fixture(scope="module")
def unzipped(fmi3_fmus, tmp_path_factory):
    """``{model: (folder, host arguments after LIBRARY)}``."""
    root = tmp_path_factory.mktemp("fmi3_unzipped")
    out = {}
    for model in NATIVE_MODELS:
        folder = root / model
        with zipfile.ZipFile(fmi3_fmus[model]) as z:
            z.extractall(folder)
        md = read_model_description(str(fmi3_fmus[model]))
        vrs = {v.name: v.valueReference for v in md.modelVariables}
        # an array's value reference with its number of values: VR*N
        outputs = [f"{v.valueReference}*{v.dimensions[0].start}" if v.dimensions
                   else str(v.valueReference) for v in md.modelVariables
                   if v.causality == "output" and v.type == "Float64"]
        inputs = {v.name: int(v.dimensions[0].start) if v.dimensions else 1
                  for v in md.modelVariables if v.causality == "input"}
        sets = [f"set:{vrs[name]}=" + ",".join(repr(x) for x in value)
                for name, value in INPUTS.items() if inputs.get(name) == len(value)]
        assert inputs.get("U", len(INPUTS["U"])) == len(INPUTS["U"]), model   # all of U set
        args = [md.guid, str(folder / "resources") + os.sep, md.defaultExperiment.stepSize,
                str(N_STEPS), str(vrs["time"]), *sets, *outputs]
        out[model] = (folder, args)
    return out


@pytest.fixture(scope="module")
def linux_host(tmp_path_factory):
    exe = tmp_path_factory.mktemp("fmi3_host") / "fmi3_host"
    subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
                    "-D_POSIX_C_SOURCE=200809L", "-I", str(NATIVE_INCLUDE), "-o", str(exe),
                    str(HOST), "-ldl", "-lm"], check=True)
    return exe


def _rows(stdout):
    lines = [line for line in stdout.splitlines() if line and line[0] in "-0123456789"]
    return np.array([[float(x) for x in line.split(",")] for line in lines])


def _passed(proc):
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert proc.stdout.strip().splitlines()[-1] == f"OK, {N_CHECKS} checks"
    rows = _rows(proc.stdout)
    assert rows.shape[0] == N_STEPS and np.isfinite(rows).all()
    return rows


@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_the_layer_under_asan_and_ubsan_runs_and_refuses_every_bad_call(unzipped, tmp_path,
                                                                        sanitized_fmi3, model):
    folder, args = unzipped[model]
    exe = link_sanitized_fmi3_host(tmp_path / "host_asan", HOST, folder / "sources",
                                   sanitized_fmi3(model))
    env = {"PATH": os.environ.get("PATH", ""), "ASAN_OPTIONS": "detect_leaks=1",
           "UBSAN_OPTIONS": "print_stacktrace=1"}
    proc = subprocess.run([str(exe), "-", *args], capture_output=True, text=True, env=env,
                          timeout=300)
    _passed(proc)
    assert "AddressSanitizer" not in proc.stderr and "runtime error" not in proc.stderr


@pytest.mark.valgrind
@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_the_shipped_binary_under_valgrind_has_no_invalid_access_and_no_leak(
        unzipped, linux_host, model):
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is needed (apt-get install -y valgrind)")
    folder, args = unzipped[model]
    library = folder / "binaries" / "x86_64-linux" / f"{model}.so"
    proc = subprocess.run(["valgrind", "-q", "--error-exitcode=9", "--leak-check=full",
                           "--errors-for-leak-kinds=definite,indirect", str(linux_host),
                           str(library), *args], capture_output=True, text=True, timeout=600)
    _passed(proc)
    assert "==" not in proc.stderr                  # no valgrind report at all


@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_the_win64_dll_under_wine_runs_like_the_linux64_binary(unzipped, linux_host, mingw,
                                                               wine, tmp_path, model):
    gcc, _ = mingw
    exe = tmp_path / "fmi3_host.exe"
    subprocess.run([gcc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-I",
                    str(NATIVE_INCLUDE), "-o", str(exe), str(HOST)], check=True)
    folder, args = unzipped[model]
    linux = subprocess.run([str(linux_host), str(folder / "binaries" / "x86_64-linux"
                                                 / f"{model}.so"), *args],
                           capture_output=True, text=True, timeout=300)
    expected = _passed(linux)
    # wine's Z: drive is the Linux root: Windows paths with backslashes.
    win_args = list(args)
    win_args[1] = "Z:" + str(folder / "resources").replace("/", "\\") + "\\"
    dll = "Z:" + str(folder / "binaries" / "x86_64-windows" / f"{model}.dll").replace("/", "\\")
    proc = wine([exe, dll, *win_args])
    got = _passed(proc)
    scale = np.maximum(np.abs(expected).max(axis=0), 1e-300)
    worst = float((np.abs(got - expected).max(axis=0) / scale).max())
    print(f"{model}: win64 under wine vs linux64, largest relative difference {worst:.3g}")
    assert worst <= TOLERANCE
    assert np.abs(expected).max() > 0               # a run that does something
