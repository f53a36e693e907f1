"""The native FMUs' win64 binaries: what they import and export, byte-reproducible builds,
fmpy's view of them, and the C host built for Windows running them under wine: the closed
loop equals the linux64 host's and our fmpy master's, and bad input (a Linux binary, a
missing DLL, a wrong step) is refused with a readable message, not a crash.

Needs mingw-w64 (x86_64-w64-mingw32-gcc) and wine (Debian: gcc-mingw-w64-x86-64 wine64;
``.ci/run`` installs both); without them the tests fail saying what to install.
"""

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.host.fmus import FmuPair, run_cosim
from cosim.host.schedule import Schedule
from fmu_build.catalogue import CATALOGUE
from fmu_build.native_build import build_native_fmu
from fmu_support.fmi_states import empty_step_note
from helpers import (C_HOST, CLOSED_LOOP, CONTROLLER, NATIVE_INCLUDE, NONLINEAR, PLANT, RATE,
                     relative_differences, unzip_fmus)

#: The largest relative difference allowed between the win64 and the linux64 closed loop.
TOLERANCE = 1e-12
#: DLLs a win64 binary may import: the Windows kernel and C runtime (msvcrt or the UCRT's
#: api sets), nothing that would have to be shipped beside it.
SYSTEM_DLLS = re.compile(r"(kernel32|msvcrt|api-ms-win-crt-[a-z0-9-]+)\.dll", re.I)


def windows_path(path):
    """A Linux path as wine's drive Z: (the root of the Linux file system) names it."""
    return "Z:" + str(path).replace("/", "\\")


@pytest.fixture(scope="module")
def hosts(tmp_path_factory, native_fmus, mingw, c_hosts):
    """The C host for linux64 and for win64 (one source), and the unzipped native FMUs."""
    folder = tmp_path_factory.mktemp("c_hosts")
    return {"linux64": c_hosts(), "win64": c_hosts("win64"),
            "dirs": unzip_fmus(native_fmus, folder)}


def run_linux(hosts, *args):
    return subprocess.run(["env", "-i", str(hosts["linux64"]), *map(str, args)],
                          capture_output=True, text=True, timeout=60)


def run_windows(wine, hosts, command, *dirs, extra=()):
    return wine([hosts["win64"], command, *map(windows_path, dirs), *extra])


def table(stdout):
    return np.genfromtxt(stdout.splitlines(), delimiter=",", names=True)


def imported_dlls(objdump, binary):
    out = subprocess.run([objdump, "-p", str(binary)], capture_output=True, text=True,
                         check=True).stdout
    return re.findall(r"DLL Name: (\S+)", out)


def exported_names(objdump, binary):
    out = subprocess.run([objdump, "-p", str(binary)], capture_output=True, text=True,
                         check=True).stdout
    table_ = out.split("[Ordinal/Name Pointer] Table", 1)[1].split("\n\n", 1)[0]
    return set(re.findall(r"\]\s+(\w+)", table_))


# -- the binaries --------------------------------------------------------------------------

def test_every_native_fmu_carries_a_win64_dll_that_imports_only_windows_and_exports_fmi2(
        native_fmus, hosts, mingw):
    _, objdump = mingw
    # Every function fmi2Functions.h declares for export, read from the header itself.
    declared = set(re.findall(r"FMI2_Export\s+\w+TYPE\s+(fmi2\w+);",
                              (NATIVE_INCLUDE / "fmi2Functions.h").read_text()))
    assert {"fmi2Instantiate", "fmi2DoStep", "fmi2SerializeFMUstate"} <= declared
    for name in native_fmus:
        dll = hosts["dirs"][name] / "binaries" / "win64" / f"{name}.dll"
        assert dll.is_file(), name
        dlls = imported_dlls(objdump, dll)
        print(f"{name}.dll imports {', '.join(dlls)}")
        assert dlls and all(SYSTEM_DLLS.fullmatch(d) for d in dlls), (name, dlls)
        assert declared <= exported_names(objdump, dll), name
    dlls = imported_dlls(objdump, hosts["win64"])
    assert all(SYSTEM_DLLS.fullmatch(d) for d in dlls), dlls


def test_two_builds_in_different_folders_give_the_same_fmu_bytes_with_the_win64_dll(
        native_fmus, tmp_path):
    # ld would write the link time into the DLL and derive its image base from the
    # output's path (the build's temporary folder): the build switches both off.
    again = build_native_fmu(CATALOGUE[PLANT], tmp_path / "elsewhere" / "deeper",
                             validate=False)
    assert again.read_bytes() == Path(native_fmus[PLANT]).read_bytes()


