"""The controller's Scheduled Execution with no Python in the process: a C host
(tests/c_host/fmi3_scheduled_host.c) activates its partition every T_y and runs a fixed
sequence of illegal calls, linked with the FMU's sources under AddressSanitizer and UBSan,
loading its linux64 binary under valgrind, and, built by mingw-w64, loading its win64 DLL
under wine. The activations' outputs equal the same host's co-simulation steps of the
same binary bit for bit (and the win64 ones the linux64 ones).
"""

import os
import shutil
import subprocess
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description

from helpers import CONTROLLER, NATIVE_INCLUDE, REPO, link_sanitized_fmi3_host

pytestmark = pytest.mark.native

HOST = REPO / "tests" / "c_host" / "fmi3_scheduled_host.c"
#: Checks of the host's abuse sequence (a change of the host changes it).
N_CHECKS = 32
#: Ticks of the host's run (5 s at T_y = 20 ms).
N_TICKS = 250


@pytest.fixture(scope="module")
def unzipped(fmi3_fmus, tmp_path_factory):
    """``(folder, host arguments after LIBRARY and before MODE, after MODE)``."""
    folder = tmp_path_factory.mktemp("fmi3_scheduled") / CONTROLLER
    with zipfile.ZipFile(fmi3_fmus[CONTROLLER]) as z:
        z.extractall(folder)
    md = read_model_description(str(fmi3_fmus[CONTROLLER]))
    variables = {v.name: v for v in md.modelVariables}
    vrs = {name: v.valueReference for name, v in variables.items()}
    n = int(variables["U"].dimensions[0].start)          # the array U[1..N] of FMI 2
    head = [md.guid, str(folder / "resources") + os.sep]
    tail = ["0.02", str(N_TICKS), str(vrs["decide"]), str(vrs["z_meas"]),
            str(vrs["U"]), str(n)]
    return folder, head, tail


@pytest.fixture(scope="module")
def linux_host(tmp_path_factory):
    exe = tmp_path_factory.mktemp("fmi3_scheduled_host") / "host"
    subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
                    "-D_POSIX_C_SOURCE=200809L", "-I", str(NATIVE_INCLUDE), "-o", str(exe),
                    str(HOST), "-ldl", "-lm"], check=True)
    return exe


def _rows(proc, checks):
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    last = proc.stdout.strip().splitlines()[-1]
    assert last == (f"OK, {N_CHECKS} checks" if checks else "OK, 0 checks"), last
    lines = [line for line in proc.stdout.splitlines() if line and line[0] in "-0123456789"]
    rows = np.array([[float(x) for x in line.split(",")] for line in lines])
    assert rows.shape[0] == N_TICKS and np.isfinite(rows).all()
    return rows


def _both(command, env=None):
    """The host's rows by Scheduled Execution and by co-simulation; they must be equal."""
    se = _rows(command("se"), True)
    cs = _rows(command("cs"), False)
    assert np.array_equal(se, cs)
    assert np.count_nonzero(se) > 0                 # the controller acted
    return se


def test_scheduled_execution_under_asan_and_ubsan_equals_co_simulation(unzipped, tmp_path,
                                                                       sanitized_fmi3):
    folder, head, tail = unzipped
    exe = link_sanitized_fmi3_host(tmp_path / "host_asan", HOST, folder / "sources",
                                   sanitized_fmi3(CONTROLLER))
    env = {"PATH": os.environ.get("PATH", ""), "ASAN_OPTIONS": "detect_leaks=1",
           "UBSAN_OPTIONS": "print_stacktrace=1"}

    def command(mode):
        proc = subprocess.run([str(exe), "-", *head, mode, *tail], capture_output=True,
                              text=True, env=env, timeout=300)
        assert "AddressSanitizer" not in proc.stderr and "runtime error" not in proc.stderr
        return proc
    _both(command)


@pytest.mark.valgrind
def test_scheduled_execution_under_valgrind_has_no_invalid_access_and_no_leak(unzipped,
                                                                            linux_host):
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is needed (apt-get install -y valgrind)")
    folder, head, tail = unzipped
    library = folder / "binaries" / "x86_64-linux" / f"{CONTROLLER}.so"

    def command(mode):
        proc = subprocess.run(["valgrind", "-q", "--error-exitcode=9", "--leak-check=full",
                               "--errors-for-leak-kinds=definite,indirect", str(linux_host),
                               str(library), *head, mode, *tail], capture_output=True,
                              text=True, timeout=600)
        assert "==" not in proc.stderr, proc.stderr[-3000:]
        return proc
    _both(command)


def test_scheduled_execution_of_the_win64_dll_under_wine_equals_linux64(unzipped, linux_host,
                                                                        mingw, wine, tmp_path):
    gcc, _ = mingw
    folder, head, tail = unzipped
    exe = tmp_path / "fmi3_scheduled_host.exe"
    subprocess.run([gcc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-I",
                    str(NATIVE_INCLUDE), "-o", str(exe), str(HOST)], check=True)
    library = folder / "binaries" / "x86_64-linux" / f"{CONTROLLER}.so"
    expected = _both(lambda mode: subprocess.run(
        [str(linux_host), str(library), *head, mode, *tail], capture_output=True, text=True,
        timeout=300))
    dll = "Z:" + str(folder / "binaries" / "x86_64-windows" / f"{CONTROLLER}.dll").replace(
        "/", "\\")
    win_head = [head[0], "Z:" + str(folder / "resources").replace("/", "\\") + "\\"]
    got = _both(lambda mode: wine([exe, dll, *win_head, mode, *tail]))
    worst = float(np.abs(got - expected).max())
    print(f"{CONTROLLER} by Scheduled Execution: win64 under wine vs linux64, largest "
          f"difference {worst:.3g} kg/s")
    assert np.array_equal(got, expected)            # valve levels: the same decisions
