"""Small drivers used by several test modules."""

import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path
from xml.etree.ElementTree import fromstring

import numpy as np

from cosim.host.fmi import ExtractedFmu, FmuCallError, FmuInstance
from fmu_build.catalogue import (closed_loop_fmu, controller_fmu, native_models, plant_fmu,
                                 rate_transition_fmu)
from plant_fmu import PlantSimulator

STATE = ("z", "dz", "p_a", "p_b")
#: The FMUs by role, as the catalogue names them.
PLANT, NONLINEAR = plant_fmu("linear").model, plant_fmu("nonlinear").model
CONTROLLER, RATE = controller_fmu().model, rate_transition_fmu().model
#: The closed loop (plant and controller in one FMU; native only).
CLOSED_LOOP = closed_loop_fmu().model
#: The FMUs that have a native build.
NATIVE_MODELS = native_models()
REPO = Path(__file__).resolve().parents[1]
#: The C host (one source for Linux and Windows) and the layer's headers it includes.
C_HOST = REPO / "tests" / "c_host" / "host.c"
NATIVE_INCLUDE = REPO / "fmu_support" / "native"
#: The flags of the sanitizer builds: AddressSanitizer and UBSan, and an invalid access or
#: undefined behaviour aborts the program (-fno-sanitize-recover).
SANITIZE = ("-g", "-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all")


def step_times(step_sizes, t0=0.0):
    """Communication points for a list of step sizes, as exact as floats allow."""
    return t0 + np.concatenate([[0.0], np.cumsum(step_sizes)])


def run_core(steps, u_of_t, **kwargs):
    """Drive the plain-Python plant over ``steps`` with ``u`` from ``u_of_t(t_start)``.

    Returns the times and the states at every communication point.
    """
    sim = PlantSimulator(**kwargs)
    times = step_times(steps, sim.t)
    xs = [sim.x.copy()]
    for t, t_next in zip(times[:-1], times[1:]):
        xs.append(sim.advance(t_next, u_of_t(t)))
    return times, np.array(xs)


def run_fmu(path, steps, inputs, parameters=None, outputs=STATE, start_time=0.0):
    """Drive an FMU through fmpy: ``inputs(t) -> {name: value}`` set before each step."""
    fmu = ExtractedFmu(path)
    inst = FmuInstance(fmu, "dut")
    try:
        inst.instantiate(start_time=start_time, parameters=parameters)
        times = step_times(steps, start_time)
        rows = [inst.get(outputs)]
        for t, h in zip(times[:-1], steps):
            inst.set(inputs(t))
            inst.do_step(t, h)
            rows.append(inst.get(outputs))
        return times, np.array(rows)
    finally:
        inst.free()
        fmu.cleanup()


def refusal_at_instantiation(fmu, parameters, name="refused"):
    """The FmuCallError of instantiating ``fmu`` (an ExtractedFmu) with ``parameters``.

    Fails the test if the FMU takes them; the instance is freed either way.
    """
    import pytest
    inst = FmuInstance(fmu, name)
    try:
        with pytest.raises(FmuCallError) as info:
            inst.instantiate(parameters=parameters)
        return info.value
    finally:
        inst.free()


def run_python(code, timeout=120):
    """Run ``code`` in a fresh interpreter; return the CompletedProcess."""
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=timeout)


def by_build(models=None, builds=("python", "native")):
    """``pytest.param(build, model)`` for every FMU of each build, the native ones marked.

    ``models``: model names (default: every FMU of the catalogue); a model
    gets a case for each build it has (no native case without C sources, no python
    case for the native-only closed loop).
    """
    import pytest

    from fmu_build.catalogue import CATALOGUE, native_models

    native = set(native_models())
    cases = []
    for build in builds:
        for model in models or CATALOGUE:
            if build == "native" and model not in native:
                continue
            if build == "python" and "python" not in CATALOGUE[model].builds:
                continue
            marks = [pytest.mark.native] if build == "native" else []
            cases.append(pytest.param(build, model, id=f"{build}-{model}", marks=marks))
    return cases