def test_fmpy_validates_the_fmus_and_lists_both_platforms(native_fmus):
    from fmpy import supported_platforms
    from fmpy.validation import validate_fmu
    cli = Path(sys.executable).with_name("fmpy")
    for name, path in native_fmus.items():
        assert validate_fmu(str(path)) == [], name
        assert sorted(supported_platforms(str(path))) == ["c-code", "linux64", "win64"], name
        proc = subprocess.run([str(cli), "validate", str(path)], capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout
        info = subprocess.run([str(cli), "info", str(path)], capture_output=True, text=True,
                              timeout=120).stdout
        assert re.search(r"Platforms\s+c-code, linux64, win64", info), info


def test_without_mingw_the_build_ships_linux64_says_so_and_refuses_a_required_win64(tmp_path):
    script = Path(__file__).resolve().parents[1] / "scripts" / "build_fmus.py"
    env = dict(os.environ, CC_WIN64=str(tmp_path / "no-such-gcc"))
    proc = subprocess.run([sys.executable, str(script), "--out", str(tmp_path), RATE],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "binaries: linux64)" in proc.stdout
    assert "native FMUs without win64 binaries: no x86_64-w64-mingw32-gcc" in proc.stdout
    from fmpy import supported_platforms
    assert supported_platforms(str(tmp_path / "native" / f"{RATE}.fmu")) == ["c-code", "linux64"]
    proc = subprocess.run([sys.executable, str(script), "--out", str(tmp_path / "required"),
                           "--platforms", "linux64,win64", RATE],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 1
    assert proc.stderr.startswith("build_fmus: win64: no x86_64-w64-mingw32-gcc")
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


# -- the win64 host under wine ---------------------------------------------------------------

@pytest.mark.parametrize("loop", ["closed", "plant alone"])
def test_the_win64_host_under_wine_runs_like_the_linux64_host_and_the_fmpy_master(
        wine, hosts, native_fmus, loop):
    dirs = [hosts["dirs"][PLANT]] + ([hosts["dirs"][CONTROLLER]] if loop == "closed" else [])
    started = time.perf_counter()
    win = run_windows(wine, hosts, "run", *dirs)
    seconds = time.perf_counter() - started
    lin = run_linux(hosts, "run", *dirs)
    assert win.returncode == 0, win.stderr
    assert lin.returncode == 0, lin.stderr
    got, ref = table(win.stdout), table(lin.stdout)
    assert got.dtype.names == ref.dtype.names and len(got) == len(ref) == 1001
    diffs = relative_differences({n: got[n] for n in got.dtype.names},
                                 {n: ref[n] for n in ref.dtype.names})
    print(f"{loop}: win64 under wine vs linux64, largest relative difference "
          f"{max(diffs.values()):.3g} ({seconds:.2f} s under wine)")
    assert max(diffs.values()) <= TOLERANCE, diffs
    assert np.array_equal(got["u"], ref["u"])            # the same decisions and pulses
    assert np.abs(got["u"]).max() > 0 and np.abs(got["z"]).max() > 0
    # Our fmpy master on the same FMUs (their linux64 binaries), the host's settings.
    pair = FmuPair(native_fmus[PLANT], native_fmus[CONTROLLER])
    try:
        master = run_cosim(Schedule(stop_time=5.0), pair.plant,
                           pair.controller if loop == "closed" else None,
                           {"sensor_noise": True, "seed": 3}, {},
                           open_loop_u=(None if loop == "closed" else
                                        lambda t: 2.7e-4 if 0.1 - 1e-12 <= t < 0.105 - 1e-12
                                        else 0.0))
    finally:
        pair.close()
    for name in got.dtype.names[2:]:
        scale = np.abs(master[name]).max()
        assert np.abs(got[name] - master[name]).max() <= TOLERANCE * scale, name


def test_the_closed_loop_fmu_s_win64_dll_under_wine_runs_like_its_linux64_binary(wine, hosts):
    """The one-FMU closed loop (its two parts in one DLL) against the two-FMU loop too."""
    win = run_windows(wine, hosts, "mpc", hosts["dirs"][CLOSED_LOOP])
    lin = run_linux(hosts, "mpc", hosts["dirs"][CLOSED_LOOP])
    pair = run_linux(hosts, "run", hosts["dirs"][PLANT], hosts["dirs"][CONTROLLER])
    for proc in (win, lin, pair):
        assert proc.returncode == 0, proc.stderr
    got, ref, two = table(win.stdout), table(lin.stdout), table(pair.stdout)
    assert len(got) == len(ref) == 1001
    diffs = relative_differences({n: got[n] for n in got.dtype.names},
                                 {n: ref[n] for n in ref.dtype.names})
    assert max(diffs.values()) <= TOLERANCE, diffs
    for name in got.dtype.names[2:]:                     # u at 5 s: see host.c ("mpc")
        scale = np.abs(two[name]).max()
        assert np.abs(got[name] - two[name]).max() <= TOLERANCE * scale, name
    assert np.array_equal(got["u"][:-1], two["u"][:-1]) and np.abs(got["u"]).max() > 0


def test_the_nonlinear_plant_s_win64_dll_under_wine_runs_like_its_linux64_binary(wine, hosts):
    """To its integrator's accuracy: mingw-w64's libm differs by an ulp or two (below), which
    can choose another valid step sequence where a valve opening decays onto its clip."""
    dirs = (hosts["dirs"][NONLINEAR], hosts["dirs"][CONTROLLER])
    win, lin = run_windows(wine, hosts, "run", *dirs), run_linux(hosts, "run", *dirs)
    assert win.returncode == 0, win.stderr
    assert lin.returncode == 0, lin.stderr
    got, ref = table(win.stdout), table(lin.stdout)
    assert got.dtype.names == ref.dtype.names and len(got) == len(ref) == 1001
    diffs = relative_differences({n: got[n] for n in got.dtype.names[2:]},
                                 {n: ref[n] for n in ref.dtype.names[2:]})
    print(f"nonlinear plant: win64 under wine vs linux64, largest relative difference "
          f"{max(diffs.values()):.3g}")
    assert max(diffs.values()) <= 20 * 1e-6, diffs        # 20 x the default tolerance
    assert np.abs(got["u"]).max() > 0 and np.abs(got["z"]).max() > 0


def test_the_win64_closed_loop_under_wine_20_runs_never_crash(wine, hosts):
    dirs = (hosts["dirs"][PLANT], hosts["dirs"][CONTROLLER])
    outputs, started = set(), time.perf_counter()
    for _ in range(20):
        proc = run_windows(wine, hosts, "run", *dirs)
        assert proc.returncode == 0, proc.stderr
        outputs.add(proc.stdout)
    print(f"20 closed loops under wine: {time.perf_counter() - started:.1f} s")
    assert len(outputs) == 1                            # and the same result every time


@pytest.mark.parametrize("model", [PLANT, RATE])
def test_legal_and_illegal_calls_on_the_win64_dll_under_wine(wine, hosts, model):
    # Every status as the layer's policy says, and every allocation freed (exit 4 if not).
    proc = run_windows(wine, hosts, "abuse", hosts["dirs"][model])
    assert proc.returncode == 0, proc.stderr
    assert "OK" in proc.stderr


# -- bad input --------------------------------------------------------------------------------

def _copy_fmu(hosts, model, folder):
    target = folder / model
    shutil.copytree(hosts["dirs"][model], target)
    return target


def test_the_windows_host_refuses_a_linux_binary_and_a_missing_dll_readably(
        wine, hosts, tmp_path):
    # The .so in place of the .dll: LoadLibrary refuses it.
    fake = _copy_fmu(hosts, PLANT, tmp_path / "so_as_dll")
    dll = fake / "binaries" / "win64" / f"{PLANT}.dll"
    shutil.copyfile(fake / "binaries" / "linux64" / f"{PLANT}.so", dll)
    proc = run_windows(wine, hosts, "run", fake)
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    assert f"cannot load {windows_path(dll)} (not a win64 library?): error " in proc.stderr
    # A linux64-only FMU: no win64 DLL at all.
    bare = _copy_fmu(hosts, PLANT, tmp_path / "linux_only")
    (bare / "binaries" / "win64" / f"{PLANT}.dll").unlink()
    proc = run_windows(wine, hosts, "run", bare)
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    assert "no such file: the FMU has no win64 binary" in proc.stderr
    # and the controller missing beside a good plant: the same
    proc = run_windows(wine, hosts, "run", hosts["dirs"][PLANT], tmp_path / "nothing")
    assert proc.returncode == 1 and "cannot open" in proc.stderr, proc.stderr


def test_the_linux_host_refuses_a_windows_binary_readably(hosts, tmp_path):
    fake = _copy_fmu(hosts, PLANT, tmp_path)
    so = fake / "binaries" / "linux64" / f"{PLANT}.so"
    shutil.copyfile(fake / "binaries" / "win64" / f"{PLANT}.dll", so)
    proc = run_linux(hosts, "run", fake)
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    assert f"cannot load {so} (not a linux64 library?): " in proc.stderr
    assert "invalid ELF header" in proc.stderr


@pytest.mark.parametrize("model, step, status, words", [
    (CONTROLLER, 0.005, "fmi2Discard", "communicationStepSize = 0.005 s must equal T_y = 0.02 s"),
    (PLANT, 20.0, "fmi2Error", "goes past stopTime = 5 s"),
    (CONTROLLER, 0.02, "fmi2OK", None),
    # a summing host's last step (250 x 20 ms): empty, for the nonlinear plant too
    (NONLINEAR, 1.865174681370263e-14, "fmi2OK",
     empty_step_note(1.865174681370263e-14, 0.0, 0.0)),
])
def test_a_wrong_step_under_wine_is_refused_with_the_fmus_message(wine, hosts, model, step,
                                                                  status, words):
    win = run_windows(wine, hosts, "step", hosts["dirs"][model], extra=[step])
    lin = run_linux(hosts, "step", hosts["dirs"][model], step)
    assert win.returncode == lin.returncode == (0 if status == "fmi2OK" else 2), win.stderr
    line = win.stdout.strip()
    assert line == lin.stdout.strip()                   # the same status and message
    assert line.startswith(f"fmi2DoStep(0, {step:.17g}) returned {status}")
    if words:
        assert words in line, line


# -- the libm functions the models call --------------------------------------------------------

def _libm_exports():
    libm = subprocess.run(["cc", "-print-file-name=libm.so.6"], capture_output=True,
                          text=True, check=True).stdout.strip()
    out = subprocess.run(["nm", "-D", "--defined-only", libm], capture_output=True, text=True,
                         check=True).stdout
    return {line.split()[-1].split("@")[0] for line in out.splitlines() if line.strip()}


def test_the_libm_functions_agree_to_one_ulp_between_glibc_and_mingw_w64(
        wine, hosts, native_fmus, mingw, tmp_path):
    source = C_HOST.with_name("libm.c")
    called = set()
    libm = _libm_exports()
    for name in native_fmus:
        so = hosts["dirs"][name] / "binaries" / "linux64" / f"{name}.so"
        out = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True,
                             text=True, check=True).stdout
        called |= {line.split()[-1].split("@")[0] for line in out.splitlines()} & libm
    tested = set(re.findall(r'print\("(\w+)"', source.read_text()))
    assert called and called <= tested, f"add {sorted(called - tested)} to {source.name}"
    subprocess.run(["cc", "-std=c99", "-O2", "-o", str(tmp_path / "libm"), str(source), "-lm"],
                   check=True)
    subprocess.run([mingw[0], "-std=c99", "-O2", "-o", str(tmp_path / "libm.exe"), str(source)],
                   check=True)
    n = 20000
    lin = subprocess.run([str(tmp_path / "libm"), str(n)], capture_output=True, text=True,
                         check=True).stdout.split()
    win = wine([tmp_path / "libm.exe", n])
    assert win.returncode == 0, win.stderr
    win = win.stdout.split()
    assert len(lin) == len(win) == 2 * n * len(tested) and lin[::2] == win[::2]
    ulps, differ = {}, {}
    for name, a, b in zip(lin[::2], lin[1::2], win[1::2]):
        d = abs(int(a, 16) - int(b, 16))    # in ulps, for results of the same sign
        ulps[name] = max(ulps.get(name, 0), d)
        differ[name] = differ.get(name, 0) + (d != 0)
    print("win64 vs linux64 libm, " + ", ".join(f"{k}: {differ[k]} of {n} differ, by at most "
                                                f"{ulps[k]} ulp" for k in sorted(ulps)))
    # mingw-w64's expm1 (the nonlinear plant's polytrope) is 2 ulp off glibc's for about 7 %
    # of the arguments; every other function at most 1 ulp.
    assert ulps.pop("expm1") <= 2 and max(ulps.values()) <= 1, ulps
    # The operations IEEE 754 rounds exactly are the same bits on both.
    assert all(ulps[k] == 0 for k in ("sqrt", "ceil", "nearbyint", "llround", "lround", "ldexp",
                                      "fmin", "fmax"))