def free_port():
    """A TCP port free on 127.0.0.1 now (for a server a test starts)."""
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_processes(procs, timeout=30):
    """Terminate ``procs`` (the last started first), wait for each, kill what outlives ``timeout`` s."""
    for proc in reversed(procs):
        proc.terminate()
    for proc in procs:
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout)


def compile_c_host(exe, platform="linux64", extra_flags=(), source=C_HOST):
    """Compile a C host (:data:`C_HOST`, or ``source``) into ``exe`` for ``"linux64"`` (cc)
    or ``"win64"`` (mingw-w64).

    The same warnings as the FMUs' binaries, then ``extra_flags`` (e.g. sanitizers);
    raises CalledProcessError if the compiler fails.
    """
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", *extra_flags,
             "-I", str(NATIVE_INCLUDE)]
    if platform == "linux64":
        cmd = ["cc", *flags, "-D_POSIX_C_SOURCE=200809L", "-o", str(exe), str(source),
               "-ldl", "-lm"]
    elif platform == "win64":
        from fmu_build.native_build import WIN64_COMPILER, win64_compiler
        compiler = win64_compiler()
        if compiler is None:
            raise FileNotFoundError(f"{WIN64_COMPILER} is needed for the win64 host "
                                    f"(apt-get install gcc-mingw-w64-x86-64)")
        cmd = [compiler, *flags, "-o", str(exe), str(source)]
    else:
        raise ValueError(platform)
    subprocess.run(cmd, check=True)
    return exe


def fmu_source_files(sources):
    """The C files an FMU's ``sources/buildDescription.xml`` lists, as paths in ``sources``."""
    from xml.etree import ElementTree
    return [Path(sources) / f.get("name") for f in
            ElementTree.parse(Path(sources) / "buildDescription.xml").getroot().iter("SourceFile")]


def compile_sanitized_archive(fmu, folder):
    """Compile an FMU's own sources under :data:`SANITIZE` into a static library.

    The FMU is unzipped into ``folder / "fmu"``; each C file its buildDescription.xml
    lists is compiled (position-independent, the FMUs' warnings, its own ``sources/``
    first on the include path) in a thread of its own, and the objects are archived into
    ``folder / "libsanitized.a"``, which is returned. Link it into a C host, or into a
    shared library with ``-Wl,--whole-archive`` (every fmi3 function, not only those a
    host calls).
    """
    from concurrent.futures import ThreadPoolExecutor
    unzipped = Path(folder) / "fmu"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unzipped)
    units = fmu_source_files(unzipped / "sources")
    objects = [Path(folder) / f"{unit.stem}.o" for unit in units]

    def compile_unit(unit, obj):
        subprocess.run(["cc", "-std=c99", "-fPIC", "-Wall", "-Wextra", "-Werror", *SANITIZE,
                        "-I", str(unzipped / "sources"), "-c", "-o", str(obj), str(unit)],
                       check=True)
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        list(pool.map(compile_unit, units, objects))
    archive = Path(folder) / "libsanitized.a"
    subprocess.run(["ar", "rcs", str(archive), *map(str, objects)], check=True)
    return archive


def link_sanitized_fmi3_host(exe, host, sources, archive):
    """Compile the FMI 3.0 C host ``host`` with the FMU linked in (``-DFMI3_LINKED``): the
    archive of :func:`compile_sanitized_archive`, under :data:`SANITIZE`; ``exe``.

    ``sources``: the unzipped FMU's ``sources/``, whose config.h comes before the layer's
    folder (the host's FMI headers) on the include path.
    """
    subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", *SANITIZE,
                    "-DFMI3_LINKED", "-I", str(sources), "-I", str(NATIVE_INCLUDE),
                    "-o", str(exe), str(host), str(archive), "-lm"], check=True)
    return exe


def rebuild_with_fmpy(fmu, folder, cmake_options=None):
    """Unzip ``fmu`` into ``folder`` and rebuild its linux64 binary from its own sources/
    with fmpy's ``build_platform_binary`` (CMake, the venv's ``cmake`` on PATH).

    Returns the rebuilt binary's path (the shipped one is deleted first, so it is fmpy's).
    """
    from fmpy.build import build_platform_binary
    folder = Path(folder)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
        model = fromstring(z.read("modelDescription.xml")).find("CoSimulation").get(
            "modelIdentifier")
    binary = folder / "binaries" / "linux64" / f"{model}.so"
    binary.unlink()
    path = os.environ["PATH"]
    os.environ["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{path}"   # cmake
    try:
        build_platform_binary(str(folder.resolve()), cmake_options=cmake_options)
    finally:
        os.environ["PATH"] = path
    assert binary.is_file()
    return binary


def unzip_fmus(fmus, folder):
    """Unzip each FMU of ``{name: path}`` into ``folder / name``; return ``{name: folder}``."""
    dirs = {}
    for name, path in fmus.items():
        dirs[name] = Path(folder) / name
        with zipfile.ZipFile(path) as z:
            z.extractall(dirs[name])
    return dirs


def relative_differences(a, b):
    """``{channel: max |a - b| / max |b|}`` over every sample (NaN where both are NaN).

    A channel that is 0 throughout in ``b`` must be 0 in ``a`` too (its difference
    is then taken absolutely).
    """
    out = {}
    assert list(a) == list(b)
    for name in a:
        x, y = np.asarray(a[name], float), np.asarray(b[name], float)
        assert x.shape == y.shape, name
        both_nan = np.isnan(x) & np.isnan(y)
        assert np.array_equal(np.isnan(x), np.isnan(y)), name
        x, y = x[~both_nan], y[~both_nan]
        scale = np.abs(y).max() if y.size else 0.0
        diff = np.abs(x - y).max() if y.size else 0.0
        out[name] = diff / scale if scale > 0 else diff
    return out


class DenseLibrary:
    """table_model/native/dense.c through ctypes: its matrices as views (``la_view``) of
    20 x 20 row-major arrays and each call's temporaries in a workspace (``la_work``) of
    ``work_size`` doubles; ``peak`` is the most the last call used of it."""

    def __init__(self, library, work_size=20000):
        import ctypes

        class View(ctypes.Structure):
            _fields_ = [("p", ctypes.c_void_p), ("ld", ctypes.c_int)]

        class Work(ctypes.Structure):
            _fields_ = [("base", ctypes.c_void_p), ("size", ctypes.c_size_t),
                        ("used", ctypes.c_size_t), ("peak", ctypes.c_size_t),
                        ("failed", ctypes.c_int)]

        self.lib, self.View, self.Work = ctypes.CDLL(str(library)), View, Work
        self.buffer = np.zeros(work_size)
        self.peak = 0

    def view(self, a):
        """The view of a C-contiguous 2-D float64 array (its rows' stride)."""
        assert a.flags.c_contiguous and a.dtype == np.float64 and a.ndim == 2
        return self.View(a.ctypes.data, a.shape[1])

    def call(self, name, *args):
        """dense.c's ``name`` with args (arrays as views or pointers by their
        dimension, the rest as given) and a fresh workspace last; its return value."""
        import ctypes
        work = self.Work()
        self.lib.la_work_init(ctypes.byref(work), self.buffer.ctypes.data_as(ctypes.c_void_p),
                              ctypes.c_size_t(self.buffer.size))
        converted = [self.view(a) if isinstance(a, np.ndarray) and a.ndim == 2
                     else a.ctypes.data_as(ctypes.c_void_p) if isinstance(a, np.ndarray)
                     else a for a in args]
        rc = getattr(self.lib, name)(*converted, ctypes.byref(work))
        self.peak = work.peak
        return rc
